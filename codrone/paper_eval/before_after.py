"""The report's before / after section: this grid beside an earlier one.

The earlier grid is a folder as ``codrone eval paper`` leaves it: ``flights.jsonl`` (its
store) and ``claims.json`` (its claims table). Its code version is gone, so its flights
are read as stored (those of the code version most of them carry) and its claims are
judged again by today's rule (:func:`codrone.paper_eval.claims.rejudge`), so both grids'
verdicts follow one rule. Methods are matched by name; a name both grids use may not be
the same method (each grid's ``paper-eval.toml`` says what it was), so the tables show
each grid's figures side by side rather than a difference.

Per world and method: flights, mean distance, the share that ended in a collision, and
the mean of the flights' mean end-to-end latency (scheduled methods only).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import pandas as pd

from codrone.paper_eval.claims import load_claims, rejudge
from codrone.paper_eval.metrics import flights_frame
from codrone.paper_eval.store import ResultStore


class BeforeError(ValueError):
    """The earlier grid's folder lacks what the section reads."""


def load_before(folder: str | Path) -> tuple[pd.DataFrame, list[dict[str, Any]], str]:
    """The earlier grid's flights (one row each, case study left out), its claims judged
    by today's rule, and the code version its flights were read at."""
    folder = Path(folder)
    store, claims_path = folder / "flights.jsonl", folder / "claims.json"
    if not store.is_file() or not claims_path.is_file():
        raise BeforeError(f"{folder}: needs flights.jsonl and claims.json (a grid's folder)")
    records = ResultStore(store).records()
    versions = Counter(r.get("code_version") for r in records)
    if not versions:
        raise BeforeError(f"{store}: no flights")
    version = versions.most_common(1)[0][0]
    df = flights_frame([r for r in records if r.get("code_version") == version])
    # The grid's own flights: the spot check's shorter twins share a store.
    df = df[df["time_limit_s"] == df["time_limit_s"].max()].reset_index(drop=True)
    try:
        claims = rejudge(json.loads(claims_path.read_text()), load_claims())
    except (ValueError, KeyError, TypeError) as exc:
        raise BeforeError(f"{claims_path}: not a claims table ({exc})") from None
    return df, claims, str(version)


def per_world(df: pd.DataFrame) -> pd.DataFrame:
    """Per (world, method): flights, mean distance, collision share, mean e2e latency."""
    if df.empty:
        return pd.DataFrame(columns=["world", "method", "flights", "mean_m", "collisions",
                                     "e2e_ms"])  # fmt: skip
    d = df.assign(collided=df["end_reason"] == "collision")
    if "e2e_latency_ms_mean" not in d.columns:
        d = d.assign(e2e_latency_ms_mean=float("nan"))
    g = d.groupby(["world", "method"])
    return pd.DataFrame({"flights": g.size(), "mean_m": g["distance_m"].mean(),
                         "collisions": g["collided"].mean(),
                         "e2e_ms": g["e2e_latency_ms_mean"].mean()}).reset_index()  # fmt: skip


def side_by_side(before: pd.DataFrame, now: pd.DataFrame) -> pd.DataFrame:
    """:func:`per_world` of both grids, one row per (world, method) either grid flew."""
    b, n = per_world(before), per_world(now)
    out = b.merge(n, on=["world", "method"], how="outer", suffixes=(" before", " now"))
    for col in ("flights before", "flights now"):  # counts, "–" where a grid had none
        out[col] = out[col].map(lambda v: "–" if pd.isna(v) else str(int(v)))
    return out.sort_values(["world", "method"]).reset_index(drop=True)


def claims_side_by_side(before: list[dict[str, Any]], now: list[Any]) -> pd.DataFrame:
    """Each claim's verdict in the earlier grid (today's rule) and now."""
    then = {c["id"]: c["verdict_now"] for c in before}
    rows = [{"claim": c.id, "before": then.get(c.id, "–"), "now": c.verdict} for c in now]
    rows += [{"claim": i, "before": v, "now": "–"} for i, v in then.items()
             if i not in {c.id for c in now}]  # fmt: skip
    return pd.DataFrame(rows)

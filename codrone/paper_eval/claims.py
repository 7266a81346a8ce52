"""The claims table: each quantitative claim of the paper (``config/paper-claims.toml``),
our measurement beside it, and whether it holds here.

A claim is "not measured" when a method it compares has no flights (not available yet)
or no flight carries the metric; it is never guessed.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from codrone.paper_eval.metrics import aggregate, by_trace

DEFAULT_CLAIMS = Path(__file__).resolve().parents[2] / "config" / "paper-claims.toml"
HOLDS, FAILS, NOT_MEASURED = "holds", "does not hold", "not measured"
WEAKER = "weaker than the paper"
# A gain claim ("up to N m") holds only when our gain reaches this share of the paper's N:
# a gain in the paper's direction but smaller is "weaker than the paper", with the ratio.
# Without it "QoN differs by up to 3 %" would hold with 0.24 points.
GAIN_SHARE_OF_PAPER = 0.5


@dataclass(frozen=True)
class ClaimResult:
    id: str
    figure: str
    text: str
    paper: float
    unit: str
    ours: float | None
    verdict: str
    detail: str


def load_claims(path: str | Path | None = None) -> list[dict[str, Any]]:
    p = Path(path) if path else DEFAULT_CLAIMS
    claims = tomllib.loads(p.read_text()).get("claim", [])
    for c in claims:
        for key in ("id", "figure", "text", "paper", "unit", "measure", "holds"):
            if key not in c:
                raise ValueError(f"{p}: claim {c.get('id', '?')} has no {key!r}")
    return claims


def _test(value: float, holds: dict[str, float]) -> bool:
    ok = True
    if "above" in holds:
        ok &= value > holds["above"]
    if "at_least" in holds:
        ok &= value >= holds["at_least"] - 1e-9
    if "at_most" in holds:
        ok &= value <= holds["at_most"] + 1e-9
    return ok


def judge_gain(verdict: str, ours: float, paper: float) -> tuple[str, str]:
    """A gain claim's verdict under :data:`GAIN_SHARE_OF_PAPER`, from its direction test's
    verdict, and the ratio to the paper's gain as text."""
    if paper <= 0.0:
        return verdict, ""
    ratio = ours / paper
    if verdict == HOLDS and ratio < GAIN_SHARE_OF_PAPER:
        verdict = WEAKER
    return verdict, f"{ratio:.2f}× the paper's"


def rejudge(stored: list[dict[str, Any]], claims: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A report's stored ``claims.json`` judged again by today's rule (for a grid whose code
    version is gone, so its report cannot be drawn again): each row gains ``verdict_now``."""
    measure = {c["id"]: c["measure"] for c in claims}
    out = []
    for row in stored:
        now = row["verdict"]
        if measure.get(row["id"]) == "max_gain" and row.get("ours") is not None:
            direction = FAILS if row["verdict"] == FAILS else HOLDS
            now, _ = judge_gain(direction, float(row["ours"]), float(row["paper"]))
        out.append({**row, "verdict_now": now})
    return out


def _cells(df: pd.DataFrame, metric: str, stat: str, by: str,
           traces: tuple[str, ...]) -> pd.DataFrame:  # fmt: skip
    """Per (world, method, x): the ``stat`` of ``metric`` (or of ``metric_stat``, for
    fields stored per flight as mean / min / max)."""
    column = metric if metric in df.columns else f"{metric}_{stat}"
    if column not in df.columns:
        return pd.DataFrame(columns=["world", "method", "x", "value"])
    if by == "trace":
        agg = by_trace(df, column, traces).rename(columns={"trace": "x"})
    else:
        agg = aggregate(df, column, ("world", "method", "speed_m_s")).rename(
            columns={"speed_m_s": "x"}
        )
    if agg.empty:
        return pd.DataFrame(columns=["world", "method", "x", "value"])
    return agg[["world", "method", "x", stat]].rename(columns={stat: "value"})


def _pairs(
    c: dict, df: pd.DataFrame, traces: tuple[str, ...], stat: str, other: str
) -> list[tuple[str, Any, float, float]]:
    """(world, x, a's value, other's value) for every cell both methods have."""
    cells = _cells(df, c["metric"], stat, c["by"], traces)
    a = cells[cells["method"] == c["a"]].set_index(["world", "x"])["value"]
    b = cells[cells["method"] == other].set_index(["world", "x"])["value"]
    both = a.index.intersection(b.index)
    return [(w, x, float(a[(w, x)]), float(b[(w, x)])) for w, x in both]


def _where(x: object) -> str:
    return f"{x:g} m/s" if isinstance(x, float) else str(x)


def _share(c: dict, df: pd.DataFrame, traces: tuple[str, ...]) -> tuple[float | None, str]:
    better = total = 0
    worst = ""
    for other in c["others"]:
        for stat in c["stats"]:
            for w, x, va, vb in _pairs(c, df, traces, stat, other):
                ok = va > vb if c["direction"] == "higher" else va < vb
                total += 1
                better += ok
                if not ok and not worst:
                    worst = f"e.g. {stat} {va:.3g} vs {other} {vb:.3g} ({w}, {_where(x)})"
    if not total:
        return None, ""
    return better / total, f"{better} of {total} cells" + (f"; {worst}" if worst else "")


def _max_gain(c: dict, df: pd.DataFrame, traces: tuple[str, ...]) -> tuple[float | None, str]:
    best: tuple[float, str] | None = None
    scale = float(c.get("scale", 1.0))
    for other in c["b"]:
        for w, x, va, vb in _pairs(c, df, traces, c["stat"], other):
            gain = scale * (va - vb)
            if best is None or gain > best[0]:
                best = (gain, f"vs {other} at {w}, {_where(x)}")
    return (best[0], best[1]) if best else (None, "")


def _nav(c: dict, nav: dict[str, dict[str, float]] | None) -> tuple[float | None, str]:
    if not nav or "gray" not in nav or "rgb" not in nav:
        return None, ""
    g, r = nav["gray"], nav["rgb"]
    q = c["quantity"]
    if q == "params_saving_pct":
        return 100.0 * (r["parameters"] - g["parameters"]) / r["parameters"], (
            f"{g['parameters']:,} vs {r['parameters']:,} parameters"
        )
    if q == "macs_ratio":
        return g["macs"] / r["macs"], f"{g['macs']:.3g} vs {r['macs']:.3g} MACs"
    if q == "latency_ratio":
        return g["latency_ms"] / r["latency_ms"], "median batch-1 latency"
    raise ValueError(f"claim {c['id']}: unknown quantity {q!r}")


def with_roles(claims: list[dict[str, Any]], roles: dict[str, str]) -> list[dict[str, Any]]:
    """``claims`` with their method names (``a``, ``b``, ``others``) mapped by ``roles``
    (a role not in ``roles`` stays as it is)."""
    out = []
    for c in claims:
        c = dict(c)
        if "a" in c:
            c["a"] = roles.get(c["a"], c["a"])
        for key in ("b", "others"):
            if key in c:
                c[key] = [roles.get(m, m) for m in c[key]]
        out.append(c)
    return out


def evaluate_claims(
    claims: list[dict[str, Any]],
    df: pd.DataFrame,
    traces: tuple[str, ...],
    bandwidth_speed_m_s: float,
    nav: dict[str, dict[str, float]] | None,
    unavailable: dict[str, str],
) -> list[ClaimResult]:
    """One :class:`ClaimResult` per claim; ``unavailable`` maps method -> reason."""
    out = []
    for c in claims:
        needed = [c.get("a"), *c.get("others", []), *c.get("b", [])]
        missing = [m for m in needed if m and m in unavailable]
        sub = df
        if c.get("at_bandwidth_speed") and not df.empty:
            sub = df[(df["speed_m_s"] - bandwidth_speed_m_s).abs() < 1e-9]
        if c["measure"] == "nav":
            value, detail = _nav(c, nav)
        elif missing or sub.empty:
            value, detail = None, ""
        elif c["measure"] == "share":
            value, detail = _share(c, sub, traces)
        elif c["measure"] == "max_gain":
            value, detail = _max_gain(c, sub, traces)
        else:
            raise ValueError(f"claim {c['id']}: unknown measure {c['measure']!r}")
        if value is None or not math.isfinite(value):
            why = (f"not available yet: {', '.join(missing)}" if missing
                   else "no stored flights carry what it compares")  # fmt: skip
            out.append(ClaimResult(c["id"], c["figure"], c["text"], float(c["paper"]), c["unit"],
                                   None, NOT_MEASURED, why))  # fmt: skip
            continue
        verdict = HOLDS if _test(value, c["holds"]) else FAILS
        if c["measure"] == "max_gain":
            verdict, share = judge_gain(verdict, value, float(c["paper"]))
            detail = f"{detail}; {share}" if detail else share
        out.append(ClaimResult(c["id"], c["figure"], c["text"], float(c["paper"]), c["unit"],
                               value, verdict, detail))  # fmt: skip
    return out

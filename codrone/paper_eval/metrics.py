"""Stored flights as a pandas table, and the paper's max / mean / min aggregates.

Per flight: distance, end reason, QoN, end-to-end latency mean / min / max, actions taken
and VLM sessions — each column present only when some flight record has the field. The
record fields read (the contract with ``codrone.sim.flight.FlightRecord``):

- ``e2e_ms``: ``{"mean", "min", "max", ...}`` of a scheduled flight (one with a
  ``scheduler``) → columns ``e2e_latency_ms_mean`` / ``_min`` / ``_max``; a plain policy's
  flight has no latency model (its e2e is the fixed 0 it was flown with), so it gets none.
  ``e2e_latency_ms`` (a dict, or flat ``e2e_latency_ms_mean`` ...) is read too;
- ``actions``: ``{label: share of decisions}`` → ``actions`` (how many distinct actions
  were run) and ``action_mix`` (the shares as JSON); a count or a list is read as a count;
- ``edge_share``, ``fallbacks``: share of decisions run on the edge, edge replies too
  late for the safety bound;
- ``vlm_sessions``, ``vlm_calls``, ``vlm_rescued``: counts;
- ``timeline``: a list of per-decision dicts (the case study; not a column).
"""

from __future__ import annotations

import json
import math
from typing import Any

import pandas as pd

STATS = ("max", "mean", "min")
SPEC_COLUMNS = ("method", "policy", "world", "seed", "speed_m_s", "time_limit_s", "trace")


def _count(value: Any) -> float:
    if isinstance(value, list | tuple):
        return float(len(value))
    return float(value) if isinstance(value, int | float) else math.nan


def flight_metrics(result: dict[str, Any]) -> dict[str, Any]:
    """The metric columns of one stored result (absent fields stay absent)."""
    row: dict[str, Any] = {
        "distance_m": float(result["distance_m"]),
        "end_reason": str(result["end_reason"]),
        "qon": float(result.get("qon", math.nan)),
        "duration_s": float(result.get("duration_s", math.nan)),
        "decisions": int(result.get("decisions", 0)),
    }
    lat = result.get("e2e_latency_ms")
    if lat is None and result.get("scheduler"):
        lat = result.get("e2e_ms")
    for stat in ("mean", "min", "max"):
        value = lat.get(stat) if isinstance(lat, dict) else result.get(f"e2e_latency_ms_{stat}")
        if value is not None:
            row[f"e2e_latency_ms_{stat}"] = float(value)
    actions = result.get("actions")
    if isinstance(actions, dict):
        if result.get("scheduler") or actions:
            row["actions"] = float(len(actions))
            row["action_mix"] = json.dumps(actions, sort_keys=True)
    elif actions is not None:
        row["actions"] = _count(actions)
    if result.get("scheduler"):
        for key in ("edge_share", "fallbacks"):
            if key in result:
                row[key] = float(result[key])
    for key in ("vlm_sessions", "vlm_calls", "vlm_rescued"):
        if key in result:
            row[key] = _count(result[key])
    compute = result.get("policy_compute_ms")
    if isinstance(compute, dict):
        row["policy_compute_ms_mean"] = float(compute.get("mean", math.nan))
    row["wall_s"] = float(result.get("wall_s", math.nan))
    return row


def flights_frame(records: list[dict[str, Any]], timeline: bool = False) -> pd.DataFrame:
    """One row per stored flight: its spec columns and metric columns. Case-study flights
    (``timeline`` specs) are left out unless ``timeline`` is true."""
    rows = []
    for rec in records:
        spec = rec["spec"]
        if bool(spec.get("timeline")) != timeline:
            continue
        row = {k: spec.get(k) for k in SPEC_COLUMNS}
        row["trace"] = row["trace"] or "none"
        row.update(flight_metrics(rec["result"]))
        rows.append(row)
    return pd.DataFrame(rows)


def aggregate(df: pd.DataFrame, metric: str, by: tuple[str, ...]) -> pd.DataFrame:
    """max / mean / min / n of ``metric`` per ``by`` group (NaN values left out)."""
    if df.empty or metric not in df.columns:
        return pd.DataFrame(columns=[*by, *STATS, "n"])
    d = df.dropna(subset=[metric])
    if d.empty:
        return pd.DataFrame(columns=[*by, *STATS, "n"])
    g = d.groupby(list(by))[metric]
    out = pd.DataFrame({"max": g.max(), "mean": g.mean(), "min": g.min(), "n": g.size()})
    return out.reset_index()


def by_trace(df: pd.DataFrame, metric: str, traces: tuple[str, ...],
             by: tuple[str, ...] = ("world", "method")) -> pd.DataFrame:  # fmt: skip
    """:func:`aggregate` per trace; a method flown without a trace (it does not use the
    link) gets its pooled figures on every trace, so it reads as a flat reference."""
    agg = aggregate(df, metric, (*by, "trace"))
    if agg.empty:
        return agg
    linked = agg[agg["trace"] != "none"]
    flat = agg[agg["trace"] == "none"]
    spread = [flat.assign(trace=t) for t in traces] if not flat.empty else []
    return pd.concat([linked, *spread], ignore_index=True)

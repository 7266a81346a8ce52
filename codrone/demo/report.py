"""What a demo flight did, read back from the files its parts wrote.

- ``decisions.jsonl`` (the companion's decision log): whose answer was flown, why the
  edge's was not, the scheduler's action ``⟨l, o, c⟩`` and bandwidth reading ``w``, ``p``,
  the end-to-end latency (frame capture → the first setpoint carrying the decision);
- ``vlm_calls.jsonl`` (the VLM session log): sessions, proposed / applied / rejected calls;
- ``bridge.json`` (the simulator's result): distance, end reason, setpoint stream.

``summary.json`` has a section per part that ran, and ``timeline.png`` is the paper's
Fig. 15 case-study layout (bandwidth, l, c, p, o) with the VLM sessions added.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Every whole JSON object line of ``path`` (a torn or foreign line is skipped)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            out.append(row)
    return out


def parse_action(label: str | None) -> tuple[int, int, int | None] | None:
    """``onboard`` / ``edge@q80`` / ``edge+depth@q95`` → (l, o, c): l 1 = edge, o 1 =
    depth, c the JPEG quality (None onboard). None for a missing or unknown label."""
    if not label:
        return None
    where, _, quality = label.partition("@q")
    base, _, depth = where.partition("+")
    if base not in ("onboard", "edge") or depth not in ("", "depth"):
        return None
    try:
        c = int(quality) if quality else None
    except ValueError:
        return None
    return int(base == "edge"), int(depth == "depth"), c


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "min": None, "max": None, "p50": None, "p99": None}
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max()),
            "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))}  # fmt: skip


def scheduler_section(decisions: list[dict[str, Any]], name: str) -> dict[str, Any]:
    actions = Counter(d["action"] for d in decisions if d.get("action"))
    total = sum(actions.values())
    return {
        "name": name,
        "decisions_with_action": total,
        "action_share": {a: n / total for a, n in sorted(actions.items())} if total else {},
    }


def edge_section(decisions: list[dict[str, Any]]) -> dict[str, Any]:
    used = sum(d.get("source") == "edge" for d in decisions)
    reasons = Counter(d["offload_reason"] for d in decisions if d.get("offload_reason"))
    return {
        "replies_used": used,
        "onboard_fallbacks": sum(reasons.values()),
        "fallback_reasons": dict(sorted(reasons.items())),
        "onboard_by_choice": len(decisions) - used - sum(reasons.values()),
    }


def _seconds(result: Any) -> float:
    """A primitive's flown time from its tool result (0 when it has none)."""
    try:
        d = json.loads(result) if isinstance(result, str) else None
    except ValueError:
        return 0.0
    s = d.get("seconds") if isinstance(d, dict) else None
    return float(s) if isinstance(s, int | float) and not isinstance(s, bool) else 0.0


def vlm_sessions(calls: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each session in order, and where its time went: ``model_wait_s`` (the replies'
    latencies), ``flying_s`` (the primitives' flown time, from their results); the rest is
    the executor's own work (hold, capture, telemetry). ``duration_s`` is None for a
    session that never ended in the log (the companion stopped first)."""
    sessions: dict[Any, dict[str, Any]] = {}
    for r in calls:
        sid = r.get("session")
        if r.get("event") == "session_start":
            sessions[sid] = {"session": sid, "trigger": r.get("trigger"), "outcome": None,
                             "duration_s": None, "calls": 0, "rounds": 0,
                             "model_wait_s": 0.0, "flying_s": 0.0}  # fmt: skip
            continue
        s = sessions.get(sid)
        if s is None:
            continue
        event = r.get("event")
        if event == "proposed":
            s["calls"] += 1
        elif event == "reply":
            s["rounds"] += 1
            s["model_wait_s"] += float(r.get("latency_s") or 0.0)
        elif event == "result":
            s["flying_s"] += _seconds(r.get("result"))
        elif event == "session_end":
            s["outcome"] = r.get("outcome")
            s["duration_s"] = r.get("duration_s")
    for s in sessions.values():
        s["model_wait_s"], s["flying_s"] = round(s["model_wait_s"], 2), round(s["flying_s"], 2)
    return list(sessions.values())


def vlm_section(calls: list[dict[str, Any]]) -> dict[str, Any]:
    events = Counter(r.get("event") for r in calls)
    ends = [r for r in calls if r.get("event") == "session_end"]
    starts = [r for r in calls if r.get("event") == "session_start"]
    return {
        "sessions": events["session_start"],
        "calls": events["proposed"],
        "applied": events["applied"],
        "governor_rejections": events["rejected"],
        "triggers": dict(Counter(str(r.get("trigger")) for r in starts)),
        "outcomes": dict(Counter(str(r.get("outcome")) for r in ends)),
        "seconds_in_sessions": round(sum(float(r.get("duration_s") or 0.0) for r in ends), 2),
        "per_session": vlm_sessions(calls),
    }


def summarise(
    bridge: dict[str, Any],
    decisions: list[dict[str, Any]],
    policy: str,
    *,
    calls: list[dict[str, Any]] | None = None,
    edge: bool = False,
    scheduler: str | None = None,
    trace: str | None = None,
) -> dict[str, Any]:
    """The demo's summary. Sections ``edge``, ``scheduler`` and ``vlm`` are there only
    when that part ran (``calls`` None: no VLM)."""
    latency = _stats([d["latency_ms"] for d in decisions if d.get("latency_ms") is not None])
    summary: dict[str, Any] = {
        "world_seed": bridge.get("world_seed"),
        "difficulty": bridge.get("difficulty"),
        "duration_s": bridge.get("flight_duration_s"),
        "distance_m": bridge.get("distance_m"),
        "end_reason": bridge.get("end_reason"),
        # Only what ended the flight: the bridge also records a touch while landing.
        "hit_obstacle_kind": (
            bridge.get("hit_obstacle_kind") if bridge.get("end_reason") == "collision" else None
        ),
        "decisions": len(decisions),
        "setpoint_rate_hz": bridge.get("setpoint_rate_hz"),
        "setpoint_gap_p99_s": bridge.get("setpoint_gap_p99_s"),
        "setpoint_gap_max_s": bridge.get("setpoint_gap_max_s"),
        "decision_latency_ms": {"p50": latency["p50"], "p99": latency["p99"]},
        "e2e_latency_ms": {"mean": latency["mean"], "min": latency["min"], "max": latency["max"]},
        "offboard_loss_events": bridge.get("offboard_loss_events"),
        "policy": policy,
    }
    if edge:
        summary["edge"] = edge_section(decisions)
        summary["link_trace"] = trace
    if scheduler:
        summary["scheduler"] = scheduler_section(decisions, scheduler)
    if calls is not None:
        summary["vlm"] = vlm_section(calls)
    summary["bridge"] = {k: v for k, v in bridge.items() if k != "trajectory_t_north_east"}
    return summary


def format_summary(summary: dict[str, Any]) -> str:
    def num(value: Any, fmt: str) -> str:
        return "n/a" if value is None else format(value, fmt)

    lat, e2e = summary["decision_latency_ms"], summary["e2e_latency_ms"]
    hit = f" ({summary['hit_obstacle_kind']})" if summary.get("hit_obstacle_kind") else ""
    lines = [
        f"world seed {summary['world_seed']} ({summary['difficulty']}), "
        f"policy {summary['policy']}",
        f"  flew {num(summary['distance_m'], '.1f')} m along the road in "
        f"{num(summary['duration_s'], '.1f')} s; ended by {summary['end_reason']}{hit}",
        f"  {summary['decisions']} decisions, e2e latency mean {num(e2e['mean'], '.1f')} / "
        f"min {num(e2e['min'], '.1f')} / max {num(e2e['max'], '.1f')} ms "
        f"(p50 {num(lat['p50'], '.1f')}, p99 {num(lat['p99'], '.1f')})",
        f"  setpoints {num(summary['setpoint_rate_hz'], '.1f')} Hz, "
        f"p99 gap {num(summary['setpoint_gap_p99_s'], '.3f')} s, "
        f"offboard-loss events {summary['offboard_loss_events']}",
    ]  # fmt: skip
    if "edge" in summary:
        e = summary["edge"]
        lines.append(
            f"  edge ({summary.get('link_trace')}): {e['replies_used']} replies flown, "
            f"{e['onboard_fallbacks']} onboard fallbacks {e['fallback_reasons'] or ''}".rstrip()
        )
    if "scheduler" in summary:
        shares = summary["scheduler"]["action_share"]
        text = ", ".join(f"{a} {100 * s:.1f} %" for a, s in shares.items()) or "no action"
        lines.append(f"  scheduler {summary['scheduler']['name']}: {text}")
    if "vlm" in summary:
        v = summary["vlm"]
        lines.append(
            f"  VLM stand-in: {v['sessions']} sessions {v['triggers'] or ''}, {v['calls']} calls, "
            f"{v['governor_rejections']} rejected by the governor, outcomes {v['outcomes'] or '-'}"
        )
        for s in v.get("per_session", []):
            took = "did not end" if s["duration_s"] is None else f"{s['duration_s']:.1f} s"
            lines.append(
                f"    session {s['session']} ({s['trigger']}): {took}, {s['calls']} calls in "
                f"{s['rounds']} model rounds ({s['model_wait_s']:.1f} s waiting for the model, "
                f"{s['flying_s']:.1f} s flying them), {s['outcome'] or 'no end logged'}"
            )
    return "\n".join(lines)


def vlm_spans(calls: list[dict[str, Any]], mono_to_wall_s: float) -> list[tuple[float, float]]:
    """(start, end) wall-clock times of each session; the session log's ``t_s`` is the
    companion's ``time.monotonic()``, which on one machine is the demo's too."""
    starts: dict[Any, float] = {}
    spans = []
    for r in calls:
        t = r.get("t_s")
        if not isinstance(t, (int, float)):
            continue
        if r.get("event") == "session_start":
            starts[r.get("session")] = float(t) + mono_to_wall_s
        elif r.get("event") == "session_end" and r.get("session") in starts:
            spans.append((starts.pop(r.get("session")), float(t) + mono_to_wall_s))
    spans += [(t0, t0) for t0 in starts.values()]  # a session the flight's end cut short
    return spans


def vlm_positions(calls: list[dict[str, Any]]) -> list[tuple[float, float]]:
    """(north, east) m where each session took over."""
    out = []
    for r in calls:
        pose = r.get("pose") if r.get("event") == "session_start" else None
        if isinstance(pose, dict) and "north_m" in pose and "east_m" in pose:
            out.append((float(pose["north_m"]), float(pose["east_m"])))
    return out

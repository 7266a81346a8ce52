"""Real-time spot check: a few of the grid's flights again through the real-time SITL stack
(``codrone demo``: the bridge, the edge, the VLM stand-in and the companion as separate
processes on loopback, MAVLink, the camera feed and HTTP between them), compared with
their simulated-time twins.

Each method of ``[spot_check]`` is mapped onto the demo's options (:func:`demo_options`):
NavNet onboard flies the companion alone; a scheduled method flies the companion's
scheduler over the link shaped by the spot check's trace, the edge with the method's depth
model and CAA, and the VLM stand-in's perception pilot with the invocation strategy's
triggers. A method the real-time stack cannot fly as configured (a sim-only policy, the
hover ablation, the map pilot, the paper's two triggers alone, another safety bound) is
left out with the reason.

What the mapping cannot carry over: the twin charges a plain policy no latency and a
scheduled method the compute profiles of ``[latency]`` (a Jetson Nano onboard, a GPU
workstation at the edge), the real-time stack spends this machine's compute; each row
shows both runtimes' decisions flown and mean end-to-end latency.
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from codrone.paper_eval.capabilities import Capabilities, passed_options
from codrone.paper_eval.config import MethodConfig, PaperConfig
from codrone.paper_eval.grid import (
    FlightSpec,
    flight_key,
    method_options,
    method_specs,
    unavailable,
)
from codrone.paper_eval.runner import run_flights
from codrone.paper_eval.store import ResultStore, code_version

log = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[2]
# The demo's edge safety bound (codrone.demo.run: edge_deadline_s), ms.
DEMO_DEADLINE_MS = 250.0
# The twin's cruise altitude (codrone.sim.flight.SimFlight's), m.
TWIN_ALTITUDE_M = 2.0
# What the twin charges that the real-time stack replaces with this machine's compute.
PROFILE_KEYS = ("profile", "edge_profile")


@dataclass(frozen=True)
class SpotFlight:
    """One comparison: the simulated-time twin and the demo options of its real-time run
    (besides the world, seed, time limit and output folder)."""

    spec: FlightSpec
    demo: dict[str, Any]


def demo_options(cfg: PaperConfig, m: MethodConfig) -> dict[str, Any] | str:
    """``m`` as ``codrone demo`` options, or why the real-time stack cannot fly it."""
    from companion.policy import POLICIES
    from companion.settings import COMPANION_SCHEDULERS

    if m.policy not in POLICIES:
        return f"policy {m.policy!r} is not a companion policy (sim only)"
    opts = passed_options(method_options(cfg, m))
    scheduler = opts.pop("scheduler", None)
    if scheduler is None:
        if opts or m.network:
            return f"a plain policy with {', '.join(sorted(opts)) or 'the link'} is sim only"
        return {"policy": m.policy, "no_edge": True, "no_vlm": True}
    if scheduler not in COMPANION_SCHEDULERS:
        return f"the companion has no scheduler {scheduler!r}"
    if not m.network:
        return "a scheduled method off the link has no real-time twin"
    vlm = str(opts.pop("vlm", "off"))
    if vlm not in ("off", "standin"):
        return f"the demo has no VLM mode {vlm!r} (the hover ablation is sim only)"
    if opts.pop("vlm_pilot", "perception") != "perception":
        return "the demo's VLM stand-in flies the perception pilot only"
    if opts.pop("vlm_stall", True) is not True:
        return "the demo always arms the stalled trigger beside the paper's two"
    deadline = float(opts.pop("deadline_ms", DEMO_DEADLINE_MS))
    if deadline != DEMO_DEADLINE_MS:
        return f"the demo's edge safety bound is {DEMO_DEADLINE_MS:g} ms, not {deadline:g}"
    for key in PROFILE_KEYS:  # this machine's compute instead: the note says so
        opts.pop(key, None)
    out = {"policy": m.policy, "scheduler": scheduler, "caa": opts.pop("caa_mode", "paper"),
           "depth": _depth_spec(str(opts.pop("depth_model", "standin"))),
           "rtt_ms": float(opts.pop("rtt_ms", 40.0)), "no_edge": False,
           "no_vlm": vlm == "off"}  # fmt: skip
    if opts:
        return f"the real-time stack takes no {', '.join(sorted(opts))}"
    return out


def _depth_spec(spec: str) -> str:
    """A depth spec with its file made absolute (the twin reads it from the repository
    root; the demo's edge may run elsewhere)."""
    kind, sep, arg = spec.partition(":")
    if sep and arg and kind in ("standin", "onnx") and not Path(arg).is_absolute():
        return f"{kind}:{REPO / arg}"
    return spec


def spot_check_specs(cfg: PaperConfig, caps: Capabilities) -> tuple[list[SpotFlight], str]:
    """The flights to compare, and a note: what is flown, and each method or world left
    out with the reason."""
    sc = cfg.spot_check
    flights: list[SpotFlight] = []
    notes: list[str] = []
    worlds = [w for w in sc.worlds if w in caps.world_kinds]
    notes += [f"world {w!r} is not available here" for w in sc.worlds if w not in worlds]
    flown = []
    for name in sc.methods:
        m = cfg.methods[name]
        options = demo_options(cfg, m)
        reason = unavailable(cfg, m, caps) or (options if isinstance(options, str) else None)
        if reason or isinstance(options, str):
            notes.append(f"{m.label} is not flown: {reason}")
            continue
        flown.append(m.label)
        flights += [SpotFlight(s, options) for w in worlds for seed in sc.seeds
                    for s in method_specs(cfg, m, w, seed, sc.speed_m_s, sc.time_limit_s,
                                          (sc.trace,))]  # fmt: skip
    head = (f"{', '.join(flown) or 'no method'} on {', '.join(worlds) or 'no world'}, seeds "
            f"{', '.join(map(str, sc.seeds))}, {sc.speed_m_s:g} m/s, {sc.time_limit_s:g} s, "
            f"trace {sc.trace} where the link is used: real-time SITL (bridge, edge, VLM "
            "stand-in and companion processes) vs the simulated-time evaluator, which "
            "charges a plain policy no latency and a scheduled method [latency]'s compute "
            "profiles where the real-time stack spends this machine's compute")  # fmt: skip
    return flights, "; ".join([head, *notes])


def agree(sim: dict[str, Any], rt: dict[str, Any], tol_m: float, tol_share: float) -> bool:
    """Same end reason, and distances within max(tol_m, tol_share × the sim distance)."""
    if rt.get("distance_m") is None:
        return False
    tol = max(tol_m, tol_share * abs(sim["distance_m"]))
    close = abs(rt["distance_m"] - sim["distance_m"]) <= tol
    return rt["end_reason"] == sim["end_reason"] and close


def demo_args(flight: SpotFlight, out: Path) -> argparse.Namespace:
    """The demo's arguments for one real-time run (the demo's own defaults for the rest)."""
    from codrone.demo.run import add_demo_arguments

    spec = flight.spec
    parser = argparse.ArgumentParser()
    add_demo_arguments(parser)
    args = parser.parse_args([])
    vars(args).update(seed=spec.seed, difficulty=spec.world, duration=spec.time_limit_s,
                      speed=1.0, v_max=spec.speed_m_s, trace=spec.trace, out=str(out),
                      **flight.demo)  # fmt: skip
    return args


def _mean(stats: Any) -> float | None:
    value = stats.get("mean") if isinstance(stats, dict) else None
    return None if value is None else round(float(value), 1)


def twin_start_s(spec: FlightSpec) -> float:
    """The world time (s) the twin's flight starts at: when its take-off ends. The
    world's moving obstacles walk from world time 0 in either runtime, so a flight that
    starts later meets them elsewhere."""
    from codrone.sim.flight import take_off
    from sitl_bridge.sim import SimConfig, SimCore
    from sitl_bridge.world import generate_world

    sim = SimCore(generate_world(spec.seed, spec.world), SimConfig())
    try:
        take_off(sim, TWIN_ALTITUDE_M)
        return float(sim.t_s)
    finally:
        sim.close()


def fly_aligned_twin(spec: FlightSpec, start_world_s: float) -> dict[str, Any]:
    """The twin again, its flight started at ``start_world_s`` of world time (a hover
    after its take-off until then) — where the real-time flight started, so both meet
    the world's moving obstacles at the same phase. Not stored: it is keyed on a start
    no grid flight has. The spot check judges agreement on this one."""
    from functools import partial

    from codrone.paper_eval.flight import Flyers, fly_spec
    from codrone.sim.flight import fly, fly_scheduled

    flyers = Flyers(partial(fly, start_world_s=start_world_s),
                    partial(fly_scheduled, start_world_s=start_world_s))  # fmt: skip
    return fly_spec(spec.to_dict(), flyers)


def _rt_start_s(rt: dict[str, Any]) -> float | None:
    """The world time of the real-time flight's first OFFBOARD (the bridge's clock)."""
    bridge = rt.get("bridge") or {}
    if bridge.get("sim_time_s") is None or bridge.get("flight_duration_s") is None:
        return None
    return round(float(bridge["sim_time_s"]) - float(bridge["flight_duration_s"]), 2)


def spot_row(spec: FlightSpec, sim: dict[str, Any], rt: dict[str, Any], ok: bool,
             sim_start_s: float | None = None) -> dict:  # fmt: skip
    """One row of the table: both runtimes' distance and end, and where they may part:
    the world time each flight started at, decisions flown, the mean e2e latency, the
    share the edge answered, VLM sessions."""
    rt_decisions = rt.get("decisions") or 0
    edge = rt.get("edge") or {}
    rt_edge = (None if not rt_decisions or "replies_used" not in edge
               else round(edge["replies_used"] / rt_decisions, 2))  # fmt: skip
    scheduled = bool(sim.get("scheduler"))
    return {"method": spec.method, "world": spec.world, "seed": spec.seed,
            "sim distance m": round(sim["distance_m"], 1),
            "real-time distance m": (None if rt.get("distance_m") is None
                                     else round(rt["distance_m"], 1)),
            "sim end": sim["end_reason"], "real-time end": rt["end_reason"],
            "sim start world s": None if sim_start_s is None else round(sim_start_s, 2),
            "real-time start world s": _rt_start_s(rt),
            "sim decisions": sim.get("decisions"), "real-time decisions": rt.get("decisions"),
            "sim e2e ms": _mean(sim.get("e2e_ms")),
            "real-time e2e ms": _mean(rt.get("e2e_latency_ms")),
            "sim edge share": round(sim.get("edge_share", 0.0), 2) if scheduled else None,
            "real-time edge share": rt_edge if scheduled else None,
            "sim VLM sessions": sim.get("vlm_sessions", 0),
            "real-time VLM sessions": (rt.get("vlm") or {}).get("sessions", 0),
            "agree": "yes" if ok else "no"}  # fmt: skip


def run_spot_check(cfg: PaperConfig, caps: Capabilities, store: ResultStore, out: Path,
                   workers: int = 1) -> dict[str, Any]:  # fmt: skip
    """Fly the twins (if not stored yet) and their real-time runs; write and return
    ``out/spot_check.json``."""
    from codrone.demo.run import run_demo

    flights, note = spot_check_specs(cfg, caps)
    sc = cfg.spot_check
    rows: list[dict[str, Any]] = []
    if flights:
        run_flights([f.spec for f in flights], store, workers=workers, progress=False)
        by_key = {r["key"]: r for r in store.records()}
        for flight in flights:
            spec = flight.spec
            sim = by_key[flight_key(spec, code_version())]["result"]
            demo_out = out / "spot_check" / f"{spec.method}-{spec.world}-{spec.seed}"
            try:
                rt = run_demo(demo_args(flight, demo_out))
            except RuntimeError as exc:  # PartFailed too: one line names the part
                log.error("real-time flight %s %s %d failed: %s", spec.method, spec.world,
                          spec.seed, exc)  # fmt: skip
                rt = {"distance_m": None, "end_reason": f"failed: {exc}"}
            start = _rt_start_s(rt)
            aligned = None if start is None else fly_aligned_twin(spec, start)
            judged = aligned if aligned is not None else sim
            ok = agree(judged, rt, sc.distance_tolerance_m, sc.distance_tolerance_share)
            row = spot_row(spec, sim, rt, ok, twin_start_s(spec))
            if aligned is not None:
                row["aligned sim distance m"] = round(aligned["distance_m"], 1)
                row["aligned sim end"] = aligned["end_reason"]
            rows.append(row)
    result = {"note": note, "rows": rows, "agreed": sum(r["agree"] == "yes" for r in rows),
              "tolerance_m": sc.distance_tolerance_m,
              "tolerance_share": sc.distance_tolerance_share}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "spot_check.json").write_text(json.dumps(result, indent=2) + "\n")
    return result

"""Real-time spot check: a few of the grid's flights again through the real-time SITL stack
(``codrone demo``: the bridge and the companion as separate processes on loopback,
MAVLink and the camera feed between them), compared with their simulated-time twins.

Only a method the companion itself can fly takes part: its policy must be a companion
policy and it must use no scheduler, VLM or trace (today: NavNet onboard). The real-time
stack's offloading, scheduler and VLM paths join when their sim-time twins exist.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from codrone.paper_eval.capabilities import Capabilities, passed_options
from codrone.paper_eval.config import PaperConfig
from codrone.paper_eval.grid import FlightSpec, flight_key, method_specs, unavailable
from codrone.paper_eval.runner import run_flights
from codrone.paper_eval.store import ResultStore, code_version

log = logging.getLogger(__name__)


def spot_check_specs(cfg: PaperConfig, caps: Capabilities) -> tuple[list[FlightSpec], str]:
    """The simulated-time twins to compare, and a note (empty list: why not)."""
    from companion.policy import POLICIES

    sc = cfg.spot_check
    m = cfg.methods[sc.method]
    reason = unavailable(cfg, m, caps)
    if reason:
        return [], f"{m.label} is not available: {reason}"
    if m.network or passed_options(m.options) or m.policy not in POLICIES:
        return [], (
            f"{m.label} needs parts the real-time companion cannot fly in this "
            "comparison yet (a scheduler, the VLM, a trace or a sim-only policy)"
        )
    specs = [
        s
        for seed in sc.seeds
        for s in method_specs(cfg, m, sc.world, seed, sc.speed_m_s, sc.time_limit_s, ())
    ]
    return specs, (f"{m.label} ({m.policy}), {sc.world} seeds {', '.join(map(str, sc.seeds))}, "
                   f"{sc.speed_m_s:g} m/s, {sc.time_limit_s:g} s: real-time SITL (bridge + "
                   "companion processes) vs the simulated-time evaluator")  # fmt: skip


def agree(sim: dict[str, Any], rt: dict[str, Any], tol_m: float, tol_share: float) -> bool:
    """Same end reason, and distances within max(tol_m, tol_share × the sim distance)."""
    if rt.get("distance_m") is None:
        return False
    tol = max(tol_m, tol_share * abs(sim["distance_m"]))
    close = abs(rt["distance_m"] - sim["distance_m"]) <= tol
    return rt["end_reason"] == sim["end_reason"] and close


def run_spot_check(cfg: PaperConfig, caps: Capabilities, store: ResultStore, out: Path,
                   workers: int = 1) -> dict[str, Any]:  # fmt: skip
    """Fly the twins (if not stored yet) and their real-time runs; write and return
    ``out/spot_check.json``."""
    from codrone.demo.run import run_demo

    specs, note = spot_check_specs(cfg, caps)
    sc = cfg.spot_check
    rows: list[dict[str, Any]] = []
    if specs:
        run_flights(specs, store, workers=workers, progress=False)
        by_key = {r["key"]: r for r in store.records()}
        for spec in specs:
            sim = by_key[flight_key(spec, code_version())]["result"]
            demo_out = out / "spot_check" / f"{spec.world}-{spec.seed}"
            args = argparse.Namespace(seed=spec.seed, difficulty=spec.world,
                                      duration=spec.time_limit_s, speed=1.0,
                                      v_max=spec.speed_m_s, policy=spec.policy,
                                      out=str(demo_out))  # fmt: skip
            try:
                rt = run_demo(args)
            except RuntimeError as exc:
                log.error("real-time flight seed %d failed: %s", spec.seed, exc)
                rt = {"distance_m": None, "end_reason": f"failed: {exc}"}
            ok = agree(sim, rt, sc.distance_tolerance_m, sc.distance_tolerance_share)
            rows.append({"seed": spec.seed, "sim distance m": round(sim["distance_m"], 1),
                         "real-time distance m": (None if rt["distance_m"] is None
                                                  else round(rt["distance_m"], 1)),
                         "sim end": sim["end_reason"], "real-time end": rt["end_reason"],
                         "agree": "yes" if ok else "no"})  # fmt: skip
    result = {"note": note, "rows": rows, "agreed": sum(r["agree"] == "yes" for r in rows),
              "tolerance_m": sc.distance_tolerance_m,
              "tolerance_share": sc.distance_tolerance_share}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "spot_check.json").write_text(json.dumps(result, indent=2) + "\n")
    return result

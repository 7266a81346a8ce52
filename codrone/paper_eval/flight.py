"""One flight of the grid, as a worker process (or a Ray task) flies it.

:func:`fly_spec` builds the world a :class:`FlightSpec` names and flies it one of two ways:

- **scheduled** (the spec names a ``scheduler``: the paper's six methods):
  :func:`codrone.sim.flight.fly_scheduled` with that scheduler, a
  :class:`codrone.sim.pipeline.Pipeline` over the latency model of the spec's compute
  profiles, trace and RTT (:func:`codrone.sim.latency_files.make_latency`; no trace: an ideal
  link, for ``local``, which never uses it), and the VLM module the spec names, if any;
- **plain** (the references): :func:`codrone.sim.flight.fly` with the spec's policy and
  keywords, onboard with no latency.

It returns the flight record as a dict with every field the record has, plus
``policy_compute_ms`` (wall ms on this machine per decision: the policy's — or the
scheduled pipeline's — compute, not an end-to-end latency) and, for the case study, the
per-decision ``timeline``.

``flyers`` replaces the two flying functions with ones of the same signatures (a
recording's: :mod:`codrone.paper_eval.recording`), so a recorded flight is built exactly
as the stored one was. Nothing here imports the recorder: its code is not part of the
code version, and editing it re-flies nothing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, NamedTuple

from codrone.paper_eval.capabilities import BUILD_KEYWORDS, SCHEDULED_KEYWORDS, build_options
from codrone.paper_eval.grid import FlightSpec
from navcore.decision import NavDecision
from navcore.frame import CameraFrame


class Flyers(NamedTuple):
    """What flies a spec: ``plain`` as :func:`codrone.sim.flight.fly`, ``scheduled`` as
    :func:`codrone.sim.flight.fly_scheduled` (same arguments, a FlightRecord back)."""

    plain: Callable[..., Any]
    scheduled: Callable[..., Any]


def default_flyers() -> Flyers:
    from codrone.sim.flight import fly, fly_scheduled

    return Flyers(fly, fly_scheduled)


class TimedPolicy:
    """``inner`` with each decision timed and, optionally, logged."""

    def __init__(self, inner: Any, timeline: bool) -> None:
        self.inner, self.name = inner, inner.name
        self.compute_ms: list[float] = []
        self.timeline: list[dict[str, Any]] | None = [] if timeline else None
        self._t0: float | None = None
        if hasattr(inner, "observe"):  # the privileged expert reads the truth first
            self.observe = inner.observe

    def decide(self, frame: CameraFrame) -> NavDecision:
        start = time.perf_counter()
        decision = self.inner.decide(frame)
        self.compute_ms.append(1e3 * (time.perf_counter() - start))
        if self.timeline is not None:
            if self._t0 is None:
                self._t0 = frame.t_capture_s
            self.timeline.append({"t_s": round(frame.t_capture_s - self._t0, 3),
                                  "s": round(float(decision.s), 4),
                                  "p": round(float(decision.p), 4),
                                  "depth_used": decision.occupancy is not None})  # fmt: skip
        return decision


def _policy(spec: FlightSpec, world: Any) -> Any:
    if spec.policy == "expert":
        from codrone.sim.expert import ExpertPolicy

        return ExpertPolicy(world)
    from codrone.sim.policies import make_sim_policy

    depth_model = str(spec.fly_keywords().get("depth_model", "standin"))
    return make_sim_policy(spec.policy, spec.nav_runtime, depth_model)


def _vlm_params(kw: dict[str, Any]) -> Any:
    """The VLM module's parameters: its defaults (``codrone.sim.vlm.SimVlmParams``: our
    ``stalled`` trigger on beside the paper's two, the stand-in's perception pilot); with
    ``vlm_stall = false`` only the paper's triggers (``collision_swing``,
    ``depth_blocked``); with ``vlm_pilot = "map"`` the stand-in's map pilot (privileged:
    a pilot with a perfect map, the upper bound)."""
    if "vlm_stall" not in kw and "vlm_pilot" not in kw:
        return None
    stall = kw.get("vlm_stall", True)
    if not isinstance(stall, bool):
        raise ValueError(f"vlm_stall must be true or false, not {stall!r}")
    from codrone.sim.vlm import STANDIN_PILOTS, SimVlmParams
    from navcore.invocation import InvocationParams

    pilot = kw.get("vlm_pilot", "perception")
    if pilot not in STANDIN_PILOTS:
        raise ValueError(f"vlm_pilot must be one of {STANDIN_PILOTS}, not {pilot!r}")
    return SimVlmParams(invocation=InvocationParams(stalled_enabled=stall), pilot=pilot)


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"mean": math.nan, "min": math.nan, "max": math.nan}
    return {"mean": sum(values) / len(values), "min": min(values), "max": max(values)}


def timeline_rows(timeline: list[Any]) -> list[dict[str, Any]]:
    """The scheduled flight's decisions as the case-study plot reads them: ``t_s``
    (capture), bandwidth reading, placement (1 edge, 0 onboard; none during a VLM
    session), JPEG quality sent (none when nothing crossed the link), p, depth used, s,
    e2e latency and the action as run."""
    rows = []
    for d in timeline:
        session = d.where == "vlm"
        rows.append({
            "t_s": round(d.t_capture_s, 3),
            "bandwidth_mbps": None if d.bandwidth_mbit_s is None else round(d.bandwidth_mbit_s, 3),
            "placement": None if session else int(d.where == "edge"),
            "compression": d.quality or None,
            "p": None if session else round(float(d.p), 4),
            "depth_used": bool(d.depth_used),
            "s": None if session else round(float(d.s), 4),
            "e2e_ms": round(1e3 * d.e2e_s, 2),
            "action": d.action,
            "reason": d.reason,
        })  # fmt: skip
    return rows


def spec_vlm(spec: FlightSpec, world: Any) -> Any:
    """The VLM module ``spec`` names (``codrone.sim.vlm.SimVlm``), or None for none."""
    from codrone.sim.vlm import sim_vlm_named

    kw = spec.fly_keywords()
    return sim_vlm_named(str(kw.get("vlm", "off")), world, spec.seed, _vlm_params(kw))


def _fly_scheduled(spec: FlightSpec, world: Any, control: Any, fly_scheduled: Callable[..., Any],
                   branch: Callable[[Any], None] | None = None) -> dict[str, Any]:  # fmt: skip
    from codrone.sim.latency_files import (
        DEFAULT_EDGE,
        DEFAULT_ONBOARD,
        DEFAULT_RTT_MS,
        make_latency,
    )
    from codrone.sim.pipeline import Pipeline
    from navcore.scheduler import make_scheduler, reads_extended

    kw = spec.fly_keywords()
    extra = sorted(set(kw) - set(SCHEDULED_KEYWORDS))
    if extra:
        raise ValueError(f"a scheduled flight takes no {', '.join(extra)}")
    scheduler = make_scheduler(str(kw["scheduler"]))
    model = "navnet-rgb" if scheduler.nav_colour == "rgb" else "navnet"
    if spec.policy != model:
        raise ValueError(f"scheduler {scheduler.name!r} flies {model}, not {spec.policy!r}")
    latency = make_latency(str(kw.get("profile", DEFAULT_ONBOARD)),
                           str(kw.get("edge_profile", DEFAULT_EDGE)), str(kw.get("trace", "none")),
                           float(kw.get("rtt_ms", DEFAULT_RTT_MS)))  # fmt: skip
    pipeline = Pipeline(latency, scheduler.nav_colour, float(kw.get("deadline_ms", 250.0)) / 1e3,
                        depth_spec=str(kw.get("depth_model", "standin")),
                        nav_runtime=spec.nav_runtime,
                        novelty=reads_extended(scheduler))  # fmt: skip
    compute_ms: list[float] = []
    run = pipeline.run

    def timed_run(*args: Any) -> Any:
        start = time.perf_counter()
        out = run(*args)
        compute_ms.append(1e3 * (time.perf_counter() - start))
        return out

    pipeline.run = timed_run  # type: ignore[method-assign]  # time each decision's compute
    vlm = spec_vlm(spec, world)
    timeline: list[Any] | None = [] if spec.timeline else None
    more = {} if branch is None else {"branch": branch}
    try:
        record = fly_scheduled(world, scheduler, pipeline, control, spec.time_limit_s,
                               seed=spec.seed, trace=spec.trace or "", timeline=timeline,
                               decision_hz=spec.decision_hz, vlm=vlm,
                               caa_mode=str(kw.get("caa_mode", "paper")), **more)  # fmt: skip
    finally:
        if vlm is not None:
            vlm.close()
    result = dict(record.to_dict())
    result["policy_compute_ms"] = _stats(compute_ms)
    if timeline is not None:
        result["timeline"] = timeline_rows(timeline)
    return result


def fly_spec(spec_dict: dict[str, Any], flyers: Flyers | None = None,
             branch: Callable[[Any], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Fly one spec (as a dict, so it pickles plainly); return its result dict. ``branch``:
    a scheduled flight's branch point (``codrone.sim.flight.SimFlight``; the family's)."""
    from codrone.sim.threads import single_threaded

    single_threaded()  # one flight per core: no thread oversubscription
    from navcore.caa import ControlParams
    from sitl_bridge.world import generate_world

    spec = FlightSpec.from_dict(spec_dict)
    world = generate_world(spec.seed, spec.world)
    control = ControlParams(v_max_m_s=spec.speed_m_s)
    flyers = flyers or default_flyers()
    start = time.perf_counter()
    if "scheduler" in spec.fly_keywords():
        result = _fly_scheduled(spec, world, control, flyers.scheduled, branch)
        result["wall_s"] = time.perf_counter() - start
        return result
    if branch is not None:
        raise ValueError(f"{spec.method}: only a scheduled flight has a branch point")
    policy = TimedPolicy(_policy(spec, world), spec.timeline)
    options = {k: v for k, v in spec.fly_keywords().items() if k not in BUILD_KEYWORDS}
    record = flyers.plain(world, policy, control, time_limit_s=spec.time_limit_s,
                 decision_hz=spec.decision_hz, **build_options(options))  # fmt: skip
    result = dict(record.to_dict())
    result["policy_compute_ms"] = _stats(policy.compute_ms)
    if spec.timeline and "timeline" not in result:
        result["timeline"] = policy.timeline
    result["wall_s"] = time.perf_counter() - start
    return result

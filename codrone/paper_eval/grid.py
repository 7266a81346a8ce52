"""The grid: one :class:`FlightSpec` per flight, and what was left out and why.

A spec is the flight's full configuration; with the code version it makes the flight's
key in the result store (:func:`flight_key`), so a flight is flown once per code version.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace
from typing import Any

from codrone.paper_eval.capabilities import Capabilities, passed_options, why_missing
from codrone.paper_eval.config import GridConfig, MethodConfig, PaperConfig


@dataclass(frozen=True)
class FlightSpec:
    method: str
    policy: str
    world: str
    seed: int
    speed_m_s: float
    time_limit_s: float
    decision_hz: float
    trace: str | None = None  # a bandwidth trace; None: the method does not use the link
    options: tuple[tuple[str, Any], ...] = ()  # further keywords for fly()
    timeline: bool = False  # record the per-decision timeline (the case study)
    nav_runtime: str = "torch"  # what NavNet runs on (codrone.sim.navnet_runtime)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["options"] = dict(self.options)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FlightSpec:
        d = dict(d)
        d["options"] = tuple(sorted(d.get("options", {}).items()))
        return cls(**d)

    def fly_keywords(self) -> dict[str, Any]:
        """What fly() is asked for besides the world, policy and control parameters."""
        kw = passed_options(self.options)
        if self.trace is not None:
            kw["trace"] = self.trace
        return kw


def flight_key(spec: FlightSpec, code_version: str) -> str:
    text = json.dumps({"spec": spec.to_dict(), "code": code_version}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class Skipped:
    what: str  # a method or a world kind
    reason: str


def method_specs(
    cfg: PaperConfig, m: MethodConfig, world: str, seed: int, speed: float, time_s: float,
    traces: tuple[str, ...], timeline: bool = False,
) -> list[FlightSpec]:  # fmt: skip
    """The flights of one method at one (world, seed, speed): one per trace if it uses the
    link, else one."""
    options = method_options(cfg, m)
    base = FlightSpec(method=m.name, policy=m.policy, world=world, seed=seed, speed_m_s=speed,
                      time_limit_s=time_s, decision_hz=cfg.decision_hz,
                      nav_runtime=cfg.nav_runtime,
                      options=tuple(sorted(options)), timeline=timeline)  # fmt: skip
    if not m.network:
        return [base]
    return [replace(base, trace=t) for t in traces]


def method_options(cfg: PaperConfig, m: MethodConfig) -> tuple[tuple[str, Any], ...]:
    """``m``'s keywords: its own, ``[latency]``'s when it is scheduled, ``[network]``'s when
    it uses the link (its own win)."""
    own = dict(m.options)
    scheduled = own.get("scheduler") not in (None, "", "none")
    extra = dict(cfg.latency_options if scheduled else ())
    extra.update(cfg.network_options if m.network else ())
    return tuple(sorted({**extra, **own}.items()))


def unavailable(cfg: PaperConfig, m: MethodConfig, caps: Capabilities) -> str | None:
    """Why ``m`` cannot be flown on this checkout, or None."""
    if m.policy not in caps.policies:
        return f"policy {m.policy!r} is not a simulator policy here"
    options = dict(method_options(cfg, m))
    sched = options.get("scheduler")
    if caps.schedulers and sched not in (None, "", "none") and sched not in caps.schedulers:
        return f"no scheduler {sched!r} here (navcore.scheduler has {', '.join(caps.schedulers)})"
    keywords = list(passed_options(tuple(options.items())))
    if m.network:
        keywords.append("trace")
    missing = caps.missing_keywords(keywords)
    return why_missing(missing) if missing else None


def expand(
    cfg: PaperConfig, grid: GridConfig, caps: Capabilities
) -> tuple[list[FlightSpec], list[Skipped]]:
    """Every flight of ``grid`` that can be flown here, and the methods and worlds that
    cannot (each with its reason)."""
    skipped: list[Skipped] = []
    methods = []
    for name in grid.methods:
        reason = unavailable(cfg, cfg.methods[name], caps)
        if reason:
            skipped.append(Skipped(name, reason))
        else:
            methods.append(cfg.methods[name])
    worlds = []
    for w in grid.worlds:
        if w in caps.world_kinds:
            worlds.append(w)
        else:
            skipped.append(Skipped(f"world {w}", f"sitl_bridge.world knows no {w!r} worlds yet "
                                   f"(it has {', '.join(caps.world_kinds)})"))  # fmt: skip
    specs = [spec for m in methods for w in worlds for v in grid.speeds_m_s for s in grid.seeds
             for spec in method_specs(cfg, m, w, s, v, grid.time_limit_s, grid.traces)]  # fmt: skip
    return specs, skipped


def case_study_spec(
    cfg: PaperConfig, caps: Capabilities, quick: bool
) -> tuple[FlightSpec | None, str]:
    """The case-study flight (the first available of its methods) and a note saying which
    method it is and why the ones before it were passed over."""
    cs = cfg.case_study
    notes = []
    if cs.world not in caps.world_kinds:
        return None, f"world {cs.world!r} is not available here"
    for name in cs.methods:
        m = cfg.methods[name]
        reason = unavailable(cfg, m, caps)
        if reason:
            notes.append(f"{m.label}: {reason}")
            continue
        t = cs.quick_time_limit_s if quick else cs.time_limit_s
        spec = method_specs(cfg, m, cs.world, cs.seed, cs.speed_m_s, t, (cs.trace,), True)[0]
        note = f"flown: {m.label}" + (f" (passed over: {'; '.join(notes)})" if notes else "")
        return spec, note
    return None, "no case-study method is available: " + "; ".join(notes)

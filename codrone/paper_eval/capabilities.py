"""What the evaluator on this checkout can fly, read from the code itself.

A method is flown only when every part it names exists: its policy is in
:data:`codrone.sim.policies.SIM_POLICIES`, every keyword it passes is one the flight takes —
a parameter of :func:`codrone.sim.flight.fly`, or, when the lab has
:func:`codrone.sim.flight.fly_scheduled`, one of the scheduled route's keywords
(``scheduler``, ``trace``, ``rtt_ms``, ``profile``, ``edge_profile``, ``deadline_ms``,
``vlm``, ``vlm_stall``, ``vlm_pilot``: :data:`SCHEDULED_KEYWORDS`) — its
scheduler is one :func:`navcore.scheduler.make_scheduler` knows, and its world kind is one
that :func:`sitl_bridge.world.generate_world` knows. A method that needs a value built
first (an object, not a name) gets one entry in :data:`OPTION_BUILDERS`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# Keyword -> function turning the config's value into what fly() takes. Names pass as-is.
OPTION_BUILDERS: dict[str, Callable[[Any], Any]] = {}
# A keyword whose value is one of these asks for nothing: it is not passed and not required.
ABSENT_VALUES = ("none", "", None)
# Which branch brings a missing keyword, for the report's "not available yet" list.
PROVIDED_BY = {"scheduler": "the A2C scheduler", "trace": "the latency model and traces",
               "rtt_ms": "the latency model", "profile": "the latency model",
               "edge_profile": "the latency model", "deadline_ms": "the latency model",
               "vlm": "the VLM module", "vlm_stall": "the VLM module",
               "vlm_pilot": "the VLM module"}  # fmt: skip
# Keywords the scheduled route reads (the rest of a spec's keywords go to fly()).
SCHEDULED_KEYWORDS = ("scheduler", "trace", "rtt_ms", "profile", "edge_profile", "deadline_ms",
                      "vlm", "vlm_stall", "vlm_pilot", "caa_mode", "depth_model")  # fmt: skip
# Keywords the evaluator reads itself on either route to build the policy or pipeline, not
# passed to fly(): ``depth_model``, the depth network's spec (edge.depth.registry).
BUILD_KEYWORDS = ("depth_model",)


@dataclass(frozen=True)
class Capabilities:
    fly_parameters: frozenset[str]
    world_kinds: tuple[str, ...]
    policies: tuple[str, ...]
    schedulers: tuple[str, ...] | None = None  # None: not checked (any name passes)

    def missing_keywords(self, keywords: list[str]) -> list[str]:
        return [k for k in keywords if k not in self.fly_parameters]

    def to_dict(self) -> dict:
        return {"fly_parameters": sorted(self.fly_parameters),
                "world_kinds": list(self.world_kinds), "policies": list(self.policies),
                "schedulers": list(self.schedulers or ())}  # fmt: skip


def detect() -> Capabilities:
    """The keywords a flight takes, the world kinds, policies and schedulers here."""
    from codrone.sim import flight as sim_flight
    from codrone.sim.policies import SIM_POLICIES
    from sitl_bridge import world

    kinds = getattr(world, "WORLD_DIFFICULTIES", None) or world.DIFFICULTIES
    params = set(inspect.signature(sim_flight.fly).parameters) | set(BUILD_KEYWORDS)
    schedulers: tuple[str, ...] = ()
    if hasattr(sim_flight, "fly_scheduled"):
        from navcore.scheduler import SCHEDULERS

        params |= set(SCHEDULED_KEYWORDS)
        schedulers = tuple(SCHEDULERS)
    return Capabilities(frozenset(params), tuple(kinds), ("expert", *SIM_POLICIES), schedulers)


def passed_options(options: tuple[tuple[str, Any], ...]) -> dict[str, Any]:
    """The keywords that ask for something (``vlm = "none"`` asks for nothing)."""
    return {k: v for k, v in options if v not in ABSENT_VALUES}


def build_options(options: dict[str, Any]) -> dict[str, Any]:
    return {k: OPTION_BUILDERS.get(k, lambda v: v)(v) for k, v in options.items()}


def why_missing(missing: list[str]) -> str:
    parts = [f"`{k}` (comes with {PROVIDED_BY[k]})" if k in PROVIDED_BY else f"`{k}`"
             for k in missing]  # fmt: skip
    return "the simulated-time flight takes no " + ", ".join(parts) + " yet"

"""Every policy the simulated-time lab can fly: the companion's, plus the depth-assisted ones.

- ``navnet+depth``: NavNet + the stand-in depth network (a stand-in for Depth Anything V2)
  + DEGAGE; CAA refines the speed with the occupancy grid;
- ``navnet+gtdepth``: the same with the simulator's true depth — the oracle.
"""

from __future__ import annotations

from collections.abc import Callable

from companion.policy import NAVNET_COLOURS, make_policy
from companion.policy import POLICIES as COMPANION_POLICIES
from navcore.decision import Policy


def _navnet_depth() -> Policy:
    from codrone.sim.assisted import navnet_with_depth

    return navnet_with_depth("standin")


def _navnet_gtdepth() -> Policy:
    from codrone.sim.assisted import navnet_with_depth

    return navnet_with_depth("gt")


SIM_POLICIES: dict[str, Callable[[], Policy]] = {
    **COMPANION_POLICIES,
    "navnet+depth": _navnet_depth,
    "navnet+gtdepth": _navnet_gtdepth,
}


# The policies whose NavNet can run on another runtime.
_NAVNET_POLICIES = (*NAVNET_COLOURS, "navnet+depth", "navnet+gtdepth")


def make_sim_policy(name: str, nav_runtime: str = "torch", depth_model: str = "standin") -> Policy:
    """The policy ``name``; its NavNet, if it has one, on ``nav_runtime``
    (:mod:`codrone.sim.navnet_runtime`); ``navnet+depth``'s depth backend is ``depth_model``
    (a stand-in spec of :func:`edge.depth.registry.make_backend`)."""
    from codrone.sim.navnet_runtime import check_runtime, make_navnet

    if name == "navnet+depth" and depth_model != "standin":
        from codrone.sim.assisted import navnet_with_depth

        navnet = make_navnet("gray", nav_runtime) if check_runtime(nav_runtime) != "torch" else None
        return navnet_with_depth(depth_model, navnet=navnet)
    if check_runtime(nav_runtime) == "torch" or name not in _NAVNET_POLICIES:
        return make_policy(name, SIM_POLICIES)
    if name in NAVNET_COLOURS:
        policy: Policy = make_navnet(NAVNET_COLOURS[name], nav_runtime)
        return policy
    from codrone.sim.assisted import navnet_with_depth

    spec = "gt" if name == "navnet+gtdepth" else "standin"
    return navnet_with_depth(spec, navnet=make_navnet("gray", nav_runtime))

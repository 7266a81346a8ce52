"""The companion's navigation policies: one camera frame in, the paper's (s, p) out.

The decision types and the ``Policy`` interface live in the core (:mod:`navcore.decision`).
Onboard the drone flies NavNet — gray (CoDrone) or RGB (the AdaDrone baseline). In SITL it
can also fly ``sim-simple``, a stand-in that reads the simulator's ground-truth depth.
Depth-assisted policies run on the edge (real time) or in the lab's simulated-time
evaluator, never here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from navcore.decision import NavDecision, Policy, PolicyError
from navcore.frame import CameraFrame
from navcore.sim_simple import SimDepthSimplePolicy

__all__ = [
    "NAVNET_COLOURS",
    "POLICIES",
    "NavDecision",
    "NoveltyScoring",
    "Policy",
    "PolicyError",
    "make_policy",
]


def _navnet_gray() -> Policy:
    # Imported on demand: NavNet pulls in torch, which the stand-in policy never needs.
    from navcore.navnet import NavNetPolicy

    return NavNetPolicy("gray")


def _navnet_rgb() -> Policy:
    from navcore.navnet import NavNetPolicy

    return NavNetPolicy("rgb")


POLICIES: dict[str, Callable[[], Policy]] = {
    SimDepthSimplePolicy.name: SimDepthSimplePolicy,  # stand-in, SITL only
    "navnet": _navnet_gray,  # CoDrone's grayscale NavNet, shipped weights
    "navnet-rgb": _navnet_rgb,  # the AdaDrone baseline: same network on RGB
}


# The policies that are NavNet, and their colour: ``navnet_weights`` may replace their file.
NAVNET_COLOURS = {"navnet": "gray", "navnet-rgb": "rgb"}


def make_policy(name: str, registry: dict[str, Callable[[], Policy]] | None = None) -> Policy:
    """The policy named ``name`` from ``registry`` (the companion's by default)."""
    registry = POLICIES if registry is None else registry
    try:
        factory = registry[name]
    except KeyError:
        raise PolicyError(f"unknown policy {name!r}; choose from {sorted(registry)}") from None
    return factory()


class NoveltyScoring:
    """NavNet that also scores each frame's novelty (:mod:`navcore.novelty`) from the same
    pass: the extended scheduler state's novelty input, as the simulated-time pipeline
    computes it. ``last_novelty`` is the score of the frame last decided (the decision loop
    reads it after the call returns; one call runs at a time)."""

    def __init__(self, nav: Any) -> None:
        from navcore.novelty import NoveltyModel, default_stats

        if not hasattr(nav, "predict_map"):
            raise PolicyError(f"policy {nav.name!r} has no feature map to score novelty on")
        self.nav, self.name = nav, nav.name
        self.model = NoveltyModel(default_stats(nav.colour))
        self.last_novelty: float | None = None

    def decide(self, frame: CameraFrame) -> NavDecision:
        s, p, fmap = self.nav.predict_map(frame.rgb)
        self.last_novelty = self.model.score(fmap)
        return NavDecision(s=s, p=p)

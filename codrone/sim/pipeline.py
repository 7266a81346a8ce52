"""What one scheduled decision costs and returns in simulated time: the action runs where
it says, on the frame it would really see, and takes as long as the latency model says.

- **onboard**: NavNet (gray for CoDrone, RGB for AdaDrone) on the camera frame; with depth
  (only where the drone's profile has a ``depth`` entry) the stand-in depth network +
  DEGAGE too. e2e = the drone's compute, sampled from its profile.
- **edge**: the frame is JPEG-encoded (gray, or RGB when depth is asked or the model is
  RGB) at the action's quality; its real byte size crosses the link model; the edge runs
  NavNet on the *decoded* JPEG (so quality costs accuracy as it would), plus depth +
  DEGAGE when asked. e2e = encode + up + edge compute + down.
- **fallback**: an edge reply later than the safety bound ``deadline_s`` (from capture)
  is not waited for: the onboard NavNet result is flown at ``max(bound, onboard time)``,
  reason ``timeout`` — what the companion's decision loop does.

With ``novelty`` on (an extended-state scheduler), every NavNet pass also scores its frame
(:mod:`navcore.novelty`) wherever it ran — the edge's reply would carry the score — and the
outcome carries it for the next decision's state.

The depth network is the stand-in for Depth Anything V2 (``edge/depth/standin.py``), or
any ``edge.depth.registry`` spec — ``gt``, the simulator's true depth, is the oracle that
bounds what depth can buy; its *cost* is always the profile's ``depth`` entry (Depth
Anything V2 Small on the named device).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from codrone.sim import threads
from navcore.decision import NavDecision
from navcore.degage import DegageState, degage
from navcore.frame import CameraFrame
from navcore.jpeg import encode_jpeg
from navcore.latency import LatencyModel
from navcore.scheduler import Action, canonical


@dataclass(frozen=True)
class Outcome:
    """One decision: what is flown, ``e2e_s`` from capture to command, where it ran
    (``onboard`` / ``edge``), the action as run, why the edge's answer was not flown."""

    decision: NavDecision
    e2e_s: float
    where: str
    action: Action
    reason: str | None = None
    up_bytes: int = 0
    novelty: float | None = None


class Pipeline:
    """The models of both places and the latency model, for one flight (DEGAGE memory is
    per place and per flight)."""

    def __init__(
        self, latency: LatencyModel, nav_colour: str = "gray", deadline_s: float = 0.25,
        depth_spec: str = "standin", nav_runtime: str = "torch", novelty: bool = False,
    ) -> None:  # fmt: skip
        from codrone.sim.navnet_runtime import make_navnet

        if not (math.isfinite(deadline_s) and deadline_s > 0):
            raise ValueError("deadline_s must be > 0")
        self.latency, self.nav_colour, self.deadline_s = latency, nav_colour, deadline_s
        # Both places run the same network; the extended state's novelty score reads its
        # features from the same pass.
        self.nav = make_navnet(nav_colour, nav_runtime, features=novelty)
        self.depth_spec = depth_spec
        self._depth = None
        self._degage: dict[str, DegageState | None] = {"onboard": None, "edge": None}
        self.onboard_depth = latency.onboard.has("depth")
        self._novelty = None
        if novelty:  # the feature map comes with s and p; a runtime without it keeps a torch twin
            from navcore.navnet import NavNetPolicy
            from navcore.novelty import NoveltyModel, default_stats

            self._novelty = NoveltyModel(default_stats(nav_colour))
            has = getattr(self.nav, "has_map", hasattr(self.nav, "predict_map"))
            self._features = self.nav if has else NavNetPolicy(nav_colour)

    def _predict(self, rgb: np.ndarray) -> tuple[float, float, float | None]:
        if self._novelty is None:
            s, p = self.nav.predict(rgb)
            return s, p, None
        if self._features is self.nav:
            s, p, fmap = self.nav.predict_map(rgb)
        else:
            s, p = self.nav.predict(rgb)
            fmap = self._features.predict_map(rgb)[2]
        return s, p, self._novelty.score(fmap)

    def reset(self, latency: LatencyModel | None = None) -> None:
        """A new flight: forget DEGAGE's memory; optionally another latency model."""
        if latency is not None:
            self.latency = latency
            self.onboard_depth = latency.onboard.has("depth")
        self._degage = {"onboard": None, "edge": None}

    def depth_backend(self):
        """The depth network depth-assisted decisions use (made on first use)."""
        if self._depth is None:
            from edge.depth.registry import make_backend

            self._depth = make_backend(self.depth_spec, threads=threads.DEPTH_THREADS)
        return self._depth

    def _occupancy(self, rgb: np.ndarray, place: str, truth_m: np.ndarray | None) -> np.ndarray:
        backend = self.depth_backend()
        # Only the oracle (``gt``) reads the scene's true depth; it is the same at both places.
        depth_map = backend.estimate([rgb], [truth_m] if backend.needs_truth else None)[0]
        occ, self._degage[place] = degage(depth_map, self._degage[place])
        return occ

    def _onboard(self, frame: CameraFrame, depth: bool) -> tuple[NavDecision, float | None]:
        s, p, novelty = self._predict(frame.rgb)
        occ = self._occupancy(frame.rgb, "onboard", frame.depth_m) if depth else None
        return NavDecision(s, p, occupancy=occ), novelty

    def run(
        self, frame: CameraFrame, action: Action, t_link_s: float, rng: np.random.Generator
    ) -> Outcome:
        """Run ``action`` on ``frame`` captured at link time ``t_link_s``."""
        action = canonical(action, self.onboard_depth)
        if action.where == "onboard":
            e2e = self.latency.onboard_s(self.nav_colour, action.depth, rng)
            d, novelty = self._onboard(frame, action.depth)
            return Outcome(d, e2e, "onboard", action, novelty=novelty)
        jpeg = action.jpeg_colour(self.nav_colour)
        image = frame.rgb if jpeg == "rgb" else cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
        data = encode_jpeg(image, action.quality)
        e2e, _ = self.latency.offload_s(self.nav_colour, jpeg, action.depth, len(data),
                                        t_link_s, rng)  # fmt: skip
        if e2e > self.deadline_s:
            onboard_s = self.latency.onboard_s(self.nav_colour, False, rng)
            d, novelty = self._onboard(frame, False)
            return Outcome(d, max(self.deadline_s, onboard_s), "onboard", action, "timeout",
                           len(data), novelty)  # fmt: skip
        flags = cv2.IMREAD_COLOR if jpeg == "rgb" else cv2.IMREAD_GRAYSCALE
        seen = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
        seen = cv2.cvtColor(seen, cv2.COLOR_BGR2RGB if jpeg == "rgb" else cv2.COLOR_GRAY2RGB)
        s, p, novelty = self._predict(seen)
        occ = self._occupancy(seen, "edge", frame.depth_m) if action.depth else None
        return Outcome(NavDecision(s, p, occupancy=occ), e2e, "edge", action, None, len(data),
                       novelty)  # fmt: skip


class PolicyPipeline:
    """A plain policy (expert, sim-simple, navnet+depth, …) flown onboard with a fixed
    latency: the zero-latency flights of the earlier figures, and ``--latency-ms``."""

    nav_colour = "gray"
    onboard_depth = False

    def __init__(self, policy, latency_s: float = 0.0) -> None:
        self.policy, self.latency_s = policy, latency_s

    def run(self, frame: CameraFrame, action: Action | None, t_link_s: float,
            rng: np.random.Generator) -> Outcome:  # fmt: skip
        return Outcome(self.policy.decide(frame), self.latency_s, "onboard", Action())

"""NavNet with depth assistance as one policy: NavNet's (s, p), plus DEGAGE's occupancy
grid from a depth backend, for CAA to refine the speed (paper IV-B2).

- ``navnet+depth``: the stand-in depth network (a stand-in for Depth Anything V2);
- ``navnet+gtdepth``: the simulator's true depth — the oracle, an upper bound on what
  any depth model can add.

Used by the simulated-time evaluator (``codrone eval flights``), where the whole loop runs
in one process; the real-time stack gets the same grid from the edge service. DEGAGE's
memory lives in the policy: one policy object per flight.
"""

from __future__ import annotations

from codrone.sim import threads
from edge.depth.base import DepthBackend
from edge.depth.registry import make_backend
from navcore.decision import NavDecision
from navcore.degage import DegageParams, DegageState, degage
from navcore.frame import CameraFrame


class DepthAssistedPolicy:
    def __init__(
        self, navnet, depth: DepthBackend, name: str, params: DegageParams | None = None
    ) -> None:
        """``navnet``: a policy with ``predict(rgb) -> (s, p)`` (navcore.navnet's)."""
        self.navnet, self.depth, self.name = navnet, depth, name
        self.params = params or DegageParams()
        self._state: DegageState | None = None

    def decide(self, frame: CameraFrame) -> NavDecision:
        s, p = self.navnet.predict(frame.rgb)
        truth = [frame.depth_m] if self.depth.needs_truth else None
        depth_map = self.depth.estimate([frame.rgb], truth)[0]
        occupancy, self._state = degage(depth_map, self._state, self.params)
        return NavDecision(s=s, p=p, occupancy=occupancy)


def navnet_with_depth(spec: str = "standin", navnet=None) -> DepthAssistedPolicy:
    """``navnet+depth`` (spec "standin") or ``navnet+gtdepth`` (spec "gt"); ``navnet``
    defaults to the shipped gray NavNet on torch."""
    if navnet is None:
        from navcore.navnet import NavNetPolicy

        navnet = NavNetPolicy("gray")
    name = "navnet+gtdepth" if spec == "gt" else "navnet+depth"
    return DepthAssistedPolicy(navnet, make_backend(spec, threads=threads.DEPTH_THREADS), name)

"""The VLM module in simulated time: the same invocation strategy, governor, session and
stand-in pilot as the real-time stack, without HTTP, with the same latency model.

:class:`SimVlm` plugs into :func:`codrone.sim.flight.fly`. Each flown decision goes to
:class:`navcore.invocation.InvocationStrategy`; on a trigger a
:class:`cloud_tools.session.VlmSession` runs with :class:`SimExecutor` — position targets
on the simulated vehicle, stepping the simulator until within tolerance or a timeout — and
the stand-in pilot behind :class:`cloud_tools.standin.StandinEndpoint`, whose modelled
latency (default 2.5 ± 0.5 s) the simulator spends hovering. Modes:

- ``standin``: the VLM stand-in (not a VLM), its pilot ``SimVlmParams.pilot``: ``perception``
  (the images and tool results only; the default) or ``map`` (privileged: the upper bound);
- ``none``: the paper's ablation, "CoDrone w/o VLM": the same triggers, then hover
  ``fallback_hover_s`` and resume.

The simulated clock moves only inside :meth:`SimExecutor.wait` and ``execute``; the
session's coroutines never sleep for real, so one ``asyncio.Runner`` runs them at once.

CAA's depth stop stays on during primitives (:mod:`navcore.motion_stop`): on every step
of a move, the newest frame's occupancy from the flight's own depth source
(:func:`session_depth`: the true depth for ``navnet+gtdepth``, the stand-in depth network
for ``navnet+depth`` and for scheduled flights) is checked along the direction of the
remaining motion; an obstacle inside the stop distance ends the move where the drone is,
and the result says so. With our CAA (``caa_mode="steer"``) the move also stops when
something would enter the drone's box swept along the move (the rule the flight's own
CAA and the companion's executor use: :func:`navcore.motion_stop.check_motion`). A flight
without a depth source (``navnet``, ``expert``, …) has no stop: its results say so.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cloud_tools.governor import Command
from cloud_tools.prompt import encode_jpeg
from cloud_tools.session import SessionAborted, SessionParams, SessionReport, VlmSession
from cloud_tools.standin import StandinBrain, StandinEndpoint, StandinErrors, StandinLatency
from cloud_tools.standin_perception import PerceptionPilot
from codrone.vlm.standin_pilot import MapPilot
from navcore.decision import NavDecision
from navcore.degage import DegageParams, DegageState, degage
from navcore.invocation import InvocationParams, InvocationStrategy, Observation, risk_ahead
from navcore.motion_stop import UNSEEN_NOTE, MotionCheck, check_motion, grid_pose, stop_result
from navcore.pose import Pose, off_target, primitive_timeout_s
from navcore.steer import Grid, remember
from sitl_bridge.camera import Frame
from sitl_bridge.sim import DeferredFrame, SimCore
from sitl_bridge.world import WorldSpec

VLM_MODES = ("off", "none", "standin")
# The stand-in's pilots: perception (the request's images and tool results only: the
# default) and map (privileged: the world's road and obstacles; the upper bound).
STANDIN_PILOTS = ("perception", "map")


@dataclass(frozen=True)
class SimVlmParams:
    """Invocation thresholds, session limits, the stand-in's latency and error rate."""

    invocation: InvocationParams = field(
        default_factory=lambda: InvocationParams(stalled_enabled=True)
    )
    session: SessionParams = field(default_factory=SessionParams)
    latency: StandinLatency = field(default_factory=StandinLatency)
    error_rate: float = 0.0
    pilot: str = "perception"  # the stand-in's pilot: STANDIN_PILOTS
    position_tolerance_m: float = 0.3
    yaw_tolerance_deg: float = 2.0
    speed_m_s: float = 0.8  # sizes a move's timeout, with the margin below
    yaw_rate_deg_s: float = 30.0
    timeout_margin_s: float = 4.0


NO_DEPTH_NOTE = "not checked for obstacles: this flight has no depth source"


class SessionDepth:
    """A flight's depth source during a session: DEGAGE's occupancy grid of a frame from a
    depth backend (``edge.depth``), once per frame, DEGAGE's memory from the session's
    first frame."""

    def __init__(self, backend: Any, params: DegageParams | None = None) -> None:
        self.backend, self.params = backend, params or DegageParams()
        self._state: DegageState | None = None
        self._seq: int | None = None
        self._occ: np.ndarray | None = None

    def occupancy(self, frame: Frame | DeferredFrame) -> np.ndarray:
        if frame.seq != self._seq:
            truth = [frame.depth_m] if self.backend.needs_truth else None
            depth_map = self.backend.estimate([frame.rgb], truth)[0]
            self._occ, self._state = degage(depth_map, self._state, self.params)
            self._seq = frame.seq
        assert self._occ is not None
        return self._occ


def session_depth(pipeline: Any) -> SessionDepth | None:
    """The depth source of a flight's pipeline: a depth-assisted policy's backend
    (``navnet+depth``: the stand-in network; ``navnet+gtdepth``: true depth), a scheduled
    flight's depth network (the one its depth-assisted decisions use); None for a
    policy without depth."""
    from codrone.sim.assisted import DepthAssistedPolicy
    from codrone.sim.pipeline import Pipeline

    if isinstance(pipeline, Pipeline):
        return SessionDepth(pipeline.depth_backend())
    policy = getattr(pipeline, "policy", None)
    if isinstance(policy, DepthAssistedPolicy):
        return SessionDepth(policy.depth, policy.params)
    return None


class SimExecutor:
    """The session's Executor on a SimCore. ``advance()`` steps the flight once (the
    flight loop's bookkeeping included); ``frame()`` is the newest capture; ``depth``
    the flight's depth source for the obstacle stop (None: no stop)."""

    def __init__(
        self,
        sim: SimCore,
        t0: float,
        advance: Callable[[], None],
        frame: Callable[[], Frame | DeferredFrame | None],
        params: SimVlmParams,
        depth: SessionDepth | None = None,
        caa_mode: str = "paper",
    ) -> None:
        self.sim, self.t0, self._advance, self._frame, self.params = sim, t0, advance, frame, params
        self.depth, self.caa_mode = depth, caa_mode
        self._grids: tuple[Grid, ...] = ()  # steer: the last grids, flight-time stamped
        self._grid_seq: int | None = None
        self.stops = 0  # moves cut short by an obstacle

    def now(self) -> float:
        return self.sim.t_s - self.t0

    def _pose(self) -> Pose:
        n, e, d = (float(v) for v in self.sim.vehicle.state.position_ned)
        return Pose(n, e, d, math.degrees(self.sim.vehicle.state.yaw_rad))

    def _step(self) -> None:
        if self.sim.done:
            raise SessionAborted(f"flight over: {self.sim.end_reason}")
        self._advance()

    async def hold(self) -> None:
        self.sim.vehicle.hold()

    async def wait(self, seconds: float) -> None:
        """Hover for ``seconds`` of simulated time (the modelled VLM latency)."""
        for _ in range(round(seconds / self.sim.dt_s)):
            self._step()

    async def position(self) -> Pose:
        return self._pose()

    async def capture(self) -> bytes:
        frame = self._frame()
        if frame is None:
            raise SessionAborted("no camera frame yet")
        return encode_jpeg(frame.rgb)

    def _check(self, pose: Pose, target: Pose) -> MotionCheck:
        frame = self._frame()
        occ = self.depth.occupancy(frame) if self.depth is not None and frame else None
        if self.caa_mode != "steer" or occ is None or frame is None:
            return check_motion(pose, target, occ)
        if frame.seq != self._grid_seq:
            heading, position = grid_pose(pose)
            self._grids = remember(self._grids, occ, frame.t_capture_s - self.t0, heading,
                                   position_m=position)  # fmt: skip
            self._grid_seq = frame.seq
        return check_motion(pose, target, occ, grids=self._grids, speed_m_s=self.params.speed_m_s)

    async def execute(self, command: Command) -> str:
        q = self.params
        if command.target is None:
            self.sim.vehicle.hold()
            await self.wait(command.value or 0.0)
            return json.dumps({"status": "done"})
        start, t = self._pose(), command.target
        self.sim.vehicle.set_position(t.north_m, t.east_m, t.down_m, math.radians(t.yaw_deg))
        timeout = primitive_timeout_s(start, t, q.speed_m_s, q.yaw_rate_deg_s,
                                      q.timeout_margin_s)  # fmt: skip
        t_start = self.now()
        note: str | None = None
        stopped: dict[str, Any] | None = None
        while True:
            pose = self._pose()
            off_m, off_deg = off_target(pose, t)
            if off_m <= q.position_tolerance_m and off_deg <= q.yaw_tolerance_deg:
                status = "done"
                break
            if self.now() - t_start >= timeout:
                status = "timeout"
                break
            check = self._check(pose, t)
            if check.status == "stop":
                self.sim.vehicle.hold()  # CAA's stop: hold where the drone is
                self.stops += 1
                stopped = stop_result(check)
                break
            if note is None and check.status in ("unseen", "no_depth"):
                note = UNSEEN_NOTE if check.status == "unseen" else NO_DEPTH_NOTE
            self._step()
        result: dict[str, Any] = stopped or {"status": status}
        result.update(off_target_m=round(off_m, 2), off_heading_deg=round(off_deg, 1))
        if note is not None and stopped is None:
            result["obstacle_check"] = note
        return json.dumps(result)


@dataclass
class SimVlmStats:
    sessions: int = 0
    proposed: int = 0
    rejected: int = 0
    session_s: float = 0.0
    obstacle_stops: int = 0  # moves cut short by CAA's depth stop
    prompt_tokens: int = 0
    completion_tokens: int = 0
    triggers: dict[str, int] = field(default_factory=dict)
    outcomes: dict[str, int] = field(default_factory=dict)
    reports: list[SessionReport] = field(default_factory=list)


class SimVlm:
    """One flight's VLM module: ``observe`` each flown decision, ``session`` on a trigger."""

    def __init__(self, world: WorldSpec, mode: str, params: SimVlmParams | None = None,
                 seed: int = 0) -> None:  # fmt: skip
        if mode not in ("none", "standin"):
            raise ValueError(f"mode must be 'none' or 'standin', got {mode!r}")
        self.world, self.mode = world, mode
        self.params = params or SimVlmParams()
        if self.params.pilot not in STANDIN_PILOTS:
            raise ValueError(f"pilot must be one of {STANDIN_PILOTS}, got {self.params.pilot!r}")
        self.seed = seed
        self.strategy = InvocationStrategy(self.params.invocation)
        self.stats = SimVlmStats()
        self._runner = asyncio.Runner()

    def observe(
        self, t_s: float, decision: NavDecision, position_ned: tuple[float, float, float]
    ) -> str | None:
        occ = decision.occupancy
        risk = risk_ahead(occ) if occ is not None and len(occ) else None
        n, e, _ = position_ned
        return self.strategy.observe(Observation(t_s, decision.s, decision.p, occ is not None,
                                                 risk, float(n), float(e)))  # fmt: skip

    def session(self, trigger: str, executor: SimExecutor) -> SessionReport:
        endpoint = None
        if self.mode == "standin":
            brain = StandinBrain(standin_pilot(self.params.pilot, self.world),
                                 StandinErrors(self.params.error_rate),
                                 seed=self.seed * 1009 + self.stats.sessions)  # fmt: skip
            endpoint = StandinEndpoint(brain, self.params.latency, executor.wait)
        session = VlmSession(executor, endpoint, self.params.session, sink=lambda r: None)
        session.count = self.stats.sessions
        report = self._runner.run(session.run(trigger))
        s = self.stats
        s.sessions += 1
        s.proposed += report.proposed
        s.rejected += report.rejected
        s.session_s += report.duration_s
        s.obstacle_stops += executor.stops
        s.prompt_tokens += report.usage.prompt_tokens
        s.completion_tokens += report.usage.completion_tokens
        s.triggers[trigger] = s.triggers.get(trigger, 0) + 1
        s.outcomes[report.outcome] = s.outcomes.get(report.outcome, 0) + 1
        s.reports.append(report)
        self.strategy.session_ended(executor.now())
        return report

    def close(self) -> None:
        self._runner.close()


def standin_pilot(name: str, world: WorldSpec) -> PerceptionPilot | MapPilot:
    """The stand-in's pilot by name: ``perception`` (sees only the request) or ``map`` (reads
    ``world``: a pilot with a perfect map). Raises ValueError on another name."""
    if name == "perception":
        return PerceptionPilot()
    if name == "map":
        return MapPilot(world)
    raise ValueError(f"unknown stand-in pilot {name!r}: {', '.join(STANDIN_PILOTS)}")


def sim_vlm_named(
    mode: str, world: WorldSpec, seed: int | None = None, params: SimVlmParams | None = None
) -> SimVlm | None:
    """The module by name: ``"standin"``; ``"hover"`` or ``"none"`` (the ablation);
    ``"off"`` or ``""`` (None: no module). Raises ValueError on another name. Both
    evaluators (``eval flights``, plain and scheduled, and ``eval paper``) build it here."""
    name = mode.strip().lower()
    if name in ("off", ""):
        return None
    if name in ("hover", "none"):
        name = "none"
    if name not in ("none", "standin"):
        raise ValueError(f"unknown VLM mode {mode!r}: standin, hover (or none), off")
    return SimVlm(world, name, params, seed=world.seed if seed is None else seed)

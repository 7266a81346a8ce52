"""Closed-loop flights in simulated time: the same core and control law as the real-time
stack, with time in the loop, as fast as the CPU allows.

:class:`SimFlight` takes off to the cruise altitude with a position setpoint (the way the
companion's takeoff does, minus MAVLink), then flies decisions with the semantics the
companion's decision loop has (docs/scheduler.md):

- a frame captured at t gives a command flown from **t + e2e latency**; until then the
  drone flies the previous command;
- **one inference in flight**: the next decision starts on the first camera frame
  captured at or after the previous command was flown (at most ``decision_hz``);
- each decision: state ⟨θ, p, ap, w⟩ → scheduler → action → :class:`~codrone.sim.pipeline.
  Pipeline` (where it runs, what it sees, how long it takes) → CAA
  (:func:`navcore.steer.adjust`: the paper's, or ours with ``caa_mode="steer"``, on the
  frame's capture time) → ``vehicle.set_velocity_body`` at the flown time.

QoN (Eq. 2, :mod:`navcore.qon`) is measured at the flown time on the newest render: the
real ``t_delay``. The flight clock (and the time limit) starts when the takeoff ends;
``distance_m`` is arc length along the road from the start. With a zero latency model
the flights are those of the earlier zero-latency figures.

End reasons: the core's ``collision`` / ``deviation``, ``time_limit``, and ``stopped``
when the drone gains less than ``stop_progress_m`` of road in ``stop_window_s``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from codrone.sim.pipeline import Outcome, Pipeline, PolicyPipeline
from navcore import caa
from navcore.degage import column_clearance
from navcore.frame import CameraFrame
from navcore.invocation import risk_ahead
from navcore.qon import QonMeter, direction_column
from navcore.scheduler import Action, Scheduler, StateTracker
from navcore.steer import CaaState, check_mode
from navcore.steer import adjust as caa_adjust
from sitl_bridge.camera import Frame
from sitl_bridge.frames import yaw_ned_to_world
from sitl_bridge.sim import END_STOPPED, END_TIME_LIMIT, DeferredFrame, SimConfig, SimCore
from sitl_bridge.world import WorldSpec

if TYPE_CHECKING:
    from codrone.sim.vlm import SimVlm

TAKEOFF_TOLERANCE_M = 0.05
RESCUE_GAIN_M, RESCUE_WINDOW_S = 5.0, 20.0
TAKEOFF_TIMEOUT_S = 20.0
IDEAL_LINK_MBIT_S = 100.0  # what an ideal link (no trace) reads as


@dataclass(frozen=True)
class FlightRecord:
    """One flight. Distances m, times s (simulated), latency ms."""

    seed: int
    difficulty: str
    policy: str
    v_max_m_s: float
    distance_m: float
    end_reason: str
    duration_s: float
    decisions: int
    decision_latency_ms: float  # mean e2e latency
    max_abs_lateral_m: float
    qon: float = math.nan
    scheduler: str = ""
    trace: str = ""
    e2e_ms: dict = field(default_factory=dict)  # mean, min, max, p90
    actions: dict = field(default_factory=dict)  # share of decisions per action as run
    edge_share: float = 0.0
    fallbacks: int = 0
    # What ended it: the kind of obstacle hit ("cliff" for the cliff face), or for a stop
    # the kind of the flight-band obstacle nearest ahead; "" when neither applies.
    end_obstacle_kind: str = ""
    end_obstacle_novel: bool = False
    end_obstacle_moving: bool = False
    # Flight time spent off the road: more than half the road width from its centre (s).
    off_road_s: float = 0.0
    # The VLM module (codrone.sim.vlm): "off", "none" (the ablation hover) or "standin".
    vlm: str = "off"
    vlm_sessions: int = 0
    vlm_calls: int = 0  # proposed calls, the rejected ones included
    vlm_rejected: int = 0
    vlm_session_s: float = 0.0
    vlm_rescued: int = 0  # sessions after which the drone gained >= 5 m of road in 20 s
    vlm_obstacle_stops: int = 0  # session moves cut short by CAA's depth stop
    vlm_prompt_tokens: int = 0
    vlm_completion_tokens: int = 0
    vlm_triggers: dict = field(default_factory=dict)
    vlm_outcomes: dict = field(default_factory=dict)
    # CAA: "paper" or "steer" (navcore.steer), decisions per branch that acted, and the
    # nearest the drone came to an obstacle (m, 3-D to its box).
    caa: str = "paper"
    caa_branches: dict = field(default_factory=dict)
    min_clearance_m: float = math.inf
    # Decisions by what the drone was within NEAR_M of (``near_class``: "novel", "moving",
    # "seen", "none"), each [with depth, all]: whether depth is asked for where NavNet is
    # blind.
    depth_by_near: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class DecisionInfo:
    """One flown decision, for the timeline and the environment's reward."""

    t_capture_s: float
    t_flown_s: float
    e2e_s: float
    where: str
    action: str
    reason: str | None
    s: float
    p: float
    depth_m: float  # X_t(g(θ)) at the flown time
    qon_ok: bool
    bandwidth_mbit_s: float | None
    depth_used: bool = False  # the flown decision had a depth map (DEGAGE occupancy)
    quality: int = 0  # the JPEG quality the frame crossed the link at; 0: not sent
    caa_branch: str = "follow"  # CAA's branch: follow, gap, slow, closing, stop
    # The invocation strategy's reading of the depth map (navcore.invocation.risk_ahead)
    risk_ahead: float | None = None
    vlm_trigger: str | None = None  # on a "vlm-session" row: the trigger that started it
    forward_m_s: float = 0.0  # the CAA's forward command after this decision
    command_depth_m: float = math.inf  # true clearance in the CAA's commanded direction
    near: str = "none"  # near_class at the flown time


def to_camera_frame(frame: Frame | DeferredFrame) -> CameraFrame:
    """A sim capture as the companion sees it (capture time on the sim clock)."""
    return CameraFrame(frame.seq, frame.t_capture_s, frame.rgb, frame.depth_m)


def obstacle_ahead(sim: SimCore, reach_m: float = 15.0, half_width_m: float = 2.5):
    """The streamed obstacle in the flight band nearest ahead of the drone (its heading,
    ``reach_m`` ahead, ``half_width_m`` either side), or None: what it stopped in front of."""
    n, e, d = sim.vehicle.state.position_ned.tolist()
    x, y, z = n, -e, -d
    yaw = yaw_ned_to_world(sim.vehicle.state.yaw_rad)
    c, s = math.cos(yaw), math.sin(yaw)
    best, best_ahead = None, math.inf
    for i in sim.scene.active_obstacles():
        o = sim.world.obstacles[i]
        ox, oy, oz, _ = sim.scene.obstacle_pose(i)
        if oz + o.size[2] < z - 0.3 or oz > z + 0.3:
            continue  # below (or, still buried, above) the flight band
        r = math.hypot(o.size[0], o.size[1]) / 2.0
        ahead = (ox - x) * c + (oy - y) * s
        across = -(ox - x) * s + (oy - y) * c
        if -r <= ahead <= reach_m + r and abs(across) <= half_width_m + r and ahead < best_ahead:
            best, best_ahead = o, ahead
    return best


NEAR_M = 10.0


def near_class(truth, near_m: float = NEAR_M) -> str:
    """What the drone is within ``near_m`` of (the nearest obstacle's box, 3-D, from the
    ground truth): "novel" (a kind NavNet never saw, moving or not), "moving", "seen", or
    "none"."""
    if not truth.nearest_obstacle_m <= near_m:
        return "none"
    return "novel" if truth.nearest_novel else "moving" if truth.nearest_moving else "seen"


def take_off(sim: SimCore, altitude_m: float) -> None:
    """Climb straight up to ``altitude_m`` (m) with a position setpoint; raises
    RuntimeError if the altitude is not reached within 20 sim s."""
    n, e, _ = sim.vehicle.state.position_ned
    sim.vehicle.set_position(float(n), float(e), -altitude_m, sim.vehicle.state.yaw_rad)
    t0 = sim.t_s
    while abs(sim.vehicle.state.altitude_m - altitude_m) > TAKEOFF_TOLERANCE_M:
        sim.step()
        if sim.done or sim.t_s - t0 > TAKEOFF_TIMEOUT_S:
            raise RuntimeError(f"takeoff to {altitude_m} m failed ({sim.end_reason})")


class SimFlight:
    """One flight, decision by decision (the gym environment steps it; :func:`fly` loops).

    ``pipeline``: a :class:`Pipeline` (scheduled) or :class:`PolicyPipeline`;
    ``link_offset_s``: where in the trace the flight starts; ``seed``: the latency draws
    and the schedulers' coins. ``vlm`` (:class:`codrone.sim.vlm.SimVlm`) watches every
    flown decision and, on a trigger, runs a session in simulated time; navigation then
    resumes from rest ("stopped" is not declared during a session).

    ``branch`` is called once with the flight, just before its first VLM session or, if
    none runs, just before its record: up to there a flight does not depend on what its
    VLM module does in a session, so flights that differ only in that can share the way
    there (:mod:`codrone.paper_eval.family` forks the process at this call).
    """

    render_on_demand = True  # every flight's SimConfig.render_on_demand (bench "before": off)

    def __init__(
        self,
        world: WorldSpec,
        pipeline: Pipeline | PolicyPipeline,
        control: caa.ControlParams,
        time_limit_s: float = 300.0,
        decision_hz: float = 10.0,
        altitude_m: float = 2.0,
        sim_config: SimConfig | None = None,
        stop_window_s: float = 30.0,
        stop_progress_m: float = 1.0,
        caa_params: caa.CaaParams | None = None,
        seed: int = 0,
        link_offset_s: float = 0.0,
        observe=None,
        vlm: SimVlm | None = None,
        caa_mode: str = "paper",
        start_world_s: float = 0.0,
        branch: Callable[[SimFlight], None] | None = None,
    ) -> None:
        if time_limit_s <= 0.0 or decision_hz <= 0.0:
            raise ValueError("time_limit_s and decision_hz must be > 0")
        if not math.isfinite(start_world_s):
            raise ValueError(f"start_world_s must be finite, got {start_world_s}")
        self.world, self.pipeline, self.control = world, pipeline, control
        self.time_limit_s, self.period_s = time_limit_s, 1.0 / decision_hz
        self.stop_window_s, self.stop_progress_m = stop_window_s, stop_progress_m
        self.caa_params, self.observe = caa_params, observe
        self.rng = np.random.default_rng(seed)
        self.link_offset_s = link_offset_s
        # Frames render when first read: takeoff frames, frames superseded while a command
        # is in flight and frames of a VLM session's hover are never read (the same pixels
        # for those that are: sitl_bridge.sim.DeferredFrame).
        self.sim = SimCore(world, replace(sim_config or SimConfig(),
                                          render_on_demand=self.render_on_demand))  # fmt: skip
        take_off(self.sim, altitude_m)
        # Hover until the world's clock reads ``start_world_s``: the world's moving
        # obstacles walk from world time 0, so a twin of a flight that started later
        # (the real-time stack's first OFFBOARD) meets them where that flight did.
        while self.sim.t_s < start_world_s - 1e-9 and not self.sim.done:
            self.sim.step()
        self.t0 = self.sim.t_s
        self.state = caa.ControlState()
        self.caa_mode, self.caa_state = check_mode(caa_mode), CaaState()
        self.branches: dict[str, int] = {}
        self.min_clearance_m = math.inf
        self.tracker = StateTracker()
        self.qon = QonMeter()
        self.progress: deque[tuple[float, float]] = deque([(0.0, 0.0)])
        self.truth = self.sim.last_truth
        self.depth_by_near: dict[str, list[int]] = {}
        self.frame: Frame | DeferredFrame | None = None  # the newest capture
        self.max_lat, self.decisions, self.off_road_steps = 0.0, 0, 0
        self.e2e: list[float] = []
        self.actions: dict[str, int] = {}
        self.edge, self.fallbacks = 0, 0
        self._last_decision_t = -math.inf
        self.vlm, self.in_session = vlm, False
        self._branch = branch
        self.rescue_checks: list[tuple[float, float]] = []  # (session end t, distance then)
        self.rescued = 0
        self._wait_for_frame(0.0)
        self._read_bandwidth()

    # -- clock ----------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Flight time, s (0 when the takeoff ended)."""
        return self.sim.t_s - self.t0

    @property
    def done(self) -> bool:
        return self.sim.done

    def _step(self) -> bool:
        """One physics tick and the end checks; True if a frame was captured."""
        result = self.sim.step()
        self.truth = result.truth
        if result.frame is not None:
            self.frame = result.frame
        self.max_lat = max(self.max_lat, abs(self.truth.lateral_offset_m))
        self.min_clearance_m = min(self.min_clearance_m, self.truth.nearest_obstacle_m)
        self.off_road_steps += abs(self.truth.lateral_offset_m) > self.sim.road.half_width_m
        t = self.t
        self.progress.append((t, self.truth.distance_m))
        while self.progress[0][0] < t - self.stop_window_s:
            self.progress.popleft()
        if t >= self.time_limit_s - 1e-9:
            self.sim.end_episode(END_TIME_LIMIT)
        elif (
            not self.in_session
            and t >= self.stop_window_s
            and self.truth.distance_m - self.progress[0][1] < self.stop_progress_m
        ):
            self.sim.end_episode(END_STOPPED)  # fmt: skip
        while (
            not self.in_session
            and self.rescue_checks
            and (
                self.truth.distance_m - self.rescue_checks[0][1] >= RESCUE_GAIN_M
                or t - self.rescue_checks[0][0] > RESCUE_WINDOW_S
            )
        ):
            gained = self.truth.distance_m - self.rescue_checks.pop(0)[1]
            self.rescued += gained >= RESCUE_GAIN_M
        return result.frame is not None

    def _wait_for_frame(self, not_before_s: float) -> None:
        """Step until a frame captured at or after ``not_before_s`` (flight time) that is
        at least one decision period after the last decision."""
        while not self.sim.done:
            f = self.frame
            if f is not None:
                tc = f.t_capture_s - self.t0
                if tc >= not_before_s - 1e-9 and tc - self._last_decision_t >= self.period_s - 1e-6:
                    return
            self._step()

    def _read_bandwidth(self) -> None:
        link = getattr(getattr(self.pipeline, "latency", None), "link", None)
        w = IDEAL_LINK_MBIT_S if link is None else link.bandwidth_mbit_s(self.link_time(self.t))
        self.tracker.observe_bandwidth(w)

    def link_time(self, t_flight_s: float) -> float:
        return t_flight_s + self.link_offset_s

    # -- decisions ------------------------------------------------------------------------
    def features(self) -> np.ndarray:
        """The scheduler's state now, normalised: the paper's ⟨θ, p, ap, w⟩, then novelty,
        the last depth reply's window risk and age, the speed command (navcore.scheduler)."""
        return self.tracker.features(self.t)

    def decide(self, action: Action | None) -> DecisionInfo | None:
        """Fly one decision on the current frame with ``action``; returns None when the
        flight is over. Advances the sim to the next decision's frame."""
        if self.sim.done or self.frame is None:
            return None
        frame = self.frame
        tc = frame.t_capture_s - self.t0
        self._last_decision_t = tc
        if self.observe is not None:
            self.observe(self.truth)
        out: Outcome = self.pipeline.run(to_camera_frame(frame), action or Action(),
                                         self.link_time(tc), self.rng)  # fmt: skip
        # Fly the previous command until the result is here.
        t_flown = tc + out.e2e_s
        while not self.sim.done and self.t < t_flown - 1e-9:
            self._step()
        if self.sim.done:
            return None
        d = out.decision
        trigger = self.vlm.observe(self.t, d, self.truth.position_ned) if self.vlm else None
        if trigger is not None:
            self._branch_point()
            self._vlm_session(trigger)
            if self.sim.done:
                return None
            after = self.decide_after_session(trigger)
            # The session's row carries the decision that fired it (not flown: the session
            # took over), so a log shows what the trigger read.
            ahead = None if d.occupancy is None else risk_ahead(d.occupancy)
            return None if after is None else replace(
                after, t_capture_s=tc, e2e_s=out.e2e_s, s=d.s, p=d.p,
                depth_used=d.occupancy is not None, risk_ahead=ahead)  # fmt: skip
        step = caa_adjust(self.caa_mode, replace(self.caa_state, control=self.state), d.s, d.p,
                          d.occupancy, tc, self.control, self.caa_params)  # fmt: skip
        self.caa_state, self.state = step.state, step.state.control
        self.branches[step.branch] = self.branches.get(step.branch, 0) + 1
        cmd = caa.velocity_command(self.state, self.control)
        self.sim.vehicle.set_velocity_body(cmd.forward_m_s, 0.0, 0.0, cmd.yaw_rate_rad_s)
        clearance = column_clearance(self.frame.depth_m, self.qon.params)  # type: ignore[union-attr]
        x = self.qon.add_clearance(clearance, d.s)
        s_cmd = self.state.theta_rad / (math.pi / 2.0)
        x_cmd = float(clearance[direction_column(s_cmd, len(clearance))])
        near = near_class(self.truth)
        counts = self.depth_by_near.setdefault(near, [0, 0])
        counts[0] += d.occupancy is not None
        counts[1] += 1
        self.tracker.update(self.state.theta_rad, d.p, cmd.forward_m_s)
        if out.novelty is not None:
            self.tracker.observe_novelty(out.novelty)
        if d.occupancy is not None:
            params = self.caa_params or caa.CaaParams()
            self.tracker.observe_depth(caa.window_risk(d.s, d.occupancy, params), self.t)
        self.decisions += 1
        self.e2e.append(out.e2e_s)
        label = out.action.label if out.reason is None else f"{out.action.label}>fallback"
        self.actions[label] = self.actions.get(label, 0) + 1
        self.edge += out.where == "edge"
        self.fallbacks += out.reason is not None
        w = self.tracker.w_mbit_s
        sent = out.action.quality if out.action.where == "edge" else 0
        risk = None if d.occupancy is None else risk_ahead(d.occupancy)
        info = DecisionInfo(tc, self.t, out.e2e_s, out.where, out.action.label, out.reason,
                            d.s, d.p, x, x >= self.qon.eps_m, w, d.occupancy is not None,
                            sent, step.branch, risk, forward_m_s=cmd.forward_m_s,
                            command_depth_m=x_cmd, near=near)  # fmt: skip
        self._wait_for_frame(self.t)
        self._read_bandwidth()
        return info

    def _vlm_session(self, trigger) -> None:
        from codrone.sim.vlm import SimExecutor, session_depth

        assert self.vlm is not None
        executor = SimExecutor(self.sim, self.t0, self._step, lambda: self.frame, self.vlm.params,
                               session_depth(self.pipeline), self.caa_mode)  # fmt: skip
        self.in_session = True
        try:
            self.vlm.session(trigger, executor)
        finally:
            self.in_session = False
        self.rescue_checks.append((self.t, self.truth.distance_m))
        # Navigation resumes from rest, with nothing in flight.
        self.state, self.caa_state = caa.ControlState(), CaaState()
        self.sim.vehicle.set_velocity_body(0.0, 0.0, 0.0, 0.0)

    def _branch_point(self) -> None:
        branch, self._branch = self._branch, None
        if branch is not None:
            branch(self)

    def decide_after_session(self, trigger: str | None = None) -> DecisionInfo | None:
        """After a VLM session: wait for a fresh frame; the next decision is the caller's.
        The row says the session ran (``t_flown_s``: when it ended), and which ``trigger``
        started it."""
        self._wait_for_frame(self.t)
        self._read_bandwidth()
        return DecisionInfo(self.t, self.t, 0.0, "vlm", "vlm-session", None, 0.0, 0.0,
                            math.inf, True, self.tracker.w_mbit_s, vlm_trigger=trigger)  # fmt: skip

    def record(self, policy: str, scheduler: str = "", trace: str = "") -> FlightRecord:
        self._branch_point()
        e2e_ms = np.array(self.e2e) * 1e3 if self.e2e else np.zeros(1)
        n = max(self.decisions, 1)
        sim = self.sim
        vs = self.vlm.stats if self.vlm is not None else None
        end_obstacle = None
        if sim.end_reason == "collision" and sim.hit_obstacle is not None:
            end_obstacle = self.world.obstacles[sim.hit_obstacle]
        elif sim.end_reason == END_STOPPED:
            end_obstacle = obstacle_ahead(sim)
        end_kind = end_obstacle.kind if end_obstacle is not None else ""
        if sim.end_reason == "collision" and end_obstacle is None:
            end_kind = "cliff"
        return FlightRecord(
            seed=self.world.seed,
            difficulty=self.world.difficulty,
            policy=policy,
            v_max_m_s=self.control.v_max_m_s,
            distance_m=float(self.truth.distance_m),
            end_reason=str(self.sim.end_reason),
            duration_s=float(self.t),
            decisions=self.decisions,
            decision_latency_ms=float(e2e_ms.mean()),
            max_abs_lateral_m=float(self.max_lat),
            qon=self.qon.value,
            scheduler=scheduler,
            trace=trace,
            e2e_ms={"mean": float(e2e_ms.mean()), "min": float(e2e_ms.min()),
                    "max": float(e2e_ms.max()), "p90": float(np.percentile(e2e_ms, 90))},
            actions={k: v / n for k, v in sorted(self.actions.items())},
            edge_share=self.edge / n,
            fallbacks=self.fallbacks,
            end_obstacle_kind=end_kind,
            end_obstacle_novel=bool(end_obstacle is not None and end_obstacle.novel),
            end_obstacle_moving=bool(end_obstacle is not None and end_obstacle.moving),
            off_road_s=self.off_road_steps * sim.dt_s,
            vlm=self.vlm.mode if self.vlm is not None else "off",
            vlm_sessions=vs.sessions if vs else 0,
            vlm_calls=vs.proposed if vs else 0,
            vlm_rejected=vs.rejected if vs else 0,
            vlm_session_s=vs.session_s if vs else 0.0,
            vlm_rescued=self.rescued,
            vlm_obstacle_stops=vs.obstacle_stops if vs else 0,
            vlm_prompt_tokens=vs.prompt_tokens if vs else 0,
            vlm_completion_tokens=vs.completion_tokens if vs else 0,
            vlm_triggers=dict(vs.triggers) if vs else {},
            vlm_outcomes=dict(vs.outcomes) if vs else {},
            caa=self.caa_mode,
            caa_branches=dict(sorted(self.branches.items())),
            min_clearance_m=float(self.min_clearance_m),
            depth_by_near={k: list(v) for k, v in sorted(self.depth_by_near.items())},
        )  # fmt: skip

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> SimFlight:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def fly(
    world: WorldSpec,
    policy,
    control: caa.ControlParams,
    time_limit_s: float = 300.0,
    decision_hz: float = 10.0,
    decision_latency_s: float = 0.0,
    altitude_m: float = 2.0,
    sim_config: SimConfig | None = None,
    stop_window_s: float = 30.0,
    stop_progress_m: float = 1.0,
    caa_params: caa.CaaParams | None = None,
    vlm: SimVlm | str | None = None,
    caa_mode: str = "paper",
    timeline: list[DecisionInfo] | None = None,
    start_world_s: float = 0.0,
) -> FlightRecord:
    """Fly a plain ``policy`` (onboard, a fixed ``decision_latency_s``, 0 by default)
    through ``world`` for up to ``time_limit_s`` sim seconds. A policy with an
    ``observe(truth)`` method (the privileged expert) gets the ground truth first.
    ``vlm`` (:class:`codrone.sim.vlm.SimVlm`, or its mode by name: ``"standin"``, or
    ``"hover"`` / ``"none"`` for the paper's ablation; ``"off"`` or None for no module)
    watches every flown decision and, on a trigger, runs a session in simulated time.
    ``timeline`` collects every decision when given; ``start_world_s``: the world time
    the flight starts at (a hover after the take-off until then; see SimFlight)."""
    if decision_latency_s < 0.0:
        raise ValueError("decision_latency_s must be >= 0")
    if isinstance(vlm, str):
        from codrone.sim.vlm import sim_vlm_named

        owned = sim_vlm_named(vlm, world)
        try:
            return fly(world, policy, control, time_limit_s, decision_hz, decision_latency_s,
                       altitude_m, sim_config, stop_window_s, stop_progress_m, caa_params,
                       owned, caa_mode, timeline, start_world_s)  # fmt: skip
        finally:
            if owned is not None:
                owned.close()
    pipeline = PolicyPipeline(policy, decision_latency_s)
    with SimFlight(world, pipeline, control, time_limit_s, decision_hz, altitude_m, sim_config,
                   stop_window_s, stop_progress_m, caa_params,
                   observe=getattr(policy, "observe", None), vlm=vlm,
                   caa_mode=caa_mode, start_world_s=start_world_s) as flight:  # fmt: skip
        while (info := flight.decide(None)) is not None:
            if timeline is not None:
                timeline.append(info)
        rec = flight.record(policy.name)
    return rec


def fly_scheduled(
    world: WorldSpec,
    scheduler: Scheduler,
    pipeline: Pipeline,
    control: caa.ControlParams,
    time_limit_s: float = 300.0,
    seed: int = 0,
    trace: str = "",
    timeline: list[DecisionInfo] | None = None,
    **kwargs,
) -> FlightRecord:
    """Fly with ``scheduler`` choosing each decision's action; ``timeline`` collects every
    decision when given."""
    with SimFlight(world, pipeline, control, time_limit_s, seed=seed, **kwargs) as flight:
        while not flight.done:
            info = flight.decide(scheduler.choose(flight.features(), flight.rng))
            if info is None:
                break
            if timeline is not None:
                timeline.append(info)
        policy = "navnet" if pipeline.nav_colour == "gray" else "navnet-rgb"
        return flight.record(policy, scheduler.name, trace)


def aggregate(records: list[FlightRecord]) -> dict:
    """Mean / min / max distance (m), QoN, e2e latency (ms) and end reasons over
    ``records``."""
    if not records:
        return {"flights": 0}
    d = [r.distance_m for r in records]
    q = [r.qon for r in records if math.isfinite(r.qon)]
    reasons: dict[str, int] = {}
    for r in records:
        reasons[r.end_reason] = reasons.get(r.end_reason, 0) + 1
    e2e = [r.e2e_ms for r in records if r.e2e_ms]
    out = {
        "flights": len(records),
        "distance_m": {"mean": sum(d) / len(d), "min": min(d), "max": max(d)},
        "end_reasons": dict(sorted(reasons.items())),
        "collisions": reasons.get("collision", 0),
        "no_collision_share": sum(r.end_reason != "collision" for r in records) / len(records),
        "mean_duration_s": sum(r.duration_s for r in records) / len(records),
        "qon": {"mean": sum(q) / len(q), "min": min(q), "max": max(q)} if q else None,
        "collisions_by_kind": _count_kinds(records, "collision"),
        "stops_by_kind": _count_kinds(records, END_STOPPED),
        "novel_ends": sum(r.end_obstacle_novel for r in records),
        "moving_ends": sum(r.end_obstacle_moving for r in records),
        "moving_collisions": sum(r.end_reason == "collision" and r.end_obstacle_moving
                                 for r in records),
        "min_clearance_m": min(r.min_clearance_m for r in records),
        "caa_branches": _sum_counts(r.caa_branches for r in records),
        "mean_off_road_s": sum(r.off_road_s for r in records) / len(records),
        "time_limit_share": sum(r.end_reason == END_TIME_LIMIT for r in records) / len(records),
        "vlm": _vlm_aggregate(records),
    }
    if e2e:
        out["e2e_ms"] = {"mean": float(np.mean([e["mean"] for e in e2e])),
                         "min": float(min(e["min"] for e in e2e)),
                         "max": float(max(e["max"] for e in e2e))}  # fmt: skip
        shares: dict[str, float] = {}
        for r in records:
            for k, v in r.actions.items():
                shares[k] = shares.get(k, 0.0) + v / len(records)
        out["actions"] = dict(sorted(shares.items()))
        out["edge_share"] = float(np.mean([r.edge_share for r in records]))
    return out


def _sum_counts(counts) -> dict[str, int]:
    total: dict[str, int] = {}
    for c in counts:
        for k, n in c.items():
            total[k] = total.get(k, 0) + n
    return dict(sorted(total.items()))


def _count_kinds(records: list[FlightRecord], reason: str) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in records:
        if r.end_reason == reason:
            kind = r.end_obstacle_kind or "none"
            counts[kind] = counts.get(kind, 0) + 1
    return dict(sorted(counts.items()))


def _vlm_aggregate(records: list[FlightRecord]) -> dict | None:
    """Sessions per km flown, calls per session, seconds in sessions (total), rescued
    sessions, tokens per call and per km (the stand-in's estimates)."""
    if all(r.vlm == "off" for r in records):
        return None
    km = sum(r.distance_m for r in records) / 1000.0
    sessions = sum(r.vlm_sessions for r in records)
    calls = sum(r.vlm_calls for r in records)
    tokens = sum(r.vlm_prompt_tokens + r.vlm_completion_tokens for r in records)
    outcomes: dict[str, int] = {}
    for r in records:
        for k, n in r.vlm_outcomes.items():
            outcomes[k] = outcomes.get(k, 0) + n
    return {
        "sessions": sessions,
        "sessions_per_km": sessions / km if km else 0.0,
        "calls_per_session": calls / sessions if sessions else 0.0,
        "session_s": sum(r.vlm_session_s for r in records),
        "rescued": sum(r.vlm_rescued for r in records),
        "obstacle_stops": sum(r.vlm_obstacle_stops for r in records),
        "rejected_calls": sum(r.vlm_rejected for r in records),
        "tokens_per_call": tokens / calls if calls else 0.0,
        "tokens_per_km": tokens / km if km else 0.0,
        "outcomes": dict(sorted(outcomes.items())),
    }

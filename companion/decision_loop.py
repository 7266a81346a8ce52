"""The decision loop: newest frame → policy [‖ edge] → CAA → setpoint streamer.

Runs at ``decision_hz``. The policy runs in its own worker thread, so the event loop (and
with it the setpoint stream) keeps going while the network computes. The loop waits for
each call before the next tick: a slow policy lowers the decision rate instead of building
a backlog, and a hung one stops the decisions (the staleness guard takes over) and the
watchdog pets (systemd restarts the service).

Offloading (``offload`` given): the rule (a fixed one or a scheduler) picks the action
from ⟨θ, p, ap, w⟩; when it picks the edge, the frame goes to the edge while the onboard
policy computes, so the onboard result is always there as the fallback. The edge's reply
is flown when it comes, however long after the decision period, as long as it is the
newest: one inference is in flight at a time, and the next one starts on the first frame
captured after this one was flown (the paper's pipeline; ``docs/scheduler.md``). The
deadline (``deadline_s``, default 0.25 s, under the staleness guard's 0.3 s) is only a
safety bound: past it, or on a connection error or bad reply, the loop flies the onboard
result, logs why and counts the reason. Until a decision is flown the drone flies the
previous one. The setpoint streamer is another task: nothing here can stall it.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from companion.camera import CameraSource
from companion.decision_log import DecisionLog, DecisionRecord
from companion.offload import EdgeClient, FlownDecision, OffloadError, Rule
from companion.setpoints import SetpointStreamer
from navcore.caa import CaaParams, ControlParams, ControlState, velocity_command, window_risk
from navcore.decision import NavDecision, Policy
from navcore.motion_stop import grid_pose
from navcore.pose import Pose, is_finite
from navcore.steer import CaaState, Grid, Mode, adjust, remember
from runtime_kit.notify import ServiceNotifier

log = logging.getLogger(__name__)

# The edge's safety bound when none is set: the drone flies the previous command while it
# waits, so the bound stays under the setpoint staleness guard's 0.3 s.
DEFAULT_EDGE_BOUND_S = 0.25


@dataclass
class LoopStats:
    decisions: int = 0
    stale_frames: int = 0
    policy_errors: int = 0
    edge_decisions: int = 0


class PoseSource(Protocol):
    def pose(self) -> Pose | None: ...  # newest telemetry, None when unknown


class DecisionLoop:
    def __init__(
        self,
        camera: CameraSource,
        policy: Policy,
        streamer: SetpointStreamer,
        control: ControlParams,
        decision_hz: float,
        frame_max_age_s: float,
        decision_log: DecisionLog,
        notifier: ServiceNotifier,
        offload: tuple[Rule, EdgeClient] | None = None,
        deadline_s: float = 0.0,
        caa_params: CaaParams | None = None,
        caa_mode: Mode = "paper",
        poses: PoseSource | None = None,
    ) -> None:
        """``offload``: the rule and the edge client (None: onboard only); ``deadline_s``:
        the safety bound per edge request, 0 = :data:`DEFAULT_EDGE_BOUND_S`; ``caa_mode``:
        the paper's CAA or ours (:func:`navcore.steer.adjust`); ``poses``: telemetry, to
        remember each grid with the pose it was seen from (without it no grids are kept
        for the executor's closing check)."""
        self.camera, self.policy, self.streamer = camera, policy, streamer
        self.offload = offload
        self.deadline_s = deadline_s or DEFAULT_EDGE_BOUND_S
        self.caa_params = caa_params or CaaParams()
        self.caa_mode = caa_mode
        self.poses = poses
        self.control = control
        self.period_s = 1.0 / decision_hz
        self.frame_max_age_s = frame_max_age_s
        self.decision_log = decision_log
        self.notifier = notifier
        notifier.expect_beats("decisions", max_gap_s=1.0 + 2.0 / decision_hz)
        self.navigating = False  # when False, decisions are computed but not flown
        self.paused = False  # a VLM session holds the stream: decisions are not flown
        # Called with each flown decision (the VLM module's invocation strategy listens).
        self.on_flown: Callable[[NavDecision], None] | None = None
        # companion.recording.CompanionRecorder (--record): gets each decision the log gets.
        self.recorder: Any = None
        self.stats = LoopStats()
        self._state = ControlState()
        self._caa = CaaState()  # the rest of CAA's memory (steer: the gap, the grids)
        self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="policy")
        self._last_seq: int | None = None
        self._last_p: float | None = None
        self._flown_at = -math.inf  # wall time the last decision was submitted
        self._unlogged: set[asyncio.Future[float]] = set()  # decisions not yet in the log
        # The newest occupancy grid received (from the edge), its frame's age when it came
        # (wall clock, the only clock the frame has) and the monotonic time it came: it
        # ages on the monotonic clock from then, so a wall-clock step back never makes an
        # old grid fresh. The VLM executor's obstacle stop reads it, also while paused.
        self._occupancy: tuple[np.ndarray, float, float] | None = None
        self.monotonic: Callable[[], float] = time.monotonic
        # The last grids with their capture times and the pose each was seen from, also
        # while paused: the executor's closing check (steer) reads them.
        self._grids: tuple[Grid, ...] = ()

    def start_navigation(self) -> None:
        self._state = ControlState()  # the filter starts from rest, like the drone
        self._caa = CaaState()
        if self.offload is not None:  # a shaped link's trace starts with the flight
            self.offload[1].restart_link_clock()
        self.navigating = True

    def resume_after_session(self) -> None:
        """A VLM session is over: fly decisions again, the filter from rest."""
        self._state = ControlState()
        self._caa = CaaState()
        self.paused = False

    def stop_navigation(self) -> None:
        self.navigating = False
        self.streamer.hold_off()

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        next_at = time.monotonic()
        try:
            while True:
                await self._tick(loop)
                self.notifier.beat("decisions")  # only reached when the tick completed
                next_at += self.period_s
                delay = next_at - time.monotonic()
                if delay < -self.period_s:  # fell behind: re-anchor instead of bursting
                    next_at = time.monotonic()
                await asyncio.sleep(max(0.0, delay))
        finally:
            self._executor.shutdown(wait=False, cancel_futures=True)

    async def _tick(self, loop: asyncio.AbstractEventLoop) -> None:
        frame = self.camera.latest()
        if frame is None or frame.seq == self._last_seq:
            return
        if time.time() - frame.t_capture_s > self.frame_max_age_s:  # wall-clock stamps
            self.stats.stale_frames += 1
            return
        if frame.t_capture_s < self._flown_at:  # captured while the last one was in flight
            return
        self._last_seq = frame.seq
        onboard = loop.run_in_executor(self._executor, self.policy.decide, frame)
        edge_task, action, bandwidth = self._start_offload(frame)
        decision: NavDecision | None = None
        try:
            decision = await onboard
        except Exception as exc:
            self.stats.policy_errors += 1
            log.warning("policy %s failed on frame %d: %s", self.policy.name, frame.seq, exc)
        source, reason = "onboard", None
        if edge_task is not None:
            edge_decision, reason = await self._finish_offload(edge_task, frame)
            if edge_decision is not None:
                decision, source = edge_decision, "edge"
        if decision is not None and decision.occupancy is not None:
            age_s = max(0.0, time.time() - frame.t_capture_s)  # a clock step: never < 0
            self._occupancy = (decision.occupancy, age_s, self.monotonic())
            self._remember_grid(decision.occupancy, frame.t_capture_s)
        if decision is None or not self.navigating or self.paused:
            return
        try:
            step = adjust(self.caa_mode, replace(self._caa, control=self._state), decision.s,
                          decision.p, decision.occupancy, frame.t_capture_s, self.control,
                          self.caa_params)  # fmt: skip
        except ValueError as exc:
            self.stats.policy_errors += 1
            log.warning("policy %s gave an unusable decision: %s", self.policy.name, exc)
            return
        self._caa, self._state = step.state, step.state.control
        command = velocity_command(self._state, self.control)
        sent = self.streamer.submit(command)
        self._flown_at, self._last_p = time.time(), decision.p
        if self.on_flown is not None:
            self.on_flown(decision)
        if self.offload is not None:
            self._observe_flown(decision, command.forward_m_s)
        self.stats.decisions += 1
        self.stats.edge_decisions += source == "edge"
        extra = {"source": source, "offload_reason": reason, "window_risk": step.risk,
                 "caa_branch": step.branch,
                 "action": action, "bandwidth_mbit_s": bandwidth}  # fmt: skip
        # Written when the stream settles the future: sent (with its latency), superseded,
        # not flown or stopped (without). The streamer settles every future it hands out,
        # also at shutdown, so every decision reaches the log before the log is closed.
        self._unlogged.add(sent)
        sent.add_done_callback(lambda fut: self._log_decision(frame, decision, command, fut, extra))

    def _observe_flown(self, decision: NavDecision, speed_m_s: float) -> None:
        """The rule's extended state: the speed command, the depth reply's window risk and
        the onboard pass's novelty score (a policy that computes one: NoveltyScoring)."""
        occ = decision.occupancy
        risk = None if occ is None else window_risk(decision.s, occ, self.caa_params)
        novelty = getattr(self.policy, "last_novelty", None)
        self.offload[0].observe(FlownDecision(speed_m_s, self.monotonic(), risk,  # type: ignore[index]
                                              novelty))  # fmt: skip

    def _remember_grid(self, occupancy: np.ndarray, t_capture_s: float) -> None:
        # The pose when the reply came, not at capture: frames carry no pose, and the
        # drone moves a latency's worth (≈ 0.1 m at 1 m/s) in between.
        pose = self.poses.pose() if self.poses is not None else None
        if pose is None or not is_finite(pose):
            self._grids = ()  # a grid with no pose cannot be laid over the next
            return
        heading, position = grid_pose(pose)
        try:
            self._grids = remember(self._grids, occupancy, t_capture_s, heading,
                                   position_m=position)  # fmt: skip
        except ValueError as exc:  # a non-finite grid: the check then has none
            log.warning("occupancy grid not kept for the closing check: %s", exc)
            self._grids = ()

    def latest_occupancy(self) -> tuple[np.ndarray, float] | None:
        """The newest occupancy grid received and its age (s, from its frame's capture),
        or None: what the VLM executor's obstacle stop checks primitives with."""
        if self._occupancy is None:
            return None
        occupancy, age_s, received_at = self._occupancy
        return occupancy, age_s + max(0.0, self.monotonic() - received_at)

    def latest_grids(self) -> tuple[tuple[Grid, ...], float] | None:
        """The last occupancy grids (capture times on the wall clock, each with the
        vehicle's pose, :func:`navcore.motion_stop.grid_pose`) and the wall time now, or
        None: the executor's closing check (steer CAA) reads them."""
        return (self._grids, time.time()) if self._grids else None

    async def flush_log(self) -> None:
        """Settle every decision still waiting for its first send (cancelled: not sent)
        and let their records be written. Call before closing the decision log."""
        for fut in list(self._unlogged):
            fut.cancel()
        # A future's done-callbacks are scheduled with call_soon: one pass of the loop
        # runs them all.
        await asyncio.sleep(0)
        if self._unlogged:
            log.error("%d decision records could not be written", len(self._unlogged))

    def _start_offload(self, frame) -> tuple[asyncio.Task | None, str | None, float | None]:
        """(the edge call or None, the action's label, the bandwidth reading)."""
        # Parked on the ground nothing is flown: spend no link or edge time on it.
        if self.offload is None or not self.navigating:
            return None, None, None
        rule, client = self.offload
        bandwidth = client.bandwidth_reading()
        action = rule.choose(self._state.theta_rad, self._last_p, bandwidth, self.monotonic())
        if action.where != "edge":
            return None, action.label, bandwidth
        task = asyncio.create_task(client.navigate(frame, action, self.deadline_s, self._state))
        return task, action.label, bandwidth

    async def _finish_offload(
        self, task: asyncio.Task, frame
    ) -> tuple[NavDecision | None, str | None]:
        """The edge's decision, or (None, why not). Bounded: the client's own deadline,
        plus a guard in case the task outlives it."""
        client = self.offload[1]  # type: ignore[index]
        try:
            async with asyncio.timeout(self.deadline_s + 0.05):
                reply = await task
        except OffloadError as exc:
            reason = exc.reason
        except TimeoutError:
            reason = "timeout"
        except Exception as exc:  # a client bug must not stop the loop
            log.exception("edge call failed on frame %d", frame.seq)
            reason = type(exc).__name__
        else:
            return NavDecision(reply.s, reply.p, occupancy=reply.occupancy), None
        client.stats.fallback(reason)
        log.info("frame %d: edge unusable (%s): flying the onboard result", frame.seq, reason)
        return None, reason

    def _log_decision(
        self, frame, decision, command, sent: asyncio.Future[float], extra: dict
    ) -> None:
        self._unlogged.discard(sent)
        latency_ms = None  # superseded or never sent: nothing to measure
        if not sent.cancelled() and sent.exception() is None:
            latency_ms = (sent.result() - frame.t_capture_s) * 1000.0
        self.decision_log.write(
            DecisionRecord(
                t_s=time.time(),
                frame_seq=frame.seq,
                frame_t_s=frame.t_capture_s,
                s=decision.s,
                p=decision.p,
                forward_m_s=command.forward_m_s,
                yaw_rate_deg_s=math.degrees(command.yaw_rate_rad_s),
                latency_ms=latency_ms,
                policy=self.policy.name,
                **extra,
            )
        )
        if self.recorder is not None:  # queues and returns: never blocks the loop
            self.recorder.decision(frame, decision, command, latency_ms, extra)

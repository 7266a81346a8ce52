"""The decision loop: newest frame → policy → low-pass filter → setpoint streamer.

Runs at ``decision_hz``. The policy runs in its own worker thread, so the event loop (and
with it the setpoint stream) keeps going while the network computes. The loop waits for
each call before the next tick: a slow policy lowers the decision rate instead of building
a backlog, and a hung one stops the decisions (the staleness guard takes over) and the
watchdog pets (systemd restarts the service).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
import time
from dataclasses import dataclass

from companion.caa import ControlParams, ControlState, low_pass, velocity_command
from companion.camera import CameraSource
from companion.decision_log import DecisionLog, DecisionRecord
from companion.policy import NavDecision, Policy
from companion.setpoints import SetpointStreamer
from companion.watchdog import ServiceNotifier

log = logging.getLogger(__name__)


@dataclass
class LoopStats:
    decisions: int = 0
    stale_frames: int = 0
    policy_errors: int = 0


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
    ) -> None:
        self.camera, self.policy, self.streamer = camera, policy, streamer
        self.control = control
        self.period_s = 1.0 / decision_hz
        self.frame_max_age_s = frame_max_age_s
        self.decision_log = decision_log
        self.notifier = notifier
        self.navigating = False  # when False, decisions are computed but not flown
        self.stats = LoopStats()
        self._state = ControlState()
        self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="policy")
        self._last_seq: int | None = None
        self._pending_logs: set[asyncio.Task[None]] = set()

    def start_navigation(self) -> None:
        self._state = ControlState()  # the filter starts from rest, like the drone
        self.navigating = True

    def stop_navigation(self) -> None:
        self.navigating = False
        self.streamer.hold_off()

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        next_at = time.monotonic()
        try:
            while True:
                await self._tick(loop)
                self.notifier.watchdog()  # only reached when the tick completed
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
        if frame.age_s > self.frame_max_age_s:
            self.stats.stale_frames += 1
            return
        self._last_seq = frame.seq
        try:
            decision: NavDecision = await loop.run_in_executor(
                self._executor, self.policy.decide, frame
            )
        except Exception as exc:
            self.stats.policy_errors += 1
            log.warning("policy %s failed on frame %d: %s", self.policy.name, frame.seq, exc)
            return
        if not self.navigating:
            return
        try:
            self._state = low_pass(self._state, decision.s, decision.p, self.control)
        except ValueError as exc:
            self.stats.policy_errors += 1
            log.warning("policy %s gave an unusable decision: %s", self.policy.name, exc)
            return
        command = velocity_command(self._state, self.control)
        sent = self.streamer.submit(command)
        self.stats.decisions += 1
        task = asyncio.create_task(self._log_when_sent(frame, decision, command, sent))
        self._pending_logs.add(task)
        task.add_done_callback(self._pending_logs.discard)

    async def _log_when_sent(self, frame, decision, command, sent: asyncio.Future[float]) -> None:
        try:
            t_sent = await asyncio.wait_for(sent, timeout=1.0)
            latency_ms = (t_sent - frame.t_capture_s) * 1000.0
        except (TimeoutError, asyncio.CancelledError):
            latency_ms = None  # superseded or never sent: nothing to measure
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
            )
        )

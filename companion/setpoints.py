"""The setpoint stream: a velocity setpoint every tick, and only what flight authority says.

MAVSDK re-sends the last setpoint by itself at 20 Hz, forever: if the decision loop hangs,
the autopilot keeps flying the last command and PX4's offboard-loss failsafe never fires.
So each tick (``rate_hz``, ≥ 20 Hz) asks the flight-authority state machine
(:mod:`navcore.authority`) what to send given the age of the newest decision: the
decision's command, zero velocity, or nothing (no autopilot). The staleness guard's zero
velocity therefore applies on the tick the decision becomes stale.

The stream loop never sends a mode command and never waits on one: mode commands belong
to the authority driver (:mod:`companion.flight_authority`), in its own task.

During a VLM session the stream carries a position target instead (``hold_target``): a
local NED position and yaw the executor set, sent every tick as long as authority says
the companion flies. A held target is a standing decision — it does not go stale — and
``release_target`` hands the stream back to the decision loop from zero velocity. Any
change of authority (a hand-over, a lost link, a re-engage) drops the target
(``drop_target``): it belongs to the session that authority just ended.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from navcore.authority import Stream
from navcore.caa import VelocityCommand
from navcore.pose import Pose

log = logging.getLogger(__name__)

ZERO = VelocityCommand(forward_m_s=0.0, yaw_rate_rad_s=0.0)
SEND_TIMES_KEPT = 900  # 30 s at 30 Hz: enough for rate and gap checks, bounded forever


class SetpointSink(Protocol):
    async def set_velocity_body(self, forward_m_s: float, yaw_rate_rad_s: float) -> None: ...
    async def set_position_ned(
        self, north_m: float, east_m: float, down_m: float, yaw_deg: float
    ) -> None: ...


# (decision age s, now s) → what to stream; the authority state machine's ``stream``.
StreamChoice = Callable[[float, float], Stream]


@dataclass
class StreamStats:
    # Monotonic s of the newest sends only: a day of streaming must not grow memory.
    send_times: deque[float] = field(default_factory=lambda: deque(maxlen=SEND_TIMES_KEPT))
    sends: int = 0
    send_errors: int = 0
    zero_sends: int = 0


class SetpointStreamer:
    def __init__(
        self,
        sink: SetpointSink,
        rate_hz: float,
        choose: StreamChoice,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.sink = sink
        self.period_s = 1.0 / rate_hz
        self.choose = choose
        self.clock = clock
        self.stats = StreamStats()
        self.last_sent: VelocityCommand | None = None
        self.streaming = Stream.ZERO  # what the last tick streamed
        self._command = ZERO
        self._decided_at = -1e9  # no decision yet: as stale as can be
        self.target: Pose | None = None  # a VLM session's position target, when held
        self._wake = asyncio.Event()
        self._pending: list[asyncio.Future[float]] = []
        self._failure_logged_at = -1e9
        self._failures_unlogged = 0

    @property
    def decision_age_s(self) -> float:
        if self.target is not None:
            return 0.0  # a held target is a standing decision
        return self.clock() - self._decided_at

    def hold_target(self, target: Pose) -> None:
        """Stream this position target (a VLM session) until released or replaced."""
        self._cancel_pending()
        self.target = target
        self._wake.set()

    def release_target(self) -> None:
        """Back to the decision loop: a fresh zero-velocity decision, so the guard gives
        the loop its usual time before it acts."""
        self.target = None
        self._command = ZERO
        self._decided_at = self.clock()
        self._wake.set()

    def drop_target(self) -> None:
        """Authority ended the session: forget the target and the last decision, so
        nothing the session or the loop decided before is flown again."""
        if self.target is not None:
            log.info("VLM target dropped: flight authority changed")
        self.reset()

    def submit(self, command: VelocityCommand) -> asyncio.Future[float]:
        """Hand over a fresh decision; the future gets the wall time it was first sent, or
        is cancelled if the decision is superseded or never flown."""
        self._cancel_pending()  # superseded before any send carried them
        self._command = command
        self._decided_at = self.clock()
        sent: asyncio.Future[float] = asyncio.get_running_loop().create_future()
        self._pending.append(sent)
        self._wake.set()
        return sent

    def reset(self) -> None:
        """Forget the last decision and any held target (a new flight starts from zero
        velocity, never from an old VLM target)."""
        self.target = None
        self._command = ZERO
        self._decided_at = -1e9
        self._cancel_pending()
        self._wake.set()

    def hold_off(self) -> None:
        """Treat the current decision as stale now (e.g. the app paused navigation)."""
        self._decided_at = -1e9
        self._wake.set()

    def close(self) -> None:
        """Settle every pending future (cancelled): nobody waits on a stream that stopped."""
        self._cancel_pending()

    async def run(self) -> None:
        next_at = self.clock()
        try:
            while True:
                timeout = max(0.0, next_at - self.clock())
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(timeout):
                        await self._wake.wait()
                self._wake.clear()
                await self._tick()
                next_at = max(next_at + self.period_s, self.clock() - self.period_s)
        finally:
            self._cancel_pending()

    async def _tick(self) -> None:
        now = self.clock()
        target = self.target
        choice = self.choose(self.decision_age_s, now)
        self.streaming = choice
        if choice is Stream.NONE:
            self._cancel_pending()
            return
        command = self._command if choice is Stream.DECISIONS else ZERO
        try:
            if target is not None and choice is Stream.DECISIONS:
                await self.sink.set_position_ned(
                    target.north_m, target.east_m, target.down_m, target.yaw_deg
                )
                self.stats.sends += 1
                self.stats.send_times.append(self.clock())
                return
            await self.sink.set_velocity_body(command.forward_m_s, command.yaw_rate_rad_s)
        except Exception as exc:  # a lost send is survivable, the next tick retries
            self.stats.send_errors += 1
            self._log_failure(exc)
            return
        self.stats.sends += 1
        self.stats.zero_sends += choice is Stream.ZERO
        self.stats.send_times.append(self.clock())
        self.last_sent = command
        if choice is Stream.DECISIONS:
            now_wall = time.time()
            for fut in self._pending:
                if not fut.done():
                    fut.set_result(now_wall)
            self._pending.clear()
        else:
            self._cancel_pending()  # zero was flown instead: never sent

    def _log_failure(self, exc: Exception) -> None:
        # At 30 Hz a dead link would fill the journal: one line per 10 s, with a count.
        now = self.clock()
        if now - self._failure_logged_at < 10.0:
            self._failures_unlogged += 1
            return
        extra = f" ({self._failures_unlogged} more not logged)" if self._failures_unlogged else ""
        log.warning("setpoint send failed: %s%s", exc, extra)
        self._failure_logged_at, self._failures_unlogged = now, 0

    def _cancel_pending(self) -> None:
        for fut in self._pending:
            if not fut.done():
                fut.cancel()
        self._pending.clear()

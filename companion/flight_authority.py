"""The flight-authority driver: runs :mod:`navcore.authority` against the real vehicle.

One asyncio task, ``step_hz`` (20 Hz) ticks. Each tick it reads the autopilot's reported
state, advances the state machine and, when the machine asks for a mode command, sends it
from a task of its own so that neither this loop nor the setpoint stream ever waits on
the autopilot's answer. Right before sending, the vehicle is read again and the machine
asked whether the command still stands: a pilot who moved a moment ago is never undone.

It also watches the link: no telemetry for ``link_timeout_s`` (or MAVSDK reporting the
system disconnected while telemetry has paused for a quarter of that) is a loss. The
loss is logged once with the mode, altitude and last
command, reported to systemd, the stream goes quiet (after one zero setpoint that
overwrites MAVSDK's own re-sent copy of the last command). When the autopilot is heard
again the start-up health check runs again before anything else; the machine then waits
for the operator. ``autopilot_wait_s`` (0: forever) bounds how long it waits for a lost
autopilot before the companion ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from typing import Any, Protocol

from companion.setpoints import SetpointStreamer
from navcore.authority import (
    FLOWN,
    Command,
    FlightAuthority,
    State,
    Stream,
    VehicleView,
)
from runtime_kit.notify import ServiceNotifier

log = logging.getLogger(__name__)


class AuthorityLink(Protocol):
    """What the driver needs of the vehicle link (``VehicleLink``, or a test's fake)."""

    telemetry: Any  # .armed, .flight_mode, .in_air, .relative_altitude_m
    connected: bool

    def heartbeat_age_s(self) -> float: ...
    def forget_telemetry(self) -> None: ...
    async def wait_healthy(self, timeout_s: float) -> None: ...
    async def set_velocity_body(self, forward_m_s: float, yaw_rate_rad_s: float) -> None: ...
    async def arm(self) -> None: ...
    async def takeoff(self, altitude_m: float, timeout_s: float) -> None: ...
    async def start_offboard(self) -> None: ...
    async def stop_offboard(self) -> None: ...
    async def land(self) -> None: ...
    async def disarm(self) -> None: ...


class Navigation(Protocol):
    """The decision loop's switch: fly decisions or only compute them."""

    def start_navigation(self) -> None: ...
    def stop_navigation(self) -> None: ...


class AuthorityDriver:
    def __init__(
        self,
        machine: FlightAuthority,
        link: AuthorityLink,
        streamer: SetpointStreamer,
        navigation: Navigation,
        notifier: ServiceNotifier,
        *,
        connection_url: str = "",
        cruise_altitude_m: float = 2.0,
        takeoff_timeout_s: float = 30.0,
        health_timeout_s: float = 20.0,
        link_timeout_s: float = 2.0,
        autopilot_wait_s: float = 0.0,
        autostart: bool = False,
        step_hz: float = 20.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.machine, self.link, self.streamer = machine, link, streamer
        self.navigation, self.notifier = navigation, notifier
        self.connection_url = connection_url
        self.cruise_altitude_m, self.takeoff_timeout_s = cruise_altitude_m, takeoff_timeout_s
        self.health_timeout_s, self.link_timeout_s = health_timeout_s, link_timeout_s
        self.autopilot_wait_s = autopilot_wait_s
        self.period_s = 1.0 / step_hz
        self.clock = clock
        self.autopilot_gone = False  # ended because the autopilot stayed away
        self.commands_sent: list[tuple[float, Command]] = []  # newest 100, for tests and logs
        self._autostart_configured = autostart
        self._autostart = autostart  # a start command is due once the vehicle is known
        self._ready = True  # connected and checked (the app ran the checks at start-up)
        self._lost_at: float | None = None
        self._checks: asyncio.Task[None] | None = None
        self._command_task: asyncio.Task[None] | None = None
        self._command: Command | None = None
        self._side_tasks: set[asyncio.Task[None]] = set()
        self._seen = machine.transition_count
        self._wake = asyncio.Event()
        # Called with the reason when the companion stops flying (a hand-over, a lost
        # link, a stop): the VLM supervisor ends its session there, whatever it awaits.
        self.on_authority_lost: list[Callable[[str], None]] = []

    # -- what the autopilot says --------------------------------------------------------
    def view(self) -> VehicleView:
        t = self.link.telemetry
        mode = getattr(t.flight_mode, "name", None if t.flight_mode is None else str(t.flight_mode))
        known = t.armed is not None and t.landed_state is not None
        return VehicleView(self._ready and known, t.armed, t.in_air if known else None, mode)

    def stream_choice(self, decision_age_s: float, now_s: float) -> Stream:
        """The setpoint stream's choice: the machine's, with the mode reported now, so a
        pilot's switch stops decisions and targets on the next stream tick."""
        return self.machine.stream(decision_age_s, now_s, self.view().mode)

    def _heard(self) -> bool:
        # MAVSDK's "disconnected" comes from HEARTBEAT alone (1 Hz): on a lossy link it
        # flaps while position and attitude still arrive at 10 Hz and more. It counts only
        # together with a pause in all telemetry; silence for link_timeout_s counts alone.
        age = self.link.heartbeat_age_s()
        if age > self.link_timeout_s:
            return False
        return self.link.connected or age <= self.link_timeout_s / 4

    # -- operator events ----------------------------------------------------------------
    def request_start(self) -> bool:
        """A start command (SIGUSR1). Taken now or refused now: never kept for later."""
        accepted, why = self.machine.request_start(self.view(), self.clock())
        (log.info if accepted else log.warning)(
            "start command %s: %s", "accepted" if accepted else "refused", why
        )
        self._after_step()
        self._wake.set()
        return accepted

    def request_stop(self) -> None:
        self.machine.request_stop(self.view(), self.clock())
        self._after_step()
        self._wake.set()

    # -- the loop -----------------------------------------------------------------------
    async def run(self) -> None:
        """Until the machine is done (stopped, landed, or the autopilot stayed away)."""
        try:
            while self.machine.state is not State.DONE:
                self._tick()
                self.notifier.beat("authority")
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(self.period_s):
                        await self._wake.wait()
                self._wake.clear()
            await self._settle_command()
        finally:
            for task in (self._checks, self._command_task, *self._side_tasks):
                if task is not None and not task.done():
                    task.cancel()

    def _tick(self) -> None:
        now = self.clock()
        self._watch_link(now)
        if self._autostart and self._ready and self.machine.state is State.PARKED:
            v = self.view()
            if v.link_up:
                self._autostart = False
                log.info("autostart: sending the start command")
                self.request_start()
        command = self.machine.step(self.view(), now, self.streamer.decision_age_s)
        self._after_step()
        if self._command is not None and self.machine.pending is not self._command:
            self._command_task.cancel()  # type: ignore[union-attr]  # authority moved on
        if command is not None:
            self._launch(command)

    def _watch_link(self, now: float) -> None:
        heard = self._heard()
        if self._ready and not heard:
            self._ready = False
            self._lost_at = now
            self._report_loss()
        elif not self._ready and heard and self._checks is None:
            self._checks = asyncio.create_task(self._recheck(), name="autopilot-checks")
        if (
            not self._ready
            and self.autopilot_wait_s > 0
            and self._lost_at is not None
            and now - self._lost_at > self.autopilot_wait_s
            and not self.autopilot_gone
        ):
            self.autopilot_gone = True
            log.error("no autopilot for %.0f s: the companion ends", self.autopilot_wait_s)
            self.machine.request_stop(self.view(), now)

    def _report_loss(self) -> None:
        t = self.link.telemetry
        mode = getattr(t.flight_mode, "name", t.flight_mode)
        alt = t.relative_altitude_m
        last = self.streamer.last_sent
        last_txt = (
            f"forward {last.forward_m_s:.2f} m/s, yaw {math.degrees(last.yaw_rate_rad_s):.1f} deg/s"
            if last is not None
            else "none"
        )
        log.error(
            "autopilot lost on %s (no telemetry for %.1f s): was %s, %s, altitude %s, "
            "last command %s; setpoints stopped, waiting for it to come back",
            self.connection_url or "the link", self.link.heartbeat_age_s(), mode,
            self.machine.state.value, "unknown" if alt is None else f"{alt:.1f} m", last_txt,
        )  # fmt: skip
        self.notifier.status(f"autopilot lost ({mode}); waiting for it to come back")
        # MAVSDK keeps re-sending the last setpoint by itself: make that copy a zero, so a
        # returning link never carries a stale command. Then the stream is silent.
        self._spawn(self._send_zero_once(), "zero-on-loss")
        self.link.forget_telemetry()

    async def _send_zero_once(self) -> None:
        with contextlib.suppress(Exception):
            await self.link.set_velocity_body(0.0, 0.0)

    async def _recheck(self) -> None:
        """The autopilot is heard again: the start-up health check, then readiness."""
        try:
            log.info("autopilot heard again on %s: checking its health", self.connection_url)
            await self.link.wait_healthy(self.health_timeout_s)
            await self._wait_telemetry(5.0)
        except Exception as exc:  # noqa: BLE001 - any failure: wait and check again
            log.warning("autopilot back but not ready: %s", exc)
        else:
            if self._heard():
                self._ready = True
                self._lost_at = None
                # SITL only: a new flight may start, and the machine takes the start
                # command only if the vehicle is disarmed on the ground.
                self._autostart = self._autostart_configured
                log.info("autopilot back and healthy: %s", self._describe())
        finally:
            self._checks = None
            self._wake.set()

    async def _wait_telemetry(self, timeout_s: float) -> None:
        deadline = self.clock() + timeout_s
        while self.link.telemetry.armed is None or self.link.telemetry.landed_state is None:
            if self.clock() > deadline:
                raise TimeoutError(f"no armed / landed state within {timeout_s:.0f} s")
            await asyncio.sleep(0.05)

    def _describe(self) -> str:
        t = self.link.telemetry
        where = "in the air" if t.in_air else "on the ground"
        mode = getattr(t.flight_mode, "name", t.flight_mode)
        return f"{where}, {'armed' if t.armed else 'disarmed'}, {mode}"

    # -- commands -----------------------------------------------------------------------
    def _launch(self, command: Command) -> None:
        self._command = command
        self._command_task = asyncio.create_task(self._execute(command), name="mode-command")

    async def _execute(self, command: Command) -> None:
        ok, detail = False, ""
        try:
            if not self.machine.confirm(command, self.view(), self.clock()):
                detail = "dropped: the vehicle changed before it was sent"
                log.info("%s %s", command.value, detail)
                return
            self.commands_sent.append((self.clock(), command))
            del self.commands_sent[:-100]
            await self._send(command)
            ok = True
        except asyncio.CancelledError:
            detail = "cancelled"
            raise
        except Exception as exc:  # noqa: BLE001 - reported to the machine, which retries
            detail = str(exc)
            log.warning("%s failed: %s", command.value, exc)
        finally:
            if self._command_task is asyncio.current_task():  # not a newer command's
                self._command = None
            self.machine.command_done(command, ok, self.clock(), detail)
            self._after_step()
            self._wake.set()

    async def _send(self, command: Command) -> None:
        link = self.link
        if command is Command.ARM:
            log.info("arming")
            await link.arm()
        elif command is Command.TAKEOFF:
            log.info("taking off to %.1f m", self.cruise_altitude_m)
            await link.takeoff(self.cruise_altitude_m, timeout_s=self.takeoff_timeout_s)
        elif command is Command.START_OFFBOARD:
            await link.start_offboard()
        elif command is Command.HOLD:
            await link.stop_offboard()
        elif command is Command.LAND:
            log.info("landing")
            await link.land()
        elif command is Command.DISARM:
            await link.disarm()

    async def _settle_command(self) -> None:
        task = self._command_task
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task

    def _spawn(self, coro: Any, name: str) -> None:
        task = asyncio.create_task(coro, name=name)
        self._side_tasks.add(task)
        task.add_done_callback(self._side_tasks.discard)

    # -- what a transition means for the rest of the companion --------------------------
    def _after_step(self) -> None:
        fresh = self.machine.transition_count - self._seen
        self._seen = self.machine.transition_count
        if fresh <= 0:
            return
        for tr in list(self.machine.transitions)[-fresh:]:
            self._on_transition(tr.before, tr.after, tr.why)

    def _on_transition(self, before: State, after: State, why: str) -> None:
        level = logging.WARNING if after is State.HANDED_OVER else logging.INFO
        log.log(level, "authority %s -> %s: %s", before.value, after.value, why)
        if after in FLOWN and before not in FLOWN:
            self.streamer.reset()  # a new flight starts from zero, not an old decision
            self.navigation.start_navigation()
            self.notifier.status("navigating")
        elif before in FLOWN and after not in FLOWN:
            self.streamer.drop_target()  # a VLM target belongs to the session that just ended
            self.navigation.stop_navigation()
        if before in FLOWN and after not in FLOWN:
            for hook in self.on_authority_lost:
                hook(why)
        if after is State.HANDED_OVER:
            self.notifier.status(f"handed over ({why}); waiting for the operator")
        elif after is State.PARKED:
            self.notifier.status("waiting for the operator")
        elif after is State.LANDING:
            self.notifier.status("landing")

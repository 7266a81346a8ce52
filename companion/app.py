"""The companion application: connect, wait for the operator (or autostart), fly, land.

Lifecycle::

    connect (timeout) → health (timeout) → stream zero setpoints, decision loop running
      → READY=1 → the flight-authority driver (companion/flight_authority.py) waits:
          operator arms and switches to OFFBOARD (GCS / RC), or a start command (SIGUSR1,
          or autostart in SITL) while the vehicle is disarmed on the ground
      → navigate: decisions flown through the low-pass filter, guarded against staleness
      → a mode the companion did not ask for: handed over, until the operator re-engages
      → the autopilot goes away: quiet, wait for it, check it again, wait for the operator
      → SIGINT / SIGTERM / flight duration over: land if the companion has the vehicle → 0

Every mode command comes from the driver's state machine (``navcore.authority``). On a real
vehicle the service never arms or takes off by itself: ``autostart`` is off by default
and only the demo and the SITL tests turn it on. Start-up failures raise ``StartupError``
after cleaning up; the command line turns it into one line and exit code 2.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import logging
import math
import signal
import time
from collections.abc import Callable

from companion.camera import CameraError, CameraSource, open_camera
from companion.decision_log import DecisionLog
from companion.decision_loop import DecisionLoop
from companion.flight_authority import AuthorityDriver
from companion.link_shaper import open_link_shaper
from companion.log_limit import RepeatLimiter, limit_repeats
from companion.offload import EdgeClient, OffloadRule, SchedulerRule
from companion.policy import NAVNET_COLOURS, POLICIES, NoveltyScoring, Policy
from companion.setpoints import SetpointStreamer
from companion.settings import CompanionSettings
from companion.vehicle_link import VehicleLink, VehicleLinkError
from companion.vlm_executor import CompanionVlmExecutor, ExecutorParams
from companion.vlm_supervisor import SessionRunner, VlmSupervisor
from navcore.authority import FLOWN, AuthorityLimits, FlightAuthority, State
from navcore.caa import ControlParams
from navcore.invocation import InvocationParams, InvocationStrategy
from navcore.steer import check_mode
from runtime_kit.errors import EXIT_STARTUP_FAILED, StartupError
from runtime_kit.notify import ServiceNotifier
from runtime_kit.tasks import cancel_and_wait, report_death

log = logging.getLogger(__name__)

EXIT_OK, EXIT_LINK_FAILED, EXIT_AUTOPILOT_GONE = 0, EXIT_STARTUP_FAILED, 3
# Loggers whose warnings repeat while something is down: at most one line per 10 s each.
_LIMITED_LOGGERS = (
    "mavsdk", "companion.app", "companion.flight_authority", "companion.setpoints",
    "companion.vehicle_link", "companion.decision_loop", "companion.camera",
    "companion.offload",
)  # fmt: skip


def load_policy(name: str, weights: str = "") -> Policy:
    """The named policy (NavNet from ``weights`` when given, else the shipped file), or a
    StartupError that says what went wrong loading it."""
    factory = POLICIES.get(name)
    if factory is None:
        raise StartupError(f"unknown policy {name!r}; choose from {sorted(POLICIES)}")
    if weights:
        if name not in NAVNET_COLOURS:
            raise StartupError(f"navnet_weights is set ({weights}) but policy {name!r} has none")
        factory = functools.partial(_navnet_from, NAVNET_COLOURS[name], weights)
    try:
        return factory()
    except Exception as exc:  # weights missing or damaged, a bug in the factory, ...
        where = f" (navnet_weights = {weights})" if weights else ""
        raise StartupError(f"policy {name!r} could not be loaded{where}: {exc!r}") from exc


def _navnet_from(colour: str, weights: str) -> Policy:
    from navcore.navnet import NavNetPolicy  # torch: only when NavNet is flown

    return NavNetPolicy(colour, weights)


def open_camera_source(url: str) -> CameraSource:
    try:
        return open_camera(url)
    except CameraError as exc:
        raise StartupError(str(exc)) from exc


class CompanionApp:
    def __init__(
        self,
        settings: CompanionSettings,
        camera: CameraSource | None = None,
        policy: Policy | None = None,
        link: VehicleLink | None = None,
        notifier: ServiceNotifier | None = None,
        vlm: Callable[[CompanionVlmExecutor], SessionRunner] | None = None,
        invocation: InvocationParams | None = None,
    ) -> None:
        """``vlm``: makes the cloud VLM session for the executor (the command line owns
        the cloud module); None flies without it. ``invocation``: its triggers."""
        self.settings = settings
        self.notifier = notifier or ServiceNotifier()
        self.policy = policy or load_policy(settings.policy, settings.navnet_weights)
        self.camera = camera or open_camera_source(settings.camera_url)
        self.link = link or VehicleLink(
            settings.connection_url,
            settings.component_id,
            settings.command_timeout_s,
            on_task_death=self._task_died,
        )
        self.authority = FlightAuthority(
            AuthorityLimits(stale_zero_s=settings.stale_zero_s, stale_hold_s=settings.stale_hold_s)
        )
        # The stream asks the driver (built below): the machine's choice, with the mode
        # telemetry reports at that tick.
        self.streamer = SetpointStreamer(
            self.link, settings.setpoint_hz, lambda age, now: self.driver.stream_choice(age, now)
        )
        control = ControlParams(
            v_max_m_s=settings.v_max_m_s,
            alpha=settings.alpha,
            beta=settings.beta,
            yaw_rate_gain=settings.yaw_rate_gain,
            max_yaw_rate_rad_s=math.radians(settings.max_yaw_rate_deg_s),
        )
        self.edge = self._make_edge_client(settings)
        try:
            self.decision_log = DecisionLog(settings.decision_log or None)
        except OSError as exc:
            raise StartupError(
                f"decision_log {settings.decision_log}: cannot be opened for writing ({exc})"
            ) from exc
        offload = (self._make_rule(settings), self.edge) if self.edge else None
        if offload is not None and getattr(offload[0], "extended", False):
            if hasattr(self.policy, "predict_map"):
                # The extended state's novelty comes from the onboard NavNet pass.
                self.policy = NoveltyScoring(self.policy)
            else:
                log.warning("policy %s has no feature map: the scheduler's novelty input "
                            "reads 0", self.policy.name)  # fmt: skip
        self.loop = DecisionLoop(
            self.camera, self.policy, self.streamer, control, settings.decision_hz,
            settings.frame_max_age_s, self.decision_log, self.notifier,
            offload=offload, deadline_s=settings.edge_deadline_s,
            caa_mode=check_mode(settings.caa), poses=self.link,
        )  # fmt: skip
        self.driver = AuthorityDriver(
            self.authority, self.link, self.streamer, self.loop, self.notifier,
            connection_url=settings.connection_url,
            cruise_altitude_m=settings.cruise_altitude_m,
            takeoff_timeout_s=settings.takeoff_timeout_s,
            health_timeout_s=settings.health_timeout_s,
            link_timeout_s=settings.link_timeout_s,
            autopilot_wait_s=settings.autopilot_wait_s,
            autostart=settings.autostart,
        )  # fmt: skip
        self.vlm: VlmSupervisor | None = None
        if vlm is not None:
            executor = CompanionVlmExecutor(
                self.streamer,
                self.link,
                self.camera,
                allowed=lambda: self.authority.vlm_session,
                depth=self.loop,
                params=ExecutorParams(caa=settings.caa),
            )
            self.vlm = VlmSupervisor(InvocationStrategy(invocation), vlm(executor), executor,
                                     self.loop, self.authority, self.link)  # fmt: skip
            self.loop.on_flown = self.vlm.on_flown
            self.driver.on_authority_lost.append(self.vlm.authority_lost)
        self.stop_requested = asyncio.Event()
        self.log_limiter = RepeatLimiter(window_s=10.0)
        self._tasks: list[asyncio.Task[None]] = []
        self._stop_sent = False

    @staticmethod
    def _make_rule(settings: CompanionSettings) -> OffloadRule | SchedulerRule:
        if not settings.scheduler:
            return OffloadRule(settings.offload, settings.jpeg_quality)
        from navcore.scheduler import make_scheduler

        return SchedulerRule(make_scheduler(settings.scheduler))

    @staticmethod
    def _make_edge_client(settings: CompanionSettings) -> EdgeClient | None:
        if settings.scheduler in ("", "onboard") and settings.offload == "onboard":
            return None
        try:
            shaper = open_link_shaper(settings.link_trace, settings.rtt_ms)
        except ValueError as exc:  # TraceError names the file and the line; a bad seed
            raise StartupError(f"link_trace: {exc}") from exc
        if shaper is not None:
            log.info("link shaped by %s (mean %.2f Mbit/s), RTT %.0f ms",
                     shaper.trace.source, shaper.trace.mean_mbit_s, settings.rtt_ms)  # fmt: skip
        return EdgeClient(settings.edge_url, settings.edge_token, shaper=shaper)

    # -- entry point ------------------------------------------------------------------
    async def run(self) -> int:
        """Fly until stopped. Returns the exit code (0, or 3 when the autopilot stayed away
        longer than ``autopilot_wait_s``); raises StartupError, cleaned up, if it cannot
        start."""
        loop = asyncio.get_running_loop()
        # MAVSDK's blocking calls run in the default executor; keep room for them so a
        # slow arm or land never queues the setpoint sends behind it.
        loop.set_default_executor(concurrent.futures.ThreadPoolExecutor(16, "mavsdk"))
        limit_repeats(_LIMITED_LOGGERS, self.log_limiter)
        self._install_signals(loop)
        try:
            await self.camera.start()
            if self.edge is not None:
                await self.edge.start()
            await self.link.connect(self.settings.connect_timeout_s)
            await self.link.wait_healthy(self.settings.health_timeout_s)
        except (StartupError, VehicleLinkError, CameraError, OSError) as exc:
            await self._close()
            raise StartupError(str(exc)) from exc
        self._tasks = [
            self._background(self.streamer.run(), "setpoints"),
            self._background(self.loop.run(), "decisions"),
            self._background(self.driver.run(), "authority", expected_end=True),
        ]
        self.notifier.expect_beats("authority", max_gap_s=1.0)
        self.notifier.ready(f"connected to {self.settings.connection_url}; waiting for operator")
        try:
            await self._supervise(self._tasks[2])
        finally:
            self.notifier.stopping()
            await self._close()
        return EXIT_AUTOPILOT_GONE if self.driver.autopilot_gone else EXIT_OK

    def request_start(self) -> None:
        """The operator's start command (SIGUSR1): taken now or refused now."""
        self.driver.request_start()

    def _install_signals(self, loop: asyncio.AbstractEventLoop) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self.stop_requested.set)
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(signal.SIGUSR1, self.request_start)

    def _background(self, coro, name: str, expected_end: bool = False) -> asyncio.Task[None]:
        return report_death(asyncio.create_task(coro, name=name), self._task_died, expected_end)

    def _task_died(self, why: str) -> None:
        self.notifier.unhealthy(why)
        self.stop_requested.set()  # land if the companion has the vehicle, then exit

    # -- supervision ------------------------------------------------------------------
    async def _supervise(self, driver_task: asyncio.Task[None]) -> None:
        """Wait for a stop (signal, flight duration) and let the driver land; returns when
        the driver is done."""
        duration = self.settings.flight_duration_s
        flown_since: float | None = None
        while not driver_task.done():
            if self.authority.state in FLOWN and flown_since is None:
                flown_since = time.monotonic()
            if duration and flown_since is not None and time.monotonic() - flown_since >= duration:
                log.info("flight duration of %.0f s reached", duration)
                self.stop_requested.set()
            if self.stop_requested.is_set() and not self._stop_sent:
                self._stop_sent = True
                self.driver.request_stop()
            await asyncio.wait({driver_task}, timeout=0.1)
        if self.authority.state is State.DONE and self.authority.transitions:
            log.info("finished: %s", self.authority.transitions[-1].why)

    async def _close(self) -> None:
        if self.vlm is not None:
            await self.vlm.close()
        await cancel_and_wait(self._tasks)
        self._tasks.clear()
        await self.loop.flush_log()  # every decision flown so far reaches the log
        await self.camera.close()
        if self.edge is not None:
            await self.edge.close()
        await self.link.close()
        self.decision_log.close()

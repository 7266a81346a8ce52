"""The real flight-authority driver and setpoint stream on a simulated clock, against the
stand-in autopilot: a test ticks them by hand, so every interleaving is exact.

``tick`` is one driver step, then the mode-command task's turn, then one stream tick; a
test that acts between the step and the send calls ``step`` and ``settle`` itself.
"""

from __future__ import annotations

import asyncio
from dataclasses import replace

from mavsdk.plugins.telemetry import FlightMode

from companion.app import CompanionApp
from companion.settings import load_settings
from navcore.caa import VelocityCommand
from navcore.decision import NavDecision
from navcore.invocation import InvocationParams
from navcore.pose import Pose
from runtime_kit.notify import ServiceNotifier
from tests.fake_autopilot import FakeAutopilotLink, SwitchableCamera
from tests.sitl_harness import ScriptedPolicy

FLY = VelocityCommand(forward_m_s=1.0, yaw_rate_rad_s=0.1)
# A session starts after 0.3 s without progress; none again for a minute after it ends.
STALL = InvocationParams(stalled_enabled=True, stall_window_s=0.3, cooldown_s=60.0)


class DriverBench:
    """The companion app's own objects, never run: in the air in ``mode``, the simulated
    clock ``t`` (s). ``vlm``: makes the session for the executor (None: no VLM)."""

    def __init__(self, mode: FlightMode = FlightMode.POSCTL, vlm=None) -> None:
        self.t = 100.0
        self.link = FakeAutopilotLink(in_air=True, mode=mode)
        self.link.telemetry.position_ned = (0.0, 0.0, -2.0)
        settings = load_settings(environ={}, overrides={"stale_zero_s": 0.3, "stale_hold_s": 2.0,
                                                        "link_timeout_s": 1.0})  # fmt: skip
        self.app = CompanionApp(settings, camera=SwitchableCamera(), policy=ScriptedPolicy(),
                                link=self.link, notifier=ServiceNotifier(), vlm=vlm,
                                invocation=STALL)  # fmt: skip
        self.machine, self.streamer, self.driver = (
            self.app.authority, self.app.streamer, self.app.driver,
        )  # fmt: skip
        self.loop = self.app.loop
        self.driver.clock = self.streamer.clock = self.now
        if self.app.vlm is not None:
            self.app.vlm.clock = self.app.vlm.executor.clock = self.now
            self.app.vlm.executor.params = replace(self.app.vlm.executor.params, poll_s=0.0)

    def now(self) -> float:
        return self.t

    def step(self) -> None:
        self.driver._tick()

    async def settle(self) -> None:
        for _ in range(8):  # the other tasks' turn (the fakes answer at once)
            await asyncio.sleep(0)

    async def tick(self, dt: float = 0.05, fresh: bool = False) -> None:
        """One step of everything: ``fresh``, a decision is flown (as the loop does)."""
        self.t += dt
        if fresh and self.loop.navigating and not self.loop.paused:
            self.streamer.submit(FLY)
            if self.loop.on_flown is not None:
                self.loop.on_flown(NavDecision(0.0, 0.9))
        self.step()
        await self.settle()
        await self.streamer._tick()

    async def engage(self) -> None:
        await self.tick()
        self.link.pilot(FlightMode.OFFBOARD)
        await self.tick(fresh=True)

    def pose(self) -> Pose:
        pose = self.link.pose()
        assert pose is not None
        return pose

    def restore_link(self, mode: FlightMode) -> None:
        """The autopilot is heard again, in the air in ``mode``."""
        self.link.gone = False
        self.link.put_in_air(mode)

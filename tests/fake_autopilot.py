"""A stand-in autopilot link for fast companion tests: PX4-like modes, no MAVLink.

``FakeAutopilotLink`` has ``VehicleLink``'s surface (telemetry, connect, health, arm,
takeoff, offboard, land, setpoints). Mode commands change the mode the way PX4 does;
a test plays the pilot with ``pilot(mode)`` and cuts the link with ``gone = True``.
It is a stand-in: it checks none of PX4's preconditions beyond the ones named here.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field

import numpy as np
from mavsdk.plugins.telemetry import FlightMode, LandedState

from companion.vehicle_link import VehicleLinkError
from navcore.frame import CameraFrame
from navcore.pose import Pose


@dataclass
class FakeTelemetry:
    armed: bool | None = False
    flight_mode: FlightMode | None = FlightMode.HOLD
    landed_state: LandedState | None = LandedState.ON_GROUND
    relative_altitude_m: float | None = 0.0
    position_ned: tuple[float, float, float] | None = (0.0, 0.0, 0.0)
    yaw_deg: float | None = 0.0
    updated_at: float = field(default_factory=time.monotonic)

    @property
    def in_air(self) -> bool:
        return self.landed_state in (LandedState.IN_AIR, LandedState.LANDING)


class FakeAutopilotLink:
    def __init__(self, *, in_air: bool = False, mode: FlightMode = FlightMode.HOLD) -> None:
        self.telemetry = FakeTelemetry()
        if in_air:
            self.put_in_air(mode)
        else:
            self.telemetry.flight_mode = mode
        self.connected = True
        self.gone = False
        self.calls: list[tuple[float, str]] = []
        self.sent: list[tuple[float, float, float]] = []  # (monotonic, forward, yaw rate)
        self.targets: list[tuple[float, float, float, float]] = []  # position setpoints, NED
        self.command_delay_s = 0.0  # how long each mode command waits for its ACK
        self.health_checks = 0

    # -- the test's hands ---------------------------------------------------------------
    def put_in_air(self, mode: FlightMode) -> None:
        t = self.telemetry
        t.armed, t.landed_state, t.relative_altitude_m, t.flight_mode = (
            True, LandedState.IN_AIR, 2.0, mode,
        )  # fmt: skip

    def put_on_ground(self) -> None:
        t = self.telemetry
        t.armed, t.landed_state, t.relative_altitude_m = False, LandedState.ON_GROUND, 0.0
        t.flight_mode = FlightMode.HOLD

    def pilot(self, mode: FlightMode) -> None:
        self.telemetry.flight_mode = mode

    def names(self) -> list[str]:
        return [name for _, name in self.calls]

    def mode_commands_after(self, t0: float) -> list[str]:
        return [name for t, name in self.calls if t >= t0 and name != "wait_healthy"]

    # -- VehicleLink's surface ----------------------------------------------------------
    def heartbeat_age_s(self) -> float:
        if self.gone:
            return 1e6
        self.telemetry.updated_at = time.monotonic()
        return 0.0

    def forget_telemetry(self) -> None:
        self.telemetry.armed = self.telemetry.landed_state = self.telemetry.flight_mode = None

    async def connect(self, timeout_s: float) -> None:
        self.calls.append((time.monotonic(), "connect"))

    async def wait_healthy(self, timeout_s: float) -> None:
        self.health_checks += 1
        self.calls.append((time.monotonic(), "wait_healthy"))

    async def wait_until(self, what, predicate, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate(self.telemetry):
            if time.monotonic() > deadline:
                raise VehicleLinkError(f"timed out waiting for {what}")
            await asyncio.sleep(0.02)

    async def _command(self, name: str) -> None:
        self.calls.append((time.monotonic(), name))
        if self.gone:
            await asyncio.sleep(0.5)
            raise VehicleLinkError(f"{name}: no answer")
        if self.command_delay_s:
            await asyncio.sleep(self.command_delay_s)

    async def set_velocity_body(self, forward_m_s: float, yaw_rate_rad_s: float) -> None:
        self.sent.append((time.monotonic(), forward_m_s, yaw_rate_rad_s))
        if self.gone:
            raise VehicleLinkError("send setpoint failed: Sending message failed")

    async def set_position_ned(
        self, north_m: float, east_m: float, down_m: float, yaw_deg: float
    ) -> None:
        self.targets.append((north_m, east_m, down_m, yaw_deg))
        if self.gone:
            raise VehicleLinkError("send target failed: Sending message failed")

    def pose(self) -> Pose | None:
        t = self.telemetry
        if t.position_ned is None or t.yaw_deg is None:
            return None
        return Pose(*t.position_ned, t.yaw_deg)

    async def arm(self) -> None:
        await self._command("arm")
        self.telemetry.armed = True

    async def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        await self._command("takeoff")
        t = self.telemetry
        t.flight_mode, t.landed_state = FlightMode.TAKEOFF, LandedState.IN_AIR
        await asyncio.sleep(0.05)
        t.relative_altitude_m, t.flight_mode = altitude_m, FlightMode.HOLD

    async def start_offboard(self) -> None:
        await self._command("start_offboard")
        if not self.sent:
            raise VehicleLinkError("start offboard failed: NO_SETPOINT_SET")
        self.telemetry.flight_mode = FlightMode.OFFBOARD

    async def stop_offboard(self) -> None:
        await self._command("stop_offboard")
        self.telemetry.flight_mode = FlightMode.HOLD

    async def hold(self) -> None:
        await self.stop_offboard()

    async def land(self) -> None:
        await self._command("land")
        self.telemetry.flight_mode = FlightMode.LAND
        asyncio.get_running_loop().call_later(0.1, self.put_on_ground)

    async def disarm(self) -> None:
        await self._command("disarm")
        self.telemetry.armed = False

    async def close(self, timeout_s: float = 5.0) -> None:
        self.calls.append((time.monotonic(), "close"))


class SwitchableCamera:
    """Fresh frames while ``on``; none while off (a camera that stalls)."""

    def __init__(self) -> None:
        self.on, self.seq = True, 0

    async def start(self) -> None:
        pass

    def latest(self) -> CameraFrame | None:
        if not self.on:
            return None
        self.seq += 1
        return CameraFrame(self.seq, time.time(), np.zeros((16, 16, 3), np.uint8))

    async def close(self) -> None:
        pass

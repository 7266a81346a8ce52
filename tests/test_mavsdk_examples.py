"""MAVSDK-Python's example sequences, flown with MAVSDK 4.1 against ``codrone sitl``.

Each test replays what one of MAVSDK-Python's ``examples/*.py`` does (shortened in
time) against a fresh bridge process, the way a new user would point a script written
for PX4 SITL at the stand-in: one setpoint, then ``offboard.start()`` at once; goto;
a geofence upload and its breach; and the things not emulated, which must fail fast.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.action import ActionError, OrbitYawBehavior
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.mission import MissionError, MissionItem, MissionPlan
from mavsdk.plugins.offboard import (
    Attitude,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.plugins.telemetry import FlightMode

from tests.sitl_harness import BridgeProcess, start_bridge

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


@dataclass
class Drone:
    action: ActionAsync
    offboard: OffboardAsync
    telemetry: TelemetryAsync
    geofence: GeofenceAsync
    mission: MissionAsync
    bridge: BridgeProcess
    result: dict[str, Any] = field(default_factory=dict)  # the bridge's, once stopped

    async def ned(self) -> tuple[float, float, float]:
        pos = (await asyncio.wait_for(self.telemetry.position_velocity_ned(), 5.0)).position
        return pos.north_m, pos.east_m, pos.down_m

    async def mode(self) -> Any:
        return await asyncio.wait_for(self.telemetry.flight_mode(), 5.0)

    async def wait_mode(self, mode: Any, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while await self.mode() != mode:
            assert time.monotonic() < deadline, f"no {mode} within {timeout_s} s"
            await asyncio.sleep(0.1)


@contextlib.asynccontextmanager
async def drone(tmp_path) -> AsyncIterator[Drone]:
    """A fresh, plain ``codrone sitl --world straight`` (no flag a user would not pass)
    and a MAVSDK 4.1 client on it, healthy."""
    bridge = start_bridge(tmp_path, "straight", end_on=None)
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(f"udpin://0.0.0.0:{bridge.mavlink_port}")
        system = await mavsdk.first_autopilot(timeout_s=60.0)
        assert system is not None, f"no autopilot; log:\n{bridge.log_path.read_text()}"
        d = Drone(
            ActionAsync(system), OffboardAsync(system), TelemetryAsync(system),
            GeofenceAsync(system), MissionAsync(system), bridge,
        )  # fmt: skip
        deadline = time.monotonic() + 30.0
        while True:  # as the examples do: global position and home ok
            health = await asyncio.wait_for(d.telemetry.health(), 5.0)
            if health.is_global_position_ok and health.is_home_position_ok:
                break
            assert time.monotonic() < deadline, "never healthy"
            await asyncio.sleep(0.25)
        yield d
        d.result = bridge.result()
        assert d.result["mavlink"]["handler_errors"] == 0
    finally:
        bridge.kill()
        # MAVSDK's destroy joins its threads; keep it off the loop and bounded.
        t = threading.Thread(target=mavsdk.destroy, daemon=True)
        t.start()
        t.join(timeout=10.0)


async def start_offboard_at_once(d: Drone, set_first) -> None:
    """The examples' opening: arm, one setpoint, start offboard immediately."""
    await d.action.arm()
    await set_first()
    await d.offboard.start()  # raised COMMAND_DENIED before PX4's offboard check
    assert await d.offboard.is_active()


async def test_offboard_velocity_ned(tmp_path) -> None:
    async with drone(tmp_path) as d:
        await start_offboard_at_once(
            d, lambda: d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        )
        await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0))
        await asyncio.sleep(2.5)
        assert (await d.ned())[2] < -2.5
        await d.offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
        await asyncio.sleep(3.0)
        n, e, _ = await d.ned()
        assert n > 3.0 and abs(e) < 1.0
        yaw = (await asyncio.wait_for(d.telemetry.attitude_euler(), 5.0)).yaw_deg
        assert yaw == pytest.approx(90.0, abs=8.0)
        await d.offboard.stop()
        await d.wait_mode(FlightMode.HOLD, 3.0)  # telemetry shows it at the next heartbeat


async def test_offboard_velocity_body(tmp_path) -> None:
    async with drone(tmp_path) as d:
        await start_offboard_at_once(
            d, lambda: d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        )
        await d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.5, 0.0))
        await asyncio.sleep(2.5)
        await d.offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(2.5)
        n, e, down = await d.ned()
        assert n > 2.5 and abs(e) < 0.5 and down < -2.0
        await d.offboard.stop()


async def test_off_the_road_the_autopilot_keeps_serving_and_records_deviation(tmp_path):
    """An offboard script flies right off the straight road (7 m wide: the episode ends
    past 3.5 + 3 m): the plain bridge writes ``deviation`` and goes on being an autopilot,
    well past the old 3 s grace; offboard stops into Hold, it lands and disarms."""
    async with drone(tmp_path) as d:
        await start_offboard_at_once(
            d, lambda: d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        )
        await d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -2.0, 0.0))
        await asyncio.sleep(1.5)
        await d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 5.0, 0.0, 0.0))
        deadline = time.monotonic() + 15.0
        while (await d.ned())[1] < 10.0:  # the road runs north: right of travel is east
            assert time.monotonic() < deadline, "never left the road"
            await asyncio.sleep(0.1)
        await d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        deadline = time.monotonic() + 10.0
        while not d.bridge.result_path.exists():  # written at the episode's end
            assert time.monotonic() < deadline, "the episode never ended"
            await asyncio.sleep(0.1)
        assert json.loads(d.bridge.result_path.read_text())["end_reason"] == "deviation"
        await asyncio.sleep(5.0)
        assert d.bridge.proc.poll() is None, "the autopilot went away"
        assert await d.mode() == FlightMode.OFFBOARD
        await d.offboard.stop()
        await d.wait_mode(FlightMode.HOLD, 3.0)
        await d.action.land()
        deadline = time.monotonic() + 30.0
        while await asyncio.wait_for(d.telemetry.armed(), 5.0):
            assert time.monotonic() < deadline, "never landed and disarmed"
            await asyncio.sleep(0.2)
    assert d.result["end_reason"] == "deviation"
    assert d.result["served_until_s"] > d.result["sim_time_s"] + 8.0
    assert d.result["final_mode"] == "LAND" and d.result["armed_at_end"] is False
    assert d.result["collisions"] == 0


async def test_offboard_position_ned(tmp_path) -> None:
    async with drone(tmp_path) as d:
        await start_offboard_at_once(
            d, lambda: d.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        )
        await d.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
        await asyncio.sleep(4.0)
        await d.offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 90.0))
        await asyncio.sleep(5.0)
        assert await d.ned() == pytest.approx((5.0, 0.0, -5.0), abs=0.6)
        await d.offboard.stop()


async def test_offboard_position_velocity_ned(tmp_path) -> None:
    async with drone(tmp_path) as d:
        await start_offboard_at_once(
            d,
            lambda: d.offboard.set_position_velocity_ned(
                PositionNedYaw(0.0, 0.0, 0.0, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0)
            ),
        )
        await d.offboard.set_position_velocity_ned(
            PositionNedYaw(0.0, 0.0, -4.0, 0.0), VelocityNedYaw(0.0, 0.0, -1.0, 0.0)
        )
        await asyncio.sleep(5.0)
        assert (await d.ned())[2] == pytest.approx(-4.0, abs=0.5)
        await d.offboard.stop()


async def test_offboard_attitude(tmp_path) -> None:
    async with drone(tmp_path) as d:
        await start_offboard_at_once(
            d, lambda: d.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
        )
        await d.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.7))  # "go up at 70 %"
        await asyncio.sleep(2.0)
        _, e0, down = await d.ned()
        assert down < -1.5
        await d.offboard.set_attitude(Attitude(30.0, 0.0, 0.0, 0.6))  # "roll 30"
        await asyncio.sleep(2.0)
        assert (await d.ned())[1] - e0 > 3.0
        await d.offboard.stop()
        await d.action.land()


async def test_goto_flies_to_the_location_in_hold(tmp_path) -> None:
    async with drone(tmp_path) as d:
        home = await asyncio.wait_for(d.telemetry.home(), 5.0)
        await d.action.arm()
        await d.action.takeoff()
        await asyncio.sleep(1.0)  # as the example: goto while still climbing
        lat = home.latitude_deg + math.degrees(15.0 / 6378137.0)  # 15 m north
        await d.action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 6, 0)
        await d.wait_mode(FlightMode.HOLD, 3.0)
        deadline = time.monotonic() + 20.0
        while (await d.ned())[0] < 14.0:
            assert time.monotonic() < deadline, "never got there"
            await asyncio.sleep(0.2)
        assert (await d.ned())[2] == pytest.approx(-6.0, abs=0.6)


async def test_geofence_upload_then_breach_holds(tmp_path) -> None:
    async with drone(tmp_path) as d:
        home = await asyncio.wait_for(d.telemetry.home(), 5.0)
        lat, lon = home.latitude_deg, home.longitude_deg
        step = 1e-4  # about 11 m north, 7.5 m east
        square = [
            Point(lat - step, lon - step), Point(lat + step, lon - step),
            Point(lat + step, lon + step), Point(lat - step, lon + step),
        ]  # fmt: skip
        # Inside any inclusion area is inside (PX4): a circle elsewhere is an exclusion.
        circle = Circle(Point(lat, lon + 10 * step), 5.0, FenceType.EXCLUSION)
        await d.geofence.upload_geofence(
            GeofenceData([Polygon(square, FenceType.INCLUSION)], [circle])
        )
        await start_offboard_at_once(
            d, lambda: d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -1.5, 0.0))
        )
        await asyncio.sleep(2.0)
        await d.offboard.set_velocity_ned(VelocityNedYaw(3.0, 0.0, 0.0, 0.0))
        await d.wait_mode(FlightMode.HOLD, 10.0)  # GF_ACTION 2: the autopilot holds
        await asyncio.sleep(2.0)
        assert (await d.ned())[0] < 16.0
        fence = await d.geofence.download_geofence()
        assert len(fence.polygons) == 1 and len(fence.circles) == 1


async def test_missions_and_orbit_fail_fast_and_cleanly(tmp_path) -> None:
    async with drone(tmp_path) as d:
        home = await asyncio.wait_for(d.telemetry.home(), 5.0)
        t0 = time.monotonic()
        item = MissionItem(home.latitude_deg, home.longitude_deg, 10.0, 5.0, True)
        with pytest.raises(MissionError) as mission_err:
            await d.mission.upload_mission(MissionPlan([item]))
        assert mission_err.value.result.name == "UNSUPPORTED"
        with pytest.raises(ActionError) as orbit_err:
            await d.action.do_orbit(
                10.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                home.latitude_deg, home.longitude_deg, home.absolute_altitude_m + 10,
            )  # fmt: skip
        assert orbit_err.value.result.name == "UNSUPPORTED"
        assert time.monotonic() - t0 < 3.0  # answered, not timed out

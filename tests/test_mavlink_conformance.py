"""The bridge's MAVLink side, seen by a plain pymavlink client on loopback UDP.

The bridge runs in a thread at a few times real time on the straight test world; the
client plays the companion (sysid 255 like a GCS, or MAVSDK's 245/190) and listens the way
MAVSDK's ``udpin://`` does, on a free port.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from sitl_bridge.bridge import BridgeConfig, parse_end_on, run_bridge  # noqa: E402
from sitl_bridge.px4 import FlightMode, MavResult  # noqa: E402

pytestmark = [pytest.mark.realtime, pytest.mark.timeout(60)]
SPEED = 4.0  # for tests that do not assert on timing; timing tests run the bridge at 1x
NAN = math.nan


class Client:
    def __init__(self) -> None:
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=245, source_component=190, dialect="common"
        )
        self.port = self.conn.port.getsockname()[1]

    def recv(self, mtype: str | list[str], timeout: float = 5.0, cond=None) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.conn.recv_match(type=mtype, blocking=True, timeout=0.1)
            if msg is not None and (cond is None or cond(msg)):
                return msg
        raise AssertionError(f"no {mtype} within {timeout} s")

    def command(self, command: int, *params: float, target: tuple[int, int] = (1, 1)) -> int:
        p = list(params) + [NAN] * (7 - len(params))
        self.conn.mav.command_long_send(*target, command, 0, *p)
        ack = self.recv("COMMAND_ACK", cond=lambda m: m.command == command)
        assert (ack.target_system, ack.target_component) == (245, 190)
        return ack.result

    def velocity_body(self, fwd: float = 0.0) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, 8, 0x05C7, NAN, NAN, NAN, fwd, 0.0, 0.0, NAN, NAN, NAN, NAN, 0.0
        )

    def stream_setpoints(self, sim_s: float, period_s: float = 0.05) -> None:
        """Zero-velocity setpoints every ``period_s`` of the bridge's simulated time (its
        ATTITUDE stamps) for ``sim_s``, reading all the while as MAVSDK does: a socket
        left unread fills (256 datagrams here, half a second of telemetry at 4x) and the
        kernel then drops what comes next, the COMMAND_ACK included."""
        now = self.sim_now_s()
        end, next_send = now + sim_s, now
        while now < end:
            if now >= next_send:
                self.velocity_body()
                next_send += period_s
            now = self.recv("ATTITUDE").time_boot_ms / 1000.0  # drains the rest on the way
        self.velocity_body()

    def sim_now_s(self) -> float:
        """Simulated time now: drop the queued backlog, then read the next ATTITUDE."""
        while self.conn.recv_match(blocking=False) is not None:
            pass
        return self.recv("ATTITUDE").time_boot_ms / 1000.0

    def wait_ready(self) -> None:
        """Until SYS_STATUS says the pre-arm checks pass (home set)."""
        self.recv(
            "SYS_STATUS",
            timeout=10.0,
            cond=lambda m: m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK,
        )


class Running:
    """A bridge in a thread and the client talking to it."""

    def __init__(self, speed: float = SPEED, world: str = "straight") -> None:
        self.client = Client()
        self.stop = threading.Event()
        self.result: dict = {}
        config = BridgeConfig(
            world=world, speed=speed, mavlink_port=self.client.port, camera_port=0,
            grace_s=0.1,
        )  # fmt: skip
        self.thread = threading.Thread(
            target=lambda: self.result.update(run_bridge(config, self.stop)), daemon=True
        )
        self.thread.start()

    def finish(self) -> dict:
        self.stop.set()
        self.thread.join(timeout=10.0)
        assert not self.thread.is_alive()
        return self.result


@pytest.fixture
def running(request: pytest.FixtureRequest) -> Iterator[Running]:
    run = Running(getattr(request, "param", SPEED))
    run.client.recv("HEARTBEAT", timeout=20.0)  # also teaches the client the bridge's port
    yield run
    run.finish()
    run.client.conn.close()


@pytest.fixture
def bridge(running: Running) -> tuple[Client, Running]:
    return running.client, running


def test_heartbeat_identifies_a_px4_quadrotor_and_shows_arming(bridge) -> None:
    client, _ = bridge
    hb = client.recv("HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert FlightMode.from_custom_mode(hb.custom_mode) is FlightMode.HOLD
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    client.wait_ready()
    assert client.command(400, 1.0) == MavResult.ACCEPTED
    hb = client.recv("HEARTBEAT", cond=lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE


def test_every_command_is_acknowledged_even_unsupported_ones(bridge) -> None:
    client, _ = bridge
    assert client.command(179, 1.0) == MavResult.UNSUPPORTED  # DO_SET_HOME
    assert client.command(31000) == MavResult.UNSUPPORTED  # a user command
    assert client.command(512, 148) in (MavResult.ACCEPTED, MavResult.UNSUPPORTED)
    client.recv("AUTOPILOT_VERSION")
    assert client.command(400, NAN) == MavResult.DENIED
    # Addressed to component 0 (any component of system 1): also ours.
    assert client.command(22, target=(1, 0)) == MavResult.DENIED  # takeoff while disarmed


def test_offboard_refused_without_setpoints(bridge) -> None:
    client, _ = bridge
    client.wait_ready()
    assert client.command(400, 1.0) == MavResult.ACCEPTED
    assert client.command(176, 129, 6) in (MavResult.TEMPORARILY_REJECTED, MavResult.DENIED)
    hb = client.recv("HEARTBEAT")
    assert FlightMode.from_custom_mode(hb.custom_mode) is FlightMode.HOLD


# At 1x: the 20 Hz stream must hold up in wall time too (at 4x a 250 ms stall of this
# process is the 1 s of silence that triggers the failsafe).
@pytest.mark.parametrize("running", [1.0], indirect=True)
def test_hold_about_one_second_after_setpoints_stop(bridge) -> None:
    client, run = bridge
    assert client.command(511, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 20_000) == MavResult.ACCEPTED
    client.wait_ready()
    assert client.command(400, 1.0) == MavResult.ACCEPTED
    client.stream_setpoints(1.5)
    assert client.command(176, 129, 6) == MavResult.ACCEPTED
    client.stream_setpoints(1.0)
    t_stop = client.sim_now_s()
    hold = client.recv(
        "HEARTBEAT",
        timeout=5.0,
        cond=lambda m: FlightMode.from_custom_mode(m.custom_mode) is FlightMode.HOLD,
    )
    t_hold = client.recv("ATTITUDE").time_boot_ms / 1000.0  # the next one, in order
    assert hold is not None
    # ATTITUDE comes at 50 Hz: sim time is read to within ~2 ticks either side.
    assert 0.85 <= t_hold - t_stop <= 1.25
    assert run.finish()["offboard_loss_events"] == 1  # that Hold, no earlier one


def test_garbage_and_foreign_targets_are_survived_and_counted(bridge) -> None:
    client, run = bridge
    sock, addr = client.conn.port, next(iter(client.conn.clients))
    sock.sendto(b"\x00\xffnot mavlink at all\x01\x02", addr)
    good = client.conn.mav.command_long_encode(1, 1, 179, 0, *([NAN] * 7)).pack(client.conn.mav)
    bad_crc = bytearray(good)
    bad_crc[-3] ^= 0xFF
    sock.sendto(bytes(bad_crc), addr)
    sock.sendto(good[: len(good) // 2], addr)  # truncated
    # A MAVLink 2 frame with a message id nobody defines.
    sock.sendto(bytes([0xFD, 1, 0, 0, 0, 245, 190, 0x99, 0x99, 0x0F, 0, 0, 0]), addr)
    client.conn.mav.command_long_send(2, 1, 400, 0, 1.0, *([NAN] * 6))  # another system
    client.conn.mav.command_long_send(1, 99, 400, 0, 1.0, *([NAN] * 6))  # another component
    assert client.command(179) == MavResult.UNSUPPORTED  # still answering
    hb = client.recv("HEARTBEAT")
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # foreign arm ignored
    counters = run.finish()["mavlink"]
    assert counters["malformed"] >= 2
    assert counters["crc_errors"] >= 1
    assert counters["unknown_msgid"] >= 1
    assert counters["foreign_target"] >= 2


def test_request_message_home_position_is_answered(bridge) -> None:
    client, _ = bridge
    client.wait_ready()
    assert client.command(512, mavlink.MAVLINK_MSG_ID_HOME_POSITION) == MavResult.ACCEPTED
    home = client.recv("HOME_POSITION")
    assert home.latitude == pytest.approx(473977420, abs=20)
    assert home.longitude == pytest.approx(85455940, abs=20)
    assert home.altitude == pytest.approx(488000, abs=50)


def _rate_hz(client: Client, mtype: str, n: int = 12) -> float:
    stamps = [client.recv(mtype).time_usec for _ in range(n)]
    return (n - 1) / ((stamps[-1] - stamps[0]) * 1e-6)


def test_set_message_interval_changes_a_rate(bridge) -> None:
    client, _ = bridge
    assert _rate_hz(client, "GPS_RAW_INT") == pytest.approx(5.0, rel=0.15)
    assert client.command(511, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 50_000) == MavResult.ACCEPTED
    client.recv("GPS_RAW_INT")
    assert _rate_hz(client, "GPS_RAW_INT") == pytest.approx(20.0, rel=0.15)
    assert client.command(511, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, -1) == MavResult.ACCEPTED
    time.sleep(0.2)
    while client.conn.recv_match(type="GPS_RAW_INT", blocking=False) is not None:
        pass
    with pytest.raises(AssertionError):
        client.recv("GPS_RAW_INT", timeout=1.0)
    assert client.command(511, 9999, 1000) == MavResult.UNSUPPORTED


def test_ping_is_answered_and_params_round_trip(bridge) -> None:
    client, _ = bridge
    client.conn.mav.ping_send(123456, 7, 0, 0)
    pong = client.recv("PING", cond=lambda m: m.seq == 7)
    assert (pong.time_usec, pong.target_system, pong.target_component) == (123456, 245, 190)
    client.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    value = client.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert value.param_value == pytest.approx(4.0)


def test_off_the_road_the_bridge_serves_on_and_records_deviation(bridge) -> None:
    """A plain bridge (no end_on) outlives its episode: an offboard position setpoint
    15 m right of the 7 m road ends the episode (``deviation``), and sim time, heartbeats
    and OFFBOARD go on for longer than any grace."""
    client, running = bridge
    client.wait_ready()

    def setpoint() -> None:  # MAVSDK set_position_ned: 15 m east, 3 m up, nose north
        client.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, 1, 0x09F8, 0.0, 15.0, -3.0, NAN, NAN, NAN, NAN, NAN, NAN, 0.0, NAN
        )

    setpoint()
    assert client.command(176, 129, 6) == MavResult.ACCEPTED  # OFFBOARD
    assert client.command(400, 1.0) == MavResult.ACCEPTED
    t_end = None
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        setpoint()
        pos = client.recv("LOCAL_POSITION_NED")
        if t_end is None and pos.y > 3.5 + 3.0 + 0.5:  # well past the deviation margin
            t_end = pos.time_boot_ms / 1000.0
        if t_end is not None and pos.time_boot_ms / 1000.0 > t_end + 6.0:
            break
        time.sleep(0.05 / SPEED)
    assert t_end is not None, "never left the road"
    assert running.thread.is_alive()
    hb = client.recv("HEARTBEAT")
    assert FlightMode.from_custom_mode(hb.custom_mode) is FlightMode.OFFBOARD
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert client.recv("LOCAL_POSITION_NED").y == pytest.approx(15.0, abs=0.5)
    result = running.finish()
    assert result["end_reason"] == "deviation" and result["end_on"] == []
    assert result["sim_time_s"] < t_end + 0.5  # the episode's metrics stop at its end
    assert result["served_until_s"] > t_end + 6.0
    assert result["armed_at_end"]  # in the air (OFFBOARD, or Hold once setpoints stopped)


def test_end_on_names_only_the_episode_ends() -> None:
    for bad in ("", "crash", "collision,,landing", "time_limit"):
        with pytest.raises(ValueError, match="--end-on takes"):
            parse_end_on(bad)
    assert parse_end_on(" collision,time-limit ") == {"collision", "time_limit"}
    assert BridgeConfig().end_on == frozenset()  # a plain bridge serves until stopped
    with pytest.raises(ValueError, match="needs a time limit"):
        BridgeConfig(end_on=parse_end_on("deviation,time-limit"))
    assert BridgeConfig(time_limit_s=5.0, end_on=parse_end_on("time-limit")).end_on


def test_serving_on_a_collision_is_a_bump_the_vehicle_flies_on_from() -> None:
    """Without --end-on collision, flying into the wall (15 m down the road) stops the
    vehicle against it, still armed in OFFBOARD; it backs off when told to."""
    run = Running(world="wall")
    client = run.client
    try:
        client.recv("HEARTBEAT", timeout=20.0)
        client.wait_ready()

        def velocity(fwd: float, down: float = 0.0) -> None:  # MAVSDK set_velocity_body
            client.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, 8, 0x05C7, NAN, NAN, NAN, fwd, 0.0, down, NAN, NAN, NAN, NAN, 0.0
            )

        def position_now() -> Any:  # the newest LOCAL_POSITION_NED, not a queued one
            client.sim_now_s()
            return client.recv("LOCAL_POSITION_NED")

        def fly(fwd: float, sim_s: float, down: float = 0.0) -> Any:
            t0 = position_now().time_boot_ms / 1000.0
            while True:
                velocity(fwd, down)
                pos = position_now()
                if pos.time_boot_ms / 1000.0 > t0 + sim_s:
                    return pos
                time.sleep(0.05 / SPEED)

        velocity(0.0)
        assert client.command(176, 129, 6) == MavResult.ACCEPTED  # OFFBOARD
        assert client.command(400, 1.0) == MavResult.ACCEPTED
        assert fly(0.0, 2.0, down=-1.0).z < -1.5  # up to 2 m: the wall is 4 m high
        pos = fly(3.0, 9.0)  # 27 m of asking; the wall is at 15 m
        assert 14.0 < pos.x < 15.0
        hb = client.recv("HEARTBEAT")
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mavlink.MAV_STATE_ACTIVE  # not a crash
        assert FlightMode.from_custom_mode(hb.custom_mode) is FlightMode.OFFBOARD
        assert fly(-2.0, 3.0).x < 11.0  # backed off the wall
    finally:
        result = run.finish()
        client.conn.close()
    assert result["end_reason"] == "collision" and result["collisions"] == 1
    assert result["collisions_after_end"] == 0  # pressing on is the same collision
    assert result["armed_at_end"] and result["hit_obstacle_kind"] == "wall"

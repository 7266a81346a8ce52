"""Px4Emulator against QuadrotorModel on a fake clock: arming, modes, offboard, failsafe."""

from __future__ import annotations

import math

import pytest

from sitl_bridge.autopilot import Px4Config, Px4Emulator
from sitl_bridge.px4 import (
    TYPEMASK_MAVSDK_POSITION_NED,
    TYPEMASK_MAVSDK_VELOCITY_BODY,
    FlightMode,
    LandedState,
    MavResult,
)
from sitl_bridge.vehicle import QuadrotorModel

NAN = math.nan
DT = 0.01
ARM = 400
SET_MODE = 176
TAKEOFF = 22
LAND = 21


class Rig:
    """An emulator, its vehicle and a fake clock that steps both."""

    def __init__(self, yaw_rad: float = 0.0, **config: float) -> None:
        self.vehicle = QuadrotorModel(yaw_rad=yaw_rad)
        self.ap = Px4Emulator(self.vehicle, Px4Config(**config))
        self.t = 0.0

    def run(self, seconds: float, setpoint: tuple | None = None, sp_period: float = 0.05):
        next_sp = self.t
        end = self.t + seconds
        while self.t < end - 1e-9:
            if setpoint is not None and self.t >= next_sp - 1e-9:
                self.ap.handle_setpoint(*setpoint, now_s=self.t)
                next_sp += sp_period
            self.ap.update(self.t)
            self.vehicle.step(DT)
            self.t += DT

    def cmd(self, command: int, *params: float) -> int:
        padded = tuple(params) + (NAN,) * (7 - len(params))
        return self.ap.handle_command(command, padded, self.t)

    def arm(self) -> None:
        self.run(1.1)  # home becomes valid after ekf_ready_s
        assert self.cmd(ARM, 1.0) == MavResult.ACCEPTED

    def takeoff(self, alt: float = 2.5) -> None:
        self.ap.config.MIS_TAKEOFF_ALT = alt
        self.arm()
        assert self.cmd(TAKEOFF) == MavResult.ACCEPTED
        self.run(6.0)
        assert self.ap.mode is FlightMode.HOLD


def body_velocity(fwd: float, yaw_rate: float = 0.0) -> tuple:
    return (8, TYPEMASK_MAVSDK_VELOCITY_BODY, NAN, NAN, NAN, fwd, 0.0, 0.0, NAN, yaw_rate)


def position_ned(n: float, e: float, d: float, yaw: float = 0.0) -> tuple:
    return (1, TYPEMASK_MAVSDK_POSITION_NED, n, e, d, NAN, NAN, NAN, yaw, NAN)


def start_offboard(rig: Rig, setpoint: tuple) -> None:
    rig.run(1.2, setpoint)
    assert rig.cmd(SET_MODE, 129, 6) == MavResult.ACCEPTED
    assert rig.ap.mode is FlightMode.OFFBOARD


def test_arming_refused_until_home_is_set() -> None:
    rig = Rig()
    assert rig.cmd(ARM, 1.0) == MavResult.TEMPORARILY_REJECTED
    rig.run(1.1)
    assert rig.cmd(ARM, 1.0) == MavResult.ACCEPTED
    assert rig.ap.armed


def test_arming_refused_with_unhealthy_sensors() -> None:
    rig = Rig()
    rig.run(1.1)
    rig.ap.sensors_healthy = False
    assert rig.cmd(ARM, 1.0) == MavResult.TEMPORARILY_REJECTED


def test_takeoff_with_nan_altitude_climbs_to_mis_takeoff_alt_then_holds() -> None:
    rig = Rig()
    rig.arm()
    assert rig.cmd(TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN) == MavResult.ACCEPTED
    assert rig.ap.landed_state is LandedState.TAKEOFF
    rig.run(6.0)
    assert rig.ap.mode is FlightMode.HOLD
    assert rig.vehicle.state.altitude_m == pytest.approx(2.5, abs=0.2)
    assert rig.ap.landed_state is LandedState.IN_AIR


def test_takeoff_refused_when_disarmed() -> None:
    rig = Rig()
    rig.run(1.1)
    assert rig.cmd(TAKEOFF) == MavResult.DENIED


def test_disarm_in_air_refused_without_force() -> None:
    rig = Rig()
    rig.takeoff()
    assert rig.cmd(ARM, 0.0) == MavResult.DENIED
    assert rig.ap.armed
    assert rig.cmd(ARM, 0.0, 21196.0) == MavResult.ACCEPTED
    assert not rig.ap.armed


def test_land_then_auto_disarm_after_com_disarm_land() -> None:
    rig = Rig()
    rig.takeoff()
    assert rig.cmd(LAND) == MavResult.ACCEPTED
    rig.run(1.0)
    assert rig.ap.landed_state is LandedState.LANDING
    assert rig.vehicle.state.velocity_ned[2] == pytest.approx(0.7, abs=0.1)
    rig.run(3.0)  # 2.5 m at 0.7 m/s: on the ground, not yet disarmed
    assert rig.vehicle.state.on_ground and rig.ap.armed
    rig.run(2.5)
    assert not rig.ap.armed


def test_offboard_refused_without_setpoints() -> None:
    rig = Rig()
    rig.arm()
    assert rig.cmd(SET_MODE, 129, 6) == MavResult.TEMPORARILY_REJECTED
    assert rig.ap.mode is FlightMode.HOLD


def test_one_setpoint_then_offboard_at_once_is_accepted() -> None:
    """What MAVSDK's offboard examples do: set one setpoint, start offboard right away."""
    rig = Rig()
    rig.arm()
    assert rig.ap.handle_setpoint(*body_velocity(0.0), now_s=rig.t)
    assert rig.cmd(SET_MODE, 129, 6) == MavResult.ACCEPTED
    assert rig.ap.mode is FlightMode.OFFBOARD


def test_offboard_refused_once_the_last_setpoint_is_com_of_loss_t_old() -> None:
    rig = Rig()
    rig.arm()
    rig.ap.handle_setpoint(*body_velocity(0.0), now_s=rig.t)
    rig.run(0.9)
    assert rig.ap.offboard_available(rig.t)
    rig.run(0.15)
    assert rig.cmd(SET_MODE, 129, 6) == MavResult.TEMPORARILY_REJECTED
    assert rig.ap.mode is FlightMode.HOLD


@pytest.mark.parametrize("setpoint", [body_velocity(0.0), position_ned(0.0, 0.0, -2.0)])
def test_offboard_refused_while_the_local_estimate_is_invalid(setpoint: tuple) -> None:
    rig = Rig()
    rig.run(0.5)  # before ekf_ready_s: no local position or velocity yet
    rig.ap.handle_setpoint(*setpoint, now_s=rig.t)
    assert rig.cmd(SET_MODE, 129, 6) == MavResult.TEMPORARILY_REJECTED
    rig.run(0.6, setpoint)
    assert rig.cmd(SET_MODE, 129, 6) == MavResult.ACCEPTED  # disarmed OFFBOARD, as in PX4


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, -135.0])
def test_body_velocity_mask_moves_forward_along_heading(yaw_deg: float) -> None:
    rig = Rig(yaw_rad=math.radians(yaw_deg))
    rig.takeoff()
    start = rig.vehicle.state.position_ned.copy()
    start_offboard(rig, body_velocity(0.0))
    rig.run(3.0, body_velocity(2.0))
    moved = rig.vehicle.state.position_ned - start
    heading = math.radians(yaw_deg)
    along = moved[0] * math.cos(heading) + moved[1] * math.sin(heading)
    across = -moved[0] * math.sin(heading) + moved[1] * math.cos(heading)
    assert along > 4.0
    assert abs(across) < 0.2
    assert abs(moved[2]) < 0.2  # altitude held with vz = 0


def test_position_mask_goes_to_the_point() -> None:
    rig = Rig()
    rig.takeoff()
    target = (5.0, -3.0, -4.0)
    start_offboard(rig, position_ned(*target, yaw=math.radians(45)))
    rig.run(10.0, position_ned(*target, yaw=math.radians(45)))
    assert rig.vehicle.state.position_ned == pytest.approx(target, abs=0.2)
    assert rig.vehicle.state.yaw_rad == pytest.approx(math.radians(45), abs=0.05)


def test_setpoints_do_not_move_the_vehicle_outside_offboard() -> None:
    rig = Rig()
    rig.takeoff()
    start = rig.vehicle.state.position_ned.copy()
    rig.run(2.0, body_velocity(3.0))
    assert rig.vehicle.state.position_ned == pytest.approx(start, abs=0.1)


def test_unsupported_mask_is_counted_and_ignored() -> None:
    rig = Rig()
    accel_only = (1, 0x0C3F, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
    assert rig.ap.handle_setpoint(*accel_only, now_s=0.0) is False
    assert rig.ap.unsupported_setpoints == 1
    assert rig.ap.handle_setpoint(*body_velocity(1.0), now_s=0.0) is True


def test_offboard_loss_switches_to_hold_after_com_of_loss_t() -> None:
    rig = Rig()
    rig.takeoff()
    start_offboard(rig, body_velocity(1.0))
    rig.run(2.0, body_velocity(1.0))
    last_sp = rig.t - DT  # the stream's last setpoint was within the last period
    rig.run(0.85)
    assert rig.ap.mode is FlightMode.OFFBOARD, "failsafe before 0.9 s"
    rig.run(0.35)
    assert rig.ap.mode is FlightMode.HOLD, "no failsafe by 1.2 s"
    assert rig.ap.offboard_loss_events == 1
    assert rig.t - last_sp < 1.25
    rig.run(3.0)
    assert float(sum(abs(rig.vehicle.state.velocity_ned))) < 0.1  # it stopped and holds


def test_offboard_loss_action_land_when_configured() -> None:
    rig = Rig(COM_OBL_RC_ACT=4)
    rig.takeoff()
    start_offboard(rig, body_velocity(0.0))
    rig.run(1.5)
    assert rig.ap.mode is FlightMode.LAND


def test_setpoint_statistics_in_offboard() -> None:
    rig = Rig()
    rig.takeoff()
    start_offboard(rig, body_velocity(0.0))
    rig.run(4.0, body_velocity(0.0), sp_period=0.05)
    stats = rig.ap.setpoint_stats(rig.t)
    assert stats.rate_hz == pytest.approx(20.0, rel=0.1)
    assert stats.gap_p99_s == pytest.approx(0.05, abs=0.011)


@pytest.mark.parametrize(
    ("params", "result"),
    [
        ((129, 4, 3), MavResult.ACCEPTED),  # HOLD
        ((129, 3, NAN), MavResult.ACCEPTED),  # POSCTL, sub mode NaN
        ((129, 1), MavResult.DENIED),  # MANUAL needs RC
        ((129, 4, 4), MavResult.DENIED),  # MISSION: none uploaded
        ((129, 42), MavResult.UNSUPPORTED),
        ((NAN, NAN), MavResult.UNSUPPORTED),
    ],
)
def test_set_mode_results(params: tuple, result: MavResult) -> None:
    rig = Rig()
    rig.arm()
    assert rig.cmd(SET_MODE, *params) == result


def test_nan_arm_param_is_denied_and_unknown_command_unsupported() -> None:
    rig = Rig()
    rig.run(1.1)
    assert rig.cmd(ARM) == MavResult.DENIED
    assert rig.cmd(179, 1.0) == MavResult.UNSUPPORTED  # DO_SET_HOME
    assert rig.cmd(31000) == MavResult.UNSUPPORTED


def test_collision_disarms_and_refuses_arming() -> None:
    rig = Rig()
    rig.takeoff()
    rig.ap.report_collision(rig.t)
    assert not rig.ap.armed
    assert rig.ap.landed_state is LandedState.ON_GROUND  # as PX4 reports any disarmed vehicle
    rig.run(2.0)
    assert rig.cmd(ARM, 1.0) == MavResult.DENIED
    assert rig.cmd(ARM, 1.0, 21196.0) == MavResult.DENIED


def test_params_round_trip() -> None:
    rig = Rig()
    assert rig.ap.set_param("MIS_TAKEOFF_ALT", 5.0)
    assert rig.ap.get_param("MIS_TAKEOFF_ALT") == 5.0
    assert not rig.ap.set_param("NO_SUCH_PARAM", 1.0)
    assert rig.ap.get_param("ekf_ready_s") is None

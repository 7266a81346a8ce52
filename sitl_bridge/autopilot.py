"""A PX4-like commander as a pure state machine: arming, modes, offboard and its failsafe.

``Px4Emulator`` owns what a companion computer sees of PX4's commander and navigator and
drives a :class:`~sitl_bridge.vehicle.QuadrotorModel` accordingly. It has no sockets and
no clock: every method takes ``now_s``, the simulated time in seconds, so the real-time
bridge and the tests run the very same logic. It never steps the vehicle; whoever owns
the physics (``SimCore`` or a test loop) does.

What is emulated, and how close it is to PX4, is written up in ``docs/sitl-autopilot.md``.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from sitl_bridge import px4, px4_params
from sitl_bridge.geofence import Geofence, breached
from sitl_bridge.mode_targets import Setpoint, engage_mode, fly_setpoint
from sitl_bridge.px4 import FlightMode, LandedState, MavCmd, MavResult, MavState
from sitl_bridge.px4_params import Px4Config
from sitl_bridge.setpoint_monitor import SetpointMonitor, SetpointStats
from sitl_bridge.vehicle import QuadrotorModel

# Px4Config and SetpointStats live in their own modules and are re-exported from here.
__all__ = ["Px4Config", "Px4Emulator", "SetpointStats"]

logger = logging.getLogger(__name__)


def _nan_to(value: float, default: float) -> float:
    return default if value is None or math.isnan(value) else float(value)


def _as_int(value: float) -> int | None:
    """A float command param read as an integer; None when it cannot be one (NaN, ±inf,
    beyond 32 bits), which PX4 answers with DENIED or UNSUPPORTED rather than acting."""
    if not math.isfinite(value) or abs(value) >= 2.0**32:
        return None
    return int(value)


class Px4Emulator:
    """PX4 commander stand-in for one vehicle. Every method takes simulated ``now_s``."""

    def __init__(
        self,
        vehicle: QuadrotorModel,
        config: Px4Config | None = None,
        boot_s: float = 0.0,
        home_alt_amsl_m: float | None = None,
    ) -> None:
        self.vehicle = vehicle
        # AMSL altitude of home, to read NAV_TAKEOFF's param7; None: param7 is ignored.
        self.home_alt_amsl_m = home_alt_amsl_m
        self.config = config or Px4Config()
        self.boot_s = boot_s
        self.armed = False
        self.mode = FlightMode.HOLD  # PX4 without RC boots into Hold
        self.crashed = False
        self.sensors_healthy = True
        self.home_ned: np.ndarray | None = None
        self.offboard_loss_events = 0
        self.first_offboard_s: float | None = None
        self.unsupported_setpoints = 0
        self.geofence: Geofence | None = None
        self.geofence_breaches = 0
        self.repositions_outside_fence = 0
        self._fence_breached = False
        self._now = boot_s
        self._takeoff_alt_m = self.config.MIS_TAKEOFF_ALT
        self._setpoint: Setpoint | None = None
        self._stream = SetpointMonitor()  # receive times, for stream checks and stats
        self._armed_s: float | None = None
        self._took_off = False
        self._landed_since: float | None = None

    # -- status -------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        """Home set and sensors healthy: what PX4's preflight checks need here."""
        return self.home_ned is not None and self.sensors_healthy and not self.crashed

    @property
    def landed_state(self) -> LandedState:
        # A wreck is down as far as the autopilot knows: PX4's land detector reports
        # landed whenever the vehicle is disarmed, and a crash disarms it.
        on_ground = self.vehicle.state.on_ground or self.crashed
        if self.armed and self.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        if on_ground:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def system_status(self) -> MavState:
        if self.crashed:
            return MavState.EMERGENCY
        return MavState.ACTIVE if self.armed else MavState.STANDBY

    @property
    def custom_mode(self) -> int:
        return self.mode.custom_mode

    @property
    def base_mode(self) -> int:
        return px4.base_mode_for(self.mode, self.armed)

    def offboard_time_s(self, now_s: float | None = None) -> float:
        """Simulated seconds spent in OFFBOARD so far."""
        return self._stream.offboard_time_s(self._now if now_s is None else now_s)

    def setpoint_stats(self, now_s: float | None = None) -> SetpointStats:
        now = self._now if now_s is None else now_s
        return self._stream.stats(now, ignored=self.unsupported_setpoints)

    # -- parameters ---------------------------------------------------------------------
    def param_names(self) -> list[str]:
        return px4_params.param_names(self.config)

    def get_param(self, name: str) -> float | int | None:
        return px4_params.get_param(self.config, name)

    def param_is_int(self, name: str) -> bool:
        return px4_params.param_is_int(name)

    def set_param(self, name: str, value: float) -> bool:
        """Set a PX4 parameter; False for unknown names or non-finite values."""
        if not px4_params.set_param(self.config, name, value):
            return False
        logger.info("param %s set to %s", name, getattr(self.config, name))
        return True

    # -- commands -----------------------------------------------------------------------
    def handle_command(self, command: int, params: tuple[float, ...], now_s: float) -> int:
        """Execute a COMMAND_LONG/COMMAND_INT; returns the MAV_RESULT for its ACK.

        ``params`` holds param1..param7; MAVSDK sends the unused ones as NaN.
        """
        p = tuple(float(x) for x in params) + (math.nan,) * (7 - len(params))
        self._now = now_s
        try:
            cmd = MavCmd(command)
        except ValueError:
            logger.info("command %d unsupported", command)
            return MavResult.UNSUPPORTED
        if cmd is MavCmd.COMPONENT_ARM_DISARM:
            result = self._cmd_arm(p, now_s)
        elif cmd is MavCmd.DO_SET_MODE:
            result = self._cmd_set_mode(p, now_s)
        elif cmd is MavCmd.NAV_TAKEOFF:
            result = self._cmd_takeoff(p[6], now_s)
        elif cmd is MavCmd.NAV_LAND:
            result = self._cmd_land(now_s)
        else:
            result = MavResult.UNSUPPORTED
        logger.info("command %s %s -> %s", cmd.name, p, MavResult(result).name)
        return int(result)

    def _cmd_arm(self, p: tuple[float, ...], now_s: float) -> MavResult:
        if math.isnan(p[0]) or p[0] not in (0.0, 1.0):
            return MavResult.DENIED
        force = _as_int(p[1]) == px4.ARM_DISARM_FORCE_MAGIC
        if p[0] == 1.0:
            if self.armed:
                return MavResult.ACCEPTED
            if self.crashed:
                return MavResult.DENIED
            if not self.ready and not force:
                return MavResult.TEMPORARILY_REJECTED
            if self._outside_fence() and self.config.GF_ACTION != 0 and not force:
                return MavResult.TEMPORARILY_REJECTED  # PX4's geofence pre-arm check
            self._arm(now_s)
            return MavResult.ACCEPTED
        if not self.armed:
            return MavResult.ACCEPTED
        if not self.vehicle.state.on_ground and not force:
            return MavResult.DENIED  # PX4 refuses to stop the motors in flight
        self._disarm("commanded" + (" (forced)" if force else ""))
        return MavResult.ACCEPTED

    def _cmd_set_mode(self, p: tuple[float, ...], now_s: float) -> MavResult:
        base = _as_int(p[0])
        if base is None or not base & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.UNSUPPORTED  # only PX4 custom modes are understood
        main, sub = _as_int(p[1]), _as_int(_nan_to(p[2], 0.0))
        if main is None or sub is None:
            return MavResult.DENIED
        mode = FlightMode.from_main_sub(main, sub)
        if mode is None:
            return MavResult.UNSUPPORTED
        if self.crashed:
            return MavResult.DENIED
        if mode is self.mode:
            return MavResult.ACCEPTED
        if mode is FlightMode.OFFBOARD:
            if not self.offboard_available(now_s):
                return MavResult.TEMPORARILY_REJECTED  # PX4's "mode not available" answer
            self._set_mode(FlightMode.OFFBOARD, now_s)
            return MavResult.ACCEPTED
        if mode in (FlightMode.HOLD, FlightMode.POSCTL):
            if not self.ready:
                return MavResult.TEMPORARILY_REJECTED
            # POSCTL without sticks is a position hold, so it is flown as one.
            self._set_mode(mode, now_s)
            return MavResult.ACCEPTED
        if mode is FlightMode.LAND:
            return self._cmd_land(now_s)
        if mode is FlightMode.TAKEOFF:
            return self._cmd_takeoff(math.nan, now_s)
        return MavResult.DENIED  # known to PX4, not emulated (needs RC, a mission, ...)

    def _cmd_takeoff(self, altitude_amsl_m: float, now_s: float) -> MavResult:
        if self.crashed or not self.armed:
            return MavResult.DENIED
        if not self.ready:
            return MavResult.TEMPORARILY_REJECTED
        alt = self.config.MIS_TAKEOFF_ALT
        if not math.isnan(altitude_amsl_m) and self.home_alt_amsl_m is not None:
            # PX4 reads NAV_TAKEOFF's param7 as AMSL; too low a target falls back.
            rel = altitude_amsl_m - self.home_alt_amsl_m
            alt = rel if rel >= 0.5 else alt
        self._takeoff_alt_m = alt
        self._set_mode(FlightMode.TAKEOFF, now_s)
        return MavResult.ACCEPTED

    def _cmd_land(self, now_s: float) -> MavResult:
        if self.crashed or not self.armed:
            return MavResult.DENIED
        self._set_mode(FlightMode.LAND, now_s)
        return MavResult.ACCEPTED

    # -- setpoints ----------------------------------------------------------------------
    def handle_setpoint(
        self, coordinate_frame: int, type_mask: int, x: float, y: float, z: float,
        vx: float, vy: float, vz: float, yaw: float, yaw_rate: float, now_s: float,
    ) -> bool:  # fmt: skip
        """A SET_POSITION_TARGET_LOCAL_NED; True if understood (and recorded).

        Understood: position (+ optional yaw) in LOCAL_NED, velocity (+ optional yaw
        rate) in LOCAL_NED or a body frame. Anything else is counted and ignored.
        """
        sp = px4.decode_position_target(
            coordinate_frame, type_mask, (x, y, z), (vx, vy, vz), yaw, yaw_rate
        )
        return self._take_setpoint(sp, now_s)

    def handle_attitude_target(
        self, type_mask: int, q: tuple[float, float, float, float], thrust: float, now_s: float
    ) -> bool:
        """A SET_ATTITUDE_TARGET (attitude quaternion + thrust); True if understood."""
        return self._take_setpoint(px4.decode_attitude_target(type_mask, q, thrust), now_s)

    def _take_setpoint(self, sp: Setpoint | None, now_s: float) -> bool:
        self._now = now_s
        if sp is None:
            self.unsupported_setpoints += 1
            return False
        self._stream.record(now_s, in_offboard=self.mode is FlightMode.OFFBOARD)
        self._setpoint = sp
        if self.mode is FlightMode.OFFBOARD and self.armed:
            self._fly_setpoint()
        return True

    def _fly_setpoint(self) -> None:
        cfg = self.config
        fly_setpoint(self.vehicle, self._setpoint, cfg.MPC_THR_HOVER, cfg.attitude_drag_per_s)

    def offboard_available(self, now_s: float) -> bool:
        """PX4's offboard check (commander ``offboardCheck.cpp``): the newest setpoint is
        younger than ``COM_OF_LOSS_T`` and the estimate it needs is valid (position for a
        position setpoint, velocity for a velocity one; attitude is always valid here).
        No history of setpoints is needed: one recent setpoint is enough."""
        last = self._stream.last_s
        if self._setpoint is None or last is None or self.crashed:
            return False
        if not now_s < last + self.config.COM_OF_LOSS_T:
            return False
        return self._setpoint.kind == "attitude" or self.local_estimate_valid

    @property
    def local_estimate_valid(self) -> bool:
        """Local position and velocity valid: the emulated EKF has converged (home set)
        and the sensors are healthy. Estimates are ground truth once valid."""
        return self.home_ned is not None and self.sensors_healthy

    # -- the commander loop -------------------------------------------------------------
    def update(self, now_s: float) -> None:
        """Advance the state machine to ``now_s``: readiness, failsafe, auto modes."""
        self._now = now_s
        st = self.vehicle.state
        if self.home_ned is None and now_s - self.boot_s >= self.config.ekf_ready_s:
            self.home_ned = st.position_ned.copy()
            logger.info("home set at %s (t=%.2f s)", self.home_ned, now_s)
        if not self.armed:
            return
        if self.mode is FlightMode.OFFBOARD:
            last = self._stream.last_s if self._stream.last_s is not None else -math.inf
            if now_s - last >= self.config.COM_OF_LOSS_T:
                self._offboard_lost(now_s)
            elif self._setpoint is not None and self._setpoint.kind != "position":
                self._fly_setpoint()  # keeps NED velocity, yaw and attitude targets fresh
        if self.mode is FlightMode.TAKEOFF:
            target_z = self._home_z() - self._takeoff_alt_m
            if st.position_ned[2] <= target_z + self.config.takeoff_tolerance_m:
                logger.info("takeoff complete at %.2f m", -st.position_ned[2])
                self._set_mode(FlightMode.HOLD, now_s)  # PX4: Takeoff ends in Loiter
        elif self.mode is FlightMode.LAND and not st.on_ground:
            self.vehicle.set_velocity_body(0.0, 0.0, self.config.MPC_LAND_SPEED, 0.0)
        self._check_geofence(now_s)
        if self.armed:
            self._auto_disarm(now_s)

    def _auto_disarm(self, now_s: float) -> None:
        st, cfg = self.vehicle.state, self.config
        if not st.on_ground:
            self._took_off = True
            self._landed_since = None
            return
        if self.mode is FlightMode.TAKEOFF:
            return
        if self._landed_since is None:
            self._landed_since = now_s
        if self._took_off or self.mode is FlightMode.LAND:
            if cfg.COM_DISARM_LAND > 0 and now_s - self._landed_since >= cfg.COM_DISARM_LAND:
                self._disarm("landed")
        elif (
            cfg.COM_DISARM_PRFLT > 0
            and self._armed_s is not None
            and now_s - self._armed_s >= cfg.COM_DISARM_PRFLT
        ):
            self._disarm("no takeoff after arming")

    # -- geofence -----------------------------------------------------------------------
    def set_geofence(self, fence: Geofence | None) -> None:
        """Replace the uploaded fence (None clears it); the breach state starts afresh."""
        self.geofence = fence
        self._fence_breached = False

    def _outside(self, position_ned: np.ndarray) -> bool:
        if self.home_ned is None:
            return False
        cfg = self.config
        return breached(
            self.geofence, tuple(position_ned), tuple(self.home_ned),
            cfg.GF_MAX_HOR_DIST, cfg.GF_MAX_VER_DIST,
        )  # fmt: skip

    def _outside_fence(self) -> bool:
        return self._outside(self.vehicle.state.position_ned)

    def _check_geofence(self, now_s: float) -> None:
        """PX4's geofence failsafe: on the breach (not while it lasts) run GF_ACTION."""
        outside = self.armed and not self.vehicle.state.on_ground and self._outside_fence()
        if outside == self._fence_breached:
            return
        self._fence_breached = outside
        if not outside:
            return
        self.geofence_breaches += 1
        action = self.config.GF_ACTION
        logger.warning(
            "geofence breached at %s (GF_ACTION %d)", self.vehicle.state.position_ned, action
        )
        if action in (2, 3):  # Hold; Return is flown as Hold (no RTL emulated)
            self._set_mode(FlightMode.HOLD, now_s)
            self.vehicle.hold()  # also when already in Hold (a goto flying out of the fence)
        elif action == 4:  # flight termination: motors off
            self._disarm("geofence flight termination")
        elif action == 5:
            self._set_mode(FlightMode.LAND, now_s)

    # -- reposition (goto) --------------------------------------------------------------
    def handle_reposition(
        self,
        north_east: tuple[float, float] | None,
        down: float | None,
        yaw: float | None,
        change_mode: bool,
        now_s: float,
    ) -> int:
        """MAV_CMD_DO_REPOSITION as PX4 (commander + navigator) does it.

        ``north_east`` None keeps the horizontal target, ``down`` None the altitude,
        ``yaw`` None points the nose at the target; all three None stops the vehicle
        where it is. With ``change_mode`` the mode becomes Hold (AUTO.LOITER) and the
        vehicle flies there; without it the target only applies if already in Hold.
        Disarmed, only the mode changes (PX4's navigator ignores the target).
        """
        self._now = now_s
        if self.crashed:
            return int(MavResult.DENIED)
        if change_mode:
            if not self.local_estimate_valid:
                return int(MavResult.TEMPORARILY_REJECTED)
            self._set_mode(FlightMode.HOLD, now_s)
        if self.mode is not FlightMode.HOLD or not self.armed:
            return int(MavResult.ACCEPTED)
        st = self.vehicle.state
        if north_east is None and down is None and yaw is None:
            self.vehicle.hold()  # PX4: all NaN pauses the vehicle where it is
            return int(MavResult.ACCEPTED)
        if north_east is None:
            target = self.vehicle.position_target
            north_east = (float(target[0]), float(target[1]))
        n, e = north_east
        d = down if down is not None else float(st.position_ned[2])
        if self.config.GF_ACTION != 0 and self._outside(np.array([n, e, d])):
            self.repositions_outside_fence += 1
            logger.warning("reposition to (%.1f, %.1f, %.1f) is outside the geofence", n, e, d)
            return int(MavResult.ACCEPTED)  # PX4 acks, then its navigator stays put
        if yaw is None:
            dn, de = n - st.position_ned[0], e - st.position_ned[1]
            yaw = math.atan2(de, dn) if math.hypot(dn, de) > 2.0 else st.yaw_rad
        self.vehicle.set_position(n, e, d, yaw)
        logger.info("reposition to (%.1f, %.1f, %.1f) yaw %.2f", n, e, d, yaw)
        return int(MavResult.ACCEPTED)

    def _offboard_lost(self, now_s: float) -> None:
        self.offboard_loss_events += 1
        action = FlightMode.LAND if self.config.COM_OBL_RC_ACT == 4 else FlightMode.HOLD
        logger.warning(
            "offboard lost: no setpoint for %.2f s, switching to %s",
            now_s - (self._stream.last_s or 0.0),
            action.name,
        )
        self._set_mode(action, now_s)

    def report_collision(self, now_s: float) -> None:
        """The simulator saw a collision: the vehicle is wrecked and stays disarmed."""
        self._now = now_s
        if self.crashed:
            return
        self.crashed = True
        self.vehicle.state.velocity_ned[:] = 0.0
        logger.warning("collision at t=%.2f s: disarming, arming refused from now on", now_s)
        if self.armed:
            self._disarm("crashed")
        self.vehicle.idle()

    # -- transitions --------------------------------------------------------------------
    def _home_z(self) -> float:
        return float(self.home_ned[2]) if self.home_ned is not None else 0.0

    def _set_mode(self, mode: FlightMode, now_s: float) -> None:
        if mode is self.mode:
            return
        if self.mode is FlightMode.OFFBOARD:
            self._stream.offboard_left(now_s)
        logger.info("mode %s -> %s", self.mode.name, mode.name)
        self.mode = mode
        if mode is FlightMode.OFFBOARD:
            self._stream.offboard_entered(now_s)
            if self.first_offboard_s is None:
                self.first_offboard_s = now_s
        self._engage_mode()

    def _engage_mode(self) -> None:
        """Give the vehicle the target that the current mode flies."""
        cfg = self.config
        engage_mode(
            self.vehicle, self.mode, self.armed, self._setpoint,
            self._home_z() - self._takeoff_alt_m, cfg.MPC_LAND_SPEED,
            cfg.MPC_THR_HOVER, cfg.attitude_drag_per_s,
        )  # fmt: skip

    def _arm(self, now_s: float) -> None:
        self.armed = True
        self._armed_s = now_s
        self._took_off = not self.vehicle.state.on_ground
        self._landed_since = None
        logger.info("armed at t=%.2f s in %s", now_s, self.mode.name)
        self._engage_mode()

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._armed_s = None
        logger.info("disarmed (%s) at t=%.2f s", why, self._now)
        self.vehicle.idle()

"""The autopilot's MAVLink 2 link over UDP: telemetry out, commands and setpoints in.

It talks like PX4 SITL on its offboard API port: sysid 1 / compid 1, MAV_TYPE_QUADROTOR,
MAV_AUTOPILOT_PX4, sending to ``host:port`` (14540 by default) so that the companion
listens with MAVSDK ``udpin://0.0.0.0:14540``, and answering whoever writes back. All
behaviour is :class:`~sitl_bridge.autopilot.Px4Emulator`'s; this module only translates.
Input is never trusted: malformed datagrams, CRC errors, unknown ids and messages for
other targets are counted in :attr:`MavlinkEndpoint.stats` and dropped, never raised.
Times are simulated seconds; ``time_boot_ms`` is the simulation clock.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.autopilot import Px4Emulator
from sitl_bridge.px4 import MavCmd, MavResult

logger = logging.getLogger(__name__)

EARTH_RADIUS_M = 6378137.0
_MAX_DATAGRAM = 65535
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
# Default stream intervals in seconds (sim time); PX4's onboard-link rates, roughly.
DEFAULT_INTERVALS_S: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.02,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0 / 30.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0 / 30.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 0.1,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
# Producible on request only (REQUEST_MESSAGE), not streamed by default.
_ON_REQUEST = {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
# PX4 v1.14.0, official release, as AUTOPILOT_VERSION encodes it.
_FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255


@dataclass
class EndpointConfig:
    host: str = "127.0.0.1"  # where the companion listens
    port: int = 14540
    bind_host: str = "0.0.0.0"
    bind_port: int = 0  # local port; 0 = any free one
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0  # AMSL
    system_id: int = 1
    component_id: int = 1


class _UdpWriter:
    """File-like sink that pymavlink's ``MAVLink.send`` writes whole packets into."""

    def __init__(self, sock: socket.socket, address: tuple[str, int], stats: Counter) -> None:
        self.sock, self.address, self.stats = sock, address, stats

    def write(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.address)
            self.stats["tx_packets"] += 1
        except OSError as exc:  # nobody listening yet, buffer full: telemetry is lossy
            self.stats["tx_errors"] += 1
            logger.debug("send failed: %s", exc)


class MavlinkEndpoint:
    """PX4-like MAVLink endpoint around a :class:`Px4Emulator`."""

    def __init__(self, emulator: Px4Emulator, config: EndpointConfig | None = None) -> None:
        self.emulator = emulator
        self.config = cfg = config or EndpointConfig()
        if emulator.home_alt_amsl_m is None:
            emulator.home_alt_amsl_m = cfg.home_alt_m
        self.stats: Counter = Counter()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((cfg.bind_host, cfg.bind_port))
        self.sock.setblocking(False)
        self._writer = _UdpWriter(self.sock, (cfg.host, cfg.port), self.stats)
        self.mav = mavlink.MAVLink(self._writer, cfg.system_id, cfg.component_id)
        self.intervals_s = dict(DEFAULT_INTERVALS_S)
        self._next_due: dict[int, float] = {}
        self._handlers = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_SET": self._on_param_set,
            "PING": self._on_ping,
            "TIMESYNC": self._on_timesync,
            "HEARTBEAT": self._on_heartbeat,
        }
        self.last_peer_heartbeat_s: float | None = None

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    def close(self) -> None:
        self.sock.close()

    # -- input --------------------------------------------------------------------------
    def poll(self, now_s: float) -> int:
        """Handle every datagram waiting on the socket; returns messages handled."""
        handled = 0
        while True:
            try:
                data, _ = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return handled
            except OSError as exc:  # e.g. ICMP port unreachable surfacing on Linux
                self.stats["rx_errors"] += 1
                logger.debug("receive failed: %s", exc)
                continue
            self.stats["rx_datagrams"] += 1
            handled += self._handle_datagram(data, now_s)

    def _handle_datagram(self, data: bytes, now_s: float) -> int:
        # A fresh parser per datagram: a truncated packet must not poison the next one.
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        handled = 0
        try:
            messages = parser.parse_buffer(data) or []
        except Exception as exc:  # robust parsing should not raise; stay alive if it does
            self.stats["malformed"] += 1
            logger.debug("parser raised on %d bytes: %s", len(data), exc)
            return 0
        if parser.buf_len() > 0:
            self.stats["malformed"] += 1  # trailing partial packet
        for msg in messages:
            try:
                handled += self._dispatch(msg, now_s)
            except Exception:  # a handler bug must not take the link down
                self.stats["handler_errors"] += 1
                logger.exception("error handling %s", msg.get_type())
        return handled

    def _dispatch(self, msg: Any, now_s: float) -> int:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            self.stats["crc_errors" if "CRC" in reason else "malformed"] += 1
            return 0
        if mtype.startswith("UNKNOWN_"):
            self.stats["unknown_msgid"] += 1
            return 0
        self.stats["rx_messages"] += 1
        handler = self._handlers.get(mtype)
        if handler is None:
            self.stats["unhandled"] += 1
            return 0
        if hasattr(msg, "target_system") and not self._for_us(msg):
            self.stats["foreign_target"] += 1
            return 0
        handler(msg, now_s)
        return 1

    def _for_us(self, msg: Any) -> bool:
        if msg.get_type() == "PING":
            return msg.target_system in (0, self.config.system_id)
        comp = getattr(msg, "target_component", 0)
        return msg.target_system == self.config.system_id and comp in (
            0,
            self.config.component_id,
        )

    def _on_command_long(self, msg: Any, now_s: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
        self._command(msg, params + (msg.param7,), now_s)

    def _on_command_int(self, msg: Any, now_s: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y))
        self._command(msg, params + (msg.z,), now_s)

    def _command(self, msg: Any, params: tuple[float, ...], now_s: float) -> None:
        self.stats["commands"] += 1
        if msg.command == MavCmd.REQUEST_MESSAGE:
            result, follow_up = self._request_message(params[0])
        elif msg.command == MavCmd.SET_MESSAGE_INTERVAL:
            result, follow_up = self._set_interval(params[0], params[1]), None
        else:
            result, follow_up = self.emulator.handle_command(msg.command, params, now_s), None
        self.mav.send(
            self.mav.command_ack_encode(
                msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )
        if follow_up is not None:  # PX4 acks first, then sends the requested message
            self._send_message(follow_up, now_s)

    def _request_message(self, msg_id: float) -> tuple[int, int | None]:
        if not math.isfinite(msg_id):
            return MavResult.DENIED, None
        mid = int(msg_id)
        if mid not in DEFAULT_INTERVALS_S and mid not in _ON_REQUEST:
            return MavResult.UNSUPPORTED, None
        if mid == mavlink.MAVLINK_MSG_ID_HOME_POSITION and self.emulator.home_ned is None:
            return MavResult.TEMPORARILY_REJECTED, None
        return MavResult.ACCEPTED, mid

    def _set_interval(self, msg_id: float, interval_us: float) -> int:
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return MavResult.DENIED
        mid = int(msg_id)
        if mid not in DEFAULT_INTERVALS_S and mid not in _ON_REQUEST:
            return MavResult.UNSUPPORTED
        if interval_us < 0:  # -1: stop the stream
            self.intervals_s[mid] = math.inf
        elif interval_us == 0:  # 0: back to the default rate
            self.intervals_s[mid] = DEFAULT_INTERVALS_S.get(mid, math.inf)
        else:
            self.intervals_s[mid] = interval_us * 1e-6
        self._next_due.pop(mid, None)
        logger.info("message %d interval set to %s s", mid, self.intervals_s[mid])
        return MavResult.ACCEPTED

    def _on_setpoint(self, msg: Any, now_s: float) -> None:
        self.stats["setpoints"] += 1
        self.emulator.handle_setpoint(
            msg.coordinate_frame, msg.type_mask, msg.x, msg.y, msg.z,
            msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate, now_s,
        )  # fmt: skip

    def _param_value(self, name: str) -> None:
        names = self.emulator.param_names()
        value = self.emulator.get_param(name)
        if self.emulator.param_is_int(name):
            # PX4 encodes integers bytewise in the float field (MAVLink param union).
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            ptype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        self.mav.send(
            self.mav.param_value_encode(name.encode(), wire, ptype, len(names), names.index(name))
        )

    def _param_name(self, msg: Any) -> str | None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        names = self.emulator.param_names()
        index = getattr(msg, "param_index", -1)
        if index >= 0:
            return names[index] if index < len(names) else None
        return name if name in names else None

    def _on_param_read(self, msg: Any, now_s: float) -> None:
        name = self._param_name(msg)
        if name is None:
            self.stats["unknown_params"] += 1  # PX4 stays silent too
            return
        self._param_value(name)

    def _on_param_list(self, msg: Any, now_s: float) -> None:
        for name in self.emulator.param_names():
            self._param_value(name)

    def _on_param_set(self, msg: Any, now_s: float) -> None:
        name = self._param_name(msg)
        if name is None:
            self.stats["unknown_params"] += 1
            return
        value = msg.param_value
        if self.emulator.param_is_int(name) and msg.param_type == mavlink.MAV_PARAM_TYPE_INT32:
            value = struct.unpack("<i", struct.pack("<f", value))[0]
        self.emulator.set_param(name, float(value))
        self._param_value(name)  # the echo is the acknowledgement

    def _on_ping(self, msg: Any, now_s: float) -> None:
        if msg.target_system == 0:  # a request; replies carry the requester as target
            self.mav.send(
                self.mav.ping_encode(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _on_timesync(self, msg: Any, now_s: float) -> None:
        if msg.tc1 == 0:
            self.mav.send(self.mav.timesync_encode(int(now_s * 1e9), msg.ts1))

    def _on_heartbeat(self, msg: Any, now_s: float) -> None:
        self.last_peer_heartbeat_s = now_s

    # -- output -------------------------------------------------------------------------
    def send_due(self, now_s: float) -> None:
        """Send every stream whose interval has elapsed (sim time)."""
        for mid, interval in self.intervals_s.items():
            if not math.isfinite(interval):
                continue
            due = self._next_due.get(mid, now_s)
            if now_s + 1e-9 >= due:
                self._send_message(mid, now_s)
                # Schedule from the due time so rates do not drift; skip missed slots.
                nxt = due + interval
                self._next_due[mid] = nxt if nxt > now_s else now_s + interval

    def _send_message(self, mid: int, now_s: float) -> None:
        builder = _BUILDERS.get(mid)
        msg = builder(self, now_s) if builder is not None else None
        if msg is not None:
            self.mav.send(msg)

    # -- telemetry builders: vehicle state -> MAVLink messages ---------------------------
    def _geodetic(self) -> tuple[int, int, float]:
        """(lat degE7, lon degE7, alt m AMSL) of the vehicle, flat-earth around home."""
        cfg = self.config
        n, e, d = self.emulator.vehicle.state.position_ned
        lat = cfg.home_lat_deg + math.degrees(n / EARTH_RADIUS_M)
        lon = cfg.home_lon_deg + math.degrees(
            e / (EARTH_RADIUS_M * math.cos(math.radians(cfg.home_lat_deg)))
        )
        return round(lat * 1e7), round(lon * 1e7), cfg.home_alt_m - float(d)

    def _heartbeat(self, now_s: float) -> Any:
        em = self.emulator
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
            em.base_mode, em.custom_mode, int(em.system_status),
        )  # fmt: skip

    def _sys_status(self, now_s: float) -> Any:
        em = self.emulator
        health = _SENSORS if em.sensors_healthy else 0
        present = _SENSORS | mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if em.ready:  # PX4 sets the pre-arm bit's health when the checks pass
            health |= mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return self.mav.sys_status_encode(
            present, present, health, 250, 16200, 500, 90, 0, 0, 0, 0, 0, 0
        )

    def _attitude(self, now_s: float) -> Any:
        st = self.emulator.vehicle.state
        roll, pitch = st.roll_pitch()
        return self.mav.attitude_encode(
            _boot_ms(now_s), roll, pitch, st.yaw_rad, 0.0, 0.0, st.yaw_rate_rad_s
        )

    def _local_position(self, now_s: float) -> Any:
        st = self.emulator.vehicle.state
        return self.mav.local_position_ned_encode(
            _boot_ms(now_s), *map(float, st.position_ned), *map(float, st.velocity_ned)
        )

    def _global_position(self, now_s: float) -> Any:
        st = self.emulator.vehicle.state
        lat, lon, alt = self._geodetic()
        rel = alt - self.config.home_alt_m - self._home_height()
        vn, ve, vd = (round(v * 100) for v in st.velocity_ned)
        hdg = round(math.degrees(st.yaw_rad) * 100) % 36000
        return self.mav.global_position_int_encode(
            _boot_ms(now_s), lat, lon, round(alt * 1000), round(rel * 1000), vn, ve, vd, hdg
        )

    def _home_height(self) -> float:
        home = self.emulator.home_ned
        return 0.0 if home is None else -float(home[2])

    def _home_position(self, now_s: float) -> Any:
        home = self.emulator.home_ned
        if home is None:
            return None
        cfg = self.config
        lat = cfg.home_lat_deg + math.degrees(home[0] / EARTH_RADIUS_M)
        lon = cfg.home_lon_deg + math.degrees(
            home[1] / (EARTH_RADIUS_M * math.cos(math.radians(cfg.home_lat_deg)))
        )
        alt_mm = round((cfg.home_alt_m - float(home[2])) * 1000)
        x, y, z = map(float, home)
        return self.mav.home_position_encode(
            round(lat * 1e7), round(lon * 1e7), alt_mm, x, y, z, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, int(now_s * 1e6),
        )  # fmt: skip

    def _extended_sys_state(self, now_s: float) -> Any:
        return self.mav.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.emulator.landed_state)
        )

    def _gps_raw(self, now_s: float) -> Any:
        st = self.emulator.vehicle.state
        lat, lon, alt = self._geodetic()
        speed = math.hypot(st.velocity_ned[0], st.velocity_ned[1])
        cog = round(math.degrees(math.atan2(st.velocity_ned[1], st.velocity_ned[0])) * 100)
        return self.mav.gps_raw_int_encode(
            int(now_s * 1e6), mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, round(alt * 1000),
            80, 120, round(speed * 100), cog % 36000, 12,
        )  # fmt: skip

    def _altitude(self, now_s: float) -> Any:
        _, _, amsl = self._geodetic()
        local = -float(self.emulator.vehicle.state.position_ned[2])
        rel = local - self._home_height()
        return self.mav.altitude_encode(int(now_s * 1e6), amsl, amsl, local, rel, math.nan, rel)

    def _battery(self, now_s: float) -> Any:
        cells = [4050] * 4 + [65535] * 6  # a 4S pack; unused cells are UINT16_MAX
        return self.mav.battery_status_encode(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
            cells, 500, -1, -1, 90,
        )  # fmt: skip

    def _autopilot_version(self, now_s: float) -> Any:
        return self.mav.autopilot_version_encode(
            _CAPABILITIES, _FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
            0, 0, 1,
        )  # fmt: skip


def _boot_ms(now_s: float) -> int:
    return int(now_s * 1000.0) & 0xFFFFFFFF


_BUILDERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: MavlinkEndpoint._heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: MavlinkEndpoint._sys_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: MavlinkEndpoint._attitude,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: MavlinkEndpoint._local_position,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: MavlinkEndpoint._global_position,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: MavlinkEndpoint._home_position,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: MavlinkEndpoint._extended_sys_state,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: MavlinkEndpoint._gps_raw,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: MavlinkEndpoint._altitude,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: MavlinkEndpoint._battery,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: MavlinkEndpoint._autopilot_version,
}

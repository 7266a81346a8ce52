"""The real-time SITL bridge: SimCore + PX4 emulator + MAVLink endpoint + camera feed.

``run_bridge`` paces the simulation against the wall clock times a speed factor. Each
physics tick it drains MAVLink input, advances the commander, steps the world, reports
collisions, sends due telemetry and publishes the new camera frame. Deadlines are
computed from the start (tick k is due at ``k * dt / speed``), so sleeping never
accumulates drift; when the host falls behind it catches up a bounded number of ticks and
then re-bases the clock instead of spiralling.

The *episode* (what the evaluations score) ends on a collision, on leaving the road, or
on the flight time limit; the bridge records how, and by default goes on being an
autopilot until it is stopped, as PX4 SITL does: a client's script never loses its
vehicle because it flew off the test road. ``end_on`` names the episode ends that also
end the bridge (the demo and the tests ask for them); after one of those, or after a
stop signal, MAVLink is served ``grace_s`` more wall seconds so the companion can land
and disarm. The result is written as soon as the episode ends (so a supervisor such as
``codrone demo`` can react while the bridge still serves) and again at exit.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl_bridge.autopilot import Px4Config, Px4Emulator
from sitl_bridge.camera import CameraConfig
from sitl_bridge.camera_feed import FrameFeedServer
from sitl_bridge.mavlink_endpoint import EndpointConfig, MavlinkEndpoint
from sitl_bridge.mavlink_signing import SigningConfig, load_key
from sitl_bridge.sim import END_COLLISION, END_DEVIATION, END_TIME_LIMIT, SimConfig, SimCore
from sitl_bridge.world import (
    WORLD_DIFFICULTIES,
    WorldSpec,
    generate_world,
    straight_world,
    wall_world,
)

logger = logging.getLogger(__name__)

_MAX_CATCHUP_TICKS = 20  # ticks run back to back before the clock is re-based
_TRAJECTORY_PERIOD_S = 0.5  # sim s between trajectory samples in the result
_CONTACT_GAP_S = 0.5  # sim s without contact before the next one counts as a new collision
# ``--end-on`` names -> the episode end reasons they stand for.
END_ON_NAMES = {"collision": END_COLLISION, "deviation": END_DEVIATION,
                "time-limit": END_TIME_LIMIT}  # fmt: skip


@dataclass
class BridgeConfig:
    """Everything ``run_bridge`` needs. Times in seconds; ``speed`` is sim s per wall s."""

    seed: int = 0
    difficulty: str = "medium"
    world: str | None = None  # None: generate from seed; "straight" / "wall"; or a JSON file
    speed: float = 1.0
    mavlink_host: str = "127.0.0.1"
    mavlink_port: int = 14540
    mavlink_bind_port: int = 0
    camera_host: str = "127.0.0.1"
    camera_port: int = 5600
    time_limit_s: float | None = None  # sim s of flight, counted from the first OFFBOARD
    result_path: str | None = None
    grace_s: float = 3.0  # wall s of MAVLink service after the episode ends
    status_period_s: float = 5.0  # wall s between status log lines
    physics_hz: float = 100.0
    camera: CameraConfig = field(default_factory=CameraConfig)
    deviation_margin_m: float = 3.0
    px4: Px4Config = field(default_factory=Px4Config)
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    signing_key_path: str | None = None  # MAVLink 2 signing key file; None: signing off
    accept_unsigned: bool = False  # with a key: still act on unsigned messages
    # Episode end reasons that end the bridge too; empty: serve until stopped.
    end_on: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        if not self.speed > 0.0:
            raise ValueError(f"speed must be positive, got {self.speed}")
        if self.time_limit_s is not None and not self.time_limit_s > 0.0:
            raise ValueError(f"time_limit_s must be positive or None, got {self.time_limit_s}")
        self.end_on = frozenset(self.end_on)
        unknown = self.end_on - set(END_ON_NAMES.values())
        if unknown:
            raise ValueError(f"end_on: unknown episode ends {sorted(unknown)}")
        if END_TIME_LIMIT in self.end_on and self.time_limit_s is None:
            raise ValueError("ending on the time limit needs a time limit (--time-limit)")


def parse_end_on(text: str) -> frozenset[str]:
    """``"collision,deviation,time-limit"`` -> the end reasons; ValueError on a bad name."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in END_ON_NAMES]
    if bad or not names:
        raise ValueError(
            f"--end-on takes a comma-separated list of {', '.join(END_ON_NAMES)}; got {text!r}"
        )
    return frozenset(END_ON_NAMES[n] for n in names)


def load_world(config: BridgeConfig) -> WorldSpec:
    """The world a config names: a test world, a JSON file, or a generated one."""
    if config.world is None:
        return generate_world(config.seed, config.difficulty)
    if config.world == "straight":
        return straight_world()
    if config.world == "wall":
        return wall_world()
    return WorldSpec.from_json(Path(config.world).read_text(encoding="utf-8"))


def write_json_atomic(path: str | os.PathLike, data: dict[str, Any]) -> None:
    """Write JSON so readers see the old file or the whole new one, never half of it."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, target)


class _Episode:
    """Flight metrics gathered tick by tick until the episode ends."""

    def __init__(self) -> None:
        self.collisions = 0
        self.collisions_after_end = 0  # onsets while the autopilot served on
        self.max_lateral_m = 0.0
        self.end_t_s: float | None = None
        self.trajectory: list[tuple[float, float, float]] = []  # (t, north, east), sim s / m
        self._last_contact_s = -math.inf

    def is_onset(self, truth: Any) -> bool:
        """A new contact: the first after ``_CONTACT_GAP_S`` without one. A bump moves
        the vehicle back out each tick while it presses on, so contact flickers."""
        return bool(truth.collision) and truth.t_s - self._last_contact_s > _CONTACT_GAP_S

    def observe(self, truth: Any) -> None:
        onset = self.is_onset(truth)
        if truth.collision:
            self._last_contact_s = truth.t_s
        if self.end_t_s is not None:
            self.collisions_after_end += int(onset)
            return
        self.collisions += int(onset)
        if not self.trajectory or truth.t_s - self.trajectory[-1][0] >= _TRAJECTORY_PERIOD_S:
            north, east, _ = truth.position_ned
            self.trajectory.append((round(truth.t_s, 2), round(north, 2), round(east, 2)))
        self.max_lateral_m = max(self.max_lateral_m, abs(truth.lateral_offset_m))


def run_bridge(
    config: BridgeConfig,
    stop_event: threading.Event | None = None,
    on_ready: Callable[[dict[str, int]], None] | None = None,
) -> dict[str, Any]:
    """Serve one episode in real time (× ``config.speed``); returns the result dict.

    Serves until SIGINT/SIGTERM (when run in the main thread) or ``stop_event``, then
    ``grace_s``; an episode end named in ``config.end_on`` (collision, deviation, the
    flight time limit) also ends it after ``grace_s``. ``on_ready`` gets the bound ports.
    """
    stop = stop_event or threading.Event()
    hard_stop = threading.Event()  # a second signal: skip the grace
    world = load_world(config)
    sim = SimCore(
        world,
        SimConfig(
            config.physics_hz, config.camera, config.deviation_margin_m, None,
            # Ending on a collision keeps the evaluations' rule, a crash; serving on, a
            # contact is a bump that PX4 flies on from (see docs/sitl-autopilot.md).
            bump_on_collision=END_COLLISION not in config.end_on,
        ),
    )  # fmt: skip
    emulator = Px4Emulator(sim.vehicle, config.px4, sim.t_s, config.home_alt_m)
    signing = None
    if config.signing_key_path is not None:
        signing = SigningConfig(load_key(config.signing_key_path), config.accept_unsigned)
    endpoint = MavlinkEndpoint(
        emulator,
        EndpointConfig(
            host=config.mavlink_host,
            port=config.mavlink_port,
            bind_port=config.mavlink_bind_port,
            home_lat_deg=config.home_lat_deg,
            home_lon_deg=config.home_lon_deg,
            home_alt_m=config.home_alt_m,
            signing=signing,
        ),
    )
    feed: FrameFeedServer | None = None
    restore = _install_signal_handlers(stop, hard_stop)
    try:
        feed = FrameFeedServer(config.camera_host, config.camera_port)
        ports = {"mavlink_local_port": endpoint.local_port, "camera_port": feed.port}
        logger.info(
            "bridge up: world seed=%d %s, speed x%.2f, MAVLink -> %s:%d, camera tcp %d",
            world.seed, world.difficulty, config.speed, config.mavlink_host,
            config.mavlink_port, feed.port,
        )  # fmt: skip
        if on_ready is not None:
            on_ready(ports)

        def on_end(episode: _Episode, behind: int) -> None:
            if config.result_path:
                write_json_atomic(
                    config.result_path,
                    _result(config, world, sim, emulator, endpoint, feed, episode, behind),
                )

        episode, behind = _loop(config, sim, emulator, endpoint, feed, stop, hard_stop, on_end)
        result = _result(config, world, sim, emulator, endpoint, feed, episode, behind)
    finally:
        restore()
        if feed is not None:
            feed.close()
        endpoint.close()
        sim.close()
    if config.result_path:
        write_json_atomic(config.result_path, result)
        logger.info("result written to %s", config.result_path)
    return result


def _loop(
    config: BridgeConfig,
    sim: SimCore,
    emulator: Px4Emulator,
    endpoint: MavlinkEndpoint,
    feed: FrameFeedServer,
    stop: threading.Event,
    hard_stop: threading.Event,
    on_end: Callable[[_Episode, int], None],
) -> tuple[_Episode, int]:
    episode = _Episode()
    wall_per_tick = sim.dt_s / config.speed
    wall0 = time.monotonic()
    ticks = 0
    behind = 0
    grace_until: float | None = None
    ended_by_stop = False  # the grace began with a stop signal, not with an --end-on end
    next_status = wall0 + config.status_period_s
    while True:
        now = time.monotonic()
        if grace_until is not None and (
            now >= grace_until
            or hard_stop.is_set()
            or (stop.is_set() and not ended_by_stop)  # a stop after an --end-on end ends it
        ):
            return episode, behind
        due = int((now - wall0) / wall_per_tick)
        if due - ticks > _MAX_CATCHUP_TICKS:
            behind += 1
            lag_ms = 1e3 * (due - ticks) * wall_per_tick
            logger.warning("%.0f ms behind real time: dropping the backlog", lag_ms)
            wall0 = now - ticks * wall_per_tick
            due = ticks + 1
        while ticks < due:
            _tick(config, sim, emulator, endpoint, feed, episode)
            ticks += 1
        if episode.end_t_s is None and (sim.done or stop.is_set()):
            sim.end_episode("stopped")  # no-op when the sim already ended it
            episode.end_t_s = sim.t_s
            ends_bridge = sim.end_reason in config.end_on or stop.is_set()
            logger.info(
                "episode ended: %s at t=%.2f s; %s", sim.end_reason, sim.t_s,
                "serving MAVLink for the grace" if ends_bridge
                else "the autopilot goes on until stopped",
            )  # fmt: skip
            on_end(episode, behind)
            if ends_bridge:
                ended_by_stop = stop.is_set()
                grace_until = time.monotonic() + config.grace_s
        elif grace_until is None and stop.is_set():  # stopped after an episode end it outlived
            ended_by_stop = True
            grace_until = time.monotonic() + config.grace_s
        if now >= next_status:
            next_status += config.status_period_s
            _log_status(sim, emulator, endpoint)
        sleep = wall0 + (ticks + 1) * wall_per_tick - time.monotonic()
        if sleep > 0:
            time.sleep(sleep)


def _tick(
    config: BridgeConfig,
    sim: SimCore,
    emulator: Px4Emulator,
    endpoint: MavlinkEndpoint,
    feed: FrameFeedServer,
    episode: _Episode,
) -> None:
    endpoint.poll(sim.t_s)
    emulator.update(sim.t_s)
    step = sim.step()
    truth = step.truth
    if truth.collision and END_COLLISION in config.end_on:
        emulator.report_collision(sim.t_s)  # a crash: disarmed, EMERGENCY
    elif episode.is_onset(truth):
        logger.warning(
            "t=%.2f s: bumped into %s; stopped against it, still flying", sim.t_s,
            truth.hit_kind,
        )  # fmt: skip
    episode.observe(truth)
    limit = config.time_limit_s
    first = emulator.first_offboard_s
    if limit is not None and first is not None and sim.t_s - first >= limit - 1e-9:
        sim.end_episode("time_limit")
    endpoint.send_due(sim.t_s)
    if step.frame is not None:
        feed.publish(step.frame, time.time())


def _log_status(sim: SimCore, emulator: Px4Emulator, endpoint: MavlinkEndpoint) -> None:
    truth, st = sim.last_truth, emulator.setpoint_stats(sim.t_s)
    logger.info(
        "t=%.1f s mode=%s armed=%s alt=%.1f m dist=%.1f m lat=%+.2f m sp=%.1f Hz "
        "losses=%d rx=%d bad=%d",
        sim.t_s, emulator.mode.name, emulator.armed, -truth.position_ned[2],
        truth.distance_m, truth.lateral_offset_m, st.rate_hz,
        emulator.offboard_loss_events, endpoint.stats["rx_messages"],
        endpoint.stats["malformed"] + endpoint.stats["crc_errors"],
    )  # fmt: skip


def _result(
    config: BridgeConfig,
    world: WorldSpec,
    sim: SimCore,
    emulator: Px4Emulator,
    endpoint: MavlinkEndpoint,
    feed: FrameFeedServer,
    episode: _Episode,
    behind: int,
) -> dict[str, Any]:
    end_t = episode.end_t_s if episode.end_t_s is not None else sim.t_s
    first = emulator.first_offboard_s
    sp = emulator.setpoint_stats(end_t)
    truth = sim.last_truth
    counters = (
        "malformed", "crc_errors", "unknown_msgid", "foreign_target", "commands",
        "handler_errors", "unsigned_rejected", "bad_signature", "replayed", "signed_accepted",
        "missions_unsupported", "fence_uploads_refused",
    )  # fmt: skip
    return {
        "world_seed": world.seed,
        "difficulty": world.difficulty,
        "world": config.world or "generated",
        "end_reason": sim.end_reason,
        "flight_duration_s": max(0.0, end_t - first) if first is not None else 0.0,
        "sim_time_s": end_t,
        "served_until_s": sim.t_s,  # sim time the autopilot was still running (at exit)
        "end_on": sorted(config.end_on),
        "distance_m": truth.distance_m,
        "max_lateral_offset_m": episode.max_lateral_m,
        "setpoint_rate_hz": sp.rate_hz,
        "setpoint_gap_p99_s": sp.gap_p99_s,
        "setpoint_gap_max_s": sp.gap_max_s,
        "setpoints_in_offboard": sp.in_offboard,
        "setpoints_ignored": sp.ignored,
        "offboard_loss_events": emulator.offboard_loss_events,
        "geofence_breaches": emulator.geofence_breaches,
        "collisions": episode.collisions,
        "collisions_after_end": episode.collisions_after_end,
        # The kind of the first obstacle the airframe touched (None: none, or the cliff).
        "hit_obstacle_kind": (
            world.obstacles[sim.hit_obstacle].kind if sim.hit_obstacle is not None else None
        ),
        "mavlink": {name: int(endpoint.stats[name]) for name in counters},
        "frames_published": feed.frames_published,
        "frames_dropped": feed.frames_dropped,
        "speed": config.speed,
        "behind_events": behind,
        "final_mode": emulator.mode.name,
        "armed_at_end": emulator.armed,
        "finite": all(math.isfinite(v) for v in truth.position_ned),
        "trajectory_t_north_east": episode.trajectory,
    }


def _install_signal_handlers(
    stop: threading.Event, hard_stop: threading.Event
) -> Callable[[], None]:
    """SIGINT/SIGTERM end the episode; a second one skips the grace. Main thread only."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum: int, _frame: object) -> None:
        (hard_stop if stop.is_set() else stop).set()
        logger.info("signal %d: %s", signum, "stopping now" if hard_stop.is_set() else "stopping")

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, previous in old.items():
            signal.signal(sig, previous)

    return restore


def add_sitl_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``codrone sitl`` options."""
    parser.add_argument("--seed", type=int, default=0, help="world seed")
    parser.add_argument(
        "--difficulty", default="medium", choices=WORLD_DIFFICULTIES,
        help="a level (easy, medium, hard) or a mix (novel, dynamic, verge, mixed)",
    )  # fmt: skip
    parser.add_argument(
        "--world", default=None, help="'straight', 'wall' or a world JSON file (default: seed)"
    )
    parser.add_argument("--speed", type=float, default=1.0, help="sim seconds per wall second")
    parser.add_argument(
        "--time-limit", type=float, default=None,
        help="flight time limit, sim s from the first OFFBOARD: ends the episode (recorded); "
        "ends the bridge only with --end-on time-limit",
    )  # fmt: skip
    parser.add_argument("--mavlink-host", default="127.0.0.1", help="companion address")
    parser.add_argument("--mavlink-port", type=int, default=14540, help="companion UDP port")
    parser.add_argument("--camera-host", default="127.0.0.1", help="camera feed bind address")
    parser.add_argument("--camera-port", type=int, default=5600, help="camera feed TCP port")
    parser.add_argument(
        "--end-on", type=_end_on_arg, default=frozenset(), metavar="ENDS",
        help="end the bridge when the episode ends this way: a comma-separated list of "
        "collision, deviation, time-limit (default: record the end, keep serving)",
    )  # fmt: skip
    parser.add_argument(
        "--grace", type=float, default=3.0,
        help="wall s served after a stop signal or an --end-on end",
    )  # fmt: skip
    parser.add_argument("--result", default=None, help="write the result JSON here")
    parser.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key file (32 bytes as hex or base64): sign and verify",
    )
    parser.add_argument(
        "--accept-unsigned",
        action="store_true",
        help="with --signing-key: still act on unsigned messages (PX4 MAV_SIGN_CFG=0)",
    )


def _end_on_arg(text: str) -> frozenset[str]:
    try:
        return parse_end_on(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run_sitl_cli(args: argparse.Namespace) -> int:
    """Run the bridge from parsed ``add_sitl_arguments`` options; prints a summary."""
    try:
        config = BridgeConfig(
            seed=args.seed,
            difficulty=args.difficulty,
            world=args.world,
            speed=args.speed,
            time_limit_s=args.time_limit,
            mavlink_host=args.mavlink_host,
            mavlink_port=args.mavlink_port,
            camera_host=args.camera_host,
            camera_port=args.camera_port,
            grace_s=args.grace,
            result_path=args.result,
            signing_key_path=args.signing_key,
            accept_unsigned=args.accept_unsigned,
            end_on=args.end_on,
        )
        load_world(config)  # fail here, with a clear message, not half-way through start-up
        if config.signing_key_path is not None:
            load_key(config.signing_key_path)
    except (OSError, ValueError) as exc:
        logger.error("cannot start the bridge: %s", exc)
        return 2
    result = run_bridge(config)
    print(
        f"sitl: {result['end_reason']} after {result['flight_duration_s']:.1f} s of flight, "
        f"{result['distance_m']:.1f} m, setpoints {result['setpoint_rate_hz']:.1f} Hz "
        f"(p99 gap {result['setpoint_gap_p99_s']:.3f} s), "
        f"{result['offboard_loss_events']} offboard losses; "
        f"served until t={result['served_until_s']:.1f} s"
    )
    return 0

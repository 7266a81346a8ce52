"""How fast the simulated-time core runs: physics plus a 200x200 camera.

Flies a privileged road follower (it reads the road and the obstacle list, not the
camera) at 2 m/s and 2 m altitude through a generated world, as fast as the CPU allows,
and times physics ticks and camera renders apart. Run::

    taskset -c 0 .venv/bin/python -m codrone.bench.sim --seconds 30 --seed 0

The wall clock lives here, never in :mod:`sitl_bridge.sim`.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Iterator

import numpy as np

from sitl_bridge.camera import CameraConfig
from sitl_bridge.frames import yaw_world_to_ned
from sitl_bridge.road import Road
from sitl_bridge.sim import SimConfig, SimCore
from sitl_bridge.vehicle import wrap_pi
from sitl_bridge.world import WORLD_DIFFICULTIES, WorldSpec, generate_world

CRUISE_M_S = 2.0
ALTITUDE_M = 2.0
_LOOKAHEAD_M = 12.0  # the follower lines up for an obstacle this far ahead


def _blockages(world: WorldSpec, road: Road) -> list[tuple[float, float, float]]:
    """(s, lateral_lo, lateral_hi) of each on-road obstacle's footprint, sorted by s."""
    out = []
    for o in world.obstacles:
        if not o.on_road:
            continue
        pts = [road.project(float(x), float(y)) for x, y in o.corners()]
        lats = [q.lateral_m for q in pts]
        out.append((statistics.fmean(q.s_m for q in pts), min(lats), max(lats)))
    return sorted(out)


def follower_setpoint(
    sim: SimCore, blockages: list[tuple[float, float, float]]
) -> tuple[float, float, float, float]:
    """Body velocity (fwd, right, down m/s) and yaw rate (rad/s) that follow the road and
    steer through the widest free gap beside the next on-road obstacle."""
    truth = sim.last_truth
    s = truth.distance_m
    hw = sim.road.half_width_m
    target = 0.0
    for bs, lo, hi in blockages:
        if bs < s - 1.0:
            continue
        if bs <= s + _LOOKAHEAD_M:
            left_gap, right_gap = lo + hw, hw - hi
            target = (lo - hw) / 2.0 if left_gap >= right_gap else (hi + hw) / 2.0
        break
    right = float(np.clip(1.2 * (target - truth.lateral_offset_m), -1.5, 1.5))
    heading_ned = yaw_world_to_ned(sim.road.point_at(s + 3.0)[2])
    yaw_rate = float(np.clip(2.0 * wrap_pi(heading_ned - truth.yaw_rad), -1.0, 1.0))
    return CRUISE_M_S, right, 0.0, yaw_rate


def follower_views(sim: SimCore, world: WorldSpec, seconds: float,
                   every_s: float) -> Iterator[None]:  # fmt: skip
    """Climb to ``ALTITUDE_M``, then fly the road follower for ``seconds`` of simulated
    time, yielding every ``every_s`` simulated seconds (the caller renders or times there)."""
    blockages = _blockages(world, sim.road)
    sim.vehicle.set_position(0.0, 0.0, -ALTITUDE_M)
    while abs(sim.vehicle.state.altitude_m - ALTITUDE_M) > 0.02:
        sim.step()
    next_view, t_end = sim.t_s, sim.t_s + seconds
    while sim.t_s < t_end and not sim.done:
        sim.vehicle.set_velocity_body(*follower_setpoint(sim, blockages))
        sim.step()
        if sim.t_s + 1e-9 < next_view:
            continue
        next_view += every_s
        yield


def _render_ms(sim: SimCore, n: int) -> float:
    sim.render()  # first frame warms caches
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        sim.render()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def bench_sim(
    sim_seconds: float = 30.0, seed: int = 0, difficulty: str = "medium", camera_hz: float = 10.0
) -> dict:
    """Fly ``sim_seconds`` of simulated time; return timings (ms, s) and counts.

    ``realtime_factor`` is simulated seconds per wall second for the whole loop (physics,
    camera at ``camera_hz``, follower). ``render_ms_*`` are per frame; ``full_world_*``
    render the same start view with the whole world in the client, for comparison.
    """
    world = generate_world(seed, difficulty)
    config = SimConfig(camera=CameraConfig(rate_hz=camera_hz))
    with SimCore(world, config) as sim:
        blockages = _blockages(world, sim.road)
        # Take off first (untimed): the benchmark is about cruising.
        sim.vehicle.set_position(0.0, 0.0, -ALTITUDE_M)
        while abs(sim.vehicle.state.altitude_m - ALTITUDE_M) > 0.02:
            sim.step()
        render_start = _render_ms(sim, 20)
        bodies_start = sim.body_count()
        with SimCore(world, SimConfig(window_behind_m=1e9, window_ahead_m=1e9)) as full:
            full.vehicle.state.position_ned[:] = sim.vehicle.state.position_ned
            full.step()
            render_full = _render_ms(full, 20)
            bodies_full = full.body_count()
        physics, renders = [], []
        max_bodies = 0
        t_start = sim.t_s
        wall0 = time.perf_counter()
        cpu0 = time.process_time()  # on a shared machine the CPU time is the steadier figure
        while sim.t_s - t_start < sim_seconds - 1e-9:
            sim.vehicle.set_velocity_body(*follower_setpoint(sim, blockages))
            t0 = time.perf_counter()
            result = sim.step()
            dt = time.perf_counter() - t0
            (physics if result.frame is None else renders).append(dt)
            max_bodies = max(max_bodies, sim.body_count())
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        render_end = _render_ms(sim, 20)
        physics_ms = 1e3 * statistics.fmean(physics)
        # A camera tick is a physics tick plus a render: take the physics share off.
        render_only = np.array(renders) * 1e3 - physics_ms
        return {
            "sim_s": sim.t_s - t_start,
            "wall_s": wall,
            "realtime_factor": (sim.t_s - t_start) / wall,
            "cpu_realtime_factor": (sim.t_s - t_start) / cpu if cpu > 0 else math.nan,
            "physics_hz": config.physics_hz,
            "camera_hz": camera_hz,
            "physics_step_ms": physics_ms,
            "render_ms_median": float(np.median(render_only)) if len(renders) else math.nan,
            "render_ms_p99": float(np.percentile(render_only, 99)) if len(renders) else math.nan,
            "frames": len(renders),
            "bodies_in_client_max": max_bodies,
            "world_obstacles": len(world.obstacles),
            "world_on_road_obstacles": len(blockages),
            "distance_m": sim.last_truth.distance_m,
            "end_reason": sim.end_reason,
            "render_ms_start": render_start,
            "render_ms_end": render_end,
            "bodies_start": bodies_start,
            "full_world_render_ms": render_full,
            "full_world_bodies": bodies_full,
        }


def format_bench(result: dict) -> str:
    """A two-column table of :func:`bench_sim`'s result."""
    rows = [
        ("simulated time (s)", f"{result['sim_s']:.1f}"),
        ("wall time (s)", f"{result['wall_s']:.2f}"),
        ("real-time factor (sim s / wall s)", f"{result['realtime_factor']:.1f}x"),
        ("real-time factor (sim s / process CPU s)", f"{result['cpu_realtime_factor']:.1f}x"),
        (
            f"physics tick at {result['physics_hz']:.0f} Hz (ms, mean)",
            f"{result['physics_step_ms']:.3f}",
        ),
        (
            f"render at {result['camera_hz']:.0f} Hz (ms, median / p99)",
            f"{result['render_ms_median']:.2f} / {result['render_ms_p99']:.2f}",
        ),
        ("frames rendered", str(result["frames"])),
        ("bodies in client (max, streamed)", str(result["bodies_in_client_max"])),
        (
            "world obstacles (on road)",
            f"{result['world_obstacles']} ({result['world_on_road_obstacles']})",
        ),
        ("distance flown along road (m)", f"{result['distance_m']:.1f}"),
        ("end reason", str(result["end_reason"])),
        (
            "render at start / end, streamed (ms)",
            f"{result['render_ms_start']:.2f} / {result['render_ms_end']:.2f}",
        ),
        (
            f"render, whole world in client ({result['full_world_bodies']} bodies) (ms)",
            f"{result['full_world_render_ms']:.2f}",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)


def format_ratio(base: dict, base_name: str, other: dict, other_name: str) -> str:
    """The two runs' real-time factors and their ratio (same process, same seed)."""
    a, b = base["realtime_factor"], other["realtime_factor"]
    ca, cb = base["cpu_realtime_factor"], other["cpu_realtime_factor"]
    return (
        f"real-time factor {other_name} / {base_name}: {b:.1f}x / {a:.1f}x = {b / a:.2f} "
        f"(on CPU time {cb:.1f}x / {ca:.1f}x = {cb / ca:.2f}) "
        f"(physics tick {other['physics_step_ms']:.3f} / {base['physics_step_ms']:.3f} ms, "
        f"render median {other['render_ms_median']:.2f} / {base['render_ms_median']:.2f} ms)"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds to fly")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", default="medium", choices=WORLD_DIFFICULTIES)
    ap.add_argument("--camera-hz", type=float, default=10.0)
    args = ap.parse_args(argv)
    print(format_bench(bench_sim(args.seconds, args.seed, args.difficulty, args.camera_hz)))


if __name__ == "__main__":
    main()

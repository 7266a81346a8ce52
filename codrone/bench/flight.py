"""``codrone bench flight``: what the speed-ups of a simulated-time flight save, measured in
one run against the code they replaced.

The code before the speed-ups is kept here verbatim (:func:`reference_navnet_forward`,
:func:`reference_composite_ground`); :func:`reference_parts` puts it back in place for the
"before" side. Every figure is a before / after pair timed in alternating rounds in the
same process, so a change in the machine's load hits both sides alike; medians over the
rounds are reported, as CPU time of this process (torch runs on 1 thread, so that is one
core's work) and wall time. Parts:

- NavNet inference per frame, on frames from a real flight; the outputs must be equal
  bit for bit;
- the camera per frame (``getCameraImage``, unchanged, + the buffer conversion + the
  analytic ground composite), and the composite alone; the images and depths must be
  equal;
- whole :func:`codrone.sim.flight.fly` flights (NavNet, default 2 m/s, medium seed 1000);
  the two flight records must be equal, field for field.

Then the estimate for the paper grid (``config/paper-eval.toml``): flights × time limit
(an upper bound: flights that crash or stop end early) × CPU per simulated second, over
the workers. Run::

    nice -n 10 codrone bench flight --seconds 30 --rounds 3

``--grid-flights`` times grid flights instead (:func:`bench_grid_flights`): each of five
methods' grid specs on both worlds, on tuning seeds, before and after back to back through
the grid's own ``fly_spec`` (the "before" side also renders every capture, gathers the
obstacle arrays per step and recomputes the trace's duration per read); the records must
be equal, field for field::

    nice -n 10 codrone bench flight --grid-flights --seconds 60
"""

from __future__ import annotations

import contextlib
import math
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from codrone.bench.grid_cases import GRID_CASES, GRID_METHODS, GRID_WORLDS, WALL_FIELDS, same_record
from codrone.sim.flight import SimFlight
from navcore.latency import BandwidthTrace
from navcore.navnet import NavNet, preprocess
from sitl_bridge.camera import SKY_RGB, ForwardCamera, zbuffer_to_metres
from sitl_bridge.sim import SimCore

# -- the code before the speed-ups -----------------------------------------------------


def reference_navnet_forward(self: NavNet, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """NavNet.forward before: everything in NCHW, the max-pool too."""
    h = self.blocks(self.stem(x))
    h = self.dropout(torch.relu(torch.flatten(h, 1)))
    return torch.tanh(self.steer(h)).squeeze(1), self.collision(h).squeeze(1)


_MIN_EYE_HEIGHT_M = 0.05


def reference_composite_ground(
    self: ForwardCamera,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    eye: tuple[float, float, float],
    yaw_world_rad: float,
) -> None:
    """ForwardCamera._composite_ground before: boolean-mask indexing, a fresh array per
    step."""
    g, c = self.ground, self.config
    assert g is not None
    z = max(eye[2], _MIN_EYE_HEIGHT_M) / self._ray_b
    cy, sy = math.cos(yaw_world_rad), math.sin(yaw_world_rad)
    gx = eye[0] + z * (cy + self._ray_a * sy)
    gy = eye[1] + z * (sy - self._ray_a * cy)
    col = np.rint((gx - g.origin_xy[0]) / g.resolution_m).astype(np.intp)
    row = np.rint((gy - g.origin_xy[1]) / g.resolution_m).astype(np.intp)
    rows, cols = g.labels.shape
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    label = np.zeros(col.shape, dtype=np.uint8)
    label[inside] = g.labels[row[inside], col[inside]]
    zg = np.broadcast_to(z, col.shape).astype(np.float32)
    r0 = self._ground_row0
    nearer = (zg < depth_m[r0:]) & (zg < c.far_m)
    rgb[r0:][nearer] = g.palette[label[nearer]]
    depth_m[r0:][nearer] = zg[nearer]
    rgb[depth_m >= c.far_m] = SKY_RGB


def reference_buffers(
    self: ForwardCamera, rgba: np.ndarray, zbuf: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """ForwardCamera's buffer conversion before (inline in render): a strided copy and
    three fresh float64 arrays."""
    c = self.config
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)[:, :, :3].copy()
    depth = zbuffer_to_metres(np.asarray(zbuf).reshape(c.height, c.width), c.near_m, c.far_m)
    return rgb, np.minimum(depth, c.far_m).astype(np.float32)


def reference_nearest(self: SimCore, x: float, y: float, z: float) -> tuple[float, int]:
    """SimCore._nearest before: every streamed obstacle's pose gathered and its yaw's
    cosine and sine computed on every physics step."""
    idx = self._active_ob
    if len(idx) == 0:
        return math.inf, -1
    pose = self._ob_pose[idx]
    for j in np.flatnonzero(self._ob_moving[idx]).tolist():
        pose[j] = self.scene.obstacle_pose(int(idx[j]))
    rx, ry = x - pose[:, 0], y - pose[:, 1]
    c, s = np.cos(pose[:, 3]), np.sin(pose[:, 3])
    half = self._ob_half[idx]
    dx = np.maximum(np.abs(rx * c + ry * s) - half[:, 0], 0.0)
    dy = np.maximum(np.abs(-rx * s + ry * c) - half[:, 1], 0.0)
    z0 = pose[:, 2]
    dz = np.maximum(np.maximum(z0 - z, z - (z0 + self._ob_height[idx])), 0.0)
    d = np.sqrt(dx * dx + dy * dy + dz * dz)
    k = int(np.argmin(d))
    return float(d[k]), int(idx[k])


def _reference_trace_duration(self: BandwidthTrace) -> float:
    if len(self.times_s) > 1:
        step = float(np.median(np.diff(self.times_s)))
        return float(self.times_s[-1] - self.times_s[0]) + max(step, 1e-3)
    return 1.0


# BandwidthTrace.duration_s before: a median of the sample steps on every read.
reference_trace_duration = property(_reference_trace_duration)

_PATCHES: tuple[tuple[type, str, Any], ...] = (
    (NavNet, "forward", reference_navnet_forward),
    (ForwardCamera, "_buffers", reference_buffers),
    (ForwardCamera, "_composite_ground", reference_composite_ground),
    (SimCore, "_nearest", reference_nearest),
    (BandwidthTrace, "duration_s", reference_trace_duration),
    # Every capture rendered at once, read or not.
    (SimFlight, "render_on_demand", False),
)


@contextlib.contextmanager
def reference_parts() -> Iterator[None]:
    """Inside: NavNet and the camera run the code before the speed-ups."""
    saved = [(cls, name, cls.__dict__[name]) for cls, name, _ in _PATCHES]
    try:
        for cls, name, fn in _PATCHES:
            setattr(cls, name, fn)
        yield
    finally:
        for cls, name, fn in saved:
            setattr(cls, name, fn)


# -- timing ----------------------------------------------------------------------------


@dataclass
class Pair:
    """Before / after times (ms or s, per unit) of one part, one entry per round."""

    cpu_before: list[float]
    cpu_after: list[float]
    wall_before: list[float]
    wall_after: list[float]

    def summary(self) -> dict[str, float]:
        cb, ca = statistics.median(self.cpu_before), statistics.median(self.cpu_after)
        wb, wa = statistics.median(self.wall_before), statistics.median(self.wall_after)
        return {"cpu_before": cb, "cpu_after": ca, "cpu_speedup": cb / ca,
                "wall_before": wb, "wall_after": wa, "wall_speedup": wb / wa}  # fmt: skip


def _timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.process_time() - c0, time.perf_counter() - w0, out


def _pair(before: Callable[[], Any], after: Callable[[], Any], rounds: int, per: float) -> Pair:
    """Time ``before`` and ``after`` alternately ``rounds`` times; divide by ``per``."""
    pair = Pair([], [], [], [])
    for _ in range(rounds):
        with reference_parts():
            cb, wb, _ = _timed(before)
        ca, wa, _ = _timed(after)
        pair.cpu_before.append(cb / per)
        pair.wall_before.append(wb / per)
        pair.cpu_after.append(ca / per)
        pair.wall_after.append(wa / per)
    return pair


def _median_ms(values: list[float]) -> float:
    return 1e3 * statistics.median(values)


# -- the parts -------------------------------------------------------------------------


@dataclass
class Views:
    """Camera views along a flight: composited frames, and the raw TinyRenderer buffers
    with the eye pose they were drawn from."""

    frames: list[np.ndarray]
    raw: list[tuple[np.ndarray, np.ndarray, tuple[float, float, float], float]]
    camera: ForwardCamera


def bench_camera(
    seed: int, difficulty: str, seconds: float, every_s: float, rounds: int
) -> tuple[dict[str, Any], Views]:
    """Fly the privileged road follower of :mod:`codrone.bench.sim`; every ``every_s`` sim
    seconds render the view before and after (``rounds`` each, alternating) and keep the
    raw buffers for the composite timing."""
    from codrone.bench.sim import follower_views
    from sitl_bridge.camera import camera_eye
    from sitl_bridge.sim import SimCore
    from sitl_bridge.world import generate_world

    world = generate_world(seed, difficulty)
    before: list[tuple[float, float]] = []
    after: list[tuple[float, float]] = []
    raw_ms: list[float] = []
    frames, raw = [], []
    equal = True
    with SimCore(world) as sim:
        cam = sim.camera
        for _ in follower_views(sim, world, seconds, every_s):
            sim.render()  # warm
            for _ in range(rounds):
                with reference_parts():
                    cb, wb, ref = _timed(sim.render)
                ca, wa, new = _timed(sim.render)
                before.append((cb, wb))
                after.append((ca, wa))
                equal &= np.array_equal(ref.rgb, new.rgb) and np.array_equal(
                    ref.depth_m, new.depth_m
                )
            frames.append(new.rgb)
            ground, cam.ground = cam.ground, None
            try:
                c0 = time.process_time()
                bare = sim.render()  # TinyRenderer alone: no analytic ground
                raw_ms.append(1e3 * (time.process_time() - c0))
            finally:
                cam.ground = ground
            st = sim.vehicle.state
            pos = sim.position_world
            from sitl_bridge.frames import yaw_ned_to_world

            yaw = yaw_ned_to_world(st.yaw_rad)
            eye, _ = camera_eye((float(pos[0]), float(pos[1]), float(pos[2])), yaw,
                                cam.config.forward_offset_m)  # fmt: skip
            raw.append((bare.rgb, bare.depth_m, eye, yaw))
    pair = Pair([c for c, _ in before], [c for c, _ in after],
                [w for _, w in before], [w for _, w in after])  # fmt: skip
    out = {k: v * 1e3 for k, v in pair.summary().items() if not k.endswith("speedup")}
    out.update(cpu_speedup=out["cpu_before"] / out["cpu_after"],
               wall_speedup=out["wall_before"] / out["wall_after"],
               views=len(frames), identical=bool(equal),
               tinyrenderer_cpu_ms=statistics.median(raw_ms))  # fmt: skip
    return out, Views(frames, raw, cam)


def bench_composite(views: Views, rounds: int) -> dict[str, Any]:
    """The analytic ground composite alone, on the stored raw buffers (ms per frame)."""
    cam = views.camera

    def run() -> list[tuple[np.ndarray, np.ndarray]]:
        outs = []
        for rgb, depth, eye, yaw in views.raw:
            r, d = rgb.copy(), depth.copy()
            cam._composite_ground(r, d, eye, yaw)
            outs.append((r, d))
        return outs

    with reference_parts():
        ref = run()
    new = run()
    identical = all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
                    for a, b in zip(ref, new, strict=True))  # fmt: skip
    pair = _pair(run, run, rounds, len(views.raw) / 1e3)
    return {**pair.summary(), "frames": len(views.raw), "identical": identical}


def bench_navnet(frames: list[np.ndarray], rounds: int, colour: str = "gray") -> dict[str, Any]:
    """NavNetPolicy's network on ``frames`` (ms per frame, batch 1)."""
    from navcore.navnet import NavNetPolicy

    model = NavNetPolicy(colour).model
    xs = [torch.from_numpy(preprocess(f, colour)).unsqueeze(0) for f in frames]

    def run() -> list[tuple[torch.Tensor, torch.Tensor]]:
        with torch.inference_mode():
            return [model(x) for x in xs]

    with reference_parts():
        ref = run()
    new = run()
    identical = all(torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
                    for a, b in zip(ref, new, strict=True))  # fmt: skip
    pair = _pair(run, run, rounds, len(xs) / 1e3)
    return {**pair.summary(), "frames": len(xs), "identical": identical}


def bench_fly(
    seed: int, difficulty: str, speed_m_s: float, seconds: float, rounds: int, policy: str
) -> dict[str, Any]:
    """Whole flights, before and after alternately (s per simulated second)."""
    from codrone.sim.flight import fly
    from codrone.sim.policies import make_sim_policy
    from navcore.caa import ControlParams
    from sitl_bridge.world import generate_world

    world = generate_world(seed, difficulty)

    def run() -> dict[str, Any]:
        record = fly(world, make_sim_policy(policy), ControlParams(v_max_m_s=speed_m_s),
                     time_limit_s=seconds)  # fmt: skip
        return record.to_dict()

    records: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
    pair = Pair([], [], [], [])
    for _ in range(rounds):
        with reference_parts():
            cb, wb, rb = _timed(run)
        ca, wa, ra = _timed(run)
        records["before"].append(rb)
        records["after"].append(ra)
        pair.cpu_before.append(cb / rb["duration_s"])
        pair.wall_before.append(wb / rb["duration_s"])
        pair.cpu_after.append(ca / ra["duration_s"])
        pair.wall_after.append(wa / ra["duration_s"])
    first = records["before"][0]
    identical = all(r == first for r in records["before"] + records["after"])
    return {**pair.summary(), "rounds": rounds, "identical": identical,
            "distance_m": first["distance_m"], "end_reason": first["end_reason"],
            "duration_s": first["duration_s"]}  # fmt: skip


def bench_runtimes(
    seed: int, difficulty: str, speed_m_s: float, seconds: float, rounds: int, policy: str
) -> dict[str, Any]:
    """The same flight with NavNet on torch and on onnxruntime, alternately (CPU s per
    simulated s, medians), and whether the two flights ended alike."""
    from codrone.sim.flight import fly
    from codrone.sim.policies import make_sim_policy
    from navcore.caa import ControlParams
    from sitl_bridge.world import generate_world

    world = generate_world(seed, difficulty)
    cpu: dict[str, list[float]] = {"torch": [], "onnx": []}
    last: dict[str, dict[str, Any]] = {}
    for _ in range(rounds):
        for runtime in cpu:
            policy_obj = make_sim_policy(policy, runtime)
            c, _, rec = _timed(lambda p=policy_obj: fly(
                world, p, ControlParams(v_max_m_s=speed_m_s), time_limit_s=seconds).to_dict())
            cpu[runtime].append(c / rec["duration_s"])
            last[runtime] = rec
    t, o = _median_ms(cpu["torch"]) / 1e3, _median_ms(cpu["onnx"]) / 1e3
    return {"cpu_torch": t, "cpu_onnx": o, "speedup": t / o,
            "distance_m": {k: v["distance_m"] for k, v in last.items()},
            "end_reason": {k: v["end_reason"] for k, v in last.items()}}  # fmt: skip


def bench_grid_flights(
    seconds: float = 60.0,
    methods: tuple[str, ...] = GRID_METHODS,
    worlds: tuple[str, ...] = GRID_WORLDS,
    cases: tuple[tuple[int, float], ...] = GRID_CASES,
    config_path: str | None = None,
) -> dict[str, Any]:
    """Each method's grid spec (``config/paper-eval.toml``, bw2 for linked methods) on each
    world and case, cut to ``seconds``, flown before and after back to back through
    :func:`codrone.paper_eval.flight.fly_spec`: CPU s per simulated s of each side (summed
    over the flights), and whether every record is the same field for field."""
    from codrone.paper_eval import capabilities
    from codrone.paper_eval.config import load_config
    from codrone.paper_eval.flight import fly_spec
    from codrone.paper_eval.grid import expand

    cfg = load_config(config_path)
    specs, _ = expand(cfg, cfg.grid, capabilities.detect())
    flights, cpu = [], {"before": 0.0, "after": 0.0}
    sim_s = 0.0
    for method in methods:
        for world in worlds:
            for seed, speed in cases:
                spec = next(x for x in specs if x.method == method and x.world == world
                            and x.speed_m_s == speed and x.trace in (None, "bw2"))  # fmt: skip
                spec_dict = replace(spec, seed=seed, time_limit_s=seconds).to_dict()
                with reference_parts():
                    cb, _, rb = _timed(lambda d=spec_dict: fly_spec(d))
                ca, _, ra = _timed(lambda d=spec_dict: fly_spec(d))
                rb, ra = ({k: v for k, v in r.items() if k not in WALL_FIELDS} for r in (rb, ra))
                cpu["before"] += cb
                cpu["after"] += ca
                sim_s += ra["duration_s"]
                flights.append({"method": method, "world": world, "seed": seed,
                                "speed_m_s": speed, "identical": same_record(rb, ra),
                                "distance_m": ra["distance_m"], "end_reason": ra["end_reason"],
                                "decisions": ra["decisions"], "cpu_before_s": cb,
                                "cpu_after_s": ca})  # fmt: skip
    return {"flights": flights, "sim_s": sim_s, "cpu_before": cpu["before"] / sim_s,
            "cpu_after": cpu["after"] / sim_s, "speedup": cpu["before"] / cpu["after"],
            "identical": all(f["identical"] for f in flights), "seconds": seconds}  # fmt: skip


def format_grid_flights(r: dict[str, Any], workers: int, config_path: str | None = None) -> str:
    lines = []
    for f in r["flights"]:
        lines.append(f"{f['method']:14s} {f['world']:6s} seed {f['seed']} {f['speed_m_s']} m/s: "
                     f"{f['distance_m']:7.2f} m, {f['end_reason']:10s} {f['decisions']:4d} "
                     f"decisions; CPU {f['cpu_before_s']:5.1f} -> {f['cpu_after_s']:5.1f} s; "
                     f"{'identical' if f['identical'] else 'DIFFERENT'}")  # fmt: skip
    g = grid_size(config_path)
    minutes = {k: g["sim_s"] * r[f"cpu_{k}"] / workers / 60.0 for k in ("before", "after")}
    lines += [
        f"{len(r['flights'])} grid flights of <= {r['seconds']:.0f} s, before and after back to "
        f"back: CPU {r['cpu_before']:.3f} -> {r['cpu_after']:.3f} s per sim s, "
        f"{r['speedup']:.2f}x; records {'all identical' if r['identical'] else 'NOT identical'}",
        f"paper grid at this CPU per sim s ({g['flights']} flights at their {g['time_limit_s']:.0f}"
        f" s limit: an upper bound) on {workers} workers: {minutes['before']:.0f} min before, "
        f"{minutes['after']:.0f} min after",
    ]
    return "\n".join(lines)


def grid_size(config_path: str | None = None) -> dict[str, Any]:
    """Flights and simulated seconds (at the time limits: an upper bound) of the full
    grid in the paper config, every method counted as if available, + the case study."""
    from codrone.paper_eval.config import load_config

    cfg = load_config(config_path)
    g = cfg.grid
    per_cell = len(g.worlds) * len(g.speeds_m_s) * len(g.seeds)
    flights = sum(per_cell * (len(g.traces) if cfg.methods[m].network else 1) for m in g.methods)
    sim_s = flights * g.time_limit_s + cfg.case_study.time_limit_s
    return {"flights": flights + 1, "sim_s": sim_s, "time_limit_s": g.time_limit_s}


def bench_flight(
    seed: int = 1000,
    difficulty: str = "medium",
    speed_m_s: float = 2.0,
    seconds: float = 30.0,
    rounds: int = 3,
    workers: int = 2,
    policy: str = "navnet",
    config_path: str | None = None,
) -> dict[str, Any]:
    """Every figure of the module doc, as a dict (ms per frame; s per simulated s)."""
    torch.set_num_threads(1)  # as in the flight workers: one core per flight
    camera, views = bench_camera(seed, difficulty, min(seconds, 20.0), 1.0, rounds)
    out: dict[str, Any] = {"torch": torch.__version__, "rounds": rounds, "camera": camera}
    out["composite"] = bench_composite(views, rounds)
    out["navnet"] = bench_navnet(views.frames, rounds)
    out["flight"] = bench_fly(seed, difficulty, speed_m_s, seconds, rounds, policy)
    out["runtimes"] = bench_runtimes(seed, difficulty, speed_m_s, seconds, rounds, policy)
    grid = grid_size(config_path)
    f = out["flight"]
    core_h = grid["sim_s"] / workers / 3600.0
    grid.update(workers=workers, hours_before=core_h * f["cpu_before"],
                hours_after=core_h * f["cpu_after"],
                hours_onnx=core_h * out["runtimes"]["cpu_onnx"])  # fmt: skip
    out["grid"] = grid
    out["setup"] = {"seed": seed, "difficulty": difficulty, "speed_m_s": speed_m_s,
                    "seconds": seconds, "policy": policy}  # fmt: skip
    return out


def format_bench_flight(r: dict[str, Any]) -> str:
    if "parallel" in r:
        from codrone.bench.parallel import format_parallel

        return format_parallel(r["parallel"])
    if "families" in r:
        from codrone.bench.families import format_families

        return format_families(r["families"])
    if "grid_flights" in r:
        return format_grid_flights(r["grid_flights"], r["workers"])
    rows = [("part", "CPU before", "CPU after", "speedup", "wall before", "wall after",
             "speedup", "same output")]  # fmt: skip

    def row(name: str, d: dict[str, Any], unit: str, scale: float = 1.0) -> None:
        rows.append((f"{name} ({unit})", f"{d['cpu_before'] * scale:.3f}",
                     f"{d['cpu_after'] * scale:.3f}", f"{d['cpu_speedup']:.2f}x",
                     f"{d['wall_before'] * scale:.3f}", f"{d['wall_after'] * scale:.3f}",
                     f"{d['wall_speedup']:.2f}x", "yes" if d["identical"] else "NO"))  # fmt: skip

    row("NavNet inference", r["navnet"], "ms/frame")
    row("camera frame", r["camera"], "ms/frame")
    row("  ground composite", r["composite"], "ms/frame")
    row("whole flight", r["flight"], "s per sim s")
    widths = [max(len(x[i]) for x in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in
                       enumerate(zip(x, widths, strict=True))) for x in rows]  # fmt: skip
    s, f, g, rt = r["setup"], r["flight"], r["grid"], r["runtimes"]
    lines += [
        f"medians of {r['rounds']} alternating rounds; torch {r['torch']}, 1 thread",
        f"TinyRenderer alone (getCameraImage + buffers): {r['camera']['tinyrenderer_cpu_ms']:.2f}"
        " ms CPU per frame",
        f"flight: {s['policy']}, {s['difficulty']} seed {s['seed']}, {s['speed_m_s']} m/s, "
        f"{f['duration_s']:.0f} s: {f['distance_m']:.2f} m, {f['end_reason']}",
        f"paper grid: {g['flights']} flights, {g['sim_s'] / 3600:.1f} sim h at the time limits; "
        f"on {g['workers']} cores at this flight's CPU cost: {g['hours_before']:.1f} h before, "
        f"{g['hours_after']:.1f} h after",
        f"NavNet runtime, whole flight (CPU s per sim s): torch {rt['cpu_torch']:.3f}, "
        f"onnx {rt['cpu_onnx']:.3f} ({rt['speedup']:.2f}x); flights "
        f"{rt['distance_m']['torch']:.2f} / {rt['distance_m']['onnx']:.2f} m, "
        f"{rt['end_reason']['torch']} / {rt['end_reason']['onnx']}; "
        f"grid with onnx: {g['hours_onnx']:.1f} h on {g['workers']} cores",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bench_flight_arguments(ap)
    args = ap.parse_args(argv)
    print(format_bench_flight(run_args(args)))


def add_bench_flight_arguments(ap: Any) -> None:
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated s per flight")
    ap.add_argument("--rounds", type=int, default=3, help="before / after rounds per part")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--difficulty", default="medium")
    ap.add_argument("--speed", type=float, default=2.0, help="V_max, m/s")
    ap.add_argument("--workers", type=int, default=2, help="cores for the grid estimate")
    ap.add_argument("--policy", default="navnet", help="simulator policy for the flights")
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument("--grid-flights", action="store_true",
                    help="only the grid flights before / after (tuning seeds), and the grid "
                         "estimate from them")  # fmt: skip
    ap.add_argument("--families", action="store_true",
                    help="only the grid's families flown alone and as one (tuning seeds): "
                         "what sharing the way to the first VLM session saves")  # fmt: skip
    ap.add_argument("--parallel", action="store_true",
                    help="only the grid's depth-reading flights, --workers at a time, with "
                         "ONNX Runtime's default pool and with one depth thread")  # fmt: skip


def run_args(args: Any) -> dict[str, Any]:
    if getattr(args, "parallel", False):
        from codrone.bench.parallel import bench_parallel

        result = {"parallel": bench_parallel(args.seconds, args.rounds, args.workers)}
    elif getattr(args, "families", False):
        from codrone.bench.families import bench_families

        result = {"families": bench_families(args.seconds)}
    elif getattr(args, "grid_flights", False):
        result = {"grid_flights": bench_grid_flights(args.seconds), "workers": args.workers}
    else:
        result = bench_flight(args.seed, args.difficulty, args.speed, args.seconds,
                              args.rounds, args.workers, args.policy)  # fmt: skip
    if args.json:
        import json
        from pathlib import Path

        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()

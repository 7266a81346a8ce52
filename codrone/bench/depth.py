"""``codrone bench depth``: depth accuracy inside each obstacle's pixels, by class and kind.

Renders frames on the given worlds (poses as in flight: 2 m ± 0.2 m up, within 1.5 m of
the centreline, half of them 2-20 m before an on-road obstacle; moving obstacles posed at
a random time, partitions part-way or all the way in) and scores every depth model given
against the simulator's true depth, in one run, on the same frames. Pixels are split by
what the camera sees there (a segmentation render of the same view):

- ``seen`` / ``novel``: static on-road obstacles of the kinds NavNet saw / was held out
  from; ``moving``: obstacles with a motion (walkers, rising and sliding panels);
- ``verge``: the roadside vegetation; ``background``: road, ground, sea, cliff and sky.

Metrics, over pixels with true depth ≤ 50 m: AbsRel (mean |d̂ - d| / d) and δ<1.25 (share
with max(d̂/d, d/d̂) < 1.25). ``occupancy_recall``: of the columns where an obstacle is the
nearest thing in DEGAGE's flight-altitude band within ``RECALL_RANGE_M``, the share where
DEGAGE's clearance on the estimate is at most 1.25× the true one (the column is marked
occupied at that range or nearer, which is what CAA acts on). Background reports
``false_occupancy`` instead: of the columns free to ``RECALL_RANGE_M``, the share the
estimate puts nearer than ``RECALL_RANGE_M`` / 1.25. ``ms_per_frame``: each model's median
wall time for one 200×200 frame, on this machine, in this run.

``by_width`` splits the obstacle figures by what the camera can resolve: a pixel is
``wide`` when the obstacle's mask through it is at least ``WIDTH_SPLIT_PX`` camera pixels
across both along its row and along its column (:func:`apparent_width_px`: the shorter of
the two runs), else ``narrow``; a column goes by the pixel DEGAGE's band sees nearest in
it. A 4 cm wire at 10 m is 0.4 px thick in the 200 px frame: what is narrow no network
input can hold, whatever it learnt.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

from edge.depth.base import DepthBackendError
from edge.depth.registry import make_backend
from navcore.degage import DegageParams, band_rows, column_clearance, metric_depth
from sitl_bridge.camera import camera_eye, zbuffer_to_metres
from sitl_bridge.frames import ned_to_world, yaw_ned_to_world, yaw_world_to_ned
from sitl_bridge.sim import SimConfig, SimCore
from sitl_bridge.world import generate_world

CLASSES = ("seen", "novel", "moving", "verge", "background")
WIDTHS = ("wide", "narrow")  # apparent width >= / < WIDTH_SPLIT_PX
WIDTH_SPLIT_PX = 2.0
CAP_M = 50.0
RECALL_RANGE_M = 10.0
RANGE_RATIO = 1.25
DEFAULT_SEEDS = "2100-2105"  # held out from every depth corpus and NavNet's data
DEFAULT_MODELS = (  # oldest first; the JSON's top-level figures are the last one's
    "levels=standin:edge/weights/standin_depth.pt",
    "broad=standin:edge/weights/standin_depth_broad.pt",
    "broad-onnx=standin:edge/weights/standin_depth_broad.onnx",
    "broad2-onnx=standin:edge/weights/standin_depth_broad2.onnx",
    "broad2=standin:edge/weights/standin_depth_broad2.pt",
    "broad3-onnx=standin:edge/weights/standin_depth_broad3.onnx",
    "broad3=standin:edge/weights/standin_depth_broad3.pt",
)


def _class_of(o: Any) -> str:
    if o.motion is not None:
        return "moving"
    if not o.on_road:
        return "verge"
    return "novel" if o.novel else "seen"


def _labels(sim: SimCore, depth_m: np.ndarray) -> np.ndarray:
    """Obstacle index per pixel (-1: none), from a segmentation render of the camera's
    view; pixels where the analytic ground is nearer than the obstacle stay -1."""
    c, st = sim.camera.config, sim.vehicle.state
    pos = ned_to_world(st.position_ned)
    xyz = (float(pos[0]), float(pos[1]), float(pos[2]))
    eye, fwd = camera_eye(xyz, yaw_ned_to_world(st.yaw_rad), c.forward_offset_m)
    view = p.computeViewMatrix(eye, (eye[0] + fwd[0], eye[1] + fwd[1], eye[2]), (0, 0, 1),
                               physicsClientId=sim.client_id)  # fmt: skip
    proj = p.computeProjectionMatrixFOV(c.vfov_deg, c.width / c.height, c.near_m, c.far_m,
                                        physicsClientId=sim.client_id)  # fmt: skip
    _, _, _, zbuf, seg = p.getCameraImage(c.width, c.height, viewMatrix=view,
                                          projectionMatrix=proj, renderer=p.ER_TINY_RENDERER,
                                          physicsClientId=sim.client_id)  # fmt: skip
    seg = np.asarray(seg, np.int64).reshape(c.height, c.width)
    z = zbuffer_to_metres(np.asarray(zbuf).reshape(c.height, c.width), c.near_m, c.far_m)
    lut = sim.scene.body_obstacle
    out = np.full(seg.shape, -1, np.int64)
    for body in np.unique(seg[seg >= 0]):
        if int(body) in lut:
            out[seg == body] = lut[int(body)]
    out[np.abs(z - depth_m) > 0.02 * z + 0.01] = -1
    return out


def bench_frames(seed: int, difficulty: str, n: int):
    """Yield (rgb, true depth, labels, world) for ``n`` seeded flight-like poses (labels:
    the obstacle index per pixel, -1 none)."""
    world = generate_world(seed, difficulty, 400.0)
    rng = np.random.default_rng([seed, 9090])
    with SimCore(world, SimConfig()) as sim:
        road = sim.road
        made = 0
        while made < n:
            t = float(rng.uniform(0.0, 300.0))
            triggers = {i: t - float(rng.uniform(0.0, 4.0)) for i, o in enumerate(world.obstacles)
                        if o.motion is not None and o.motion.mode != "patrol"
                        and rng.random() < 0.7}  # fmt: skip
            sim.scene.set_time(t, triggers)
            poses = [sim.scene.obstacle_pose(i) for i in range(len(world.obstacles))]
            ahead = [
                road.project(q[0], q[1]).s_m
                for q, o in zip(poses, world.obstacles, strict=True)
                if o.on_road
            ]
            if ahead and rng.random() < 0.5:
                s = float(ahead[int(rng.integers(len(ahead)))] - rng.uniform(2.0, 20.0))
            else:
                s = float(rng.uniform(0.0, road.length_m - 20.0))
            s = min(max(s, 0.0), road.length_m - 20.0)
            x, y = road.offset_point(s, float(rng.uniform(-1.5, 1.5)))
            if any(math.hypot(q[0] - x, q[1] - y) < 0.5 * math.hypot(*o.size[:2]) + 0.6
                   for q, o in zip(poses, world.obstacles, strict=True)):  # fmt: skip
                continue
            st = sim.vehicle.state
            st.position_ned[:] = (x, -y, -(2.0 + float(rng.uniform(-0.2, 0.2))))
            st.yaw_rad = yaw_world_to_ned(road.point_at(s)[2] + float(rng.uniform(-0.3, 0.3)))
            sim.scene.update(s)
            sim.scene.set_time(t, triggers)  # bodies streamed in just now take their pose
            frame = sim.render()
            yield frame.rgb, frame.depth_m, _labels(sim, frame.depth_m), world
            made += 1


def _runs(labels: np.ndarray) -> np.ndarray:
    """Per pixel, the length of the run of equal labels along its row."""
    change = np.ones(labels.shape, bool)
    change[:, 1:] = labels[:, 1:] != labels[:, :-1]  # column 0 starts a run: rows never join
    ids = np.cumsum(change.ravel()) - 1
    return np.bincount(ids)[ids].reshape(labels.shape)


def apparent_width_px(labels: np.ndarray) -> np.ndarray:
    """Per pixel, how many camera pixels across the labelled region through it is: the
    shorter of its row run and its column run (a horizontal wire: its thickness, not its
    span). From the segmentation mask, so occlusion and partial views count as seen."""
    return np.minimum(_runs(labels), _runs(labels.T).T)


class _Tally:
    """Running sums for one model: per class and per kind."""

    def __init__(self) -> None:
        self.px: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(3))  # n, absrel, delta
        self.cols: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(2))  # n, hits
        self.ms: list[float] = []

    def add(self, key: str, est: np.ndarray, true: np.ndarray) -> None:
        ratio = est / true
        self.px[key] += (len(true), float(np.sum(np.abs(ratio - 1.0))),
                         float(np.sum(np.maximum(ratio, 1.0 / ratio) < RANGE_RATIO)))  # fmt: skip

    def summary(self, key: str) -> dict[str, Any]:
        n, absrel, delta = self.px[key]
        cn, hits = self.cols[key]
        out: dict[str, Any] = {"abs_rel": absrel / n if n else None,
                               "delta1": delta / n if n else None, "pixels": int(n)}  # fmt: skip
        if key == "background":
            out["occupancy_recall"] = None
            out["false_occupancy"] = hits / cn if cn else None
        else:
            out["occupancy_recall"] = hits / cn if cn else None
        out["columns"] = int(cn)
        return out


def _score(tally: _Tally, est: np.ndarray, true: np.ndarray, labels: np.ndarray, world) -> None:
    prm = DegageParams()
    valid = true <= CAP_M
    kinds = {i: (o.kind, _class_of(o)) for i, o in enumerate(world.obstacles)}
    wide = apparent_width_px(labels) >= WIDTH_SPLIT_PX
    for i in np.unique(labels[valid]):
        m = valid & (labels == i)
        kind, cls = kinds[int(i)] if i >= 0 else ("background", "background")
        tally.add(cls, est[m], true[m])
        if i < 0:
            continue
        tally.add(f"kind:{kind}", est[m], true[m])
        for width, part in (("wide", m & wide), ("narrow", m & ~wide)):
            if part.any():
                for key in (cls, f"kind:{kind}"):
                    tally.add(f"{width}:{key}", est[part], true[part])
    band = band_rows(true.shape[0], prm)
    c_true = column_clearance(true, prm)
    c_est = column_clearance(metric_depth(est, prm), prm)
    band_labels, band_true = labels[band], true[band]
    row = np.argmin(band_true, axis=0)
    nearest = band_labels[row, np.arange(true.shape[1])]
    nearest_wide = wide[band][row, np.arange(true.shape[1])]
    for j in np.flatnonzero(c_true <= RECALL_RANGE_M):
        i = int(nearest[j])
        if i < 0:
            continue
        kind, cls = kinds[i]
        hit = float(c_est[j] <= RANGE_RATIO * c_true[j])
        width = "wide" if nearest_wide[j] else "narrow"
        for key in (cls, f"kind:{kind}"):
            tally.cols[key] += (1.0, hit)
            tally.cols[f"{width}:{key}"] += (1.0, hit)
    free = c_true > RECALL_RANGE_M
    tally.cols["background"] += (
        float(free.sum()),
        float(np.sum(free & (c_est < RECALL_RANGE_M / RANGE_RATIO))),
    )


def make_backends(models: Sequence[str], threads: int = 1) -> dict[str, Any]:
    """``LABEL=SPEC`` (or a bare spec, labelled by itself) -> {label: depth backend}."""
    backends = {}
    for item in models:
        label, _, spec = item.partition("=")
        backends[label if spec else item] = make_backend(spec or item, threads=threads)
    return backends


def bench_depth(
    difficulties: Sequence[str], seeds: Sequence[int], models: Sequence[str],
    frames_per_world: int = 20, threads: int = 1,
) -> dict[str, Any]:  # fmt: skip
    """Score each ``LABEL=SPEC`` model on the same frames (each on ``threads`` CPU
    threads); the JSON layout of the CLI, whose top-level ``by_class`` / ``by_kind`` are
    the last model's."""
    backends = make_backends(models, threads)
    tallies = {label: _Tally() for label in backends}
    frames = 0
    for difficulty in difficulties:
        for seed in seeds:
            for rgb, true, labels, world in bench_frames(seed, difficulty, frames_per_world):
                frames += 1
                for label, backend in backends.items():
                    t0 = time.perf_counter()
                    est = backend.estimate([rgb], [true])[0]
                    tallies[label].ms.append((time.perf_counter() - t0) * 1e3)
                    _score(tallies[label], metric_depth(est, DegageParams()), true, labels, world)
    out: dict[str, Any] = {"difficulties": list(difficulties), "seeds": list(seeds),
                           "frames": frames, "threads": threads, "cap_m": CAP_M,
                           "recall_range_m": RECALL_RANGE_M, "width_split_px": WIDTH_SPLIT_PX,
                           "models": {}}  # fmt: skip
    for label, tally in tallies.items():
        kinds = sorted(k for k in tally.px if k.startswith("kind:"))
        out["models"][label] = {
            "spec": dict(m.partition("=")[::2] for m in models).get(label, label),
            "description": backends[label].description,
            "ms_per_frame": float(np.median(tally.ms[1:] or tally.ms)),
            "by_class": {c: tally.summary(c) for c in CLASSES},
            "by_kind": {k[5:]: tally.summary(k) for k in kinds},
            "by_width": {w: {"by_class": {c: tally.summary(f"{w}:{c}") for c in CLASSES[:-1]},
                             "by_kind": {k[5:]: tally.summary(f"{w}:{k}") for k in kinds}}
                         for w in WIDTHS},  # fmt: skip
        }
    main = list(out["models"])[-1]  # the last listed: by convention the newest
    out["by_class"], out["by_kind"] = (out["models"][main]["by_class"],
                                       out["models"][main]["by_kind"])  # fmt: skip
    out["by_width"] = out["models"][main]["by_width"]
    out["reported_model"] = main
    return out


def _f(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def format_bench_depth(result: dict[str, Any]) -> str:
    """The by-class and by-kind tables, every model side by side."""
    labels = list(result["models"])
    lines = [
        f"depth on {'+'.join(result['difficulties'])}, seeds {result['seeds'][0]}-"
        f"{result['seeds'][-1]}, {result['frames']} frames (true depth <= "
        f"{result['cap_m']:g} m; occupancy within {result['recall_range_m']:g} m)"
    ]
    for label in labels:
        m = result["models"][label]
        lines.append(
            f"  {label}: {m['spec']}  ({m['description']}), {m['ms_per_frame']:.1f} ms/frame"
        )
    head = f"{'':18s}" + "".join(f"| {lb:^26s}" for lb in labels)
    sub = f"{'class / kind':18s}" + "| AbsRel  d<1.25  occ.rec  " * len(labels)
    lines += ["", head, sub]
    kinds = sorted({k for lb in labels for k in result["models"][lb]["by_kind"]})
    rows = [(c, "by_class") for c in CLASSES] + [(k, "by_kind") for k in kinds]
    for name, section in rows:
        cells = []
        for lb in labels:
            e = result["models"][lb][section].get(name, {})
            occ = e.get("occupancy_recall") if name != "background" else e.get("false_occupancy")
            cells.append(
                f"| {_f(e.get('abs_rel')):>6s}  {_f(e.get('delta1')):>6s}  "
                f"{_f(occ):>6s}{'*' if name == 'background' else ' '} "
            )
        lines.append(f"{name:18s}" + "".join(cells))
    lines.append(
        "* background: false occupancy (free columns read nearer than "
        f"{result['recall_range_m'] / RANGE_RATIO:g} m)"
    )
    return "\n".join(lines + _width_table(result, labels, kinds))


def _width_table(result: dict[str, Any], labels: list[str], kinds: list[str]) -> list[str]:
    """The obstacle rows again, split by apparent width (wide / narrow), with the share
    of each row's columns within the recall range that are narrow."""
    split = result.get("width_split_px", WIDTH_SPLIT_PX)
    lines = ["", f"by apparent width in the camera frame: wide >= {split:g} px, narrow < "
             f"{split:g} px (cols: columns within {result['recall_range_m']:g} m)",
             f"{'':24s}{'cols':>6s} " + "".join(f"| {lb:^26s}" for lb in labels)]  # fmt: skip
    first = result["models"][labels[0]]["by_width"]
    for name, section in [(c, "by_class") for c in CLASSES[:-1]] + [(k, "by_kind") for k in kinds]:
        for width in WIDTHS:
            cols = first[width][section].get(name, {}).get("columns", 0)
            if not first[width][section].get(name, {}).get("pixels") and not cols:
                continue
            cells = []
            for lb in labels:
                e = result["models"][lb]["by_width"][width][section].get(name, {})
                cells.append(f"| {_f(e.get('abs_rel')):>6s}  {_f(e.get('delta1')):>6s}  "
                             f"{_f(e.get('occupancy_recall')):>6s}  ")  # fmt: skip
            lines.append(f"{name + ' ' + width:24s}{cols:>6d} " + "".join(cells))
    return lines


def add_bench_depth_arguments(p: argparse.ArgumentParser, difficulties: Sequence[str]) -> None:
    p.add_argument("--difficulty", nargs="+", default=["novel"], choices=difficulties,
                   help="levels or mixes to render (several: pooled)")  # fmt: skip
    p.add_argument("--seeds", default=DEFAULT_SEEDS, help="world seeds: 2100-2105 or 1,2,3")
    p.add_argument("--frames-per-world", type=int, default=20)
    p.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS), metavar="LABEL=SPEC",
                   help="depth backends to compare (specs as edge --depth-backend)")  # fmt: skip
    p.add_argument("--threads", type=int, default=1, help="CPU threads per model")
    p.add_argument("--json", default=None, help="write the figures here")


def run_bench_depth_cli(args: argparse.Namespace) -> int:
    from codrone.seeds import parse_seeds

    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        raise SystemExit(f"--seeds: {exc}") from exc
    if args.frames_per_world < 1:
        raise SystemExit("--frames-per-world must be >= 1")
    try:
        result = bench_depth(args.difficulty, seeds, args.models, args.frames_per_world,
                             args.threads)  # fmt: skip
    except DepthBackendError as exc:
        raise SystemExit(f"bench depth: {exc}") from exc
    print(format_bench_depth(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0

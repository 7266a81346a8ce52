"""The navigation dataset, made in the simulator.

Each world (seed, difficulty) is flown in simulated time by a *perturbed* copy of the
privileged expert (:mod:`codrone.sim.expert`) while every camera frame is stored with
the *unperturbed* expert's labels for the pose it was taken from (DAgger-style: the
network sees off-nominal states and learns how to recover from them):

- ``steer`` ∈ [-1, 1]: the expert's steering command at that pose;
- ``collision`` ∈ {0, 1}: the corridor rule of :class:`codrone.sim.expert.CollisionOracle`.

Perturbations (rates per sim second, drawn from a generator seeded by the world seed):
speed — V_max redrawn in [0.8, 2.5] m/s every ~15 s; steering — Ornstein-Uhlenbeck noise
(σ 0.15) on the flown command plus excursions (hold s = ±0.4..1.0 for 0.4..1.2 s, ~1 per
8 s); yaw kicks of ±0.15..0.5 rad (~1 per 10 s); lateral and yaw offsets — a world is flown
as episodes of 2-6 s (or until a collision or deviation ends one), the first from the
road's start, then 50 % facing an on-road obstacle 1.5-7 m ahead (±0.4 m, ±0.15 rad), flown
straight on for a late reaction of 0.2-1 s (the collision positives, near misses and
swerves), 50 % from a random road pose (up to ±2 m,
±0.3 rad off). Each episode starts teleported to 2 m altitude, already
flying at 0.7 V_max (the first at rest; no takeoff frames).

On disk: one compressed ``.npz`` shard per world (``gray`` (N, 200, 200) uint8, ``rgb``
(N, 200, 200, 3) uint8, ``steer`` float32, ``collision`` uint8, and per-frame ``s_m``,
``lateral_m``, ``speed_m_s``, ``perturbed``), under ``<split>/``, and ``manifest.json``.
Splits are by world seed, never by frame.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from codrone.seeds import parse_seeds
from codrone.sim.expert import Expert
from navcore import caa
from navcore.navnet import to_gray
from sitl_bridge.frames import yaw_ned_to_world, yaw_world_to_ned
from sitl_bridge.sim import SimConfig, SimCore
from sitl_bridge.world import DIFFICULTIES, WorldSpec, generate_world

MANIFEST = "manifest.json"
DATASET_FORMAT = "codrone-nav-dataset"
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class RecordConfig:
    """Frames per world, altitude (m), speeds (m/s), perturbation rates (1/s) and sizes."""

    frames_per_world: int = 400
    altitude_m: float = 2.0
    v_range_m_s: tuple[float, float] = (0.8, 2.5)
    speed_change_rate: float = 1.0 / 15.0
    noise_sigma: float = 0.15
    noise_tau_s: float = 1.0
    excursion_rate: float = 1.0 / 8.0
    excursion_s: tuple[float, float] = (0.4, 1.2)
    excursion_mag: tuple[float, float] = (0.4, 1.0)
    yaw_kick_rate: float = 1.0 / 10.0
    yaw_kick_rad: tuple[float, float] = (0.15, 0.5)
    start_lateral_m: float = 2.0
    start_yaw_rad: float = 0.3
    episode_frames: tuple[int, int] = (20, 60)
    facing_share: float = 0.5


def split_of(seed: int) -> str:
    """Deterministic split by world seed: 6 of every 8 seeds train, 1 val, 1 test."""
    return {6: "val", 7: "test"}.get(seed % 8, "train")


def difficulty_of(seed: int, difficulty: str | None = None) -> str:
    """``difficulty`` when given; otherwise worlds cycle through the levels by seed."""
    return difficulty if difficulty is not None else DIFFICULTIES[seed % len(DIFFICULTIES)]


class HeldOutWorldError(ValueError):
    """A world holds obstacles that must never reach a training set."""


def check_trainable(world: WorldSpec) -> None:
    """Raise :class:`HeldOutWorldError` when ``world`` holds a novel (held-out) kind, or a
    moving obstacle (the labels are static). Novel kinds exist to test NavNet on what it
    has never seen: one frame of them in training would void that test."""
    novel = sorted({o.kind for o in world.obstacles if o.novel})
    if novel:
        raise HeldOutWorldError(
            f"world seed {world.seed} ({world.difficulty}) holds novel kinds {novel}, "
            "held out from training: use a level or the 'verge' mix"
        )
    moving = sorted({o.kind for o in world.obstacles if o.moving})
    if moving:
        raise HeldOutWorldError(
            f"world seed {world.seed} ({world.difficulty}) holds moving obstacles {moving}; "
            "the dataset's labels are static"
        )


def _episode_start(
    rng: np.random.Generator, expert: Expert, cfg: RecordConfig, first: bool
) -> tuple[float, float, float, bool]:
    """(s, lateral, yaw offset, facing an obstacle?) of an episode's start: the road's
    start for the first one, then facing an obstacle (share ``facing_share``) or at random
    along the road; always clear of obstacles by 1 m."""
    if first:
        return 0.0, 0.0, 0.0, False
    road = expert.road
    lat_max = min(cfg.start_lateral_m, road.half_width_m - 0.8)
    for _ in range(50):
        obstacles = expert.obstacle_s
        yaw_max = cfg.start_yaw_rad
        if len(obstacles) and rng.random() < cfg.facing_share:
            # Facing an obstacle, 1.5-7 m before it: the positive collision labels.
            k = int(rng.integers(len(obstacles)))
            s = float(obstacles[k] - rng.uniform(1.5, 7.0))
            edge = road.half_width_m - 0.4  # obstacles near the edge are faced too
            lat = float(np.clip(expert.obstacle_lateral[k] + rng.uniform(-0.4, 0.4),
                                -edge, edge))  # fmt: skip
            yaw_max = cfg.start_yaw_rad / 2.0
        else:
            s = float(rng.uniform(0.0, road.length_m - 80.0))
            lat = float(rng.uniform(-lat_max, lat_max))
        s = min(max(s, 0.0), road.length_m - 80.0)
        if expert.oracle.clearance(*road.offset_point(s, lat)) > 1.0:
            return s, lat, float(rng.uniform(-yaw_max, yaw_max)), yaw_max < cfg.start_yaw_rad
    return 0.0, 0.0, 0.0, False


def _place(
    sim: SimCore, s_m: float, lateral_m: float, yaw_offset: float, alt: float, speed: float
) -> None:
    """Teleport the vehicle to a road pose at ``alt`` metres, flying ``speed`` m/s ahead."""
    x, y = sim.road.offset_point(s_m, lateral_m)
    heading = sim.road.point_at(s_m)[2] + yaw_offset
    st = sim.vehicle.state
    st.position_ned[:] = (x, -y, -alt)
    st.yaw_rad = yaw_world_to_ned(heading)
    st.velocity_ned[:] = (speed * math.cos(st.yaw_rad), speed * math.sin(st.yaw_rad), 0.0)
    st.on_ground = False
    sim.vehicle.set_velocity_body(speed, 0.0, 0.0, 0.0)


def record_world(
    seed: int, cfg: RecordConfig, difficulty: str | None = None
) -> dict[str, np.ndarray]:
    """Fly world ``seed`` (difficulty by :func:`difficulty_of`) and return its frames.
    Raises :class:`HeldOutWorldError` for a world with novel kinds or moving obstacles."""
    world = generate_world(seed, difficulty_of(seed, difficulty))
    check_trainable(world)
    rng = np.random.default_rng([seed, 20240607])
    expert = Expert(world)
    out: dict[str, list] = {k: [] for k in ("gray", "rgb", "steer", "collision", "s_m",
                                            "lateral_m", "speed_m_s", "perturbed")}  # fmt: skip
    n, episode = 0, 0
    while n < cfg.frames_per_world:
        with SimCore(world, SimConfig()) as sim:
            s0, lat0, yaw0, facing = _episode_start(rng, expert, cfg, episode == 0)
            control = caa.ControlParams(v_max_m_s=float(rng.uniform(*cfg.v_range_m_s)))
            v0 = 0.0 if episode == 0 else 0.7 * control.v_max_m_s  # already cruising
            _place(sim, s0, lat0, yaw0, cfg.altitude_m, v0)
            expert.reset()
            n_end = min(cfg.frames_per_world, n + int(rng.integers(*cfg.episode_frames)))
            episode += 1
            dt = sim.dt_s
            state, noise, excursion_left, excursion_s = caa.ControlState(v0), 0.0, 0.0, 0.0
            if facing:  # a late reaction: straight on for a moment
                excursion_left, excursion_s = float(rng.uniform(0.2, 1.0)), 0.0
            truth = sim.last_truth
            while not sim.done and n < n_end:
                if rng.random() < cfg.yaw_kick_rate * dt:
                    kick = rng.uniform(*cfg.yaw_kick_rad) * rng.choice((-1.0, 1.0))
                    sim.vehicle.state.yaw_rad += float(kick)
                if rng.random() < cfg.speed_change_rate * dt:
                    control = caa.ControlParams(v_max_m_s=float(rng.uniform(*cfg.v_range_m_s)))
                result = sim.step()
                truth = result.truth
                if result.frame is None:
                    continue
                n_, e_, _ = truth.position_ned
                x, y, yaw = n_, -e_, yaw_ned_to_world(truth.yaw_rad)
                speed = math.hypot(truth.velocity_ned[0], truth.velocity_ned[1])
                s_lab, p_exp = expert.command(x, y, yaw, speed)
                rgb = result.frame.rgb
                out["gray"].append(to_gray(rgb))
                out["rgb"].append(rgb)
                out["steer"].append(s_lab)
                out["collision"].append(expert.oracle.label(x, y, yaw))
                out["s_m"].append(truth.distance_m)
                out["lateral_m"].append(truth.lateral_offset_m)
                out["speed_m_s"].append(speed)
                out["perturbed"].append(excursion_left > 0.0)
                n += 1
                # The flown command: the expert's, disturbed (one decision per frame).
                period = 1.0 / sim.config.camera.rate_hz
                a = math.exp(-period / cfg.noise_tau_s)
                noise = a * noise + cfg.noise_sigma * math.sqrt(1 - a * a) * rng.normal()
                if excursion_left <= 0.0 and rng.random() < cfg.excursion_rate * period:
                    excursion_left = float(rng.uniform(*cfg.excursion_s))
                    excursion_s = float(rng.uniform(*cfg.excursion_mag) * rng.choice((-1, 1)))
                s_fly = excursion_s if excursion_left > 0.0 else s_lab + noise
                excursion_left -= period
                state = caa.low_pass(state, float(np.clip(s_fly, -1, 1)), p_exp, control)
                cmd = caa.velocity_command(state, control)
                sim.vehicle.set_velocity_body(cmd.forward_m_s, 0.0, 0.0, cmd.yaw_rate_rad_s)
    return {
        "gray": np.stack(out["gray"]),
        "rgb": np.stack(out["rgb"]),
        "steer": np.asarray(out["steer"], np.float32),
        "collision": np.asarray(out["collision"], np.uint8),
        "s_m": np.asarray(out["s_m"], np.float32),
        "lateral_m": np.asarray(out["lateral_m"], np.float32),
        "speed_m_s": np.asarray(out["speed_m_s"], np.float32),
        "perturbed": np.asarray(out["perturbed"], bool),
    }


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_shard(job: tuple[int, str, RecordConfig, str | None]) -> dict:
    seed, out_dir, cfg, difficulty = job
    data = record_world(seed, cfg, difficulty)
    split = split_of(seed)
    rel = Path(split) / f"world_{seed:04d}.npz"
    path = Path(out_dir) / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)
    return {
        "file": rel.as_posix(),
        "seed": seed,
        "difficulty": difficulty_of(seed, difficulty),
        "split": split,
        "frames": int(len(data["steer"])),
        "collision_share": float(data["collision"].mean()),
        "steer_abs_mean": float(np.abs(data["steer"]).mean()),
        "perturbed_share": float(data["perturbed"].mean()),
        "bytes": path.stat().st_size,
        "sha256": _sha256(path),
    }


def make_dataset(
    out_dir: str | Path,
    seeds: Sequence[int],
    cfg: RecordConfig | None = None,
    workers: int = 2,
    difficulty: str | None = None,
) -> dict:
    """Record one shard per world seed into ``out_dir`` and write ``manifest.json``.
    ``difficulty``: one level or mix for every world (None: levels cycle by seed). Every
    world is checked (:func:`check_trainable`) before anything is written."""
    cfg = cfg or RecordConfig()
    for seed in seeds:
        check_trainable(generate_world(int(seed), difficulty_of(int(seed), difficulty)))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(int(s), str(out), cfg, difficulty) for s in seeds]
    bar = tqdm(total=len(jobs), desc="worlds", unit="world")
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            shards = []
            for info in pool.imap_unordered(_write_shard, jobs):
                shards.append(info)
                bar.update()
    else:
        shards = []
        for job in jobs:
            shards.append(_write_shard(job))
            bar.update()
    bar.close()
    shards.sort(key=lambda d: d["seed"])
    splits = {
        name: {
            "seeds": [d["seed"] for d in shards if d["split"] == name],
            "frames": sum(d["frames"] for d in shards if d["split"] == name),
        }
        for name in SPLITS
    }
    manifest = {
        "format": DATASET_FORMAT,
        "version": 1,
        "image_size": [200, 200],
        "record_config": asdict(cfg),
        "labels": {
            "steer": "expert steering command at the frame's pose, [-1, 1], + = right",
            "collision": "1 if a flight-band obstacle overlaps the corridor 5 m ahead, "
            "±0.6 m across the heading (codrone.sim.expert.CollisionOracle)",
        },
        "splits": splits,
        "shards": shards,
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def read_manifest(data_dir: str | Path) -> dict:
    """The dataset's manifest; raises FileNotFoundError / ValueError naming the file."""
    path = Path(data_dir) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"no dataset manifest at {path}")
    manifest = json.loads(path.read_text())
    if manifest.get("format") != DATASET_FORMAT:
        raise ValueError(f"{path} is not a {DATASET_FORMAT} manifest")
    return manifest


def load_split(data_dir: str | Path, split: str, colour: str = "gray") -> dict[str, np.ndarray]:
    """Concatenate a split's shards: ``images`` (gray (N,200,200) or rgb (N,200,200,3))
    uint8, ``steer`` float32, ``collision`` uint8, ``seed`` int per frame."""
    if colour not in ("gray", "rgb"):
        raise ValueError(f"colour must be 'gray' or 'rgb', got {colour!r}")
    manifest = read_manifest(data_dir)
    parts: dict[str, list[np.ndarray]] = {"images": [], "steer": [], "collision": [], "seed": []}
    for shard in manifest["shards"]:
        if shard["split"] != split:
            continue
        with np.load(Path(data_dir) / shard["file"]) as z:
            parts["images"].append(z[colour])
            parts["steer"].append(z["steer"])
            parts["collision"].append(z["collision"])
            parts["seed"].append(np.full(len(z["steer"]), shard["seed"], np.int32))
    if not parts["steer"]:
        raise ValueError(f"split {split!r} of {data_dir} has no shards")
    return {k: np.concatenate(v) for k, v in parts.items()}


def run_dataset_cli(args) -> int:  # argparse.Namespace
    cfg = RecordConfig(frames_per_world=args.frames_per_world)
    difficulty = getattr(args, "difficulty", None)
    try:
        manifest = make_dataset(args.out, parse_seeds(args.seeds), cfg, args.workers, difficulty)
    except HeldOutWorldError as exc:
        print(f"train dataset: refused: {exc}")
        return 2
    for name, info in manifest["splits"].items():
        print(f"{name:5s}: {len(info['seeds']):3d} worlds, {info['frames']:6d} frames")
    print(f"manifest written to {Path(args.out) / MANIFEST}")
    return 0

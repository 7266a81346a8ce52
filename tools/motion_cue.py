"""Does a one-step change of NavNet's feature map rise in front of a moving obstacle?

The extended scheduler's novelty score reads one frame, and a van scores as a seen
obstacle does (docs/scheduler.md): what makes it novel is its motion. The cheapest motion
cue is how much NavNet's last feature map (128 x 7 x 7, the map the novelty score reads)
changes from one camera frame to the next, per position, over what that position's change
is on NavNet's own training worlds (``change_norm``; ``change_raw`` without that
normaliser). This tool measures whether that cue (and the novelty score's one-step
difference, ``novelty_step``) separates frames with a mover ahead from frames with only a
still obstacle ahead, as ROC-AUCs beside the novelty score's own (``novelty``).

The privileged expert flies each world at 2 m/s; every camera frame is kept and labelled
by what is within ``--ahead`` metres in front of the drone and 6 m to either side (at that
frame's obstacle poses): *mover* (an obstacle that moves), *still* (on-road obstacles that
do not), or *open*. The normalisers come from the same expert on the levels' training
seeds (NavNet's dataset split), never the scored worlds::

    python tools/motion_cue.py --seeds 100-103 --difficulty dynamic mixed \\
        --json docs/data/scheduler/motion_cue_100-103.json

A measurement for the scheduler's state (docs/scheduler.md), not part of a flight.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

AHEAD_M, SIDE_M = 15.0, 6.0
LABELS = {"open": 0, "still": 1, "mover": 2}


def frame_label(obstacles: list[tuple[float, float, bool]], x: float, y: float, yaw: float,
                ahead_m: float = AHEAD_M) -> int:  # fmt: skip
    """2 a mover, 1 a still obstacle, 0 neither within ``ahead_m`` in front, ``SIDE_M``
    to either side; ``obstacles`` are (x, y, moves) in the world frame."""
    label = 0
    c, s = math.cos(yaw), math.sin(yaw)
    for ox, oy, moves in obstacles:
        dx, dy = ox - x, oy - y
        fwd, side = dx * c + dy * s, -dx * s + dy * c
        if fwd > 0.0 and math.hypot(dx, dy) < ahead_m and abs(side) < SIDE_M:
            label = max(label, LABELS["mover"] if moves else LABELS["still"])
    return label


def step_change(maps: np.ndarray) -> np.ndarray:
    """(N, 128, 7, 7) maps of consecutive frames -> (N - 1, 49): each position's L2 change."""
    q = maps.reshape(len(maps), maps.shape[1], -1)
    return np.linalg.norm(q[1:] - q[:-1], axis=1)


def fly(seed: int, difficulty: str, max_frames: int, ahead_m: float = AHEAD_M,
        speed_m_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(gray frames, labels) of the expert flying world ``seed``, every camera frame."""
    from codrone.training.novelty_stats import expert_flight

    frames, labels, watched = [], [], None
    for gray, sim, world, x, y, yaw in expert_flight(seed, difficulty, max_frames, speed_m_s):
        if watched is None:
            watched = [i for i, o in enumerate(world.obstacles)
                       if o.on_road or o.motion is not None]  # fmt: skip
        poses = [(*sim.scene.obstacle_pose(i)[:2], world.obstacles[i].motion is not None)
                 for i in watched]  # fmt: skip
        frames.append(gray)
        labels.append(frame_label(poses, x, y, yaw, ahead_m))
    return np.stack(frames), np.asarray(labels, np.int8)


def study(seeds: list[int], difficulties: list[str], fit_seeds: list[int], max_frames: int,
          ahead_m: float = AHEAD_M) -> dict[str, Any]:  # fmt: skip
    """The cue's normalisers on ``fit_seeds`` (``medium``), its AUCs on the scored worlds."""
    from codrone.training.novelty_stats import navnet_maps, roc_auc
    from navcore.navnet import NavNetPolicy
    from navcore.novelty import NoveltyModel, default_stats

    policy, novelty = NavNetPolicy("gray"), NoveltyModel(default_stats())
    fit = [step_change(navnet_maps(fly(s, "medium", max_frames, ahead_m)[0], policy))
           for s in fit_seeds]  # fmt: skip
    # Each position's mean change on the training worlds, floored at a tenth of the mean
    # over all positions: a ReLU'd map is 0 at many positions most of the time, and a
    # per-position median (or an unfloored mean) near 0 would let those positions swamp
    # the score.
    train = np.concatenate(fit)
    norm = np.maximum(train.mean(axis=0), 0.1 * float(train.mean()))
    scores: dict[str, list[np.ndarray]] = {
        k: [] for k in ("change_raw", "change_norm", "novelty", "novelty_step")
    }
    labels = []
    for difficulty in difficulties:
        for seed in seeds:
            gray, label = fly(seed, difficulty, max_frames, ahead_m)
            maps = navnet_maps(gray, policy)
            change, nov = step_change(maps), novelty.scores(maps)
            for key, value in (("change_raw", change.mean(axis=1)),
                               ("change_norm", (change / norm).mean(axis=1)),
                               ("novelty", nov[1:]), ("novelty_step", np.diff(nov))):  # fmt: skip
                scores[key].append(value)
            labels.append(label[1:])
    lab = np.concatenate(labels)
    out: dict[str, Any] = {"seeds": seeds, "difficulties": difficulties, "fit_seeds": fit_seeds,
                           "ahead_m": ahead_m, "max_frames": max_frames,
                           "frames": {k: int(np.sum(lab == v)) for k, v in LABELS.items()},
                           "scores": {}}  # fmt: skip
    for key, parts in scores.items():
        v = np.concatenate(parts)
        mover = v[lab == 2]
        out["scores"][key] = {
            "auc_mover_vs_still": roc_auc(mover, v[lab == 1]),
            "auc_mover_vs_open": roc_auc(mover, v[lab == 0]),
            "auc_mover_vs_rest": roc_auc(mover, v[lab != 2]),
            "median": {k: float(np.median(v[lab == c])) if np.any(lab == c) else None
                       for k, c in LABELS.items()},
        }  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    from codrone.seeds import parse_seeds
    from codrone.training.dataset import split_of

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="100-103", help="worlds to score: 100-103 or 1,2")
    ap.add_argument("--difficulty", nargs="+", default=["dynamic", "mixed"])
    ap.add_argument("--fit-seeds", default="0-10", help="levels' seeds for the normalisers "
                    "(only NavNet's training split is used)")  # fmt: skip
    ap.add_argument("--max-frames", type=int, default=400, help="camera frames a world")
    ap.add_argument("--ahead", type=float, default=AHEAD_M, help="label range, m")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    fit = [s for s in parse_seeds(args.fit_seeds) if split_of(s) == "train"]
    if not fit:
        raise SystemExit(f"--fit-seeds {args.fit_seeds}: no seed of NavNet's training split")
    result = study(list(parse_seeds(args.seeds)), args.difficulty, fit, args.max_frames,
                   args.ahead)  # fmt: skip
    f = result["frames"]
    print(f"frames: mover {f['mover']}, still {f['still']}, open {f['open']}")
    print(f"{'score':<14} {'mover/still':>11} {'mover/open':>10} {'mover/rest':>10}")
    for key, s in result["scores"].items():
        print(
            f"{key:<14} {s['auc_mover_vs_still']:>11.3f} {s['auc_mover_vs_open']:>10.3f} "
            f"{s['auc_mover_vs_rest']:>10.3f}"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

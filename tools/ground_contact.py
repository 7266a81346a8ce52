"""Do the depth stand-ins read an obstacle at the distance of the ground under its lower edge?

A monocular network's first depth cue is where an object meets the ground: the lower
the contact row in the image, the nearer. It is right for anything standing on the
road and wrong for anything held up off it (a board on thin legs, a limb over the road,
a wire between posts), which it places as far as the ground row under its lower edge.
This tool measures how closely each model follows that cue, per obstacle kind, on the
frames of ``codrone bench depth`` (the same poses):

- per obstacle column (a camera column through an obstacle whose pixels there lie within
  ``--range`` metres): the obstacle's true depth ``d`` (median over its pixels in the
  column), the model's estimate ``d_hat`` there, and the **contact depth** ``d_c``: the
  true depth of the pixel just under the obstacle's lowest one, when that pixel is ground
  (no obstacle), i.e. where the image says the object stands;
- per kind: the medians of ``d_hat / d`` and ``d_c / d``, and the share of columns where
  ``d_hat`` is nearer to ``d_c`` than to ``d`` (in log ratio), among columns whose contact
  is off by more than 25 % (``d_c / d`` > 1.25: the object is held up).

For a model that has learnt depth beyond the contact cue, ``d_hat / d`` stays near 1
whatever ``d_c / d`` is, and that share is low::

    python tools/ground_contact.py --difficulty novel --seeds 8200-8209 --models \\
        broad2=standin:edge/weights/standin_depth_broad2.onnx

A measurement for the depth stand-ins (docs/edge.md), not part of a flight.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from typing import Any

import numpy as np

HELD_UP_RATIO = 1.25  # d_c / d above this: the object does not stand where its edge is
RANGE_M = 12.0


def contact_columns(true: np.ndarray, labels: np.ndarray, range_m: float = RANGE_M):
    """Yield (obstacle index, column, rows mask, d, d_c) for each obstacle column within
    ``range_m`` whose lowest obstacle pixel has a ground pixel under it."""
    h = true.shape[0]
    for i in np.unique(labels[labels >= 0]):
        mask = labels == i
        for j in np.flatnonzero(mask.any(axis=0)):
            rows = np.flatnonzero(mask[:, j])
            low = int(rows.max())
            if low + 1 >= h or labels[low + 1, j] >= 0:
                continue  # the frame's edge, or another obstacle under it: no contact seen
            d = float(np.median(true[rows, j]))
            if d <= range_m:
                yield int(i), int(j), rows, d, float(true[low + 1, j])


def summarise(ratios: dict[str, list[tuple[float, float]]]) -> dict[str, Any]:
    """Per kind: columns, medians of d_hat/d and d_c/d, and the held-up columns' share read
    nearer the contact depth than the true one."""
    out: dict[str, Any] = {}
    for kind, pairs in sorted(ratios.items()):
        est, contact = np.log(np.array(pairs)).T
        held = contact > np.log(HELD_UP_RATIO)
        follows = np.abs(est - contact) < np.abs(est)
        out[kind] = {
            "columns": len(pairs),
            "median_est_over_true": float(np.exp(np.median(est))),
            "median_contact_over_true": float(np.exp(np.median(contact))),
            "held_up_columns": int(held.sum()),
            "held_up_read_at_contact": float(follows[held].mean()) if held.any() else None,
        }
    return out


def study(difficulty: str, seeds: list[int], models: list[str], frames_per_world: int,
          range_m: float = RANGE_M) -> dict[str, Any]:  # fmt: skip
    from codrone.bench.depth import bench_frames, make_backends
    from navcore.degage import DegageParams, metric_depth

    backends = make_backends(models, threads=1)
    ratios: dict[str, dict[str, list[tuple[float, float]]]] = {
        m: defaultdict(list) for m in backends
    }
    for seed in seeds:
        for rgb, true, labels, world in bench_frames(seed, difficulty, frames_per_world):
            columns = list(contact_columns(true, labels, range_m))
            if not columns:
                continue
            for label, backend in backends.items():
                est = metric_depth(backend.estimate([rgb], [true])[0], DegageParams())
                for i, j, rows, d, d_c in columns:
                    kind = world.obstacles[i].kind
                    ratios[label][kind].append((float(np.median(est[rows, j])) / d, d_c / d))
    return {"difficulty": difficulty, "seeds": seeds, "frames_per_world": frames_per_world,
            "range_m": range_m, "held_up_ratio": HELD_UP_RATIO,
            "models": {m: summarise(r) for m, r in ratios.items()}}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from codrone.seeds import parse_seeds

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--difficulty", default="novel")
    ap.add_argument("--seeds", default="8200-8209")
    ap.add_argument("--frames-per-world", type=int, default=10)
    ap.add_argument("--range", type=float, default=RANGE_M, help="obstacle columns within, m")
    ap.add_argument("--models", nargs="+", required=True, metavar="LABEL=SPEC")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    result = study(args.difficulty, list(parse_seeds(args.seeds)), args.models,
                   args.frames_per_world, args.range)  # fmt: skip
    print(f"{'model':<14} {'kind':<16} {'cols':>5} {'est/true':>9} {'contact/true':>12} "
          f"{'held up':>8} {'read at contact':>15}")  # fmt: skip
    for model, kinds in result["models"].items():
        for kind, k in kinds.items():
            share = k["held_up_read_at_contact"]
            print(f"{model:<14} {kind:<16} {k['columns']:>5} {k['median_est_over_true']:>9.2f} "
                  f"{k['median_contact_over_true']:>12.2f} {k['held_up_columns']:>8} "
                  f"{'-' if share is None else f'{share:.2f}':>15}")  # fmt: skip
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

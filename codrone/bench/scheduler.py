"""``codrone bench scheduler``: what one scheduling decision costs onboard — FLOPs and time
of building the state and running the actor, per learned scheduler, with the novelty
score (the extended state's one non-trivial input) counted separately.

Per decision: the state tracker's update + :meth:`StateTracker.features` + the actor's
``choose``, timed together on this machine (numpy, one process). The novelty score reads
NavNet's 128×7×7 feature map, which NavNet's own pass gives; the shipped default variant
and the first (``mean``) are timed, each from the map (its averaging counted with it).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from navcore.novelty import DEFAULT_VARIANT, NoveltyModel, default_stats
from navcore.scheduler import (
    MlpScheduler,
    StateTracker,
    default_scheduler_weights,
    mlp_flops,
    save_mlp,
)

TRAINED_EXTENDED_SHAPES = [(8, 60), (60, 60), (60, 8)]  # what `--state extended` trains


def _timed_us(fn, runs: int) -> tuple[float, float]:
    for _ in range(min(50, runs)):
        fn()
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e6), float(np.percentile(ts, 90) * 1e6)


def _decision(mlp: MlpScheduler, rng: np.random.Generator):
    tracker = StateTracker()
    tracker.observe_bandwidth(2.0)
    tracker.observe_depth(0.3, 0.0)

    def one() -> None:
        tracker.update(0.1, 0.2, 2.0)
        tracker.observe_bandwidth(1.5)
        tracker.observe_novelty(0.7)
        mlp.choose(tracker.features(0.5), rng)

    return one


def bench_scheduler(runs: int = 2000) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    rows: dict[str, Any] = {}
    for name in ("a2c", "a2c-paper", "adadrone"):
        mlp = MlpScheduler(default_scheduler_weights(name), name)
        med, p90 = _timed_us(_decision(mlp, rng), runs)
        rows[name] = {"inputs": mlp.inputs, "flops": mlp.flops(), "median_us": med,
                      "p90_us": p90, "weights": mlp.path.name}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:  # the width `--state extended` trains
        layers = [(rng.normal(size=s).astype(np.float32), np.zeros(s[1], np.float32))
                  for s in TRAINED_EXTENDED_SHAPES]  # fmt: skip
        path = save_mlp(Path(tmp) / "m.npz", layers, {"action_set": "codrone", "state": "extended"})
        mlp = MlpScheduler(path, "a2c (trained width)")
        med, p90 = _timed_us(_decision(mlp, rng), runs)
        rows[mlp.name] = {"inputs": 8, "flops": mlp_flops(TRAINED_EXTENDED_SHAPES),
                          "median_us": med, "p90_us": p90, "weights": "random, same shape"}
    fmap = rng.random((128, 7, 7), dtype=np.float32)
    for variant in dict.fromkeys((DEFAULT_VARIANT, "mean")):  # the default, then the first
        novelty = NoveltyModel(default_stats("gray", variant))
        med, p90 = _timed_us(lambda m=novelty: m.score(fmap), runs)
        rows[f"novelty ({variant})"] = {"flops": novelty.flops(), "median_us": med,
                                        "p90_us": p90, "weights": novelty.path.name}  # fmt: skip
    return rows


def format_bench_scheduler(rows: dict[str, Any]) -> str:
    lines = [f"{'':22} {'inputs':>6} {'FLOPs':>8} {'median µs':>10} {'p90 µs':>8}  weights"]
    for name, r in rows.items():
        lines.append(f"{name:22} {r.get('inputs', '-'):>6} {r['flops']:>8} "
                     f"{r['median_us']:>10.1f} {r['p90_us']:>8.1f}  {r['weights']}")  # fmt: skip
    return "\n".join(lines)


def add_bench_scheduler_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--runs", type=int, default=2000, help="timed decisions per figure")
    p.add_argument("--json", default=None, help="write the figures here")


def run_bench_scheduler_cli(args: argparse.Namespace) -> int:
    rows = bench_scheduler(args.runs)
    print(format_bench_scheduler(rows))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0

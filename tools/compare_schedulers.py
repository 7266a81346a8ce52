"""Fly learned schedulers from weight files (and shipped or fixed ones by name) on the same
held-out worlds, traces and speeds; print one markdown row per scheduler, pooled.

    python tools/compare_schedulers.py --seeds 7200-7201 --difficulty mixed medium \\
        --speed 2 3 --trace bw2 --time-limit 90 \\
        a2c-paper onboard trained-ext=out/sched/a2c_extended_8k.npz \\
        trained-paper=out/sched/a2c_paper_8k.npz

A ``NAME=FILE`` argument loads ``FILE`` (any `codrone train scheduler` export); a bare name
is :func:`navcore.scheduler.make_scheduler`'s. Flights are seeded by the world seed; NavNet
runs on onnxruntime (the novelty input from the same pass), one thread a process;
``--depth-model`` and ``--caa`` as in `codrone eval flights`; ``--workers`` processes.
Besides the pooled row, a per-cell table (world, speed, trace) of mean distance.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from codrone.seeds import parse_seeds


def fly(spec: str, seed: int, difficulty: str, speed: float, trace: str, time_limit: float,
        depth_model: str = "standin", caa: str = "paper") -> dict:  # fmt: skip
    from codrone.sim.threads import single_threaded

    single_threaded()
    from codrone.sim.flight import fly_scheduled
    from codrone.sim.latency_files import make_latency
    from codrone.sim.pipeline import Pipeline
    from navcore.caa import ControlParams
    from navcore.scheduler import MlpScheduler, make_scheduler, reads_extended
    from sitl_bridge.world import generate_world

    name, _, path = spec.partition("=")
    scheduler = MlpScheduler(path, name) if path else make_scheduler(name)
    latency = make_latency("jetson-nano", "gpu-workstation", trace, 40.0)
    pipeline = Pipeline(latency, scheduler.nav_colour, 0.25, depth_spec=depth_model,
                        nav_runtime="onnx", novelty=reads_extended(scheduler))  # fmt: skip
    rec = fly_scheduled(generate_world(seed, difficulty), scheduler, pipeline,
                        ControlParams(v_max_m_s=speed), time_limit, seed=seed, trace=trace,
                        caa_mode=caa)  # fmt: skip
    depth = sum(v for k, v in rec.actions.items() if "depth" in k)
    return {"scheduler": name, "seed": seed, "difficulty": difficulty, "speed": speed,
            "trace": trace, "distance_m": rec.distance_m, "end": rec.end_reason,
            "hit": rec.end_obstacle_kind, "e2e_mean_ms": rec.e2e_ms.get("mean"),
            "e2e_min_ms": rec.e2e_ms.get("min"), "depth_share": depth,
            "depth_by_near": rec.depth_by_near}  # fmt: skip


def _near_novel(rows: list[dict]) -> str:
    """Pooled depth share of decisions within 10 m of a novel obstacle / all others, and
    their ratio (codrone.sim.flight.near_class)."""
    near, other = [0, 0], [0, 0]
    for r in rows:
        for cls, (with_depth, n) in r["depth_by_near"].items():
            acc = near if cls == "novel" else other
            acc[0], acc[1] = acc[0] + with_depth, acc[1] + n
    if near[1] == 0:
        return "– (no decision near one)"
    a, b = near[0] / near[1], other[0] / max(other[1], 1)
    ratio = f"{a / b:.1f}×" if b > 0 else ("∞" if a > 0 else "–")
    return f"{a:.2f} / {b:.2f} ({ratio}, {near[1]} near)"


def _fly_row(job: tuple) -> dict:
    return fly(*job)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("schedulers", nargs="+")
    ap.add_argument("--seeds", default="7200-7201")
    ap.add_argument("--difficulty", nargs="+", default=["mixed", "medium"])
    ap.add_argument("--speed", nargs="+", type=float, default=[2.0, 3.0])
    ap.add_argument("--trace", nargs="+", default=["bw2"])
    ap.add_argument("--time-limit", type=float, default=90.0)
    ap.add_argument("--depth-model", default="standin")
    ap.add_argument("--caa", choices=("paper", "steer"), default="paper")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    jobs = [(s, seed, d, v, tr, args.time_limit, args.depth_model, args.caa)
            for s in args.schedulers for seed in parse_seeds(args.seeds)
            for d in args.difficulty for v in args.speed for tr in args.trace]  # fmt: skip
    if args.workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(_fly_row, jobs))
    else:
        rows = [_fly_row(j) for j in jobs]
    print("| scheduler | flights | mean m | min m | max m | e2e mean / min ms | depth share "
          "| depth share near novel / elsewhere | ends |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for s in args.schedulers:
        name = s.partition("=")[0]
        mine = [r for r in rows if r["scheduler"] == name]
        ends: dict[str, int] = {}
        for r in mine:
            ends[r["end"]] = ends.get(r["end"], 0) + 1
        dist = [r["distance_m"] for r in mine]
        print(f"| {name} | {len(mine)} | {np.mean(dist):.1f} | {min(dist):.1f} | "
              f"{max(dist):.1f} | {np.mean([r['e2e_mean_ms'] for r in mine]):.0f} / "
              f"{min(r['e2e_min_ms'] for r in mine):.0f} | "
              f"{np.mean([r['depth_share'] for r in mine]):.2f} | {_near_novel(mine)} | "
              f"{', '.join(f'{k} {v}' for k, v in sorted(ends.items()))} |")
    cells = sorted({(r["difficulty"], r["speed"], r["trace"]) for r in rows})
    names = [s.partition("=")[0] for s in args.schedulers]
    print()
    print("| world | V m/s | trace | " + " | ".join(names) + " |")
    print("|" + " --- |" * (3 + len(names)))
    for d, v, tr in cells:
        means = [np.mean([r["distance_m"] for r in rows if r["scheduler"] == n
                          and (r["difficulty"], r["speed"], r["trace"]) == (d, v, tr)])
                 for n in names]  # fmt: skip
        print(f"| {d} | {v:g} | {tr} | " + " | ".join(f"{m:.1f}" for m in means) + " |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

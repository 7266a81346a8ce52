"""Where a grid flight's time goes: cProfile of one flight of `config/paper-eval.toml`'s
grid, and NavNet's per-decision cost with and without the features export, in one process.

    python tools/profile_flight.py flight codrone mixed --seconds 120 --seed 17
    python tools/profile_flight.py navnet --frames 50 --rounds 3
    python tools/profile_flight.py blas --frames 50

``flight``: the method's first grid spec on that world at 1.5 m/s (bw2 for linked methods),
flown for ``--seconds`` on ``--seed``; prints the wall time, the outcome and the top
functions by cumulative and own time. ``navnet``: ms a decision for s and p alone (the
plain export), s and p on the plain export plus the torch twin's features (the path before
the features export), and one pass of the features export, alternating in rounds.
``blas``: ms a frame of the position novelty score on the features export's maps, with
numpy's BLAS pool at its default and capped at one thread (run it beside other work: the
default pool's threads spin against it).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from dataclasses import replace


def profile_flight(method: str, world: str, seconds: float, seed: int, top: int) -> None:
    from codrone.paper_eval import capabilities
    from codrone.paper_eval.config import load_config
    from codrone.paper_eval.flight import fly_spec
    from codrone.paper_eval.grid import expand

    cfg = load_config()
    specs, _ = expand(cfg, cfg.grid, capabilities.detect())
    spec = next(s for s in specs if s.method == method and s.world == world
                and s.speed_m_s == 1.5 and s.trace in (None, "bw2"))  # fmt: skip
    spec = replace(spec, seed=seed, time_limit_s=seconds)
    prof = cProfile.Profile()
    start = time.perf_counter()
    prof.enable()
    res = fly_spec(spec.to_dict())
    prof.disable()
    print(f"{method} {world} seed {seed}: wall {time.perf_counter() - start:.1f} s, "
          f"{res['distance_m']:.1f} m, {res['end_reason']}, {res['decisions']} decisions")
    stats = pstats.Stats(prof)
    stats.sort_stats("cumulative").print_stats(top)
    stats.sort_stats("tottime").print_stats(top)


def bench_navnet(frames: int, rounds: int) -> None:
    import numpy as np

    from codrone.sim.navnet_runtime import make_navnet
    from codrone.sim.threads import single_threaded
    from navcore.navnet import NavNetPolicy

    single_threaded()
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (200, 200, 3), dtype=np.uint8) for _ in range(frames)]
    plain, twin = make_navnet("gray", "onnx"), NavNetPolicy("gray")
    features = make_navnet("gray", "onnx", features=True)
    paths = {"s, p (plain export)": plain.predict,
             "s, p + torch twin's features (before)": lambda r: (plain.predict(r),
                                                                 twin.predict_features(r)),
             "s, p, map in one pass (features export)": features.predict_map}  # fmt: skip
    for k in range(rounds):
        ms = {}
        for name, fn in paths.items():
            start = time.perf_counter()
            for r in images:
                fn(r)
            ms[name] = 1e3 * (time.perf_counter() - start) / frames
        before, after = list(ms.values())[1:]
        print(f"round {k}: " + ", ".join(f"{n} {v:.2f} ms" for n, v in ms.items())
              + f"; before / after {before / after:.2f}x")


def bench_blas(frames: int) -> None:
    import numpy as np
    import torch
    from threadpoolctl import threadpool_limits

    from codrone.sim.navnet_runtime import make_navnet
    from navcore.novelty import NoveltyModel, default_stats

    torch.set_num_threads(1)
    model, nav = NoveltyModel(default_stats("gray")), make_navnet("gray", "onnx", features=True)
    rng = np.random.default_rng(0)
    maps = [nav.predict_map(rng.integers(0, 256, (200, 200, 3), dtype=np.uint8))[2]
            for _ in range(frames)]  # fmt: skip

    def timed() -> float:
        start = time.perf_counter()
        for h in maps:
            model.score(h)
        return 1e3 * (time.perf_counter() - start) / frames

    default = timed()
    with threadpool_limits(limits=1):
        one = timed()
    print(f"position score: BLAS pool at its default {default:.2f} ms a frame, "
          f"one thread {one:.2f} ms")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    f = sub.add_parser("flight")
    f.add_argument("method")
    f.add_argument("world")
    f.add_argument("--seconds", type=float, default=120.0)
    f.add_argument("--seed", type=int, default=17)
    f.add_argument("--top", type=int, default=30)
    n = sub.add_parser("navnet")
    n.add_argument("--frames", type=int, default=50)
    n.add_argument("--rounds", type=int, default=3)
    b = sub.add_parser("blas")
    b.add_argument("--frames", type=int, default=50)
    args = ap.parse_args()
    if args.what == "flight":
        profile_flight(args.method, args.world, args.seconds, args.seed, args.top)
    elif args.what == "navnet":
        bench_navnet(args.frames, args.rounds)
    else:
        bench_blas(args.frames)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

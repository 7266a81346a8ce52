"""What one depth thread per flight saves when flights run side by side, measured in one run.

The grid flies one flight per core. A flight's depth network ran on ONNX Runtime's default
intra-op pool (a thread per core, spinning between runs), so each depth-reading flight took
the other flight's core as well. This bench flies the depth-reading methods' grid specs
(``config/paper-eval.toml``, bw2 for linked methods) on both worlds and the tuning cases of
``codrone bench flight --grid-flights``, cut to ``--seconds``, through the grid's own
``fly_spec`` in a pool of ``--workers`` processes: once with the library's default pool
("before": :data:`codrone.sim.threads.DEPTH_THREADS` = 0) and once with one thread
("after"), the two sides alternating over ``--rounds``. Prints the wall of each side (the
median over rounds), the ratio, and whether every record is the same field for field::

    codrone bench flight --parallel --seconds 60 --rounds 2
"""

from __future__ import annotations

import multiprocessing as mp
import statistics
import time
from dataclasses import replace
from typing import Any

from codrone.bench.grid_cases import GRID_CASES, GRID_WORLDS, WALL_FIELDS, same_record

# The grid's methods whose flights read the depth network on (nearly) every decision.
DEPTH_METHODS = ("offload", "local")


def _init(depth_threads: int) -> None:
    from codrone.sim import threads

    threads.DEPTH_THREADS = depth_threads


def _fly(spec: dict[str, Any]) -> dict[str, Any]:
    from codrone.paper_eval.flight import fly_spec

    record = fly_spec(spec)
    return {k: v for k, v in record.items() if k not in WALL_FIELDS}


def _side(specs: list[dict[str, Any]], workers: int, depth_threads: int) -> tuple[float, list]:
    start = time.perf_counter()
    # spawn, as the grid's own pool: nothing inherited from this process.
    with mp.get_context("spawn").Pool(workers, _init, (depth_threads,)) as pool:
        records = pool.map(_fly, specs, chunksize=1)
    return time.perf_counter() - start, records


def grid_depth_specs(
    seconds: float, methods: tuple[str, ...] = DEPTH_METHODS, config_path: str | None = None
) -> list[dict[str, Any]]:
    """The grid specs of ``methods`` on the bench's worlds and tuning cases, cut to
    ``seconds``."""
    from codrone.paper_eval import capabilities
    from codrone.paper_eval.config import load_config
    from codrone.paper_eval.grid import expand

    cfg = load_config(config_path)
    specs, _ = expand(cfg, cfg.grid, capabilities.detect())
    out = []
    for method in methods:
        for world in GRID_WORLDS:
            for seed, speed in GRID_CASES:
                spec = next(x for x in specs if x.method == method and x.world == world
                            and x.speed_m_s == speed and x.trace in (None, "bw2"))  # fmt: skip
                out.append(replace(spec, seed=seed, time_limit_s=seconds).to_dict())
    return out


def bench_parallel(seconds: float = 60.0, rounds: int = 2, workers: int = 2) -> dict[str, Any]:
    """Wall of the depth-reading grid flights, ``workers`` at a time, with ONNX Runtime's
    default pool and with one thread, and whether their records are the same."""
    if rounds < 1 or workers < 1:
        raise ValueError("rounds and workers must be >= 1")
    specs = grid_depth_specs(seconds)
    walls: dict[str, list[float]] = {"before": [], "after": []}
    records: dict[str, list] = {}
    for r in range(rounds):
        order = ("before", "after") if r % 2 == 0 else ("after", "before")
        for side in order:
            wall, recs = _side(specs, workers, 0 if side == "before" else 1)
            walls[side].append(wall)
            records.setdefault(side, recs)
    before, after = (statistics.median(walls[s]) for s in ("before", "after"))
    pairs = zip(specs, records["before"], records["after"], strict=True)
    flights = [{"method": s["method"], "world": s["world"], "seed": s["seed"],
                "speed_m_s": s["speed_m_s"], "distance_m": a["distance_m"],
                "end_reason": a["end_reason"], "identical": same_record(b, a)}
               for s, b, a in pairs]  # fmt: skip
    same = all(f["identical"] for f in flights)
    return {"flights": flights, "seconds": seconds, "rounds": rounds, "workers": workers,
            "wall_before_s": before, "wall_after_s": after, "walls": walls,
            "speedup": before / after, "identical": same}  # fmt: skip


def format_parallel(r: dict[str, Any]) -> str:
    lines = [f"{f['method']:>8} {f['world']:>6} seed {f['seed']} {f['speed_m_s']} m/s: "
             f"{f['distance_m']:.1f} m, {f['end_reason']}, "
             f"{'same record' if f['identical'] else 'RECORDS DIFFER'}"
             for f in r["flights"]]  # fmt: skip
    lines.append(
        f"{len(r['flights'])} flights of {r['seconds']:.0f} s, {r['workers']} at a time: "
        f"wall {r['wall_before_s']:.1f} s with ONNX Runtime's default pool, "
        f"{r['wall_after_s']:.1f} s with one depth thread ({r['speedup']:.2f}x; median of "
        f"{r['rounds']} alternating rounds); records "
        f"{'identical' if r['identical'] else 'DIFFER'}"
    )
    return "\n".join(lines)

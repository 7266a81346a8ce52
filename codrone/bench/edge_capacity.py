"""``codrone bench edge --edge-process``: batched vs unbatched against real ``codrone edge``
processes, with the edge's own CPU time per reply.

The in-process bench (:mod:`codrone.bench.edge`) shares one interpreter — and one GIL —
between the drones' HTTP clients and the edge, and its replies per second depend on the
CPU share the process gets on a shared machine. Here each mode is its own ``codrone edge``
subprocess (``--max-batch 16 --batch-wait-ms 5`` and ``--max-batch 1 --batch-wait-ms 0``),
and besides wall-clock replies per second the edge's user + system CPU seconds over the
measured window are read from ``/proc``: CPU ms per reply is what a dedicated edge's
capacity follows (cores / CPU per reply) and is far less sensitive to other jobs. Modes
alternate for ``rounds`` rounds (batched, unbatched, batched, …) so that a drift in the
machine's load hits both. With several ``--edge-tree`` checkouts (A/B: the same command
against two versions of the edge) each round runs every tree, in an order that alternates
from round to round, and the ratios are per tree.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import aiohttp
import numpy as np

from codrone.bench.edge_load import _drone, sim_jpegs
from codrone.bench.edge_soak import _wait_ready, cpu_seconds, edge_process

MODES = {
    "batched": ["--max-batch", "16", "--batch-wait-ms", "5"],
    "unbatched": ["--max-batch", "1", "--batch-wait-ms", "0"],
}


async def _measure(url, pid, n, frames, depth, seconds, rate_hz) -> dict:
    lat: list[tuple[float, int, float]] = []
    errors: list[str] = []
    nav = f"{url}/v1/navigate"
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as session:
        await _drone(session, nav, 0, frames, depth, rate_hz, time.monotonic() + 0.5, [], [])
        cpu0, t0 = cpu_seconds(pid), time.monotonic()
        until = t0 + seconds
        await asyncio.gather(*(
            _drone(session, nav, d, frames, depth, rate_hz, until, lat, errors, d / n)
            for d in range(n)
        ))  # fmt: skip
        cpu, wall = cpu_seconds(pid) - cpu0, time.monotonic() - t0
    ms = np.array([x[0] for x in lat]) if lat else np.array([np.nan])
    return {
        "replies": len(lat), "errors": len(errors), "error_kinds": sorted(set(errors)),
        "throughput_rps": len(lat) / wall, "offered_rps": n * rate_hz,
        "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
        "mean_batch": float(np.mean([x[1] for x in lat])) if lat else 0.0,
        "edge_cpu_s": cpu, "edge_cpu_ms_per_reply": cpu * 1e3 / max(len(lat), 1),
        "edge_cpu_util": cpu / wall,
    }  # fmt: skip


def bench_edge_processes(
    n: int = 16,
    seconds: float = 8.0,
    rate_hz: float = 1000.0,
    depth: bool = True,
    depth_backend: str = "standin",
    rounds: int = 2,
    trees: list[str | None] | None = None,
) -> dict:
    """Alternate batched / unbatched edges ``rounds`` times, for each tree in ``trees``
    (None: this checkout); returns runs and ratios."""
    frames = sim_jpegs(depth=depth)
    backend = depth_backend if depth else "none"
    trees = list(trees or [None])
    runs = []
    for rnd in range(rounds):
        for tree in trees if rnd % 2 == 0 else trees[::-1]:
            for mode, extra in MODES.items():
                with edge_process(backend, extra, tree) as edge:

                    async def main(edge=edge) -> dict:
                        await _wait_ready(edge.url, edge.proc, 180.0)
                        return await _measure(edge.url, edge.proc.pid, n, frames, depth,
                                              seconds, rate_hz)  # fmt: skip

                    run = asyncio.run(main())
                runs.append({"round": rnd, "tree": tree, "mode": mode, "drones": n, **run})
    ratios = ab_ratios(runs, rounds, trees)
    config = {"drones": n, "seconds": seconds, "rate_hz": rate_hz, "depth": backend,
              "jpeg": "RGB q80" if depth else "gray q95", "rounds": rounds,
              "edge_trees": trees}  # fmt: skip
    return {"config": config, "runs": runs, "ratios": ratios}


def ab_ratios(runs: list[dict], rounds: int, trees: list[str | None]) -> list[dict]:
    """Per (round, tree): batched / unbatched throughput, unbatched / batched CPU per
    reply, batched / unbatched p99."""
    ratios = []
    for rnd, tree in ((rnd, tree) for rnd in range(rounds) for tree in trees):
        b, u = (next(r for r in runs if r["round"] == rnd and r["tree"] == tree
                     and r["mode"] == m) for m in MODES)  # fmt: skip
        ratios.append({
            "round": rnd, "tree": tree,
            "throughput": b["throughput_rps"] / max(u["throughput_rps"], 1e-9),
            "cpu_per_reply": u["edge_cpu_ms_per_reply"] / max(b["edge_cpu_ms_per_reply"], 1e-9),
            "p99": b["p99_ms"] / max(u["p99_ms"], 1e-9),
        })  # fmt: skip
    return ratios


def format_bench_edge_processes(result: dict) -> str:
    cfg = result["config"]
    lines = [
        f"edge processes: {cfg['drones']} drones at {cfg['rate_hz']:g} Hz, depth "
        f"{cfg['depth']}, {cfg['jpeg']}, {cfg['seconds']:g} s per run",
        f"{'rnd':>3s} {'tree':12s} {'mode':9s} {'rps':>7s} {'p50 ms':>7s} {'p99 ms':>7s} "
        f"{'errors':>6s} {'batch':>5s} {'cpu ms/reply':>12s} {'cpu util':>8s}",
    ]
    for r in result["runs"]:
        lines.append(
            f"{r['round']:3d} {_tree_name(r['tree']):12s} {r['mode']:9s} "
            f"{r['throughput_rps']:7.1f} {r['p50_ms']:7.1f} {r['p99_ms']:7.1f} "
            f"{r['errors']:6d} {r['mean_batch']:5.2f} "
            f"{r['edge_cpu_ms_per_reply']:12.2f} {r['edge_cpu_util']:8.2f}"
        )
    for rt in result["ratios"]:
        lines.append(
            f"round {rt['round']} {_tree_name(rt['tree'])}: batched/unbatched throughput "
            f"{rt['throughput']:.2f}x, "
            f"edge CPU per reply {rt['cpu_per_reply']:.2f}x less, p99 {rt['p99']:.2f}x"
        )
    return "\n".join(lines)


def _tree_name(tree: str | None) -> str:
    return "this" if tree is None else Path(tree).name[-12:]

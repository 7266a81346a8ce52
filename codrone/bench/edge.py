"""``codrone bench edge``: N simulated drones at 10 Hz against a local edge, batched and
unbatched in the same run.

Frames are real: rendered once by :class:`sitl_bridge.sim.SimCore` along a generated world
and JPEG-encoded (RGB at quality 80 with depth, grayscale at 95 without). The edge runs in
this process on 127.0.0.1 (a free port), with the shipped NavNet and the configured depth
backend, loaded once and shared by both modes: ``batched`` (max_batch 16, 5 ms wait) and
``unbatched`` (max_batch 1). Drone d of N starts at phase d/N of the 100 ms period (drones
are not in lockstep), then sends one request every 100 ms (waiting for the previous
answer; a late drone re-anchors rather than bursts) for ``--seconds``; every request is
bounded by a 2 s timeout. Reported per (N, mode): replies per second, p50 / p99
latency (client side, ms), errors, mean batch size; and per N the batched / unbatched
throughput and p99 ratios.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from pathlib import Path

import aiohttp
import numpy as np

from codrone.bench.edge_load import REQUEST_TIMEOUT_S, _drone, sim_jpegs


def add_bench_edge_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drones", default="1,4,16", help="comma-separated drone counts")
    p.add_argument("--seconds", type=float, default=5.0, help="per (N, mode) run, wall s")
    p.add_argument("--rate-hz", type=float, default=10.0, help="requests per drone per s")
    p.add_argument("--no-depth", action="store_true", help="navigation only (gray JPEG)")
    p.add_argument("--depth", dest="depth_backend", default="standin", help="depth backend spec")
    p.add_argument("--navnet-weights", default="", help="NavNet weights (default: shipped)")
    p.add_argument("--threads", type=int, default=1, help="torch threads on the edge")
    p.add_argument("--json", default=None, help="write the figures here")
    p.add_argument(
        "--soak",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="soak instead: the first --drones count at --rate-hz against a "
        "`codrone edge` subprocess for SECONDS, depth for --depth-share of "
        "the drones; latency and the edge's resident memory over time",
    )
    p.add_argument("--depth-share", type=float, default=1 / 3, help="soak: share with depth")
    p.add_argument("--sample-s", type=float, default=5.0, help="soak: RSS sample period, s")
    p.add_argument("--plot", default=None, help="soak: write the plot (PNG) here")
    p.add_argument(
        "--edge-process",
        action="store_true",
        help="batched vs unbatched against `codrone edge` subprocesses (the first --drones "
        "count), with the edge's CPU time per reply; modes alternate for --rounds",
    )
    p.add_argument("--rounds", type=int, default=2, help="--edge-process: rounds")
    p.add_argument(
        "--edge-tree",
        action="append",
        default=None,
        help="--edge-process: run the edge from this source checkout; give it twice or more "
        "for an A/B in one run (rounds alternate the trees)",
    )


async def _run_mode(
    navigator, n: int, mode: str, frames, depth, seconds, rate_hz, max_batch: int = 16
) -> dict:
    from aiohttp import web

    from edge.config import EdgeSettings
    from edge.service import create_app

    batch = max_batch if mode == "batched" else 1
    settings = EdgeSettings(
        port=0,
        max_batch=batch,
        batch_wait_ms=5.0 if batch > 1 else 0.0,
        request_timeout_s=REQUEST_TIMEOUT_S,
    )
    runner = web.AppRunner(create_app(settings, navigator), handle_signals=False, access_log=None)
    await runner.setup()
    try:
        site = web.TCPSite(runner, "127.0.0.1", 0)
        await site.start()
        port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
        url = f"http://127.0.0.1:{port}/v1/navigate"
        lat: list[tuple[float, int]] = []
        errors: list[str] = []
        connector = aiohttp.TCPConnector(limit=0)
        async with aiohttp.ClientSession(connector=connector) as session:
            # Warm-up: one request per drone, not counted.
            await _drone(session, url, 0, frames, depth, rate_hz, time.monotonic() + 0.3, [], [])
            t0 = time.monotonic()
            until = t0 + seconds
            await asyncio.gather(
                *(_drone(session, url, d, frames, depth, rate_hz, until, lat, errors, d / n)
                  for d in range(n))
            )  # fmt: skip
            wall = time.monotonic() - t0
    finally:
        await asyncio.wait_for(runner.cleanup(), timeout=10.0)
    ms = np.array([x[0] for x in lat]) if lat else np.array([np.nan])
    return {
        "drones": n,
        "mode": mode,
        "replies": len(lat),
        "errors": len(errors),
        "error_kinds": sorted(set(errors)),
        "throughput_rps": len(lat) / wall,
        "offered_rps": n * rate_hz,
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_batch": float(np.mean([x[1] for x in lat])) if lat else 0.0,
    }


def bench_edge(
    drones: list[int],
    seconds: float = 5.0,
    rate_hz: float = 10.0,
    depth: bool = True,
    depth_backend: str = "standin",
    navnet_weights: str = "",
    threads: int = 1,
) -> dict:
    """Run every (N, mode); returns ``{"config", "runs", "ratios"}``."""
    from edge.config import EdgeSettings
    from edge.service import load_navigator

    settings = EdgeSettings(
        depth_backend=depth_backend if depth else "none",
        navnet_weights=navnet_weights,
        torch_threads=threads,
    )
    navigator = load_navigator(settings)
    frames = sim_jpegs(depth=depth)

    async def main() -> list[dict]:
        runs = []
        for n in drones:
            for mode in ("batched", "unbatched"):
                runs.append(await _run_mode(navigator, n, mode, frames, depth, seconds, rate_hz))
        return runs

    runs = asyncio.run(main())
    ratios = {}
    for n in drones:
        b, u = (
            next(r for r in runs if r["drones"] == n and r["mode"] == m)
            for m in ("batched", "unbatched")
        )
        ratios[str(n)] = {
            "throughput": b["throughput_rps"] / max(u["throughput_rps"], 1e-9),
            "p99": b["p99_ms"] / max(u["p99_ms"], 1e-9),
        }
    depth_name = navigator.depth.description if navigator.depth is not None else None
    config = {
        "seconds": seconds,
        "rate_hz": rate_hz,
        "depth": depth_name,
        "jpeg": "RGB q80" if depth else "gray q95",
        "frame_px": "200x200",
        "frames_bytes_mean": float(np.mean([len(f) for f in frames])),
        "torch_threads": threads,
    }
    return {"config": config, "runs": runs, "ratios": ratios}


def format_bench_edge(result: dict) -> str:
    cfg = result["config"]
    lines = [
        f"depth: {cfg['depth']}; {cfg['jpeg']}, "
        f"{cfg['rate_hz']:.0f} Hz per drone, {cfg['seconds']:.0f} s per run",
        f"{'N':>3s} {'mode':9s} {'rps':>7s} {'offered':>7s} {'p50 ms':>7s} {'p99 ms':>7s} "
        f"{'errors':>6s} {'batch':>5s}",
    ]
    for r in result["runs"]:
        lines.append(
            f"{r['drones']:3d} {r['mode']:9s} {r['throughput_rps']:7.1f} "
            f"{r['offered_rps']:7.0f} {r['p50_ms']:7.1f} {r['p99_ms']:7.1f} "
            f"{r['errors']:6d} {r['mean_batch']:5.2f}"
        )
    for n, rt in result["ratios"].items():
        lines.append(
            f"N={n}: batched/unbatched throughput {rt['throughput']:.2f}x, p99 {rt['p99']:.2f}x"
        )
    return "\n".join(lines)


def run_bench_edge_cli(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.threads)
    drones = [int(x) for x in args.drones.split(",") if x.strip()]
    if args.soak > 0:
        from codrone.bench.edge_soak import run_soak_cli

        return run_soak_cli(args, drones[0])
    if args.edge_process:
        from codrone.bench.edge_capacity import bench_edge_processes, format_bench_edge_processes

        result = bench_edge_processes(drones[0], args.seconds, args.rate_hz, not args.no_depth,
                                      args.depth_backend, args.rounds,
                                      args.edge_tree)  # fmt: skip
        print(format_bench_edge_processes(result))
        if args.json:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        return 0
    result = bench_edge(
        drones,
        args.seconds,
        args.rate_hz,
        not args.no_depth,
        args.depth_backend,
        args.navnet_weights,
        args.threads,
    )
    print(format_bench_edge(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0

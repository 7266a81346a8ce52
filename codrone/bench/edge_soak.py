"""``codrone bench edge --soak SECONDS``: a long run of N simulated drones against a real
``codrone edge`` process — errors, latency, and the edge's resident memory over time.

The edge runs as a subprocess (``python -m codrone.cli edge``, shipped NavNet, the chosen
depth backend, default settings: micro-batching on) so that its resident set is its own,
read from ``/proc/<pid>/status`` every ``--sample-s``. Drones ``0 .. round(N·share)−1``
ask for depth with RGB JPEG q80 frames, the others navigate only with grayscale q95 (as
the companion sends them); each sends at ``--rate-hz`` with the staggered phases of
:mod:`codrone.bench.edge`. Reported: replies, errors (by kind), p50 / p99 latency (client
side) overall and per sample window, and the least-squares slope of RSS against time
after a warm-up (the first 10 % of the run, at least one sample window), in MB per hour.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import aiohttp
import numpy as np

from codrone.bench.edge_load import _drone, sim_jpegs


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mb(pid: int) -> float:
    """Resident set size of ``pid`` (MB), from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def rss_slope(samples: list[tuple[float, float]], warmup_s: float) -> dict:
    """Linear fit of (t_s, rss_mb) after ``warmup_s``: slope in MB/h, and the fit's ends."""
    pts = np.array([s for s in samples if s[0] >= warmup_s])
    if len(pts) < 3:
        return {"slope_mb_per_h": float("nan"), "points": len(pts)}
    slope, intercept = np.polyfit(pts[:, 0], pts[:, 1], 1)
    return {
        "slope_mb_per_h": float(slope * 3600.0),
        "intercept_mb": float(intercept),
        "points": int(len(pts)),
        "from_s": float(pts[0, 0]),
        "rss_first_mb": float(pts[0, 1]),
        "rss_last_mb": float(pts[-1, 1]),
        "rss_max_mb": float(pts[:, 1].max()),
    }


async def _wait_ready(url: str, proc: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    async with aiohttp.ClientSession() as session:
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise RuntimeError(f"the edge exited with {proc.returncode} while loading")
            with contextlib.suppress(aiohttp.ClientError, OSError):
                async with session.get(f"{url}/readyz") as r:
                    if r.status == 200:
                        return
            await asyncio.sleep(0.5)
    raise TimeoutError(f"the edge was not ready within {timeout_s:.0f} s")


async def _soak(
    url: str, pid: int, n: int, seconds: float, rate_hz: float, share: float, sample_s: float
) -> dict:
    n_depth = int(round(n * share))
    rgb, gray = sim_jpegs(depth=True), sim_jpegs(depth=False)
    lat: list[tuple[float, int, float]] = []
    errors: list[str] = []
    samples: list[tuple[float, float]] = []
    t0 = time.monotonic()
    until = t0 + seconds

    async def sampler() -> None:
        while True:
            samples.append((time.monotonic() - t0, rss_mb(pid)))
            await asyncio.sleep(sample_s)

    nav = f"{url}/v1/navigate"
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as session:
        task = asyncio.create_task(sampler())
        try:
            await asyncio.gather(*(
                _drone(session, nav, d, rgb if d < n_depth else gray, d < n_depth, rate_hz,
                       until, lat, errors, d / n)
                for d in range(n)
            ))  # fmt: skip
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    samples.append((time.monotonic() - t0, rss_mb(pid)))
    wall = time.monotonic() - t0
    ms = np.array([x[0] for x in lat]) if lat else np.array([np.nan])
    done = np.array([x[2] - t0 for x in lat]) if lat else np.array([])
    windows = []
    for w0 in np.arange(0.0, wall, sample_s):
        sel = ms[(done >= w0) & (done < w0 + sample_s)] if lat else np.array([])
        if len(sel):
            windows.append({"t_s": float(w0 + sample_s / 2), "replies": int(len(sel)),
                            "p50_ms": float(np.percentile(sel, 50)),
                            "p99_ms": float(np.percentile(sel, 99))})  # fmt: skip
    warmup = max(sample_s, 0.1 * seconds)
    return {
        "drones": n, "depth_drones": n_depth, "rate_hz": rate_hz, "seconds": seconds,
        "wall_s": wall, "replies": len(lat), "offered": int(n * rate_hz * seconds),
        "errors": len(errors), "error_kinds": sorted(set(errors)),
        "throughput_rps": len(lat) / wall,
        "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
        "mean_batch": float(np.mean([x[1] for x in lat])) if lat else 0.0,
        "rss": samples, "windows": windows, "rss_fit": rss_slope(samples, warmup),
        "frames_bytes_mean": {"rgb": float(np.mean([len(f) for f in rgb])),
                              "gray": float(np.mean([len(f) for f in gray]))},
    }  # fmt: skip


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of ``pid`` so far (s), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class EdgeProcess:
    url: str
    proc: subprocess.Popen
    command: str
    log_tail: list[str] = field(default_factory=list)


@contextlib.contextmanager
def edge_process(
    depth_backend: str, extra: Sequence[str] = (), tree: str | None = None
) -> Iterator[EdgeProcess]:
    """``codrone edge`` on a free port; SIGTERM, then SIGKILL, on the way out. Its log goes
    to a file (a pipe nobody reads would fill and stall the edge); the last lines are kept
    in ``log_tail``. ``tree``: run the edge from that source checkout (A/B comparisons)."""
    port = _free_port()
    cmd = [sys.executable, "-m", "codrone.cli", "edge", "--port", str(port),
           "--depth", depth_backend, *extra]  # fmt: skip
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    cwd = None
    if tree:  # `python -m` puts the working folder first on sys.path: run it in the tree
        cwd = env["PYTHONPATH"] = str(Path(tree).resolve())
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=log)
        edge = EdgeProcess(f"http://127.0.0.1:{port}", proc, " ".join(cmd))
        try:
            yield edge
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.seek(0)
            edge.log_tail = log.read().decode(errors="replace").splitlines()[-5:]


def soak_edge(
    n: int = 16,
    seconds: float = 600.0,
    rate_hz: float = 10.0,
    depth_share: float = 1 / 3,
    depth_backend: str = "standin",
    sample_s: float = 5.0,
) -> dict:
    """Start ``codrone edge`` on a free port, soak it, stop it."""
    with edge_process(depth_backend) as edge:

        async def main() -> dict:
            await _wait_ready(edge.url, edge.proc, 180.0)
            return await _soak(edge.url, edge.proc.pid, n, seconds, rate_hz, depth_share,
                               sample_s)  # fmt: skip

        result = asyncio.run(main())
    result["edge_exit"] = edge.proc.returncode
    result["edge_log_tail"] = edge.log_tail
    result["command"] = edge.command
    return result


def format_soak(r: dict) -> str:
    fit = r["rss_fit"]
    return "\n".join([
        f"soak: {r['drones']} drones at {r['rate_hz']:.0f} Hz ({r['depth_drones']} with depth),"
        f" {r['wall_s']:.0f} s",
        f"replies {r['replies']} of {r['offered']} offered ({r['throughput_rps']:.1f}/s), "
        f"errors {r['errors']} {r['error_kinds']}, mean batch {r['mean_batch']:.2f}",
        f"latency p50 {r['p50_ms']:.1f} ms, p99 {r['p99_ms']:.1f} ms",
        f"edge RSS {fit.get('rss_first_mb', float('nan')):.1f} -> "
        f"{fit.get('rss_last_mb', float('nan')):.1f} MB (max {fit.get('rss_max_mb', 0):.1f}); "
        f"slope after {fit.get('from_s', 0):.0f} s: {fit['slope_mb_per_h']:+.2f} MB/h "
        f"({fit['points']} samples)",
    ])  # fmt: skip


def plot_soak(r: dict, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    t, rss = np.array(r["rss"]).T
    ax1.plot(t, rss, ".-", label="edge RSS")
    fit = r["rss_fit"]
    if np.isfinite(fit["slope_mb_per_h"]):
        tt = np.array([fit["from_s"], t[-1]])
        ax1.plot(tt, fit["intercept_mb"] + fit["slope_mb_per_h"] / 3600.0 * tt, "--",
                 label=f"fit: {fit['slope_mb_per_h']:+.2f} MB/h")  # fmt: skip
    ax1.set_ylabel("resident memory (MB)")
    ax1.legend()
    w = r["windows"]
    ax2.plot([x["t_s"] for x in w], [x["p50_ms"] for x in w], label="p50")
    ax2.plot([x["t_s"] for x in w], [x["p99_ms"] for x in w], label="p99")
    ax2.set_ylabel("latency (ms)")
    ax2.set_xlabel("time (s)")
    ax2.legend()
    fig.suptitle(f"edge soak: {r['drones']} drones at {r['rate_hz']:.0f} Hz, "
                 f"{r['depth_drones']} with depth; {r['errors']} errors")  # fmt: skip
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_soak_cli(args: argparse.Namespace, drones: int) -> int:
    result = soak_edge(drones, args.soak, args.rate_hz, args.depth_share, args.depth_backend,
                       args.sample_s)  # fmt: skip
    print(format_soak(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    if args.plot:
        plot_soak(result, args.plot)
    return 0 if result["errors"] == 0 else 1

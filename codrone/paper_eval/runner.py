"""Fly the grid's pending flights on a local process pool or as Ray tasks; either way the
parent process appends each finished flight to the store the moment it ends.

A flight that raises is not stored (the next run tries it again); its error is returned
and written to ``errors.jsonl`` beside the store.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from tqdm import tqdm

from codrone.paper_eval.grid import FlightSpec, flight_key
from codrone.paper_eval.store import ResultStore, code_version, git_describe

log = logging.getLogger(__name__)


@dataclass
class RunSummary:
    planned: int = 0
    already_stored: int = 0
    flown: int = 0
    failed: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    flight_wall_s: list[float] = field(default_factory=list)
    interrupted: bool = False  # stopped by Ctrl-C or SIGTERM; the flights stored stay


def _job(specs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A worker's unit: fly one family of specs (codrone.paper_eval.family; most are of
    one); an exception comes back as data, not a dead pool."""
    if len(specs) > 1:
        from codrone.paper_eval.family import fly_family

        return fly_family(specs)
    from codrone.paper_eval.flight import fly_spec

    try:
        return [{"spec": specs[0], "result": fly_spec(specs[0])}]
    except Exception as exc:
        return [{"spec": specs[0], "error": f"{type(exc).__name__}: {exc}",
                 "traceback": traceback.format_exc()}]  # fmt: skip


def _local(jobs: list[list[dict[str, Any]]], workers: int) -> Iterator[list[dict[str, Any]]]:
    if workers <= 1:
        for job in jobs:
            yield _job(job)
        return
    # spawn: no PyBullet or torch state forked from this process (a family forks its own
    # worker, codrone.paper_eval.family); a fresh worker every 20 tasks keeps memory flat.
    with mp.get_context("spawn").Pool(workers, maxtasksperchild=20) as pool:
        yield from pool.imap_unordered(_job, jobs)


def _ray(
    jobs: list[list[dict[str, Any]]], address: str, workers: int
) -> Iterator[list[dict[str, Any]]]:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray needs Ray: pip install 'codrone[cluster]'") from None
    started = not ray.is_initialized()
    if started:
        if address == "local":
            ray.init(num_cpus=max(1, workers), include_dashboard=False,
                     logging_level=logging.WARNING, log_to_driver=False)  # fmt: skip
        else:
            ray.init(address=address, logging_level=logging.WARNING)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_job)
        pending = [task.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


# The machine's speed: NavNet onboard on a tuning world, short, flown in the driver.
REFERENCE_SPEC = FlightSpec("navnet", "navnet", "mixed", 101, 1.5, 30.0, 10.0,
                            nav_runtime="onnx")  # fmt: skip


def reference_cpu() -> float:
    """CPU s per simulated s of :data:`REFERENCE_SPEC` in this process, after a short
    warm-up flight (the imports and model loads are not counted)."""
    from dataclasses import replace

    from codrone.paper_eval.flight import fly_spec

    fly_spec(replace(REFERENCE_SPEC, time_limit_s=1.0).to_dict())
    start = time.process_time()
    result = fly_spec(REFERENCE_SPEC.to_dict())
    return (time.process_time() - start) / result["duration_s"]


def run_flights(
    specs: list[FlightSpec],
    store: ResultStore,
    workers: int = 2,
    ray_address: str | None = None,
    progress: bool = True,
    limit: int | None = None,
    share_prefixes: bool = True,
) -> RunSummary:
    """Fly every spec whose key is not in ``store`` yet (at most ``limit`` of them).
    ``share_prefixes``: fly each family of specs that differ only in their VLM module's
    sessions as one, up to its first session (codrone.paper_eval.family; not on Ray)."""
    start = time.monotonic()
    version = code_version()
    done = store.keys()
    summary = RunSummary(planned=len(specs))
    pending = []
    for spec in specs:
        if flight_key(spec, version) in done:
            summary.already_stored += 1
        else:
            pending.append(spec.to_dict())
    pending = pending[:limit] if limit is not None else pending
    if not pending:
        summary.wall_s = time.monotonic() - start
        return summary
    if share_prefixes and not ray_address:
        from codrone.paper_eval.family import group_families

        jobs = group_families(pending)
    else:
        jobs = [[d] for d in pending]
    results = _ray(jobs, ray_address, workers) if ray_address else _local(jobs, workers)
    try:
        with tqdm(total=len(pending), desc="flights", unit="flight",
                  disable=not progress) as bar:  # fmt: skip
            _store_results(results, store, summary, version, bar)
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM through the CLI: what landed stays
        summary.interrupted = True
        log.warning("interrupted: %d flights flown and stored; the next run flies the rest",
                    summary.flown)  # fmt: skip
    summary.wall_s = time.monotonic() - start
    return summary


def _store_results(results: Iterator[list[dict[str, Any]]], store: ResultStore,
                   summary: RunSummary, version: str, bar: Any) -> None:  # fmt: skip
    """Append each finished flight to the store as it lands; log and keep each error."""
    git = git_describe()
    errors_path = store.path.with_name("errors.jsonl")
    for out in (out for outs in results for out in outs):
        spec = FlightSpec.from_dict(out["spec"])
        if "error" in out:
            log.error("flight %s failed: %s", out["spec"], out["error"])
            summary.failed.append(out)
            with errors_path.open("a") as fh:
                fh.write(json.dumps({**out, "code_version": version}) + "\n")
        else:
            result = out["result"]
            store.append({"key": flight_key(spec, version), "code_version": version,
                          "git": git, "spec": spec.to_dict(), "result": result,
                          "wall_s": result.get("wall_s"),
                          "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})  # fmt: skip
            summary.flown += 1
            summary.flight_wall_s.append(float(result.get("wall_s") or 0.0))
        bar.update()

"""``codrone eval paper``: fly the grid (resuming the store), then write the report.

codrone eval paper --quick                    # CI: two short flights and the report
codrone eval paper --workers 2                # the full grid of config/paper-eval.toml
codrone eval paper --ray local                # the same flights as tasks of a local Ray
codrone eval paper --ray ray://head:10001     # ... or of a Ray cluster
codrone eval paper --list-flights             # the store's flights and their keys
codrone eval paper --record-flight KEY        # fly one stored flight again, recorded (.rrd)

After flying, the case study is recorded too (OUT/<case study>.rrd, once per code
version; the viewer extra; ``--no-record`` skips it).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import shlex
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from codrone.paper_eval.config import GridConfig, PaperConfig

log = logging.getLogger("codrone.paper_eval")


def add_paper_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="the small [quick] grid (CI)")
    p.add_argument("--out", default=None, help="output folder (default out/paper-eval[-quick])")
    p.add_argument("--workers", type=int, default=2, help="flight processes (Ray: CPUs)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run flights as Ray tasks: 'local' or a cluster address")  # fmt: skip
    p.add_argument("--config", default=None, help="grid config (default config/paper-eval.toml)")
    p.add_argument("--store", default=None, help="result store (default OUT/flights.jsonl)")
    p.add_argument("--limit", type=int, default=None, help="fly at most N pending flights")
    only = p.add_mutually_exclusive_group()
    only.add_argument("--report-only", action="store_true", help="fly nothing; report the store")
    only.add_argument("--list-flights", action="store_true",
                      help="print the store's flights with their keys; fly nothing")  # fmt: skip
    only.add_argument("--record-flight", default=None, metavar="KEY",
                      help="fly the store's flight KEY again with a Rerun recording, next to "
                           "the report (the viewer extra); fly nothing else")  # fmt: skip
    p.add_argument("--no-record", action="store_true",
                   help="do not record the case study after flying")  # fmt: skip
    p.add_argument("--spot-check", action="store_true",
                   help="also fly [spot_check] through the real-time SITL stack")  # fmt: skip
    p.add_argument("--worlds", nargs="+", default=None, help="override the grid's worlds")
    p.add_argument("--speeds", nargs="+", type=float, default=None, help="override speeds, m/s")
    p.add_argument("--seeds", default=None, help="override the seeds: 4000-4004 or 1,2")
    p.add_argument("--methods", nargs="+", default=None, help="override the methods")
    p.add_argument("--time-limit", type=float, default=None, help="override flight time, s")
    p.add_argument("--nav-runs", type=int, default=50, help="timed runs per NavNet model")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--before", metavar="DIR", default=None,
                   help="an earlier grid's folder (flights.jsonl, claims.json): the report "
                        "gets a before / after section against it")  # fmt: skip
    p.add_argument("--fly-alone", action="store_true",
                   help="fly every flight from its start, not sharing the way to the first "
                        "VLM session with the flights that differ only after it")  # fmt: skip


def _override(grid: GridConfig, args: argparse.Namespace, cfg: PaperConfig) -> GridConfig:
    """The grid with the command line's overrides (a sample of it, or a bigger one)."""
    from codrone.seeds import parse_seeds

    changes: dict = {}
    if args.worlds:
        changes["worlds"] = tuple(args.worlds)
    if args.speeds:
        if not all(v > 0 for v in args.speeds):
            raise ValueError("--speeds must be > 0")
        changes["speeds_m_s"] = tuple(args.speeds)
    if args.seeds:
        changes["seeds"] = tuple(parse_seeds(args.seeds))
    if args.methods:
        unknown = [m for m in args.methods if m not in cfg.methods]
        if unknown:
            raise ValueError(f"--methods: unknown {', '.join(unknown)}; the config has "
                             f"{', '.join(cfg.methods)}")  # fmt: skip
        changes["methods"] = tuple(args.methods)
    if args.time_limit is not None:
        if not args.time_limit > 0:
            raise ValueError("--time-limit must be > 0")
        changes["time_limit_s"] = float(args.time_limit)
    return dataclasses.replace(grid, **changes)


def run_paper_cli(args: argparse.Namespace) -> int:
    from codrone.paper_eval import capabilities, runlog
    from codrone.paper_eval.config import ConfigError, load_config
    from codrone.paper_eval.grid import case_study_spec, expand
    from codrone.paper_eval.report import ReportInputs, write_report
    from codrone.paper_eval.runner import reference_cpu, run_flights
    from codrone.paper_eval.store import ResultStore, code_version, git_describe

    if args.workers < 1 or (args.limit is not None and args.limit < 0):
        log.error("--workers must be >= 1 and --limit >= 0")
        return 2
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    out = Path(args.out or ("out/paper-eval-quick" if args.quick else "out/paper-eval"))
    store = ResultStore(args.store or out / "flights.jsonl")
    if args.list_flights or args.record_flight is not None:
        return _one_flight(args, store, out)
    grid = cfg.quick if args.quick else cfg.grid
    try:
        grid = _override(grid, args, cfg)
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    caps = capabilities.detect()
    specs, skipped = expand(cfg, grid, caps)
    case, case_note = case_study_spec(cfg, caps, args.quick)
    for s in skipped:
        log.info("not flown: %s (%s)", s.what, s.reason)
    run_info = {}
    if not args.report_only:
        _warn_other_platforms(out)
        where = f"Ray {args.ray}" if args.ray else f"{args.workers} local process(es)"
        started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        try:
            with _interruptible():
                summary = run_flights(specs + ([case] if case else []), store, args.workers,
                                      args.ray, not args.no_progress, args.limit,
                                      share_prefixes=not args.fly_alone)  # fmt: skip
        except RuntimeError as exc:
            log.error("%s", exc)
            return 2
        walls = summary.flight_wall_s
        run_info = {"flown": summary.flown, "already_stored": summary.already_stored,
                    "failed": len(summary.failed), "wall_s": summary.wall_s, "where": where,
                    "flight_wall_mean_s": sum(walls) / len(walls) if walls else None}  # fmt: skip
        print(
            f"{summary.planned} flights planned: {summary.already_stored} already stored, "
            f"{summary.flown} flown, {len(summary.failed)} failed, {summary.wall_s:.0f} s"
        )
        # This machine's speed, once the flights are done (not counted in wall_s).
        ref = None
        if summary.flown and not summary.interrupted:
            try:
                ref = reference_cpu()
            except Exception as exc:  # the figure is an aside: the run's flights are stored
                log.warning("reference flight failed, no reference_cpu: %s", exc)
        runlog.append_run(out / "runs.jsonl", started_at=started, wall_s=summary.wall_s,
                          flown=summary.flown, already_stored=summary.already_stored,
                          failed=len(summary.failed), where=where, quick=bool(args.quick),
                          git=git_describe(), code_version=code_version(),
                          reference_cpu=ref, interrupted=summary.interrupted)  # fmt: skip
        if summary.interrupted:  # the run's line and RUN.md's header, then out: no report
            _write_run_header(out, store, specs + ([case] if case else []))
            return 130
    if case is not None and not args.report_only and not args.no_record:
        _record_case_study(case, store, out)
    if args.spot_check:
        from codrone.paper_eval.realtime import run_spot_check

        spot = run_spot_check(cfg, caps, store, out, workers=1)
        print(f"spot check: {spot['agreed']} of {len(spot['rows'])} agree ({spot['note']})")
    argv = getattr(args, "argv", None) or ["eval", "paper"]
    command = "codrone " + " ".join(shlex.quote(a) for a in argv)
    inputs = ReportInputs(cfg, grid, args.quick, skipped, case_note, command, run_info,
                          args.nav_runs, args.before)  # fmt: skip
    path = write_report(inputs, store, out)
    print(f"report written to {path}")
    _write_run_header(out, store, specs + ([case] if case else []))
    return 1 if run_info.get("failed") else 0


def _warn_other_platforms(out: Path) -> None:
    """Say so when this code version's flights in the store flew on another platform: the
    grid then holds flights that this machine would fly differently in their last bits."""
    from codrone.paper_eval import runlog
    from codrone.paper_eval.store import code_version

    here = runlog.platform_info()
    others = runlog.other_platforms(runlog.read_runs(out / "runs.jsonl"), code_version(), here)
    for run in others:
        log.warning("the store's run of %s (%s flights) flew on another platform (%s; here %s):"
                    " a flight is the same bit for bit only on one platform, so this grid "
                    "will mix them", run.get("started_at"), run.get("flown"),
                    run.get("platform"), here)  # fmt: skip


@contextlib.contextmanager
def _interruptible() -> Iterator[None]:
    """Inside: SIGTERM and SIGINT raise KeyboardInterrupt (SIGINT too when this process
    was started with it ignored, as a shell's ``cmd &`` does), so a stopped run still
    writes its line of the run log; after: the handlers it had."""
    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _write_run_header(out: Path, store: Any, specs: list) -> None:
    """RUN.md's first lines from the run log, when a run of this code version flew here
    (an old grid's report, rewritten, keeps the header it has)."""
    from codrone.paper_eval import runlog
    from codrone.paper_eval.grid import flight_key
    from codrone.paper_eval.store import code_version, git_describe

    version, keys = code_version(), store.keys()
    runs = runlog.read_runs(out / "runs.jsonl")
    if not any(r.get("code_version") == version and r.get("flown", 0) > 0 for r in runs):
        return
    stored = sum(flight_key(s, version) in keys for s in specs)
    fields = runlog.header(runs, stored, git_describe(), version)
    print(f"{runlog.write_header(out / 'RUN.md', fields)}: "
          + ", ".join(f"{k} {v}" for k, v in fields.items()))


def _one_flight(args: argparse.Namespace, store: Any, out: Path) -> int:
    """``--list-flights`` or ``--record-flight KEY``: one look at the store, no grid."""
    from codrone.paper_eval import recording
    from codrone.paper_eval.store import code_version
    from companion.recording import require_rerun

    if args.list_flights:
        lines = recording.list_flights(store, code_version())
        print(f"{len(lines)} flights in {store.path} (* this checkout's code version):")
        print("\n".join(lines))
        return 0
    require_rerun()  # without the viewer extra: refused before anything is flown
    try:
        record = recording.find_flight(store, args.record_flight)
    except recording.FlightNotFound as exc:
        log.error("%s", exc)
        return 2
    return 0 if _record(record, out, "flight") else 1


def _record(record: dict[str, Any], out: Path, what: str) -> bool:
    """Fly ``record`` again with a recording; print where it went and whether it is the
    stored flight. False when the re-flown flight differs from the stored one."""
    from codrone.paper_eval import recording
    from codrone.paper_eval.store import code_version

    path = recording.recording_path(out, record)
    if record.get("code_version") != code_version():
        log.warning("flight %s was flown by code version %s, this checkout is %s: the "
                    "recording is of its spec flown by this code", record["key"],
                    record.get("code_version"), code_version())  # fmt: skip
    print(f"recording {what} {record['key']}: {recording.describe(record['spec'])}")
    flown = recording.record_flight(record, path)
    diffs = recording.compare(record["result"], flown)
    if diffs:
        log.warning("the re-flown flight differs from the stored one: %s", "; ".join(diffs))
    else:
        print(f"re-flown as stored: {flown['end_reason']} after {flown['distance_m']:.1f} m, "
              f"{flown['decisions']} decisions")  # fmt: skip
    print(f"recording written to {path} (open it: codrone view {shlex.quote(str(path))})")
    return not diffs or record.get("code_version") != code_version()


def _record_case_study(case: Any, store: Any, out: Path) -> None:
    """Record the stored case-study flight once per code version (its key names the
    file); skipped, with a note, without the viewer extra."""
    from codrone.paper_eval import recording
    from codrone.paper_eval.grid import flight_key
    from codrone.paper_eval.store import code_version
    from companion.recording import RecordingUnavailable, require_rerun

    try:
        record = recording.find_flight(store, flight_key(case, code_version()))
        require_rerun()
    except (recording.FlightNotFound, RecordingUnavailable) as exc:
        log.info("case study not recorded: %s", exc)
        return
    if not recording.recording_path(out, record).exists():
        _record(record, out, "the case study")

"""``codrone``: one command line for every part of the stack.

codrone demo        fly the full stack in SITL and write a summary
codrone sitl        run the PyBullet SITL bridge (PX4-like autopilot over MAVLink)
codrone companion   run the onboard companion (what the systemd unit starts)
codrone edge        run the edge navigation service (NavNet, depth, DEGAGE, CAA)
codrone bench sim   how fast the simulated-time core runs
codrone bench nav   NavNet (gray) vs the RGB baseline: size, MACs, inference time
codrone bench flight  simulated-time flight speed-ups, before vs after in one run
codrone bench edge  N simulated drones against a local edge: throughput, latency, batching
codrone bench scheduler  one scheduling decision's FLOPs and time, novelty apart
codrone bench depth depth accuracy per obstacle class (seen / novel / moving), models side by side
codrone train       make the navigation dataset, train NavNet, evaluate it offline
codrone eval        closed-loop flights in simulated time; `eval paper`: the paper's evaluation
codrone vlm-standin the VLM stand-in endpoint (a perception or map pilot, not a VLM) for SITL and CI
codrone view        Rerun's web viewer for a flight recording (.rrd) on 127.0.0.1
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from collections.abc import Sequence
from typing import Any

from codrone import __version__
from companion.recording import RecordingUnavailable


def _setup_logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def _add_companion(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("companion", help="run the onboard companion application")
    p.add_argument("--config", help="TOML settings file (a FILE.d/ folder beside it is read too)")
    p.add_argument("--connection", dest="connection_url", help="MAVSDK URL, udpin://0.0.0.0:14540")
    p.add_argument("--camera", dest="camera_url", help="sitl://HOST:PORT or an OpenCV source")
    p.add_argument("--policy", help="navigation policy: navnet (default), navnet-rgb, sim-simple")
    p.add_argument(
        "--autostart",
        action="store_const",
        const=True,
        default=None,
        help="arm, take off and start offboard without the operator (SITL only)",
    )
    p.add_argument(
        "--duration",
        dest="flight_duration_s",
        type=float,
        help="land after this many seconds of navigation (0: never)",
    )
    p.add_argument("--decision-log", help="JSON-lines decision log path")
    p.add_argument("--record", default=None, metavar="FILE",
                   help="also record every decision to a Rerun .rrd file (the viewer extra)")
    p.add_argument("--record-live", default=None, metavar="URL",
                   help="with --record: also stream to a Rerun viewer's server "
                        "(rerun+http://127.0.0.1:PORT/proxy)")  # fmt: skip
    p.add_argument("--v-max", dest="v_max_m_s", type=float, help="V_max, m/s")
    p.add_argument("--caa", choices=("paper", "steer"),
                   help="CAA: the paper's (default) or ours (docs/caa-steer.md)")  # fmt: skip
    p.add_argument("--altitude", dest="cruise_altitude_m", type=float, help="cruise altitude, m")
    p.add_argument(
        "--autopilot-wait",
        dest="autopilot_wait_s",
        type=float,
        help="exit (code 3) when the autopilot is gone this many seconds (0: wait forever)",
    )
    p.add_argument("--vlm-config",
                   help="TOML with a [vlm] table: fly with the cloud VLM module (over the "
                        "[vlm] table of --config)")  # fmt: skip
    p.add_argument("--vlm", dest="vlm_enabled", action=argparse.BooleanOptionalAction,
                   default=None, help="fly with (or without) the cloud VLM module")  # fmt: skip
    p.add_argument("--vlm-url", dest="vlm_base_url", help="VLM endpoint, http(s)://…/v1")
    p.add_argument("--vlm-model", help="VLM model name")
    p.add_argument("--vlm-mode", choices=("auto", "tools", "text"), help="function calls or text")
    p.add_argument("--vlm-timeout", dest="vlm_timeout_s", type=float, help="per attempt, s")
    p.add_argument("--vlm-log", default=None, help="JSON-lines VLM call log path")
    p.add_argument("--vlm-stall", dest="vlm_stalled", action=argparse.BooleanOptionalAction,
                   default=None, help="also the 'stalled' trigger (our extension)")  # fmt: skip
    p.set_defaults(func=_run_companion)


# --vlm-* options → VlmSettings fields (None: not given).
_VLM_FLAGS = {"enabled": "vlm_enabled", "base_url": "vlm_base_url", "model": "vlm_model",
              "mode": "vlm_mode", "timeout_s": "vlm_timeout_s", "call_log": "vlm_log",
              "stalled": "vlm_stalled"}  # fmt: skip


def _vlm_for_companion(args: argparse.Namespace) -> tuple[Any, Any]:
    """The cloud module, composed here (the companion does not import it) from the
    companion's VLM settings (``[vlm]`` of --config, CODRONE_VLM_*, --vlm-config, --vlm-*):
    a factory of sessions for the companion's executor, and the invocation thresholds."""
    from companion.settings import load_vlm_settings

    overrides = {key: getattr(args, flag, None) for key, flag in _VLM_FLAGS.items()}
    vs = load_vlm_settings(args.config, overrides=overrides, vlm_file=args.vlm_config)
    if not vs.enabled:
        return None, None
    from cloud_tools.client import VlmClient, VlmConfig
    from cloud_tools.governor import GovernorLimits
    from cloud_tools.session import JsonlCallLog, SessionParams, VlmSession, log_sink
    from runtime_kit.errors import StartupError

    try:
        config = VlmConfig(base_url=vs.base_url, model=vs.model, api_key_env=vs.api_key_env,
                           mode=vs.mode, timeout_s=vs.timeout_s, retries=vs.retries,
                           retry_backoff_s=vs.retry_backoff_s, max_tokens=vs.max_tokens,
                           temperature=vs.temperature)  # fmt: skip
        session = SessionParams(
            limits=GovernorLimits(max_calls=vs.max_calls, max_session_s=vs.max_session_s,
                                  min_altitude_m=vs.min_altitude_m,
                                  max_altitude_m=vs.max_altitude_m),  # fmt: skip
            max_rounds=vs.max_rounds, fallback_hover_s=vs.fallback_hover_s,
        )  # fmt: skip
        invocation = vs.invocation()
    except ValueError as exc:  # the settings' checks should have caught it: say so anyway
        raise StartupError(f"VLM settings: {exc}") from exc
    try:
        sink = JsonlCallLog(vs.call_log) if vs.call_log else log_sink
    except OSError as exc:
        raise StartupError(f"VLM call_log {vs.call_log}: cannot be opened ({exc})") from exc

    def make_session(executor: Any) -> VlmSession:
        return VlmSession(executor, VlmClient(config), session, sink=sink)

    return make_session, invocation


def _run_companion(args: argparse.Namespace) -> int:
    from companion.app import CompanionApp
    from companion.settings import load_settings
    from runtime_kit.errors import EXIT_STARTUP_FAILED, StartupError

    keys = ("connection_url", "camera_url", "policy", "autostart", "flight_duration_s",
            "decision_log", "v_max_m_s", "cruise_altitude_m", "autopilot_wait_s",
            "caa")  # fmt: skip
    logger = logging.getLogger("codrone")

    async def run_then_arm_exit_guard() -> int:
        # Built inside the loop: the app owns asyncio objects.
        settings = load_settings(args.config, overrides={k: getattr(args, k) for k in keys})
        vlm, invocation = _vlm_for_companion(args)
        try:
            app = CompanionApp(settings, vlm=vlm, invocation=invocation)
            app.loop.recorder = recorder
            code = await app.run()
        finally:
            if recorder is not None:  # every decision logged is queued by now
                recorder.close()
        # The vehicle is safe and the logs are closed. If a MAVSDK call stuck in a worker
        # thread would keep the interpreter from exiting, exit anyway: a service that
        # never exits cannot be restarted by systemd.
        _exit_guard(code, after_s=10.0)
        return code

    recorder = None
    if getattr(args, "record", None):  # refused here, before anything starts, without rerun
        from companion.recording import CompanionRecorder

        recorder = CompanionRecorder(args.record, live_url=getattr(args, "record_live", None))
    # The process boundary for start-up failures: one line, exit 2. What the app had
    # started is already closed when StartupError reaches here.
    try:
        return asyncio.run(run_then_arm_exit_guard())
    except StartupError as exc:
        logger.error("cannot start the companion: %s", exc)
        if exc.__cause__ is not None:
            logger.debug("cause", exc_info=exc.__cause__)
        return EXIT_STARTUP_FAILED


def _exit_guard(code: int, after_s: float) -> None:
    import os
    import threading

    def force_exit() -> None:
        logging.getLogger("codrone").warning(
            "still shutting down %.0f s after the companion finished: exiting now", after_s
        )
        logging.shutdown()
        os._exit(code)

    timer = threading.Timer(after_s, force_exit)
    timer.daemon = True
    timer.start()


def _wanted(command: str, selected: str | None) -> bool:
    """Whether to build ``command``'s options: only for the command being run (its module
    may be heavy: PyBullet, matplotlib, transformers; the companion on the drone must not
    import them, nor ``codrone --help``)."""
    return selected == command


def _add_sitl(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("sitl", help="run the PyBullet SITL bridge")
    if _wanted("sitl", selected):
        from sitl_bridge.bridge import add_sitl_arguments, run_sitl_cli

        add_sitl_arguments(p)
        p.set_defaults(func=run_sitl_cli)


def _add_edge(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("edge", help="run the edge navigation service")
    if _wanted("edge", selected):
        from edge.server import add_edge_arguments, run_edge_cli

        add_edge_arguments(p)
        p.set_defaults(func=run_edge_cli)


def _run_bench_scheduler(args: argparse.Namespace) -> int:
    from codrone.bench.scheduler import run_bench_scheduler_cli

    return run_bench_scheduler_cli(args)


def _run_bench_edge(args: argparse.Namespace) -> int:
    from codrone.bench.edge import run_bench_edge_cli

    return run_bench_edge_cli(args)


def _add_demo(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("demo", help="fly the full stack in SITL and write summary.json")
    if _wanted("demo", selected):
        from codrone.demo.run import add_demo_arguments, run_demo_cli

        add_demo_arguments(p)
        p.set_defaults(func=run_demo_cli)


def _add_vlm_standin(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("vlm-standin", help="the VLM stand-in endpoint (perception or map pilot)")
    if _wanted("vlm-standin", selected):
        from codrone.vlm.standin_cli import add_standin_arguments, run_standin_cli

        add_standin_arguments(p)
        p.set_defaults(func=run_standin_cli)


def _add_view(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("view", help="Rerun's web viewer for a flight recording (.rrd)")
    if _wanted("view", selected):
        from codrone.record.view import add_view_arguments, run_view_cli

        add_view_arguments(p)
        p.set_defaults(func=run_view_cli)


def _world_difficulties(command: str, selected: str | None) -> tuple[str, ...] | None:
    """The levels and mixes ``--difficulty`` takes, read from the simulator only when
    ``command`` is the one being run (the companion's command line never imports it)."""
    if not _wanted(command, selected):
        return None
    from sitl_bridge.world import WORLD_DIFFICULTIES

    return WORLD_DIFFICULTIES


def _add_bench(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("bench", help="benchmarks that print figures")
    difficulties = _world_difficulties("bench", selected)
    bench = p.add_subparsers(dest="bench", required=True)
    sim = bench.add_parser("sim", help="simulated-time core: sim seconds per wall second")
    sim.add_argument("--seconds", type=float, default=30.0, help="simulated seconds to fly")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--difficulty", default="medium", choices=difficulties)
    sim.add_argument(
        "--against", default=None, choices=difficulties,
        help="also run this level or mix in the same process and print the ratio",
    )  # fmt: skip
    sim.set_defaults(func=_run_bench_sim)
    nav = bench.add_parser("nav", help="NavNet gray vs RGB: parameters, MACs, inference time")
    nav.add_argument("--runs", type=int, default=200, help="timed runs per figure")
    nav.add_argument("--no-onnx", action="store_true", help="skip the onnxruntime timings")
    nav.add_argument("--json", default=None, help="write the figures here")
    nav.add_argument("--profile", default=None, metavar="FILE",
                     help="instead: write this machine's compute profile (JSON) here")  # fmt: skip
    nav.set_defaults(func=_run_bench_nav)
    flight = bench.add_parser("flight", help="flight speed-ups: before vs after, one run")
    if _wanted("bench", selected):
        from codrone.bench.flight import add_bench_flight_arguments

        add_bench_flight_arguments(flight)
    flight.set_defaults(func=_run_bench_flight)
    edge = bench.add_parser("edge", help="simulated drones at 10 Hz against a local edge")
    if _wanted("bench", selected):
        from codrone.bench.edge import add_bench_edge_arguments

        add_bench_edge_arguments(edge)
    edge.set_defaults(func=_run_bench_edge)
    sched = bench.add_parser("scheduler", help="a scheduling decision: FLOPs and time")
    if _wanted("bench", selected):
        from codrone.bench.scheduler import add_bench_scheduler_arguments

        add_bench_scheduler_arguments(sched)
    sched.set_defaults(func=_run_bench_scheduler)
    depth = bench.add_parser("depth", help="depth accuracy per obstacle class and kind")
    if _wanted("bench", selected):
        from codrone.bench.depth import add_bench_depth_arguments

        add_bench_depth_arguments(depth, difficulties)
    depth.set_defaults(func=_run_bench_depth)


def _run_bench_depth(args: argparse.Namespace) -> int:
    from codrone.bench.depth import run_bench_depth_cli

    return run_bench_depth_cli(args)


def _run_bench_sim(args: argparse.Namespace) -> int:
    from codrone.bench.sim import bench_sim, format_bench, format_ratio

    base = bench_sim(args.seconds, seed=args.seed, difficulty=args.difficulty)
    print(format_bench(base))
    if args.against:
        other = bench_sim(args.seconds, seed=args.seed, difficulty=args.against)
        print()
        print(format_bench(other))
        print()
        print(format_ratio(base, args.difficulty, other, args.against))
    return 0


def _run_bench_flight(args: argparse.Namespace) -> int:
    from codrone.bench.flight import format_bench_flight, run_args

    print(format_bench_flight(run_args(args)))
    return 0


def _run_bench_nav(args: argparse.Namespace) -> int:
    import json

    from codrone.bench.nav import bench_nav, bench_profile, format_bench_nav

    if args.profile:
        prof = bench_profile(runs=args.runs)
        with open(args.profile, "w") as fh:
            json.dump(prof, fh, indent=2)
        for key, e in prof["models"].items():
            print(f"{key:18s} median {e['median_ms']:8.3f} ms  p90 {e['p90_ms']:8.3f} ms")
        print(f"profile written to {args.profile}")
        return 0
    result = bench_nav(runs=args.runs, onnx=not args.no_onnx)
    print(format_bench_nav(result))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


def _add_train(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("train", help="navigation dataset, NavNet training and offline metrics")
    train = p.add_subparsers(dest="train", required=True)
    ds = train.add_parser("dataset", help="record the simulator-made dataset (sharded npz)")
    ds.set_defaults(func=_run_train_dataset)
    fit = train.add_parser("navnet", help="train NavNet (gray) or the RGB baseline")
    fit.set_defaults(func=_run_train_navnet)
    ev = train.add_parser("evaluate", help="offline metrics of shipped models on a split")
    ev.set_defaults(func=_run_train_evaluate)
    ds.add_argument("--out", default="out/nav/data", help="dataset folder")
    ds.add_argument(
        "--difficulty", default=None, choices=_world_difficulties("train", selected),
        help="one level or mix for every world (default: easy/medium/hard cycle by seed); "
        "mixes with novel or moving obstacles are refused",
    )  # fmt: skip
    ds.add_argument("--seeds", default="0-55", help="world seeds: 0-55 or 1,2,3")
    ds.add_argument("--frames-per-world", type=int, default=400)
    ds.add_argument("--workers", type=int, default=2, help="recording processes")
    fit.add_argument("--data", default="out/nav/data", help="dataset folder")
    fit.add_argument("--colour", choices=("gray", "rgb"), default="gray")
    fit.add_argument("--epochs", type=int, default=5)
    fit.add_argument("--batch-size", type=int, default=64)
    fit.add_argument("--lr", type=float, default=1e-3)
    fit.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    fit.add_argument("--seed", type=int, default=0)
    fit.add_argument("--out", default=None, help="weights file (default: out/nav/navnet_COLOUR.pt)")
    fit.add_argument("--plot", default=None, help="loss/metric plot PNG (default: beside --out)")
    ev.add_argument("--data", default="out/nav/data", help="dataset folder")
    ev.add_argument("--split", default="test", choices=("train", "val", "test"))
    ev.add_argument("--weights", nargs="*", default=None, help="weights files (default: shipped)")
    ev.add_argument("--json", default=None, help="write the metrics here")
    sch = train.add_parser("scheduler", help="A2C neural scheduler (stable-baselines3)")
    from codrone.training.train_scheduler import add_train_scheduler_arguments

    add_train_scheduler_arguments(sch)
    sch.set_defaults(func=_run_train_scheduler)


def _run_train_dataset(args: argparse.Namespace) -> int:
    from codrone.training.dataset import run_dataset_cli

    return run_dataset_cli(args)


def _run_train_navnet(args: argparse.Namespace) -> int:
    from codrone.training.train import run_train_cli

    return run_train_cli(args)


def _run_train_scheduler(args: argparse.Namespace) -> int:
    from codrone.training.train_scheduler import run_train_scheduler_cli

    return run_train_scheduler_cli(args)


def _run_train_evaluate(args: argparse.Namespace) -> int:
    from codrone.training.train import run_evaluate_cli

    return run_evaluate_cli(args)


def _add_eval(sub: argparse._SubParsersAction, selected: str | None) -> None:
    p = sub.add_parser("eval", help="closed-loop evaluations in simulated time")
    ev = p.add_subparsers(dest="eval", required=True)
    flights = ev.add_parser("flights", help="fly seeds per policy and speed; JSON records")
    if _wanted("eval", selected):
        from codrone.sim.eval_flights import add_eval_arguments

        add_eval_arguments(flights)
    flights.set_defaults(func=_run_eval_flights)
    case = ev.add_parser("vlm-case", help="one VLM session against the stand-in, step by step")
    if _wanted("eval", selected):
        from codrone.vlm.case_study import add_case_arguments, run_case_cli

        add_case_arguments(case)
        case.set_defaults(func=run_case_cli)
    paper = ev.add_parser("paper", help="the paper's evaluation: methods x traces x speeds, report")
    if _wanted("eval", selected):
        from codrone.paper_eval.cli import add_paper_arguments

        add_paper_arguments(paper)
    paper.set_defaults(func=_run_eval_paper)


def _run_eval_flights(args: argparse.Namespace) -> int:
    from codrone.sim.eval_flights import run_eval_cli

    return run_eval_cli(args)


def _run_eval_paper(args: argparse.Namespace) -> int:
    from codrone.paper_eval.cli import run_paper_cli

    return run_paper_cli(args)


def _selected_command(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (skipping global options), or None."""
    tokens = iter(argv)
    for token in tokens:
        if token == "--log-level":
            next(tokens, None)
        elif not token.startswith("-"):
            return token
    return None


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with ``selected``, only that subcommand gets its options
    (the others still show in ``--help``), so unrelated heavy modules stay unimported."""
    parser = argparse.ArgumentParser(
        prog="codrone", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"codrone {__version__}")
    parser.add_argument("--log-level", default="info", help="debug, info, warning, error")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_demo(sub, selected)
    _add_sitl(sub, selected)
    _add_companion(sub)
    _add_edge(sub, selected)
    _add_bench(sub, selected)
    _add_train(sub, selected)
    _add_eval(sub, selected)
    _add_vlm_standin(sub, selected)
    _add_view(sub, selected)
    return parser


# Which extra of the package each command needs (pyproject.toml's optional dependencies).
EXTRA_FOR_COMMAND = {
    "companion": "companion",
    "edge": "edge",
    "sitl": "sim",
    "demo": "lab",
    "bench": "lab",
    "train": "lab",
    "eval": "lab",
    "vlm-standin": "lab",  # the map pilot reads the simulator's worlds
    "view": "viewer",
}
_OUR_PACKAGES = frozenset(
    {"navcore", "runtime_kit", "camera_wire", "companion", "edge", "cloud_tools", "sitl_bridge",
     "codrone"}
)  # fmt: skip


def missing_extra_message(command: str | None, exc: ModuleNotFoundError) -> str | None:
    """One line naming the extra to install, when ``exc`` is a third-party module that
    ``command``'s extra provides; None when the missing module is not an extra's."""
    top = (exc.name or "").split(".")[0]
    extra = EXTRA_FOR_COMMAND.get(command or "")
    if not top or top in _OUR_PACKAGES or extra is None:
        return None
    return (
        f"codrone {command} needs the '{extra}' extra ({top} is not installed): "
        f"pip install 'codrone[{extra}]'"
    )


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _selected_command(argv)
    try:
        args = build_parser(command).parse_args(argv)
        args.argv = argv  # for reports that print the command that made them
        _setup_logging(args.log_level)
        return int(args.func(args) or 0)
    except RecordingUnavailable as exc:  # --record / view without the viewer extra
        print(f"codrone {command}: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        message = missing_extra_message(command, exc)
        if message is None:
            raise
        print(message, file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

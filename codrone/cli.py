"""``codrone``: one command line for every part of the stack.

codrone demo        fly the full stack in SITL and write a summary
codrone sitl        run the PyBullet SITL bridge (PX4-like autopilot over MAVLink)
codrone companion   run the onboard companion (what the systemd unit starts)
codrone bench sim   how fast the simulated-time core runs
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from collections.abc import Sequence

from codrone import __version__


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
    p.add_argument("--policy", help="navigation policy (sim-simple)")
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
    p.add_argument("--v-max", dest="v_max_m_s", type=float, help="V_max, m/s")
    p.add_argument("--altitude", dest="cruise_altitude_m", type=float, help="cruise altitude, m")
    p.set_defaults(func=_run_companion)


def _run_companion(args: argparse.Namespace) -> int:
    from companion.app import CompanionApp
    from companion.settings import SettingsError, load_settings

    keys = ("connection_url", "camera_url", "policy", "autostart", "flight_duration_s",
            "decision_log", "v_max_m_s", "cruise_altitude_m")  # fmt: skip
    try:
        settings = load_settings(args.config, overrides={k: getattr(args, k) for k in keys})
        app = CompanionApp(settings)
    except (SettingsError, ValueError) as exc:
        logging.getLogger("codrone").error("%s", exc)
        return 2
    return asyncio.run(app.run())


def _add_sitl(sub: argparse._SubParsersAction) -> None:
    from sitl_bridge.bridge import add_sitl_arguments, run_sitl_cli

    p = sub.add_parser("sitl", help="run the PyBullet SITL bridge")
    add_sitl_arguments(p)
    p.set_defaults(func=run_sitl_cli)


def _add_demo(sub: argparse._SubParsersAction) -> None:
    from codrone.demo import add_demo_arguments, run_demo_cli

    p = sub.add_parser("demo", help="fly the full stack in SITL and write summary.json")
    add_demo_arguments(p)
    p.set_defaults(func=run_demo_cli)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks that print figures")
    bench = p.add_subparsers(dest="bench", required=True)
    sim = bench.add_parser("sim", help="simulated-time core: sim seconds per wall second")
    sim.add_argument("--seconds", type=float, default=30.0, help="simulated seconds to fly")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--difficulty", default="medium")
    sim.set_defaults(func=_run_bench_sim)


def _run_bench_sim(args: argparse.Namespace) -> int:
    from sitl_bridge.bench import bench_sim, format_bench

    print(format_bench(bench_sim(args.seconds, seed=args.seed, difficulty=args.difficulty)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="codrone", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"codrone {__version__}")
    parser.add_argument("--log-level", default="info", help="debug, info, warning, error")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_demo(sub)
    _add_sitl(sub)
    _add_companion(sub)
    _add_bench(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _setup_logging(args.log_level)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())

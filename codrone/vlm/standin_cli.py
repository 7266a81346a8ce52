"""``codrone vlm-standin``: the VLM stand-in endpoint.

    codrone vlm-standin [--pilot perception|map] --seed 7 --difficulty medium --port 8090
                        [--mode text] [--latency 2.5 --jitter 0.5] [--error-rate 0.3 --error-seed 1]

A stand-in, not a vision-language model. Its pilot is ``perception`` (the default: the
request's images and tool results only, classical vision) or ``map`` (privileged: it
reads the world's road and obstacles and the tool results, never the images; a pilot
with a perfect map, the upper bound). Point the companion's VLM client (or any
``openai`` client) at ``http://HOST:PORT/v1``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal

log = logging.getLogger(__name__)


def add_standin_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pilot", choices=("perception", "map"), default="perception",
                   help="perception: the images and tool results only; map: privileged, "
                        "reads the world's road and obstacles (the upper bound)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="world seed (as codrone sitl)")
    p.add_argument("--difficulty", default="medium", help="world difficulty (as codrone sitl)")
    p.add_argument("--world", default=None, help="'straight', 'wall' or a world JSON file")
    p.add_argument(
        "--mode",
        choices=("tools", "text"),
        default="tools",
        help="tools: native function calls; text: rejects tools, answers JSON text",
    )
    p.add_argument("--latency", type=float, default=2.5, help="mean answer latency, s")
    p.add_argument("--jitter", type=float, default=0.5, help="uniform latency jitter, ± s")
    p.add_argument(
        "--error-rate",
        type=float,
        default=0.0,
        help="share of answers replaced by wrong / malformed / made-up calls",
    )
    p.add_argument("--error-seed", type=int, default=0, help="seed of the error mode")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8090)


def run_standin_cli(args: argparse.Namespace) -> int:
    from cloud_tools.standin import StandinErrors, StandinLatency, serve, standin_app
    from cloud_tools.standin_perception import PerceptionPilot
    from codrone.vlm.standin_pilot import MapPilot
    from sitl_bridge.bridge import BridgeConfig, load_world

    try:
        world = load_world(BridgeConfig(seed=args.seed, difficulty=args.difficulty,
                                        world=args.world))  # fmt: skip
        latency = StandinLatency(args.latency, args.jitter)
        errors = StandinErrors(args.error_rate)
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    pilot = MapPilot(world) if args.pilot == "map" else PerceptionPilot()
    app = standin_app(pilot, args.mode, latency, errors, args.error_seed)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        async with serve(app, args.host, args.port) as port:
            who = (f"a map pilot of world seed {world.seed}" if args.pilot == "map"
                   else "a perception pilot: the images and tool results only")  # fmt: skip
            log.info("VLM stand-in (not a VLM: %s) on "
                     "http://%s:%d/v1, mode %s, latency %.1f±%.1f s, error rate %.2f",
                     who, args.host, port, args.mode, args.latency, args.jitter,
                     args.error_rate)  # fmt: skip
            await stop.wait()

    asyncio.run(main())
    return 0

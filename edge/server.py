"""``codrone edge``: run the edge service until SIGINT / SIGTERM (what the systemd unit
starts). Loads the settings (file, drop-ins, ``CODRONE_EDGE_*``, options), loads the
models, serves, tells systemd ``READY=1`` once the models are loaded."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
from collections.abc import Callable
from typing import Any

from aiohttp import web

from edge.config import EdgeSettings, load_edge_settings

log = logging.getLogger(__name__)


def add_edge_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="TOML settings file (a FILE.d/ folder beside it is read too)")
    p.add_argument("--host", help="listen address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="listen port (default 8600)")
    p.add_argument(
        "--depth",
        dest="depth_backend",
        help="depth backend: standin[:FILE], hf:MODEL_OR_FOLDER, onnx:FILE, none",
    )
    p.add_argument("--navnet-weights", help="NavNet weights file (default: shipped gray)")
    p.add_argument("--caa", choices=("paper", "steer"), help="CAA: the paper's (default) or ours")
    p.add_argument("--batch-wait-ms", type=float, help="micro-batch wait budget, ms")
    p.add_argument("--max-batch", type=int, help="largest micro-batch")
    p.add_argument(
        "--access-log",
        choices=("all", "sampled", "errors", "off"),
        help="access log: every request, sampled (default), errors only, off",
    )


def runner_options(settings: EdgeSettings) -> dict[str, Any]:
    """aiohttp's own server options for the edge (``web.AppRunner`` keywords)."""
    return {
        # A connection that has not sent a whole request head this long after connecting
        # (or after its last reply) is closed: aiohttp's keep-alive timer runs from the
        # connection's start, so this is the header timeout too.
        "keepalive_timeout": settings.header_timeout_s,
        # A client that disconnects cancels its handler: its request leaves the
        # micro-batcher's queue before a model sees it.
        "handler_cancellation": True,
        # After an early reply (413, 408), read and drop the rest of a body for at most
        # this long, then close: a slow sender cannot hold the connection on.
        "lingering_time": 1.0,
        "handle_signals": False,
    }


async def serve(
    settings: EdgeSettings,
    stop: asyncio.Event,
    navigator=None,
    on_listening: Callable[[int], None] | None = None,
) -> None:
    """Serve until ``stop`` is set. Model loading happens in the app's cleanup context.
    ``on_listening(port)`` is told the bound port (``port = 0`` picks a free one)."""
    from edge.access_log import access_logger_class
    from edge.listener import connection_limit, start_listener
    from edge.service import TRUSTED, create_app

    logger_class = access_logger_class(settings.access_log, settings.access_log_sample)
    app = create_app(settings, navigator)
    runner = web.AppRunner(app, access_log_class=logger_class, **runner_options(settings))
    limit = connection_limit(settings.max_connections)
    await runner.setup()  # loads the models (bounded by load_timeout_s)
    listener = None
    try:
        listener, _ = await start_listener(runner, settings.host, settings.port, limit,
                                           app[TRUSTED])  # fmt: skip
        port = listener.sockets[0].getsockname()[1]
        log.info("edge listening on http://%s:%d (at most %d connections)",
                 settings.host, port, limit)  # fmt: skip
        if on_listening is not None:
            on_listening(port)
        with contextlib.suppress(Exception):
            from runtime_kit.notify import ServiceNotifier

            ServiceNotifier().ready(f"edge on {settings.host}:{port}")
        await stop.wait()
    finally:
        if listener is not None:
            listener.close()  # no new connections; runner.cleanup() ends the open ones
        await asyncio.wait_for(runner.cleanup(), timeout=10.0)


def run_edge_cli(args: argparse.Namespace) -> int:
    from runtime_kit.settings import SettingsError

    keys = (
        "host",
        "port",
        "depth_backend",
        "navnet_weights",
        "batch_wait_ms",
        "max_batch",
        "access_log",
        "caa",
    )
    try:
        settings = load_edge_settings(args.config, overrides={k: getattr(args, k) for k in keys})
    except SettingsError as exc:
        log.error("%s", exc)
        return 2

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        try:
            await serve(settings, stop)
        except (OSError, TimeoutError, RuntimeError, ValueError) as exc:
            log.error("edge failed: %s", exc)
            return 2
        return 0

    return asyncio.run(main())

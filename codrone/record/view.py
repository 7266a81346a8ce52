"""``codrone view FILE.rrd [--port N] [--no-open]``: Rerun's web viewer for a recording,
served on 127.0.0.1 by the ``rerun`` command that ships in the ``rerun-sdk`` wheel (no
internet needed: the viewer's files are in the wheel).

Two loopback ports: the web viewer's (``--port``, default 9090) and the gRPC server the
recording is loaded into (``--grpc-port``, default a free one). The address printed is
the viewer's with the usual ``?url=`` form naming the recording's server.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import webbrowser
from pathlib import Path
from urllib.parse import quote

HOST = "127.0.0.1"
DEFAULT_WEB_PORT = 9090
START_TIMEOUT_S = 30.0


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def viewer_url(web_port: int, grpc_port: int) -> str:
    """The viewer's address, with ``?url=`` naming the recording's gRPC proxy."""
    proxy = f"rerun+http://{HOST}:{grpc_port}/proxy"
    return f"http://{HOST}:{web_port}/?url={quote(proxy, safe='')}"


def rerun_command(args: list[str]) -> list[str]:
    """The wheel's ``rerun`` command, run through this interpreter (the same venv)."""
    return [sys.executable, "-m", "rerun", *args]


def serve(
    source: str | None, web_port: int, grpc_port: int, log_path: Path | None = None
) -> subprocess.Popen:
    """Start the viewer on loopback: for ``source`` (an ``.rrd`` path), or with None an
    empty server that a live recording connects to. Returns once the viewer answers;
    raises RuntimeError (the process stopped) or TimeoutError."""
    out = open(log_path, "ab") if log_path is not None else subprocess.DEVNULL  # noqa: SIM115
    cmd = rerun_command(["--serve-web", "--bind", HOST, "--web-viewer-port", str(web_port),
                         "--port", str(grpc_port), *([source] if source else [])])  # fmt: skip
    # Its own process group: ``python -m rerun`` runs the viewer binary as a child, and
    # stop() must take both down, or the binary outlives us and spins a core.
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the viewer stopped at start (exit code {proc.returncode})")
        with (contextlib.suppress(urllib.error.URLError, OSError),
              urllib.request.urlopen(f"http://{HOST}:{web_port}/", timeout=1.0) as r):
            if r.status == 200:
                return proc
        time.sleep(0.2)
    stop(proc)
    raise TimeoutError(f"the viewer did not answer on port {web_port} in {START_TIMEOUT_S:.0f} s")


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """Stop the viewer and everything it started (its process group): SIGTERM, then
    SIGKILL after ``timeout_s``."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout_s)
    with contextlib.suppress(ProcessLookupError):  # a child that ignored SIGTERM
        os.killpg(proc.pid, signal.SIGKILL)


def add_view_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a recording (.rrd): eval flights --record, demo --record")
    p.add_argument("--port", type=int, default=DEFAULT_WEB_PORT, help="web viewer port")
    p.add_argument("--grpc-port", type=int, default=0, help="recording server port (0: free)")
    p.add_argument("--no-open", action="store_true", help="print the address, open no browser")


def run_view_cli(args: argparse.Namespace) -> int:
    from companion.recording import require_rerun

    require_rerun()
    path = Path(args.file)
    if not path.is_file():
        print(f"codrone view: no such recording: {path}", file=sys.stderr)
        return 2
    if path.suffix != ".rrd":
        print(f"codrone view: {path} is not a Rerun recording (.rrd)", file=sys.stderr)
        return 2
    if not 0 < args.port < 65536 or not 0 <= args.grpc_port < 65536:
        print("codrone view: ports must be in 1..65535", file=sys.stderr)
        return 2
    grpc_port = args.grpc_port or free_tcp_port()
    # SIGTERM (systemd, a supervisor, a test) unwinds like Ctrl-C, so the viewer is stopped.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        proc = serve(str(path), args.port, grpc_port)
    except (RuntimeError, TimeoutError) as exc:
        print(f"codrone view: {exc} (is port {args.port} taken? try --port)", file=sys.stderr)
        return 1
    url = viewer_url(args.port, grpc_port)
    print(f"viewing {path} at {url}  (Ctrl-C to stop)", flush=True)
    if not args.no_open:
        webbrowser.open(url)
    try:
        return int(proc.wait() or 0)
    except KeyboardInterrupt:
        return 0
    finally:
        stop(proc)

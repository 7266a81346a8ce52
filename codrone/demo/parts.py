"""The demo's processes: each part of the stack runs as ``codrone <command>`` in a process
group of its own, with its own log, and is stopped by signalling that whole group.

Why a group each: a terminal's Ctrl-C goes to the demo only, so the demo decides the
order (the companion first, so the drone lands while the simulator still runs), and a
stop reaches whatever a part started itself (MAVSDK's ``mavsdk_server``). On Linux each
part also gets ``PR_SET_PDEATHSIG``: a demo killed outright (``kill -9``) still takes its
parts with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


class PartFailed(RuntimeError):
    """A part did not start, or stopped on its own; the message is the one line to print."""

    def __init__(self, part: Part, what: str) -> None:
        super().__init__(f"the {part.name} {what}; its log: {part.log_path}")
        self.part = part


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):  # not Linux: the demo's own stop still applies
        pass


@dataclass
class Part:
    """One ``codrone`` subcommand (``program`` + ``args``). ``ready``: None when started
    is enough, else a check polled until it answers True (an HTTP health route)."""

    name: str
    args: list[str]
    log_path: Path
    env: Mapping[str, str] = field(default_factory=dict)
    ready: Callable[[], bool] | None = None
    program: tuple[str, ...] = (sys.executable, "-m", "codrone.cli")
    proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        cmd = [*self.program, *self.args]
        log.info("starting the %s: codrone %s", self.name, " ".join(self.args))
        with self.log_path.open("wb") as fh:
            self.proc = subprocess.Popen(
                cmd, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env={**os.environ, **self.env}, start_new_session=True,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )  # fmt: skip

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def exit_code(self) -> int | None:
        """None while it runs (or before it started)."""
        return self.proc.poll() if self.proc is not None else None

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_ready(self, timeout_s: float) -> None:
        """Until ``ready`` answers True; raises PartFailed if the part exits or the time
        runs out first."""
        deadline = time.monotonic() + timeout_s
        while True:
            code = self.exit_code()
            if code is not None:
                raise PartFailed(self, f"exited while starting (exit code {code})")
            if self.ready is None or self.ready():
                return
            if time.monotonic() > deadline:
                raise PartFailed(self, f"was not ready within {timeout_s:.0f} s")
            time.sleep(0.25)

    def signal_group(self, sig: int) -> None:
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):  # the group is gone
            os.killpg(self.proc.pid, sig)

    def stop(self, *steps: tuple[int, float]) -> int | None:
        """Signal the group with each ``(signal, seconds to wait)`` step in turn until the
        part exits (default: SIGINT, 15 s), then SIGKILL whatever is left of the group.
        Returns the part's exit code (negative: the signal that ended it)."""
        if self.proc is None:
            return None
        steps = steps or ((signal.SIGINT, 15.0),)
        for sig, wait_s in steps:
            if self.proc.poll() is not None:
                break
            self.signal_group(sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=wait_s)
        if self.proc.poll() is None:
            total = sum(w for _, w in steps)
            log.error("the %s did not stop within %.0f s: killing it", self.name, total)
        # The leader may be gone while a child of its own (mavsdk_server) lives on.
        self.signal_group(signal.SIGKILL)
        self.proc.wait()
        return self.proc.returncode

    def group_alive(self) -> bool:
        """Whether a live process (not a zombie) of the part's group is left."""
        return self.proc is not None and bool(live_group_members(self.proc.pid))


def live_group_members(pgid: int) -> list[int]:
    """The pids of process group ``pgid`` that are not zombies (Linux: from /proc; else
    whether the group answers a signal 0, as ``[pgid]`` or ``[]``)."""
    proc = Path("/proc")
    if not (proc / "self" / "stat").exists():
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return []
        return [pgid]
    members = []
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            # pid (comm) state ppid pgrp ...: comm may hold spaces, so split after ')'.
            state, _ppid, pgrp = (entry / "stat").read_text().rsplit(")", 1)[1].split()[:3]
        except (OSError, ValueError, IndexError):
            continue  # gone meanwhile
        if int(pgrp) == pgid and state != "Z":
            members.append(int(entry.name))
    return members


def http_ok(url: str, timeout_s: float = 1.0) -> Callable[[], bool]:
    """A readiness check: GET ``url`` answers 2xx."""

    def check() -> bool:
        try:
            with urllib.request.urlopen(url, timeout=timeout_s) as resp:  # noqa: S310 (loopback)
                return 200 <= resp.status < 300
        except (urllib.error.URLError, OSError, ValueError):
            return False

    return check

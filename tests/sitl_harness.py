"""Test harness: a real SITL bridge process and an in-process companion, on loopback.

The bridge runs as its own process (``codrone sitl``), as it does in the demo, so its
real-time loop never competes with the companion for the GIL. The companion runs in the
test's event loop, so a test can swap its policy and watch its internals.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from companion.app import CompanionApp
from companion.settings import load_settings
from navcore.decision import NavDecision
from navcore.frame import CameraFrame

# The setpoint-stream bar of a SITL flight, read on the bridge's simulated clock: >= 20 Hz
# with p99 gap <= 0.1 s. The bridge stamps a setpoint with the 100 Hz physics tick that
# drains it, and a host that falls behind runs up to 20 ticks back to back before it
# re-bases its clock, so one catch-up reads as a gap of up to 0.2 s that the companion did
# not make. The worst gap is therefore held to STREAM_GAP_MAX_S, below any stall PX4 would
# notice (the bridge's offboard loss is 1 s), not to the p99 bar.
STREAM_GAP_P99_S = 0.1 + 1e-6  # 10 ticks, with room for the float sum of 10 x 0.01
STREAM_GAP_MAX_S = 0.3


def assert_stream_held(result: dict) -> None:
    """The bridge's result shows a setpoint stream that held in OFFBOARD."""
    assert result["setpoint_rate_hz"] >= 20.0, result
    assert result["setpoint_gap_p99_s"] <= STREAM_GAP_P99_S, result
    assert result["setpoint_gap_max_s"] <= STREAM_GAP_MAX_S, result


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class BridgeProcess:
    proc: subprocess.Popen
    mavlink_port: int
    camera_port: int
    result_path: Path
    log_path: Path

    def result(self, timeout_s: float = 20.0) -> dict:
        """Stop the bridge (SIGINT) and read its result JSON."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(
                f"bridge ignored SIGINT; log:\n{self.log_path.read_text()}"
            ) from None
        assert self.result_path.exists(), f"no result; log:\n{self.log_path.read_text()}"
        return json.loads(self.result_path.read_text())

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def start_bridge(
    tmp_path: Path,
    world: str,
    *extra: str,
    mavlink_port: int | None = None,
    camera_port: int | None = None,
    name: str = "bridge",
    end_on: str | None = "collision,deviation",
) -> BridgeProcess:
    """``mavlink_port``: where the bridge sends (the companion's port, or a proxy's);
    given ports let a second bridge take the place of a first one. ``end_on``: the
    episode ends that end the bridge, as the tests have always flown (None: a plain
    ``codrone sitl``, which serves until stopped); "time-limit" joins with --time-limit."""
    if end_on is not None and "--time-limit" in extra:
        end_on += ",time-limit"
    ends = [] if end_on is None else ["--end-on", end_on]
    mav_port = mavlink_port or free_port(socket.SOCK_DGRAM)
    cam_port = camera_port or free_port(socket.SOCK_STREAM)
    result = tmp_path / f"{name}.json"
    log_path = tmp_path / f"{name}.log"
    cmd = [sys.executable, "-m", "codrone.cli", "sitl", "--world", world,
           "--mavlink-port", str(mav_port), "--camera-port", str(cam_port),
           "--result", str(result), *ends, *extra]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=log_path.open("w"), stderr=subprocess.STDOUT)
    return BridgeProcess(proc, mav_port, cam_port, result, log_path)


def companion_for(
    bridge: BridgeProcess,
    tmp_path: Path,
    policy: ScriptedPolicy | None = None,
    listen_port: int | None = None,
    **overrides,
) -> CompanionApp:
    """``listen_port``: the companion's MAVLink port when a proxy sits in between."""
    settings = load_settings(
        environ={},
        overrides={
            "connection_url": f"udpin://0.0.0.0:{listen_port or bridge.mavlink_port}",
            "camera_url": f"sitl://127.0.0.1:{bridge.camera_port}",
            "autostart": True,
            "decision_log": str(tmp_path / "decisions.jsonl"),
            **overrides,
        },
    )
    return CompanionApp(settings, policy=policy)


class ScriptedPolicy:
    """Test double: a fixed (s, p), that can be told to hang like a stuck network."""

    name = "scripted-test-policy"

    def __init__(self, s: float = 0.0, p: float = 0.0) -> None:
        self.decision = NavDecision(s, p)
        self.calls = 0
        self.release = threading.Event()
        self.release.set()

    def stall(self) -> None:
        self.release.clear()

    def resume(self) -> None:
        self.release.set()

    def decide(self, frame: CameraFrame) -> NavDecision:
        self.release.wait(timeout=30.0)
        self.calls += 1
        return self.decision


@dataclass
class SentLog:
    """Every setpoint the companion hands to MAVSDK: (monotonic s, forward m/s)."""

    sent: list[tuple[float, float]] = field(default_factory=list)
    hold_requests: list[float] = field(default_factory=list)  # monotonic s of each ACKed Hold


def record_setpoints(app: CompanionApp) -> SentLog:
    log = SentLog()
    original = app.link.set_velocity_body

    async def recording(forward_m_s: float, yaw_rate_rad_s: float) -> None:
        # Logged when the companion sends, not when MAVSDK answers: under load a send
        # begun before the link was lost can complete after it, and it is not a new send.
        log.sent.append((time.monotonic(), forward_m_s))
        await original(forward_m_s, yaw_rate_rad_s)

    original_stop = app.link.stop_offboard

    async def recording_stop() -> None:
        await original_stop()
        log.hold_requests.append(time.monotonic())

    app.link.set_velocity_body = recording  # type: ignore[method-assign]
    app.link.stop_offboard = recording_stop  # type: ignore[method-assign]
    return log


def north_m(app: CompanionApp) -> float:
    """How far north (m, local NED) the companion's telemetry puts the vehicle."""
    pos = app.link.telemetry.position_ned
    return pos[0] if pos else 0.0


async def wait_for(predicate, timeout_s: float, what: str, interval_s: float = 0.05) -> float:
    """Poll until predicate() is true; returns the monotonic time it became true."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(interval_s)
    return time.monotonic()


@contextlib.asynccontextmanager
async def running(app: CompanionApp):
    """Run the companion for the body of the block, then stop it (lands) and check exit 0."""
    task = asyncio.create_task(app.run())
    try:
        yield task
    finally:
        app.stop_requested.set()
        code = await asyncio.wait_for(task, timeout=60.0)
        assert code == 0


@dataclass
class EdgeProcess:
    """A ``codrone edge`` process on loopback, as the systemd unit would run it."""

    proc: subprocess.Popen
    port: int
    log_path: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    async def wait_ready(self, timeout_s: float = 90.0) -> None:
        import aiohttp

        deadline = time.monotonic() + timeout_s
        async with aiohttp.ClientSession() as session:
            while time.monotonic() < deadline:
                if self.proc.poll() is not None:
                    raise AssertionError(f"edge exited; log:\n{self.log_path.read_text()}")
                try:
                    async with session.get(
                        f"{self.url}/readyz", timeout=aiohttp.ClientTimeout(total=1.0)
                    ) as r:
                        if r.status == 200:
                            return
                except (aiohttp.ClientError, TimeoutError):
                    pass
                await asyncio.sleep(0.2)
        raise AssertionError(f"edge not ready in {timeout_s} s; log:\n{self.log_path.read_text()}")

    def kill(self) -> None:
        """SIGKILL: the edge vanishes mid-request, as a crashed server would."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def start_edge(tmp_path: Path, port: int, token: str, *extra: str) -> EdgeProcess:
    log_path = tmp_path / f"edge-{port}-{time.monotonic_ns()}.log"
    env = {**os.environ, "CODRONE_EDGE_TOKEN": token}
    cmd = [sys.executable, "-m", "codrone.cli", "edge", "--port", str(port), *extra]
    proc = subprocess.Popen(cmd, stdout=log_path.open("w"), stderr=subprocess.STDOUT, env=env)
    return EdgeProcess(proc, port, log_path)

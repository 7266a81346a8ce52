"""The fault matrix (issue 12): each fault a vehicle meets, injected mid-flight in the
real-time SITL bridge (``--speed 1``) through MAVSDK, one test per row, figures recorded.

Six rows share one flight (one bridge, one companion, a UDP proxy on the MAVLink link and
a TCP proxy on the camera feed, both loopback): each starts by waiting for the vehicle to
cruise in OFFBOARD again, so they run in file order and the MAVLink blackout, which hands
the vehicle over for good, comes last. The edge row and the SIGKILL row fly their own
bridge; the bad-file row flies nothing. Each row's figures go into ``FIGURES`` and, at the
end of the module, into a JSON file whose path is printed (run with ``-s``);
docs/reliability.md quotes them.

Timing margins: where a promise is a threshold (zero velocity at 0.3 s, Hold at 2 s,
COM_OF_LOSS_T = 1 s), the assertion adds one setpoint or physics tick plus a poll interval
and, on the mode as seen in telemetry, the ACK and telemetry delay; the margins are named
next to each assertion and in docs/reliability.md.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import pytest_asyncio
from mavsdk.plugins.telemetry import FlightMode

from companion.decision_log import read_decision_log
from navcore.authority import OWNED, State
from navcore.navnet import default_weights
from tests.camera_proxy import CameraFaultProxy
from tests.fault_standins import NotifyListenerStandIn, StandInEdge, log_lines_after
from tests.sitl_harness import (
    BridgeProcess,
    ScriptedPolicy,
    SentLog,
    assert_stream_held,
    companion_for,
    free_port,
    north_m,
    record_setpoints,
    running,
    start_bridge,
    wait_for,
)
from tests.udp_proxy import Faults, UdpFaultProxy

pytestmark = [
    pytest.mark.slow,
    pytest.mark.timeout(240),
    pytest.mark.asyncio(loop_scope="module"),
]

FIGURES: dict[str, dict] = {}
REPO = Path(__file__).resolve().parent.parent
COM_OF_LOSS_T_S = 1.0  # sitl_bridge/px4_params.py: the bridge's offboard-loss timeout
SETPOINT_MSGID = 84  # SET_POSITION_TARGET_LOCAL_NED: what MAVSDK's velocity setpoints are


def watchdog_sec() -> float:
    """``WatchdogSec=`` of the shipped unit file: the interval systemd allows between pets."""
    unit = (REPO / "systemd" / "codrone-companion.service").read_text()
    value = next(line for line in unit.splitlines() if line.startswith("WatchdogSec="))
    return float(value.split("=", 1)[1].rstrip("s"))


def record(row: str, test: str, **figures: object) -> None:
    FIGURES[row] = {"test": test, **figures}
    print(f"\nfault matrix [{row}] {test}: {json.dumps(figures, default=str)}")


@pytest.fixture(scope="module", autouse=True)
def figures_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("fault-matrix") / "figures.json"
    yield path
    path.write_text(json.dumps(FIGURES, indent=2, default=str) + "\n")
    print(f"\nfault matrix figures: {path}")


def mavlink_msgid(datagram: bytes) -> int | None:
    """The message id of a MAVLink 1 or 2 frame (MAVSDK sends one message a datagram)."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        return int.from_bytes(datagram[7:10], "little")
    if len(datagram) >= 6 and datagram[0] == 0xFE:
        return datagram[5]
    return None


def gaps_s(times: list[float]) -> np.ndarray:
    return np.diff(np.sort(np.asarray(times))) if len(times) > 1 else np.zeros(0)


# -- the shared flight ---------------------------------------------------------------------
@dataclass
class Flight:
    bridge: BridgeProcess
    app: object
    policy: ScriptedPolicy
    link: UdpFaultProxy
    camera: CameraFaultProxy
    sent: SentLog
    notify: NotifyListenerStandIn
    log_path: Path
    # Setpoint datagrams as the bridge's socket receives them: (monotonic s, bytes).
    at_bridge: list[tuple[float, bytes]] = field(default_factory=list)

    async def cruising(self, metres: float = 1.0) -> None:
        app = self.app
        await wait_for(lambda: app.authority.state is State.ENGAGED
                       and app.link.telemetry.flight_mode == FlightMode.OFFBOARD,
                       60.0, "engaged in OFFBOARD")  # fmt: skip
        start = north_m(app)
        await wait_for(lambda: north_m(app) >= start + metres, 20.0, "cruising")

    def setpoints_between(self, t0: float, t1: float) -> list[float]:
        seen: set[bytes] = set()  # a duplicated datagram is one setpoint
        times = []
        for t, data in list(self.at_bridge):
            if t0 <= t <= t1 and data not in seen:
                seen.add(data)
                times.append(t)
        return times


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flight")
    companion_port = free_port(socket.SOCK_DGRAM)
    notify = NotifyListenerStandIn()
    with UdpFaultProxy(companion_port, seed=12) as link:
        bridge = start_bridge(tmp, "straight", mavlink_port=link.listen_port)
        camera = CameraFaultProxy(bridge.camera_port, seed=12).start()
        try:
            policy = ScriptedPolicy(s=0.0, p=0.0)
            old = os.environ.get("NOTIFY_SOCKET")
            os.environ["NOTIFY_SOCKET"] = notify.path  # read once, when the notifier is made
            try:
                app = companion_for(
                    bridge, tmp, policy=policy, listen_port=companion_port, v_max_m_s=1.5,
                    camera_url=f"sitl://127.0.0.1:{camera.port}",
                )  # fmt: skip
            finally:
                if old is None:
                    os.environ.pop("NOTIFY_SOCKET", None)
                else:
                    os.environ["NOTIFY_SOCKET"] = old
            f = Flight(bridge, app, policy, link, camera, record_setpoints(app), notify,
                       tmp / "decisions.jsonl")  # fmt: skip

            def tap(direction: str, data: bytes, t: float) -> None:
                if direction == "down" and mavlink_msgid(data) == SETPOINT_MSGID:
                    f.at_bridge.append((t, data))

            link.on_deliver = tap
            async with running(app):
                await wait_for(lambda: app.link.telemetry.flight_mode == FlightMode.OFFBOARD,
                               90.0, "offboard after takeoff")  # fmt: skip
                yield f
            result = bridge.result()
            FIGURES["shared flight"] = {
                k: result[k] for k in ("end_reason", "flight_duration_s", "distance_m",
                                       "offboard_loss_events", "setpoint_gap_p99_s",
                                       "setpoint_gap_max_s", "collisions", "final_mode")
            }  # fmt: skip
        finally:
            camera.close()
            bridge.kill()
            notify.close()


async def stale_figures(f: Flight, fault_at: float) -> dict:
    """Wait out the staleness guard after a fault that stops decisions; its figures. The
    Hold is timed where it happens, in the bridge's log (its mode change, ms stamps), and
    as the companion's telemetry shows it (PX4's HEARTBEAT, 1 Hz, carries the mode)."""
    app, sent = f.app, f.sent
    await wait_for(lambda: app.streamer.decision_age_s > 0.6, 3.0, "decisions to stop")
    last = app.streamer._decided_at  # the last fresh decision
    last_wall = time.time() - (time.monotonic() - last)
    await wait_for(lambda: any(t > last for t in sent.hold_requests), 4.0, "the guard's Hold")
    hold_seen = await wait_for(lambda: app.link.telemetry.flight_mode == FlightMode.HOLD,
                               3.0, "Hold in telemetry")  # fmt: skip
    zero_at = next(t for t, fwd in sent.sent if t > last and fwd == 0.0)
    hold_req = next(t for t in sent.hold_requests if t > last)
    at_bridge = log_lines_after(f.bridge.log_path, last_wall, "mode OFFBOARD -> HOLD")
    return {
        "zero_after_last_decision_s": round(zero_at - last, 3),
        "zero_after_fault_s": round(zero_at - fault_at, 3),
        "hold_at_bridge_after_last_decision_s": round(at_bridge[0][0] - last_wall, 3),
        "hold_acked_after_last_decision_s": round(hold_req - last, 3),
        "hold_in_telemetry_after_last_decision_s": round(hold_seen - last, 3),
        "_last": last,
    }


def assert_guard(fig: dict) -> None:
    # The 0.3 s threshold is checked on each 30 Hz stream tick: + 1/30 s, + 50 ms of poll
    # and scheduling slack on a loaded host.
    assert fig["zero_after_last_decision_s"] <= 0.3 + 0.1, fig
    # Hold is asked for at 2 s: + one 20 Hz driver tick + the command's round trip.
    assert 2.0 <= fig["hold_at_bridge_after_last_decision_s"] <= 2.0 + 0.3, fig
    assert fig["hold_acked_after_last_decision_s"] <= 2.0 + 0.3, fig
    # Telemetry shows the mode with the next HEARTBEAT (1 Hz): up to 1 s more.
    assert fig["hold_in_telemetry_after_last_decision_s"] <= 2.0 + 0.3 + 1.1, fig


async def resumed(f: Flight, back_at: float) -> float:
    """Navigation resumes: OFFBOARD again and moving; seconds from ``back_at``."""
    app = f.app
    await wait_for(lambda: app.link.telemetry.flight_mode == FlightMode.OFFBOARD, 10.0,
                   "offboard again")  # fmt: skip
    offboard_at = time.monotonic()
    start = north_m(app)
    await wait_for(lambda: north_m(app) >= start + 1.0, 15.0, "flying again")
    return offboard_at - back_at


# -- row 1 -----------------------------------------------------------------------------------
async def test_camera_freeze_zero_then_hold_then_resumes(flight: Flight):
    f = flight
    await f.cruising()
    frames_before = f.app.camera.frames_received
    frozen_at = time.monotonic()
    f.camera.mode = "freeze"
    fig = await stale_figures(f, frozen_at)
    await asyncio.sleep(max(0.0, frozen_at + 4.0 - time.monotonic()))
    frames_frozen = f.app.camera.frames_received - frames_before
    f.camera.mode = "pass"
    back_at = time.monotonic()
    fig["offboard_again_after_frames_return_s"] = round(await resumed(f, back_at), 3)
    fig["frames_through_during_freeze"] = frames_frozen  # the one or two already on the wire
    fig.pop("_last")
    record("camera feed freezes, then returns", "test_camera_freeze_zero_then_hold_then_resumes",
           freeze_s=4.0, **fig)  # fmt: skip
    assert_guard(fig)
    assert frames_frozen <= 2


# -- row 2 -----------------------------------------------------------------------------------
async def test_corrupt_and_wrong_size_frames_refused_counted_then_like_a_freeze(flight: Flight):
    f = flight
    await f.cruising()
    source = f.app.camera
    bad_at = time.monotonic()
    refused: dict[str, int] = {}
    received = []
    guard_task = asyncio.create_task(stale_figures(f, bad_at))
    for mode in ("tiny", "oversize", "bad_length", "corrupt"):
        before = source.frames_rejected
        f.camera.mode = mode
        await asyncio.sleep(1.0)
        refused[mode] = source.frames_rejected - before
        received.append(source.frames_received)
    decisions_bad = f.app.loop.stats.decisions
    f.camera.mode = "pass"
    back_at = time.monotonic()
    fig = await guard_task
    fig.pop("_last")
    fig["offboard_again_after_good_frames_s"] = round(await resumed(f, back_at), 3)
    fig["refused_by_kind"] = refused
    fig["accepted_after_the_first_bad_second"] = received[-1] - received[0]
    record("camera sends corrupt or wrong-size frames",
           "test_corrupt_and_wrong_size_frames_refused_counted_then_like_a_freeze",
           bad_s=4.0, **fig)  # fmt: skip
    assert all(n >= 1 for n in refused.values()), refused
    assert received[-1] == received[0], "a bad frame was accepted"
    assert f.app.loop.stats.decisions > decisions_bad  # decisions again on good frames
    assert_guard(fig)


# -- row 3 -----------------------------------------------------------------------------------
async def test_impaired_mavlink_link_the_flight_goes_on(flight: Flight):
    f, app = flight, flight.app
    await f.cruising()
    clean_from = time.monotonic()
    await asyncio.sleep(4.0)
    t0 = time.monotonic()
    transitions = app.authority.transition_count
    north0, wall0 = north_m(app), time.time()
    f.link.faults = Faults(loss=0.2, jitter_s=0.05, duplicate=0.1, reorder=0.1,
                           reorder_delay_s=0.03)  # fmt: skip
    dropped0, dup0 = f.link.stats.dropped, f.link.stats.duplicated
    await asyncio.sleep(10.0)
    t1 = time.monotonic()
    f.link.faults = Faults()
    clean = gaps_s(f.setpoints_between(clean_from, t0))
    bad = gaps_s(f.setpoints_between(t0, t1))
    losses = log_lines_after(f.bridge.log_path, wall0, "offboard lost")
    fig = {
        "impairment": "20 % loss, 0-50 ms jitter, 10 % duplicates, 10 % reordered +30 ms",
        "seconds": 10.0,
        "setpoints_at_bridge": int(bad.size + 1),
        "gap_p50_s": round(float(np.percentile(bad, 50)), 4),
        "gap_p99_s": round(float(np.percentile(bad, 99)), 4),
        "gap_max_s": round(float(bad.max()), 4),
        "unimpaired_gap_p99_s": round(float(np.percentile(clean, 99)), 4),
        "datagrams_dropped": f.link.stats.dropped - dropped0,
        "datagrams_duplicated": f.link.stats.duplicated - dup0,
        "metres_flown": round(north_m(app) - north0, 1),
        "authority_transitions": app.authority.transition_count - transitions,
    }
    record("MAVLink link impaired", "test_impaired_mavlink_link_the_flight_goes_on", **fig)
    assert app.authority.state is State.ENGAGED and fig["authority_transitions"] == 0
    assert app.link.telemetry.flight_mode == FlightMode.OFFBOARD
    assert not losses, losses  # the bridge never lost the stream
    assert fig["metres_flown"] >= 5.0
    assert fig["gap_max_s"] < COM_OF_LOSS_T_S


# -- row 6 (shares the flight; before the blackout, which ends it) ---------------------------
async def test_hung_decision_loop_stops_the_watchdog_pets(flight: Flight):
    f = flight
    await f.cruising()
    interval = watchdog_sec()
    await wait_for(lambda: any(t > time.monotonic() - 0.5 for t in f.notify.pets()), 3.0,
                   "watchdog pets while healthy")  # fmt: skip
    f.policy.stall()
    hung_at = time.monotonic()
    await asyncio.sleep(interval + 1.0)
    pets = f.notify.pets()
    last_pet = max(t for t in pets if t <= time.monotonic())
    silent_s = time.monotonic() - last_pet
    f.policy.resume()
    resumed_at = time.monotonic()
    first_again = await wait_for(lambda: any(t > resumed_at for t in f.notify.pets()), 5.0,
                                 "pets again")  # fmt: skip
    offboard_s = await resumed(f, resumed_at)
    fig = {
        "watchdog_sec": interval,
        "last_pet_after_hang_s": round(last_pet - hung_at, 3),
        "silent_for_s": round(silent_s, 3),
        "pets_again_after_resume_s": round(first_again - resumed_at, 3),
        "offboard_again_after_resume_s": round(offboard_s, 3),
    }
    record("decision loop hung", "test_hung_decision_loop_stops_the_watchdog_pets", **fig)
    # The loop's beat limit is 1 s + 2 decision periods: the pets stop after ~1.2 s, well
    # inside one WatchdogSec; systemd would restart the service one WatchdogSec later.
    assert fig["last_pet_after_hang_s"] <= interval, fig
    assert silent_s >= 1.0, fig  # no pet since, for longer than the loop's limit


# -- row 8 -----------------------------------------------------------------------------------
def fill_disk(log) -> None:
    """Fault injection: the log's open file now fails every write with ENOSPC, as a full
    disk does (Linux's /dev/full); the path itself stays writable, as after space returns."""
    assert log._fh is not None
    log._fh.close()
    log._fh = Path("/dev/full").open("a", encoding="utf-8")  # noqa: SIM115 - kept open


async def test_decision_log_disk_full_the_flight_goes_on(flight: Flight, caplog):
    f, app = flight, flight.app
    caplog.set_level(logging.INFO)
    await f.cruising()
    log = app.decision_log
    log.retry_s = 3.0
    rows_before = read_decision_log(f.log_path)
    north0, decisions0 = north_m(app), app.loop.stats.decisions
    failed0, count0 = log.failed, log.count
    fill_disk(log)
    full_at = time.monotonic()
    await wait_for(lambda: log.failed > failed0, 5.0, "a failed write")
    await wait_for(lambda: log._fh is not None and log._failing_since is None, 10.0,
                   "the log writable again")  # fmt: skip
    back_at = time.monotonic()
    await asyncio.sleep(1.0)
    rows = read_decision_log(f.log_path)
    lines = f.log_path.read_text().splitlines()
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    callbacks = [r for r in caplog.records if "Exception in callback" in r.getMessage()]
    fig = {
        "full_for_s": round(back_at - full_at, 2),
        "records_not_written": log.failed - failed0,
        "records_written_after": len(rows) - len(rows_before),
        "decisions_during": app.loop.stats.decisions - decisions0,
        "metres_flown": round(north_m(app) - north0, 1),
        "error_lines": [r.getMessage() for r in errors],
    }
    record("decision-log disk full", "test_decision_log_disk_full_the_flight_goes_on", **fig)
    assert len(errors) == 1 and "No space left on device" in errors[0].getMessage(), fig
    assert str(f.log_path) in errors[0].getMessage()
    assert not callbacks
    assert app.authority.state is State.ENGAGED
    assert fig["metres_flown"] >= 2.0 and fig["decisions_during"] >= 20
    assert len(lines) == len(rows)  # no torn or garbled line
    assert rows[: len(rows_before)] == rows_before  # what was written stays
    assert fig["records_written_after"] >= 5  # writing resumed
    # Every decision is either in the file or counted as not written.
    assert log.count - log.failed == len(rows)
    assert count0 - failed0 == len(rows_before)


# -- row 4 (last on the shared flight: it hands the vehicle over) ----------------------------
async def test_mavlink_blackout_autopilot_holds_companion_does_not_fight(flight: Flight):
    f, app = flight, flight.app
    await f.cruising()
    commands = len(app.driver.commands_sent)
    wall0, t0 = time.time(), time.monotonic()
    f.link.blackout(3.0)
    lost = await wait_for(lambda: app.authority.state is State.LINK_LOST, 4.0, "loss seen")
    handed = await wait_for(lambda: app.authority.state is State.HANDED_OVER, 40.0,
                            "back, in the air: handed over")  # fmt: skip
    why = app.authority.transitions[-1].why
    await asyncio.sleep(4.0)
    holds = log_lines_after(f.bridge.log_path, wall0, "mode OFFBOARD -> HOLD")
    fig = {
        "blackout_s": 3.0,
        "bridge_hold_after_blackout_s": round(holds[0][0] - wall0, 3) if holds else None,
        "companion_saw_loss_after_s": round(lost - t0, 3),
        "companion_handed_over_after_s": round(handed - t0, 3),
        "handed_over_because": why,
        "mode_4_s_later": app.link.telemetry.flight_mode.name,
        "commands_sent_after": len(app.driver.commands_sent) - commands,
    }
    record("MAVLink blackout 3 s",
           "test_mavlink_blackout_autopilot_holds_companion_does_not_fight", **fig)  # fmt: skip
    assert holds, "the bridge never failed safe to Hold"
    # COM_OF_LOSS_T after the last setpoint (≤ 1 tick before the blackout) + a 10 ms
    # physics tick + log stamps truncated to 1 ms.
    assert fig["bridge_hold_after_blackout_s"] <= COM_OF_LOSS_T_S + 0.1, fig
    assert app.link.telemetry.flight_mode == FlightMode.HOLD and app.link.telemetry.in_air
    assert app.authority.state is State.HANDED_OVER
    assert fig["commands_sent_after"] == 0  # no OFFBOARD, no arm, no land


# -- row 7 -----------------------------------------------------------------------------------
async def test_edge_slow_garbage_killed_onboard_fallback_no_setpoint_gap(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="companion.decision_loop")
    bridge = start_bridge(tmp_path, "straight")
    edge = StandInEdge(free_port(socket.SOCK_STREAM)).start()
    try:
        app = companion_for(bridge, tmp_path, policy=ScriptedPolicy(s=0.0, p=0.4),
                            v_max_m_s=1.5, offload="edge", edge_url=edge.url)  # fmt: skip
        sent = record_setpoints(app)
        stats = app.loop.stats
        phases: dict[str, dict] = {}
        async with running(app):
            await wait_for(lambda: app.link.telemetry.flight_mode == FlightMode.OFFBOARD,
                           90.0, "offboard after takeoff")  # fmt: skip
            await wait_for(lambda: stats.edge_decisions >= 10, 30.0, "10 edge decisions")
            assert app.edge is not None
            for phase in ("slow", "garbage", "killed"):
                if phase == "killed":
                    edge.kill()
                else:
                    edge.mode = phase
                await asyncio.sleep(0.3)  # an answer already on its way may still land
                t0, d0, e0 = time.monotonic(), stats.decisions, stats.edge_decisions
                reasons0 = dict(app.edge.stats.fallbacks)
                await asyncio.sleep(3.0)
                t1 = time.monotonic()
                fallbacks = {k: v - reasons0.get(k, 0) for k, v in app.edge.stats.fallbacks.items()
                             if v > reasons0.get(k, 0)}  # fmt: skip
                gaps = gaps_s([t for t, _ in sent.sent if t0 <= t <= t1])
                phases[phase] = {
                    "decisions_per_s": round((stats.decisions - d0) / (t1 - t0), 1),
                    "edge_decisions": stats.edge_decisions - e0,
                    "fallbacks": fallbacks,
                    "companion_send_gap_max_s": round(float(gaps.max()), 4),
                }
            assert app.link.telemetry.flight_mode == FlightMode.OFFBOARD
        result = bridge.result()
        rows = read_decision_log(tmp_path / "decisions.jsonl")
        logged = {r.getMessage().split("(")[1].split(")")[0] for r in caplog.records
                  if "edge unusable" in r.getMessage()}  # fmt: skip
        record("edge slow, garbage replies, killed",
               "test_edge_slow_garbage_killed_onboard_fallback_no_setpoint_gap",
               phases=phases, reasons_logged=sorted(logged),
               reasons_in_decision_log=sorted({r["offload_reason"] for r in rows
                                               if r["offload_reason"]}),
               bridge_gap_p99_s=result["setpoint_gap_p99_s"],
               bridge_gap_max_s=result["setpoint_gap_max_s"],
               offboard_loss_events=result["offboard_loss_events"])  # fmt: skip
        # Each fault gives its own reason (a loaded host may add the odd timeout).
        for phase, reason in (("slow", "timeout"), ("garbage", "bad_reply"),
                              ("killed", "connection")):  # fmt: skip
            got = phases[phase]["fallbacks"]
            assert got.get(reason, 0) >= 0.8 * sum(got.values()) > 0, phases
        # A decision waits for the edge up to its safety bound before the onboard result is
        # flown (a late reply is flown if it is the newest), so a slow edge sets the pace:
        # one decision per bound + period at worst; a failing edge falls back at once.
        bound_s = app.loop.deadline_s
        period_s = 1.0 / app.settings.decision_hz
        for name, phase in phases.items():
            floor = 0.8 / (bound_s + period_s) if name == "slow" else 5.0
            assert phase["edge_decisions"] == 0 and phase["decisions_per_s"] >= floor, phases
        assert {"timeout", "bad_reply", "connection"} <= logged
        assert_stream_held(result)
        assert result["offboard_loss_events"] == 0
    finally:
        edge.close()
        bridge.kill()


# -- row 5 -----------------------------------------------------------------------------------
def start_companion_process(config: Path, log_path: Path) -> subprocess.Popen:
    """``codrone companion`` as the systemd unit runs it: its own process, to be killed."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "codrone.cli", "companion", "--config", str(config)]
    return subprocess.Popen(cmd, stdout=log_path.open("w"), stderr=subprocess.STDOUT, env=env)


async def test_companion_sigkilled_in_the_air_bridge_holds_restart_never_takes_off(tmp_path):
    bridge = start_bridge(tmp_path, "straight")
    config = tmp_path / "companion.toml"
    config.write_text(
        f'connection_url = "udpin://0.0.0.0:{bridge.mavlink_port}"\n'
        f'camera_url = "sitl://127.0.0.1:{bridge.camera_port}"\n'
        'policy = "sim-simple"\nautostart = true\nv_max_m_s = 1.5\n'
        f'decision_log = "{tmp_path / "killed.jsonl"}"\n'
    )
    first = start_companion_process(config, tmp_path / "companion-1.log")
    try:
        wall_start = time.time()
        await wait_for(lambda: log_lines_after(bridge.log_path, wall_start, "-> OFFBOARD"),
                       120.0, "the first companion in OFFBOARD", interval_s=0.2)  # fmt: skip
        await asyncio.sleep(3.0)  # cruising
        wall_kill = time.time()
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10.0)
        await wait_for(lambda: log_lines_after(bridge.log_path, wall_kill, "-> HOLD"), 5.0,
                       "the bridge to hold", interval_s=0.05)  # fmt: skip
        hold_t = log_lines_after(bridge.log_path, wall_kill, "mode OFFBOARD -> HOLD")[0][0]
        # systemd restarts the service; with autostart on (SITL), the harder case.
        app = companion_for(bridge, tmp_path, policy=ScriptedPolicy(), autostart=True)
        sent = record_setpoints(app)
        async with running(app):
            await wait_for(lambda: app.driver.view().link_up, 60.0, "connected, checked")
            restart_s = time.time() - wall_kill
            await asyncio.sleep(6.0)
            view = app.driver.view()
            state = app.authority.state
            commands = [c.value for _, c in app.driver.commands_sent]
            why = [t.why for t in app.authority.transitions]
            # Even the operator's start command is refused while the vehicle is in the air.
            start_taken = app.driver.request_start()
            await asyncio.sleep(1.0)
            fig = {
                "bridge_hold_after_kill_s": round(hold_t - wall_kill, 3),
                "restarted_companion_up_after_kill_s": round(restart_s, 1),
                "restarted_sees": {
                    "in_air": view.in_air,
                    "armed": view.armed,
                    "mode": view.mode,
                },  # fmt: skip
                "state_6_s_later": state.value,
                "commands_sent": commands,
                "commands_after_start_command": [c.value for _, c in app.driver.commands_sent],
                "transitions": why,
                "start_command_in_the_air_taken": start_taken,
                "nonzero_setpoints": sum(fwd != 0.0 for _, fwd in sent.sent),
            }
        result = bridge.result()
        fig["final_mode"] = result["final_mode"]
        fig["armed_at_end"] = result["armed_at_end"]
        record("companion SIGKILLed in the air",
               "test_companion_sigkilled_in_the_air_bridge_holds_restart_never_takes_off",
               **fig)  # fmt: skip
        # COM_OF_LOSS_T after the last setpoint, which came ≤ 1/30 s before the kill.
        assert fig["bridge_hold_after_kill_s"] <= COM_OF_LOSS_T_S + 0.1, fig
        assert view.in_air and view.armed and view.mode == "HOLD", fig
        assert state not in OWNED and fig["commands_sent"] == [], fig
        assert fig["commands_after_start_command"] == [], fig
        assert start_taken is False
        assert fig["nonzero_setpoints"] == 0
        assert result["final_mode"] == "HOLD" and result["armed_at_end"] is True
    finally:
        with contextlib.suppress(ProcessLookupError):
            first.kill()
        bridge.kill()


# -- row 9 -----------------------------------------------------------------------------------
def bad_inputs(tmp: Path) -> dict[str, tuple[str, list[str]]]:
    """case → (config file text, what the error line must name)."""
    trace = tmp / "bad.trace"
    trace.write_text("0.0\t1.0\n1.0\tfast\n")
    truncated = tmp / "truncated.pt"
    truncated.write_bytes(default_weights("gray").read_bytes()[:4096])
    base = 'connection_url = "udpin://0.0.0.0:1"\nconnect_timeout_s = 600\npolicy = "navnet"\n'
    return {
        "toml syntax": ("v_max_m_s = = 2\n", ["{cfg}", "not valid TOML", "line 1"]),
        "wrong type": (base + 'v_max_m_s = "fast"\n', ["{cfg}", "v_max_m_s", "'fast'"]),
        "unknown key": (base + "v_maxx = 2.0\n", ["{cfg}", "'v_maxx'"]),
        "out of range": (base + "stale_hold_s = -1\n", ["{cfg}", "stale_hold_s"]),
        "bad trace": (base + f'offload = "edge"\nlink_trace = "{trace}"\n',
                      ["link_trace", f"{trace}:2", "not numbers"]),
        "damaged weights": (base + f'navnet_weights = "{truncated}"\n',
                            ["navnet_weights", str(truncated)]),
        "wrong-channel weights": (
            base.replace('"navnet"', '"navnet-rgb"')
            + f'navnet_weights = "{default_weights("gray")}"\n',
            ["navnet_weights", "1-channel model, 3 expected"]),
        "unwritable decision log": (base + f'decision_log = "{trace}/d.jsonl"\n',
                                    ["decision_log", f"{trace}/d.jsonl"]),
    }  # fmt: skip


async def test_bad_config_trace_or_weights_exit_2_naming_file_and_field(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env = {k: v for k, v in env.items() if not k.startswith("CODRONE_")}
    slots = asyncio.Semaphore(3)  # a few at a time: each imports the companion (and torch)

    async def one(case: str, text: str) -> tuple[int | None, str, float, Path]:
        cfg = tmp_path / f"{case.replace(' ', '_')}.toml"
        cfg.write_text(text)
        async with slots:
            started = time.monotonic()
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "codrone.cli", "companion", "--config", str(cfg),
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT, env=env,
            )  # fmt: skip
            try:
                out, _ = await asyncio.wait_for(proc.communicate(), timeout=150.0)
            finally:
                if proc.returncode is None:
                    proc.kill()
            return proc.returncode, out.decode(), time.monotonic() - started, cfg

    cases = bad_inputs(tmp_path)
    done = await asyncio.gather(*(one(case, text) for case, (text, _) in cases.items()))
    out = dict(zip(cases, done, strict=True))
    figures = {}
    for case in cases:
        code, text, elapsed, cfg = out[case]
        line = next((ln for ln in text.splitlines() if "cannot start the companion" in ln), "")
        figures[case] = {"exit": code, "line": line.split("codrone: ", 1)[-1],
                         "done_after_s": round(elapsed, 1)}  # fmt: skip
    record(
        "bad config file, bad trace file, damaged weights",
        "test_bad_config_trace_or_weights_exit_2_naming_file_and_field",
        **figures,
    )
    for case, (_, names) in bad_inputs(tmp_path).items():
        code, text, elapsed, cfg = out[case]
        assert code == 2, (case, text)
        assert "Traceback" not in text, (case, text)
        line = figures[case]["line"]
        for name in names:
            assert name.replace("{cfg}", str(cfg)) in line, (case, name, line)
        # Before anything flies: the companion would wait 600 s for a heartbeat first.
        assert "heartbeat" not in line and elapsed < 150.0, (case, text)

"""`codrone demo` end to end: every part as its own process, one short seeded flight; and
the clean stop when a part dies mid-flight or the operator presses Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from codrone.cli import build_parser
from codrone.demo.parts import live_group_members
from codrone.demo.run import format_summary, run_demo

pytestmark = [pytest.mark.slow, pytest.mark.skipif(sys.platform != "linux", reason="/proc")]

SUMMARY_KEYS = {
    "world_seed", "difficulty", "duration_s", "distance_m", "end_reason", "decisions",
    "setpoint_rate_hz", "setpoint_gap_p99_s", "decision_latency_ms", "e2e_latency_ms",
    "offboard_loss_events", "edge",
}  # fmt: skip
PART_COMMANDS = {"bridge": "sitl", "edge": "edge", "VLM stand-in": "vlm-standin",
                 "companion": "companion"}  # fmt: skip
PART_LOGS = {"bridge": "bridge.log", "edge": "edge.log", "VLM stand-in": "vlm.log",
             "companion": "companion.log"}  # fmt: skip


def demo_options(out: Path, *extra: str) -> list[str]:
    return ["demo", "--out", str(out), "--speed", "1", *extra]


@pytest.mark.timeout(360)
def test_the_demo_flies_the_whole_stack_and_reports_each_part(tmp_path):
    # A wall across the road 15 m ahead: NavNet stops in front of it, and 10 s without
    # progress start a VLM session (the stall trigger) — whatever NavNet does elsewhere,
    # which in a generated world is not the same from run to run.
    args = build_parser("demo").parse_args(
        demo_options(tmp_path, "--world", "wall", "--duration", "35", "--vlm-latency", "1",
                     "--record")  # the stream must hold its rate with the recording on
    )
    summary = run_demo(args)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert set(on_disk) >= SUMMARY_KEYS
    assert summary["end_reason"] in ("time_limit", "collision", "deviation", "stopped")
    assert summary["decisions"] > 20
    assert summary["edge"]["replies_used"] > 0, "the edge never answered"
    assert summary["scheduler"]["name"] == "a2c" and summary["link_trace"] == "bw2"
    assert len(summary["scheduler"]["action_share"]) > 1, summary["scheduler"]
    assert summary["vlm"]["sessions"] >= 1, "no VLM session ran"
    # Every session reached the endpoint and ended with its reply. The default pilot
    # (perception) may answer with no call here: the wall lies beyond its 6 m look-ahead,
    # so it hands back. The executor's calls through MAVSDK are flown in
    # tests/test_vlm_sitl_flight.py.
    events = [json.loads(line) for line in (tmp_path / "vlm_calls.jsonl").read_text().splitlines()]
    ends = {e["session"]: e for e in events if e["event"] == "session_end"}
    replies = {e["session"] for e in events if e["event"] == "reply"}
    assert ends and replies & set(ends), events  # a session answered and ended
    assert all(e["outcome"] for e in ends.values()), ends
    assert summary["setpoint_rate_hz"] >= 20.0
    assert summary["setpoint_gap_p99_s"] <= 0.1
    assert summary["e2e_latency_ms"]["min"] <= summary["e2e_latency_ms"]["mean"]
    assert summary["companion_exit_code"] == 0
    assert summary["bridge"]["armed_at_end"] is False  # the companion landed and disarmed
    for name in (
        "flight.png",
        "timeline.png",
        "bridge.log",
        "edge.log",
        "vlm.log",
        "companion.log",
        "vlm_calls.jsonl",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "ended by" in format_summary(summary)
    # One recording: a frame per logged decision, the lab's side merged in.
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(summary["recording"]).stream().collect().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    logged = len((tmp_path / "decisions.jsonl").read_text().splitlines())
    assert rows["/camera/gray"] == logged and rows["/world/path"] == rows["/flight/end"] == 1
    assert rows["/vlm/calls"] >= 1 and not (tmp_path / "companion.rrd").exists()


def _children(pid: int) -> dict[str, int]:
    """The demo's parts: subcommand → pid (each leads its own process group)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid and b"codrone.cli" in argv:
            found[argv[argv.index(b"codrone.cli") + 1].decode()] = int(entry.name)
    return found


def _lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


KILLS = ["bridge", "edge", "VLM stand-in", "companion", "ctrl-c"]


def _start_with_sigint_ignored() -> None:  # in the child, between fork and exec
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("victim", KILLS)
def test_a_part_dying_mid_flight_or_ctrl_c_stops_every_part_in_order(tmp_path, victim):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # Started as a non-interactive shell's `demo &` starts it, with SIGINT ignored: the
    # demo's Ctrl-C must land all the same (Python gives no KeyboardInterrupt there).
    demo = subprocess.Popen(
        [sys.executable, "-m", "codrone.cli", *demo_options(tmp_path, "--duration", "120")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=_start_with_sigint_ignored,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 180.0
        # Flying: the companion is navigating in offboard.
        while _lines(tmp_path / "decisions.jsonl") < 5:
            assert demo.poll() is None, demo.communicate()[1][-3000:]
            assert time.monotonic() < deadline, "the demo flight never started"
            time.sleep(0.25)
        parts = _children(demo.pid)
        assert set(parts) == set(PART_COMMANDS.values()), parts
        if victim == "ctrl-c":
            # The interrupt must land mid-flight: a flight already over ends the demo
            # normally (exit 0), which is not what this case checks.
            assert not (tmp_path / "bridge.json").exists(), "the flight ended before Ctrl-C"
            demo.send_signal(signal.SIGINT)
        else:
            os.killpg(parts[PART_COMMANDS[victim]], signal.SIGKILL)
        _, err = demo.communicate(timeout=200)
    finally:
        if demo.poll() is None:
            demo.kill()
    if victim == "ctrl-c":
        assert demo.returncode == 130, err[-3000:]
        assert "demo interrupted: landing and stopping every part" in err
    else:
        assert demo.returncode == 1, err[-3000:]
        line = f"demo: the {victim} stopped mid-flight (exit code -9); its log: "
        assert line + str(tmp_path / PART_LOGS[victim]) in err, err[-3000:]
    # Nothing left behind: no live process in any part's group (mavsdk_server included).
    leftovers: dict[str, list[int]] = {}
    for _ in range(40):
        leftovers = {n: m for n, p in parts.items() if (m := live_group_members(p))}
        if not leftovers:
            break
        time.sleep(0.25)
    assert not leftovers, leftovers
    if victim in ("edge", "ctrl-c", "VLM stand-in"):  # the companion was there to land it
        result = json.loads((tmp_path / "bridge.json").read_text())
        assert result["armed_at_end"] is False, result["final_mode"]
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert summary.get("failed_part", "interrupted") in (victim, "interrupted")

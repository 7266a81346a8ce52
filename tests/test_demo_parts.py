"""The demo's supervision and report, without a flight: process groups, start failures,
the summary's sections and the timeline."""

from __future__ import annotations

import json
import os
import signal
import sys
import time

import numpy as np
import pytest

from codrone.demo.parts import Part, PartFailed
from codrone.demo.report import (
    format_summary,
    parse_action,
    read_jsonl,
    summarise,
    vlm_positions,
    vlm_spans,
)
from codrone.demo.timeline import _series, plot_timeline

# A leader that ignores SIGINT and starts a child of its own that ignores it too: only the
# group kill ends both.
STUBBORN = (
    "import os, signal, subprocess, sys, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "c = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
    "signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)']); "
    "print(c.pid, flush=True); time.sleep(60)"
)


def _gone(pid: int, within_s: float = 5.0) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        with open(f"/proc/{pid}/stat") as fh:  # a zombie waiting for init counts as gone
            if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
                return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
def test_stopping_a_part_kills_its_whole_group_even_a_child_that_ignores_sigint(tmp_path):
    part = Part("stubborn", ["-c", STUBBORN], tmp_path / "stubborn.log", program=(sys.executable,))
    part.start()
    deadline = time.monotonic() + 20.0
    while not part.log_path.read_text().strip() and time.monotonic() < deadline:
        time.sleep(0.05)
    child = int(part.log_path.read_text().split()[0])
    assert part.group_alive()
    code = part.stop((signal.SIGINT, 0.5))
    assert code == -signal.SIGKILL
    assert _gone(child), "the part's own child outlived it"
    assert not part.group_alive()


def test_a_part_that_exits_while_starting_is_named_with_its_log(tmp_path):
    part = Part("edge", ["-c", "import sys; sys.exit(2)"], tmp_path / "edge.log",
                ready=lambda: False, program=(sys.executable,))  # fmt: skip
    part.start()
    with pytest.raises(PartFailed) as err:
        part.wait_ready(20.0)
    line = f"the edge exited while starting (exit code 2); its log: {part.log_path}"
    assert str(err.value) == line
    part.stop()


def test_a_part_never_ready_fails_after_its_timeout(tmp_path):
    part = Part("VLM stand-in", ["-c", "import time; time.sleep(30)"], tmp_path / "vlm.log",
                ready=lambda: False, program=(sys.executable,))  # fmt: skip
    part.start()
    with pytest.raises(PartFailed, match="the VLM stand-in was not ready within 0 s"):
        part.wait_ready(0.3)
    assert part.stop((signal.SIGINT, 5.0)) is not None
    assert not part.running()


@pytest.mark.parametrize(
    "label,expected",
    [("onboard", (0, 0, None)), ("edge@q80", (1, 0, 80)), ("edge+depth@q95", (1, 1, 95)),
     ("onboard+depth", (0, 1, None)), (None, None), ("", None), ("cloud@q80", None),
     ("edge@qhigh", None), ("edge+fog@q60", None)],
)  # fmt: skip
def test_scheduler_action_labels_read_as_l_o_c(label, expected):
    assert parse_action(label) == expected


DECISIONS = [
    {"t_s": 100.0, "p": 0.1, "latency_ms": 50.0, "source": "edge", "action": "edge+depth@q80",
     "bandwidth_mbit_s": 2.0},
    {"t_s": 100.1, "p": 0.2, "latency_ms": 30.0, "source": "onboard", "action": "onboard",
     "bandwidth_mbit_s": 0.4},
    {"t_s": 100.2, "p": 0.9, "latency_ms": 70.0, "source": "onboard", "action": "edge@q60",
     "offload_reason": "timeout", "bandwidth_mbit_s": 0.3},
    {"t_s": 100.3, "p": 0.5, "latency_ms": None, "source": "edge", "action": "edge@q60"},
]  # fmt: skip
CALLS = [
    {"t_s": 5.0, "session": 1, "event": "session_start", "trigger": "stalled",
     "pose": {"north_m": 30.0, "east_m": -1.0, "altitude_m": 2.0, "yaw_deg": 0.0}},
    {"t_s": 6.0, "session": 1, "event": "proposed", "name": "move_left"},
    {"t_s": 6.0, "session": 1, "event": "rejected", "name": "move_left", "reason": "geofence"},
    {"t_s": 7.0, "session": 1, "event": "proposed", "name": "move_right"},
    {"t_s": 7.0, "session": 1, "event": "reply", "calls": 1, "latency_s": 1.0},
    {"t_s": 7.0, "session": 1, "event": "applied", "name": "move_right"},
    {"t_s": 9.0, "session": 1, "event": "result", "result": '{"status": "done", "seconds": 2.0}'},
    {"t_s": 9.5, "session": 1, "event": "session_end", "outcome": "done", "duration_s": 4.5},
    {"t_s": 20.0, "session": 2, "event": "session_start", "trigger": "collision_swing",
     "pose": {"north_m": 50.0, "east_m": 2.0}},
]  # fmt: skip


def test_the_summary_has_a_section_per_part_that_ran():
    bridge = {"world_seed": 18, "difficulty": "mixed", "distance_m": 40.0, "end_reason": "x",
              "trajectory_t_north_east": [[0, 0, 0]]}  # fmt: skip
    onboard = summarise(bridge, DECISIONS, "navnet")
    assert not {"edge", "scheduler", "vlm"} & set(onboard)
    assert "trajectory_t_north_east" not in onboard["bridge"]
    full = summarise(bridge, DECISIONS, "navnet", calls=CALLS, edge=True, scheduler="a2c",
                     trace="bw2")  # fmt: skip
    assert full["e2e_latency_ms"] == {"mean": 50.0, "min": 30.0, "max": 70.0}
    assert full["edge"] == {"replies_used": 2, "onboard_fallbacks": 1,
                            "fallback_reasons": {"timeout": 1}, "onboard_by_choice": 1}  # fmt: skip
    assert full["scheduler"]["action_share"] == {"edge+depth@q80": 0.25, "edge@q60": 0.5,
                                                 "onboard": 0.25}  # fmt: skip
    assert full["vlm"]["sessions"] == 2 and full["vlm"]["calls"] == 2
    assert full["vlm"]["governor_rejections"] == 1 and full["vlm"]["applied"] == 1
    assert full["vlm"]["outcomes"] == {"done": 1}
    assert full["vlm"]["triggers"] == {"stalled": 1, "collision_swing": 1}
    first, second = full["vlm"]["per_session"]
    assert first == {"session": 1, "trigger": "stalled", "outcome": "done", "duration_s": 4.5,
                     "calls": 2, "rounds": 1, "model_wait_s": 1.0, "flying_s": 2.0}  # fmt: skip
    assert second["duration_s"] is None and second["outcome"] is None  # cut short
    text = format_summary(full)
    assert "session 1 (stalled): 4.5 s, 2 calls in 1 model rounds (1.0 s waiting" in text
    assert "session 2 (collision_swing): did not end" in text
    json.dumps(full)  # what summary.json gets


def test_vlm_sessions_are_placed_in_time_and_on_the_map():
    assert vlm_spans(CALLS, 1000.0) == [(1005.0, 1009.5), (1020.0, 1020.0)]
    assert vlm_positions(CALLS) == [(30.0, -1.0), (50.0, 2.0)]


def test_a_torn_last_line_is_skipped(tmp_path):
    path = tmp_path / "d.jsonl"
    path.write_text(json.dumps(DECISIONS[0]) + "\n[1, 2]\n" + '{"t_s": 1')
    assert read_jsonl(path) == [DECISIONS[0]]
    assert read_jsonl(tmp_path / "absent.jsonl") == []


def test_the_timeline_draws_with_and_without_scheduler_fields(tmp_path):
    out = plot_timeline(DECISIONS, [(100.05, 100.15)], tmp_path / "t.png", title="x")
    assert out.stat().st_size > 10_000
    bare = [{"t_s": 1.0, "p": 0.1, "source": "onboard"}, {"t_s": 1.1, "p": 0.2},
            {"t_s": 9.0, "p": 0.3}]  # a gap: a VLM session flew the drone  # fmt: skip
    assert plot_timeline(bare, [], tmp_path / "bare.png").stat().st_size > 10_000
    assert plot_timeline([], [], tmp_path / "empty.png").is_file()


def test_the_timeline_breaks_its_lines_where_no_decision_was_flown():
    series = _series([{"t_s": 10.0, "p": 0.1}, {"t_s": 10.1, "p": 0.2}, {"t_s": 30.0, "p": 0.3}],
                     10.0)  # fmt: skip
    assert list(series["t"]) == pytest.approx([0.0, 0.1, 10.05, 20.0])
    assert np.isnan(series["p"][2]) and series["p"][3] == 0.3


def test_the_demo_passes_the_depth_model_on_and_refuses_a_missing_file(tmp_path):
    import argparse

    from codrone.demo.run import add_demo_arguments, plan_demo

    parser = argparse.ArgumentParser()
    add_demo_arguments(parser)
    plan = plan_demo(parser.parse_args(["--out", str(tmp_path)]))
    assert plan.edge is not None and plan.edge.args[3:5] == ["--depth", "standin"]
    model = "standin:edge/weights/standin_depth_broad2.onnx"
    plan = plan_demo(parser.parse_args(["--out", str(tmp_path), "--depth", model]))
    assert plan.edge is not None and plan.edge.args[3:5] == ["--depth", model]
    with pytest.raises(ValueError, match="no file"):
        plan_demo(parser.parse_args(["--out", str(tmp_path), "--depth", "standin:none.onnx"]))

"""Families of grid flights (codrone.paper_eval.family): flown as one up to the first VLM
session, each member's result is the one flying it alone gives."""

from dataclasses import replace

import pytest

from codrone.paper_eval import capabilities
from codrone.paper_eval import flight as paper_flight
from codrone.paper_eval.config import load_config
from codrone.paper_eval.family import family_key, fly_family, group_families
from codrone.paper_eval.flight import fly_spec
from codrone.paper_eval.grid import expand

# Wall-clock fields: the only ones a shared prefix may change.
WALL_CLOCK = {"wall_s", "policy_compute_ms", "shared_prefix_wall_s"}


def _grid_specs():
    cfg = load_config()
    specs, _ = expand(cfg, cfg.grid, capabilities.detect())
    return specs


def _cell(methods, world="medium", seed=105, speed=1.5, seconds=55.0):
    """``methods``' grid specs at one (world, speed, bw2), on a tuning seed, shortened."""
    by_method = {s.method: s for s in _grid_specs()
                 if s.world == world and s.speed_m_s == speed and s.trace in (None, "bw2")
                 and s.seed == 4100}  # fmt: skip
    return [replace(by_method[m], seed=seed, time_limit_s=seconds).to_dict() for m in methods]


def test_families_are_the_flights_that_differ_only_in_the_vlm_modules_sessions():
    specs = [s for s in _grid_specs() if s.world == "mixed" and s.speed_m_s == 1.0
             and s.seed == 4100 and s.trace in (None, "bw1")]  # fmt: skip
    families = group_families([s.to_dict() for s in specs])
    shared = sorted(sorted(d["method"] for d in f) for f in families if len(f) > 1)
    assert shared == [["codrone", "codrone-mappilot", "codrone-novlm"],
                      ["codrone-paper", "codrone-paper-novlm"]]  # fmt: skip
    assert sum(len(f) for f in families) == len(specs)
    codrone = next(s for s in specs if s.method == "codrone")
    assert family_key(replace(codrone, trace="bw2")) != family_key(codrone)
    assert family_key(replace(codrone, timeline=True)) is None  # the case study flies alone
    assert family_key(next(s for s in specs if s.method == "navnet")) is None


def _assert_same_as_alone(outs, specs):
    for out, spec in zip(outs, specs, strict=True):
        assert out["spec"] == spec and "result" in out, out.get("traceback")
        alone = fly_spec(spec)
        got = out["result"]
        assert {k: v for k, v in got.items() if k not in WALL_CLOCK} == \
            {k: v for k, v in alone.items() if k not in WALL_CLOCK}, spec["method"]  # fmt: skip
        assert 0.0 < got["shared_prefix_wall_s"] <= got["wall_s"]


def test_a_family_branched_at_its_first_session_matches_its_members_flown_alone():
    specs = _cell(["codrone", "codrone-novlm"])  # medium 105: depth_blocked fires inside 55 s
    outs = fly_family(specs)
    assert [o["result"]["vlm"] for o in outs] == ["standin", "none"]
    assert all(o["result"]["vlm_sessions"] >= 1 for o in outs)
    _assert_same_as_alone(outs, specs)


def test_a_family_with_no_session_branches_at_its_record():
    specs = _cell(["codrone-paper", "codrone-paper-novlm"], seconds=6.0)
    outs = fly_family(specs)
    assert [o["result"]["vlm_sessions"] for o in outs] == [0, 0]
    assert [o["result"]["vlm"] for o in outs] == ["standin", "none"]
    _assert_same_as_alone(outs, specs)


def test_a_member_that_fails_after_the_branch_is_reported_and_the_others_land(monkeypatch):
    real = paper_flight.spec_vlm

    def failing_map_pilot(spec, world):
        if spec.method == "codrone-mappilot":
            raise RuntimeError("no map today")
        return real(spec, world)

    monkeypatch.setattr(paper_flight, "spec_vlm", failing_map_pilot)
    outs = fly_family(_cell(["codrone", "codrone-mappilot", "codrone-novlm"], seconds=4.0))
    assert [("result" in o) for o in outs] == [True, False, True]
    assert "no map today" in outs[1]["error"]


def test_a_family_that_fails_before_its_branch_reports_every_member():
    specs = [dict(d, world="no-such-world") for d in _cell(["codrone", "codrone-novlm"])]
    outs = fly_family(specs)
    assert [o["spec"]["method"] for o in outs] == ["codrone", "codrone-novlm"]
    assert "no-such-world" in outs[0]["error"]
    assert "its family failed first" in outs[1]["error"]


def test_only_a_scheduled_flight_takes_a_branch_point():
    spec = next(s for s in _grid_specs() if s.method == "navnet")
    with pytest.raises(ValueError, match="branch point"):
        fly_spec(replace(spec, time_limit_s=1.0).to_dict(), branch=lambda flight: None)


# A child of a family inherits its parent's onnxruntime sessions, whose pool threads it
# does not have: destroying one there waits forever (a grid run hung on it). The script
# builds sessions as finished flights leave them (garbage in cycles) and one still held,
# forks, and in the child drops the held one and collects: the child must exit.
_FORK_AFTER_SESSIONS = """
import gc, os, time
import numpy as np
from edge.depth.registry import make_backend
from codrone.paper_eval import family

gc.disable()  # the cycles stay garbage until the child collects them

class Flight:
    pass

for _ in range(3):
    f = Flight()
    f.depth = make_backend("standin:edge/weights/standin_depth_broad2.onnx")
    f.depth.estimate([np.zeros((120, 160, 3), np.uint8)], None)
    f.itself = f
    del f
held = make_backend("standin:edge/weights/standin_depth_broad2.onnx")
held.estimate([np.zeros((120, 160, 3), np.uint8)], None)
time.sleep(0.5)  # past onnxruntime's spinning: its pool threads wait on their condvars
pid = os.fork()
if pid == 0:
    family._keep_inherited()
    del held
    gc.collect()
    os._exit(0)
for _ in range(300):  # 30 s, then kill it: a failing test leaves no hung process behind
    if os.waitpid(pid, os.WNOHANG)[0]:
        print("child exited")
        break
    time.sleep(0.1)
else:
    os.kill(pid, 9)
    print("child hung")
"""


def test_a_child_never_destroys_the_onnxruntime_sessions_it_inherited():
    import subprocess
    import sys

    from codrone.paper_eval.store import ROOT

    run = subprocess.run([sys.executable, "-c", _FORK_AFTER_SESSIONS], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "child exited" in run.stdout


def test_a_member_process_that_never_answers_is_killed_and_reported():
    import os
    import time

    from codrone.paper_eval.family import Brancher

    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # a member that hangs, its pipe open
        os.close(read_fd)
        time.sleep(60)
        os._exit(0)
    os.close(write_fd)
    out = Brancher._receive(pid, read_fd, {"method": "codrone"}, timeout_s=0.2)
    assert out["spec"] == {"method": "codrone"}
    assert "killed" in out["error"] and "0.2 s" in out["error"]
    with pytest.raises(ChildProcessError):  # reaped: no child left behind
        os.waitpid(pid, os.WNOHANG)

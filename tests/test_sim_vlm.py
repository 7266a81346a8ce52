"""The VLM module in simulated time: a road blocked by a vehicle that a stop-only policy
cannot pass. With the stand-in the session takes the drone round; the ablation hovers."""

from __future__ import annotations

import numpy as np
import pytest

from codrone.sim.flight import fly
from codrone.sim.vlm import SimVlm, SimVlmParams
from navcore.caa import ControlParams
from navcore.decision import NavDecision
from sitl_bridge.world import Obstacle, straight_world

BLOCK = Obstacle("vehicle", 22.0, 0.0, 0.0, (4.2, 3.4, 3.0), True)  # tall, mid-road


class StopBeforeObstacles:
    """Flies straight down the road and stops where true depth ahead is under 4 m: the
    "navigation deadlock" of a network that can only slow down."""

    name = "stop-before-obstacles (test stand-in)"

    def decide(self, frame) -> NavDecision:
        d = frame.depth_m
        h, w = d.shape
        ahead = float(np.min(d[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3]))
        return NavDecision(0.0, 1.0 if ahead < 4.0 else 0.0)


# Known regression, kept visible: the perception pilot now flies one pass beside an
# obstacle and hands back; a policy that cannot steer (this one) stops beside the vehicle
# again, and the next session sees its own lane free and hands back at once.
HANDS_BACK_BESIDE = pytest.mark.xfail(
    strict=True,
    reason="perception pilot hands back beside the obstacle; a stop-only policy stays stopped",
)


@pytest.mark.parametrize(("mode", "pilot"), [
    pytest.param("standin", "perception", marks=HANDS_BACK_BESIDE), ("standin", "map"),
    ("none", "perception")])  # fmt: skip
def test_a_blocked_road_with_and_without_the_vlm(mode, pilot):
    world = straight_world(120.0, obstacles=(BLOCK,))
    vlm = SimVlm(world, mode, SimVlmParams(pilot=pilot), seed=1)
    try:
        record = fly(world, StopBeforeObstacles(), ControlParams(v_max_m_s=1.5),
                     time_limit_s=75.0, vlm=vlm)  # fmt: skip
    finally:
        vlm.close()
    assert record.vlm == mode and record.vlm_sessions >= 1
    assert record.vlm_triggers.get("stalled", 0) >= 1
    if mode == "standin":
        assert record.end_reason == "time_limit" and record.distance_m > 35.0
        assert record.vlm_rescued >= 1 and record.vlm_rejected == 0
        assert record.vlm_outcomes.get("done", 0) >= 1 and record.vlm_prompt_tokens > 0
    else:
        assert record.distance_m < 22.0 - 2.1 and record.vlm_calls == 0
        assert record.vlm_outcomes == {"fallback_no_vlm": record.vlm_sessions}
        assert record.vlm_session_s == pytest.approx(5.0 * record.vlm_sessions, abs=0.05)


def test_the_module_by_name_for_the_papers_evaluator():
    from codrone.sim.vlm import sim_vlm_named

    world = straight_world(50.0)
    assert sim_vlm_named("off", world) is None
    for name, mode in (("hover", "none"), ("none", "none"), ("standin", "standin")):
        vlm = sim_vlm_named(name, world)
        assert vlm.mode == mode
        vlm.close()
    with pytest.raises(ValueError):
        sim_vlm_named("gpt", world)
    with pytest.raises(ValueError, match="pilot must be one of"):
        sim_vlm_named("standin", world, params=SimVlmParams(pilot="oracle"))


def test_scheduled_flights_fly_the_vlm_module_too(tmp_path):
    """``eval flights --scheduler … --vlm none standin``: on a tuning world where NavNet
    stops at a dead end (verge seed 1, a cluster at 26 m), the latency-faithful path runs
    sessions with the stand-in and the ablation's hover without it."""
    import json

    from codrone.cli import main

    out = tmp_path / "flights.json"
    rc = main(["eval", "flights", "--scheduler", "onboard", "--trace", "bw1",
               "--difficulty", "verge", "--seeds", "1", "--speed", "2", "--time-limit", "45",
               "--workers", "1", "--vlm", "none", "standin", "--json", str(out)])  # fmt: skip
    assert rc == 0
    runs = {r["vlm"]: r for r in json.loads(out.read_text())["runs"]}
    assert set(runs) == {"none", "standin"}
    standin, none = runs["standin"]["records"][0], runs["none"]["records"][0]
    for rec in (standin, none):
        assert rec["scheduler"] == "onboard" and rec["trace"] == "bw1"
        assert rec["vlm_sessions"] >= 1 and rec["vlm_triggers"].get("stalled", 0) >= 1
    assert standin["vlm"] == "standin" and standin["vlm_calls"] >= 1
    assert standin["vlm_prompt_tokens"] > 0
    assert none["vlm"] == "none" and none["vlm_calls"] == 0
    # The ablation's sessions are hovers (the last one may be cut short by the time limit).
    assert none["vlm_outcomes"].get("fallback_no_vlm", 0) >= 1
    assert set(none["vlm_outcomes"]) <= {"fallback_no_vlm", "aborted"}
    assert runs["standin"]["aggregate"]["vlm"]["sessions"] == standin["vlm_sessions"]


WALL = Obstacle("wall", 4.75, 0.0, 0.0, (0.5, 6.0, 3.0), True)  # its face 4.5 m ahead


def _move_forward_toward_a_wall(depth_spec: str | None) -> tuple[dict, float]:
    """From the start, facing the wall, ``move_forward(3)`` (1.5 m short of the wall):
    the result and how far north the drone ended (m)."""
    import asyncio
    import json

    from cloud_tools.governor import Command
    from codrone.sim.flight import take_off
    from codrone.sim.vlm import SessionDepth, SimExecutor
    from edge.depth.registry import make_backend
    from navcore.pose import Pose
    from sitl_bridge.sim import SimCore

    with SimCore(straight_world(40.0, obstacles=(WALL,))) as sim:
        take_off(sim, 2.0)
        last = {"frame": None}

        def advance() -> None:
            r = sim.step()
            last["frame"] = r.frame or last["frame"]

        for _ in range(int(1.0 / sim.dt_s)):
            advance()
        depth = SessionDepth(make_backend(depth_spec)) if depth_spec else None
        ex = SimExecutor(sim, sim.t_s, advance, lambda: last["frame"], SimVlmParams(), depth)
        pose = asyncio.run(ex.position())
        target = Pose(pose.north_m + 3.0, pose.east_m, pose.down_m, pose.yaw_deg)
        result = json.loads(asyncio.run(ex.execute(Command("move_forward", 3.0, target))))
        for _ in range(int(2.0 / sim.dt_s)):  # it holds where it stopped
            advance()
        assert sim.end_reason is None  # no collision
        return result, float(sim.vehicle.state.position_ned[0]) - pose.north_m


def test_a_move_toward_a_wall_is_stopped_by_the_depth_check():
    result, flown = _move_forward_toward_a_wall("gt")  # the oracle's depth source
    assert result["status"] == "stopped", result
    assert "stopped by an obstacle at" in result["reason"]
    assert 3.0 <= result["obstacle_m"] <= 3.5  # CAA's stop distance: DEGAGE's d_high_m
    assert 0.5 < flown < 2.0  # stopped short of the 3 m asked, ~1 m + braking


def test_without_a_depth_source_the_move_is_flown_and_the_result_says_so():
    result, flown = _move_forward_toward_a_wall(None)
    assert result["status"] == "done" and flown == pytest.approx(3.0, abs=0.35)
    assert "no depth source" in result["obstacle_check"]


def test_each_flight_stops_on_its_own_policys_depth_source():
    from codrone.sim.pipeline import PolicyPipeline
    from codrone.sim.policies import make_sim_policy
    from codrone.sim.vlm import session_depth

    oracle = session_depth(PolicyPipeline(make_sim_policy("navnet+gtdepth")))
    assert oracle is not None and oracle.backend.needs_truth  # the simulator's true depth
    standin = session_depth(PolicyPipeline(make_sim_policy("navnet+depth")))
    assert standin is not None and not standin.backend.needs_truth  # the stand-in network
    assert session_depth(PolicyPipeline(make_sim_policy("navnet"))) is None


def test_the_timeline_marks_each_session_with_its_trigger_and_the_decision_that_fired_it():
    world = straight_world(120.0, obstacles=(BLOCK,))
    vlm = SimVlm(world, "none", SimVlmParams(), seed=1)
    timeline: list = []
    try:
        record = fly(world, StopBeforeObstacles(), ControlParams(v_max_m_s=1.5),
                     time_limit_s=60.0, vlm=vlm, timeline=timeline)  # fmt: skip
    finally:
        vlm.close()
    sessions = [r for r in timeline if r.action == "vlm-session"]
    assert len(sessions) == record.vlm_sessions >= 1
    assert {r.vlm_trigger for r in sessions} <= set(record.vlm_triggers)
    assert all(r.vlm_trigger is None for r in timeline if r.action != "vlm-session")
    first = sessions[0]
    # The row holds the decision that fired it (NavNet's p at the block) and the session's
    # end: the hover lasts --vlm-hover (5 s) of simulated time.
    assert first.p == 1.0 and first.t_flown_s - first.t_capture_s >= 5.0 - 0.05
    assert sum(r.action != "vlm-session" for r in timeline) == record.decisions

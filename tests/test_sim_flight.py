"""The simulated-time evaluator: same control law, end reasons, latency, CLI records."""

import pytest

from codrone.sim.flight import aggregate, fly
from navcore import caa
from navcore.decision import NavDecision
from sitl_bridge.world import straight_world, wall_world


class Constant:
    def __init__(self, s=0.0, p=0.0):
        self.name, self.s, self.p = "constant", s, p
        self.frames = []

    def decide(self, frame):
        self.frames.append(frame.t_capture_s)
        return NavDecision(self.s, self.p)


def test_flying_straight_into_a_wall_ends_in_collision():
    rec = fly(wall_world(15.0), Constant(), caa.ControlParams(v_max_m_s=2.0), time_limit_s=60.0)
    assert rec.end_reason == "collision"
    assert 13.0 < rec.distance_m < 15.5
    assert rec.decision_latency_ms == 0.0


def test_an_open_road_flies_to_the_time_limit_at_the_commanded_speed():
    rec = fly(straight_world(), Constant(), caa.ControlParams(v_max_m_s=2.0), time_limit_s=10.0)
    assert rec.end_reason == "time_limit"
    assert rec.duration_s == pytest.approx(10.0, abs=0.02)
    assert 17.0 < rec.distance_m < 20.0  # 2 m/s less the spin-up
    assert rec.decisions == pytest.approx(100, abs=1)  # 10 Hz


def test_decisions_use_the_frame_captured_at_decision_time():
    policy = Constant()
    fly(straight_world(), policy, caa.ControlParams(), time_limit_s=2.0)
    gaps = [b - a for a, b in zip(policy.frames, policy.frames[1:], strict=False)]
    assert all(g == pytest.approx(0.1, abs=1e-6) for g in gaps)


def test_a_drone_that_never_moves_is_stopped():
    rec = fly(straight_world(), Constant(p=1.0), caa.ControlParams(), time_limit_s=60.0,
              stop_window_s=5.0)  # fmt: skip
    assert rec.end_reason == "stopped"
    assert rec.duration_s == pytest.approx(5.0, abs=0.1)


def test_decision_latency_delays_the_command():
    params = caa.ControlParams(v_max_m_s=2.0)
    now = fly(straight_world(), Constant(), params, time_limit_s=3.0)
    late = fly(straight_world(), Constant(), params, time_limit_s=3.0, decision_latency_s=0.5)
    assert late.decision_latency_ms == 500.0
    assert late.distance_m < now.distance_m - 0.7  # ≈ 0.5 s at up to 2 m/s lost


def test_the_evaluator_runs_the_companions_control_law(monkeypatch):
    calls = []
    real = caa.low_pass

    def spy(prev, s, p, params):
        calls.append((s, p))
        return real(prev, s, p, params)

    monkeypatch.setattr(caa, "low_pass", spy)
    rec = fly(straight_world(), Constant(s=0.2), caa.ControlParams(), time_limit_s=1.0)
    assert len(calls) == rec.decisions and calls[0] == (0.2, 0.0)


def test_aggregate_counts_end_reasons():
    a = fly(wall_world(15.0), Constant(), caa.ControlParams(), time_limit_s=30.0)
    b = fly(straight_world(), Constant(), caa.ControlParams(), time_limit_s=3.0)
    agg = aggregate([a, b])
    assert agg["end_reasons"] == {"collision": 1, "time_limit": 1}
    assert agg["distance_m"]["min"] == min(a.distance_m, b.distance_m)


def test_eval_flights_writes_records_and_aggregates(tmp_path):
    from codrone.cli import main

    out = tmp_path / "flights.json"
    args = ["eval", "flights", "--policy", "expert", "simple", "--seeds", "1000", "--speed", "1",
            "--time-limit", "5", "--workers", "1", "--json", str(out)]  # fmt: skip
    rc = main(args)
    assert rc == 0
    import json

    result = json.loads(out.read_text())
    assert [r["policy"] for r in result["runs"]] == ["expert", "simple"]
    rec = result["runs"][0]["records"][0]
    assert {"seed", "distance_m", "end_reason", "duration_s", "decision_latency_ms"} <= set(rec)
    assert result["runs"][0]["aggregate"]["flights"] == 1


def test_decisions_say_what_is_near_and_how_clear_the_commanded_direction_is():
    timeline = []
    rec = fly(wall_world(15.0), Constant(), caa.ControlParams(v_max_m_s=2.0), time_limit_s=60.0,
              timeline=timeline)  # fmt: skip
    assert rec.end_reason == "collision"
    # The wall (a seen kind) is within 10 m for the last ~5 s before contact, nothing before.
    first = next(i for i, d in enumerate(timeline) if d.near != "none")
    assert 20 < first < len(timeline) - 40
    assert {d.near for d in timeline[:first]} == {"none"}
    assert {d.near for d in timeline[first:]} == {"seen"}
    assert rec.depth_by_near == {"none": [0, first], "seen": [0, len(timeline) - first]}
    assert 0.0 < timeline[-1].command_depth_m < 2.0 < timeline[0].command_depth_m
    assert timeline[-1].forward_m_s == pytest.approx(2.0, abs=0.1)  # NavNet blind: full speed

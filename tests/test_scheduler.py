"""The scheduler's seam: action collapse, state features, fixed schedulers, the numpy MLP
loaded strictly, and the companion's scheduler rule."""

import math

import numpy as np
import pytest

from companion.offload import SchedulerRule
from navcore.scheduler import (
    ADADRONE_ACTIONS,
    CODRONE_ACTIONS,
    Action,
    MlpScheduler,
    StateTracker,
    canonical,
    default_scheduler_weights,
    features,
    make_scheduler,
    mlp_flops,
    paper_action,
    save_mlp,
)


def test_twelve_paper_actions_collapse_to_eight_runs():
    runs = {paper_action(loc, o, c) for loc in (0, 1) for o in (0, 1) for c in (0, 1, 2)}
    assert runs == set(CODRONE_ACTIONS) and len(runs) == 8
    assert canonical(Action("onboard", True, 60), onboard_depth=False) == Action("onboard")
    assert Action("edge", True, 80).jpeg_colour() == "rgb"
    assert Action("edge", False, 80).jpeg_colour() == "gray"
    assert Action("edge", False, 80).jpeg_colour("rgb") == "rgb"
    assert len(ADADRONE_ACTIONS) == 4 and not any(a.depth for a in ADADRONE_ACTIONS)


def test_features_are_normalised_and_tracker_keeps_ap_and_harmonic_w():
    x = features(math.pi / 2, 1.0, 0.0, 5.0)
    np.testing.assert_allclose(x[:4], [1.0, 1.0, -1.0, 0.0])  # the paper's four first
    assert features(0.0, 0.5, 0.5, None)[3] == -1.0
    assert np.all(np.abs(features(9.0, 3.0, -2.0, 1e9)) <= 1.0)
    t = StateTracker()
    for p in (0.0, 0.0, 0.0, 0.0, 0.0, 1.0):  # only the last 5 count
        t.update(0.1, p)
    assert t.ap == pytest.approx(0.2)
    t.observe_bandwidth(1.0)
    t.observe_bandwidth(4.0)
    assert t.w_mbit_s == pytest.approx(2 / (1 + 0.25))


def test_fixed_schedulers_follow_the_papers_rules():
    rng = np.random.default_rng(0)
    x = features(0.0, 0.1, 0.1, 2.0)
    offload = [make_scheduler("offload").choose(x, rng) for _ in range(3000)]
    assert all(a.where == "edge" and a.quality == 95 for a in offload)
    assert np.mean([a.depth for a in offload]) == pytest.approx(1 / 3, abs=0.03)
    local = [make_scheduler("local").choose(x, rng) for _ in range(3000)]
    assert all(a.where == "onboard" for a in local)
    assert np.mean([a.depth for a in local]) == pytest.approx(1 / 3, abs=0.03)
    assert make_scheduler("offload-nodepth").choose(x, rng) == Action("edge", False, 95)
    thr = make_scheduler("threshold")
    assert thr.choose(features(0, 0.1, 0.1, 0.5), rng).where == "onboard"  # poor link
    assert thr.choose(features(0, 0.8, 0.6, 4.0), rng) == Action("edge", True, 95)
    assert thr.choose(features(0, 0.1, 0.1, 1.2), rng) == Action("edge", False, 60)


def _layers(rng, sizes):
    return [(rng.normal(size=(a, b)).astype(np.float32), np.zeros(b, np.float32))
            for a, b in zip(sizes, sizes[1:], strict=False)]  # fmt: skip


def test_mlp_loads_strictly_and_costs_about_1e4_flops(tmp_path):
    rng = np.random.default_rng(1)
    good = save_mlp(tmp_path / "ok.npz", _layers(rng, [4, 64, 64, 8]), {"action_set": "codrone"})
    m = MlpScheduler(good)
    assert m.choose(np.zeros(4, np.float32), rng) in CODRONE_ACTIONS
    assert 0.9e4 <= m.flops() <= 1.1e4 and m.flops() == mlp_flops([(4, 64), (64, 64), (64, 8)])
    wrong_n = save_mlp(tmp_path / "n.npz", _layers(rng, [4, 64, 4]), {"action_set": "codrone"})
    with pytest.raises(ValueError, match="4 outputs"):
        MlpScheduler(wrong_n)
    wrong_in = save_mlp(tmp_path / "i.npz", _layers(rng, [5, 8, 4]), {"action_set": "adadrone"})
    with pytest.raises(ValueError, match="layer 0"):
        MlpScheduler(wrong_in)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.npz"):
        MlpScheduler(tmp_path / "junk.npz")


def test_extended_state_reads_novelty_depth_reply_age_and_speed():
    t = StateTracker()
    x = t.features(0.0)  # nothing seen yet: no novelty, no depth reply (oldest, zero risk)
    np.testing.assert_allclose(x[4:], [-1.0, -1.0, 1.0, -1.0])
    t.update(0.0, 0.1, 1.5)
    t.observe_novelty(1.0)
    t.observe_depth(0.75, 10.0)
    np.testing.assert_allclose(t.features(10.5)[4:], [0.0, 0.5, -0.5, 0.0])
    assert t.features(99.0)[6] == 1.0  # an old reply reads as old as never
    t.observe_novelty(float("nan"))
    t.observe_depth(float("inf"), 11.0)  # bad readings change nothing
    np.testing.assert_allclose(t.features(10.5)[4:7], [0.0, 0.5, -0.5])
    assert np.all(np.abs(features(0, 0, 0, 1, novelty=9, depth_risk=3, depth_age_s=-1,
                                  speed_m_s=40)) <= 1.0)  # fmt: skip


@pytest.mark.parametrize("name", ["a2c", "a2c-paper", "adadrone"])
def test_shipped_policies_load(name):
    path = default_scheduler_weights(name)
    if not path.is_file():
        pytest.skip(f"{path.name} not trained yet")
    m = make_scheduler(name)
    assert m.nav_colour == ("rgb" if name == "adadrone" else "gray")
    assert m.inputs == (8 if name == "a2c" else 4)
    assert m.flops() <= 1e4  # Table II: the scheduler stays within 10^4 FLOPs a decision


def test_a2c_paper_reads_four_inputs_and_a2c_eight(tmp_path):
    rng = np.random.default_rng(3)
    paper = save_mlp(tmp_path / "p.npz", _layers(rng, [4, 16, 8]), {"action_set": "codrone"})
    ext = save_mlp(tmp_path / "e.npz", _layers(rng, [8, 16, 8]),
                   {"action_set": "codrone", "state": "extended"})  # fmt: skip
    x = rng.uniform(-1, 1, 8).astype(np.float32)
    y = x.copy()
    y[4:] = -x[4:]
    mp, me = MlpScheduler(paper), MlpScheduler(ext)
    np.testing.assert_array_equal(mp.logits(x), mp.logits(y))  # blind to the extended inputs
    assert not np.allclose(me.logits(x), me.logits(y))
    mislabelled = save_mlp(tmp_path / "m.npz", _layers(rng, [8, 16, 8]), {"action_set": "codrone"})
    with pytest.raises(ValueError, match="layer 0"):
        MlpScheduler(mislabelled)  # 8 inputs but the paper's state


def test_an_ablated_actor_cannot_read_the_inputs_it_was_trained_without(tmp_path):
    rng = np.random.default_rng(4)
    layers = _layers(rng, [8, 16, 8])
    meta = {"action_set": "codrone", "state": "extended"}
    ablated = save_mlp(tmp_path / "a.npz", layers, {**meta, "held": ["depth"]})
    full = save_mlp(tmp_path / "f.npz", layers, meta)
    x = rng.uniform(-1, 1, 8).astype(np.float32)
    y = x.copy()
    y[5:7] = -x[5:7]  # depth risk and age
    ma, mf = MlpScheduler(ablated), MlpScheduler(full)
    assert ma.held == (5, 6)
    np.testing.assert_array_equal(ma.logits(x), ma.logits(y))
    assert not np.allclose(mf.logits(x), mf.logits(y))
    z = x.copy()
    z[7] = -x[7]  # what it was not trained without still counts
    assert not np.allclose(ma.logits(x), ma.logits(z))
    x_before = x.copy()
    ma.logits(x)
    np.testing.assert_array_equal(x, x_before)  # the caller's state is not written to
    for bad in (["novelty", 3], "depth", ["wind"]):
        f = save_mlp(tmp_path / "bad.npz", layers, {**meta, "held": bad})
        with pytest.raises(ValueError, match="held|cannot hold"):
            MlpScheduler(f)
    paper = save_mlp(tmp_path / "p.npz", _layers(rng, [4, 16, 8]),
                     {"action_set": "codrone", "held": ["novelty"]})  # fmt: skip
    with pytest.raises(ValueError, match="cannot hold 'novelty'"):
        MlpScheduler(paper)  # the paper's state has no novelty input to hold


def test_companion_rule_tracks_state_and_never_asks_onboard_depth():
    class Always:
        name, nav_colour = "always-onboard-depth", "gray"

        def choose(self, x, rng):
            self.x = x
            return Action("onboard", True)

    sched = Always()
    rule = SchedulerRule(sched)
    assert rule.choose(0.0, 0.4, 2.5) == Action("onboard")  # no depth model on the drone
    rule.choose(0.0, 0.8, 2.5)
    assert sched.x[2] == pytest.approx(2 * 0.6 - 1)  # ap over the two p values


def test_the_companion_rule_feeds_the_extended_state_as_the_simulated_flight_does():
    from companion.offload import FlownDecision

    class Reads8:
        name, nav_colour, inputs = "reads-8", "gray", 8

        def choose(self, x, rng):
            self.x = x
            return Action("edge", True, 80)

    sched = Reads8()
    rule = SchedulerRule(sched)
    assert rule.extended
    rule.choose(0.0, 0.2, 5.0, t_s=10.0)
    assert sched.x[4:].tolist() == pytest.approx([-1.0, -1.0, 1.0, -1.0])  # nothing seen yet
    rule.observe(FlownDecision(speed_m_s=1.5, t_s=10.0, window_risk=0.75, novelty=1.5))
    rule.choose(0.0, 0.2, 5.0, t_s=10.5)
    # novelty 1.5 → 0.5; risk 0.75 → 0.5; age 0.5 s → -0.5; 1.5 m/s → 0
    assert sched.x[4:].tolist() == pytest.approx([0.5, 0.5, -0.5, 0.0])
    tracker = StateTracker()  # the simulated-time flight's route to the same state
    tracker.update(0.0, 0.2, 1.5)
    tracker.observe_novelty(1.5)
    tracker.observe_depth(0.75, 10.0)
    assert tracker.features(10.5)[4:].tolist() == pytest.approx(sched.x[4:].tolist())

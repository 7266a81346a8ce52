"""CI: A2C trains a few hundred steps on two environment processes, exports its actor,
and the numpy scheduler loads it and agrees with SB3's deterministic policy."""

import json

import numpy as np
import pytest

from codrone.training.train_scheduler import train_scheduler
from navcore.scheduler import CODRONE_ACTIONS, MlpScheduler

pytestmark = pytest.mark.timeout(600)


def test_a2c_trains_and_its_actor_loads_without_the_training_stack(tmp_path):
    out = tmp_path / "sched.npz"
    s = train_scheduler(steps=200, envs=2, seed=1, reward="qon+safety", episode_s=4.0,
                        out=out, progress=False)  # fmt: skip
    assert s["episodes"] >= 2 and out.is_file() and out.with_suffix(".png").is_file()
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["command"].startswith("codrone train scheduler") and meta["steps"] == 200
    assert meta["export_agreement"] == 1.0  # numpy actor == SB3's deterministic policy
    m = MlpScheduler(out)
    assert 0.9e4 <= m.flops() <= 1.1e4
    rng = np.random.default_rng(0)
    xs = rng.uniform(-1, 1, (20, 4)).astype(np.float32)
    assert all(m.choose(x, rng) in CODRONE_ACTIONS for x in xs)


def test_the_extended_actor_trains_on_mixes_and_speeds_within_1e4_flops(tmp_path):
    out = tmp_path / "ext.npz"
    s = train_scheduler(steps=100, envs=1, seed=2, episode_s=3.0, out=out, progress=False,
                        vec="dummy", state="extended", difficulties=("mixed", "medium"),
                        speeds=(1.0, 3.0), nav_runtime="onnx", reward="safe-rate",
                        caa="steer", traces=("bw1", "hsdpa-train"),
                        held=("novelty",), collision_penalty=120.0)  # fmt: skip
    assert s["name"] == "a2c" and s["export_agreement"] == 1.0
    assert s["held"] == ["novelty"] and s["collision_penalty"] == 120.0
    assert s["command"].endswith("--hold novelty --collision-penalty 120")
    assert "--difficulty mixed medium --speed 1 3 --nav-runtime onnx --caa steer" in s["command"]
    assert "--reward safe-rate" in s["command"] and "--trace bw1 hsdpa-train" in s["command"]
    assert s["traces"] == ["bw1", "hsdpa-train"]
    assert s["nav_runtime"] == "onnx" and s["caa"] == "steer"
    m = MlpScheduler(out)
    assert m.inputs == 8 and m.flops() <= 1e4 and m.held == (4,)


def test_return_per_decision_compares_the_first_and_last_fifth_of_the_episodes():
    from codrone.training.train_scheduler import return_per_decision

    curve = [{"return": r * 10.0, "length": 10} for r in (0.1, 0.2, 0.5, 0.5, 0.5, 0.8, 0.9)]
    first, last = return_per_decision(curve)  # a fifth of 7 episodes: 1
    assert first == pytest.approx(0.1) and last == pytest.approx(0.9)
    assert all(np.isnan(return_per_decision(curve[:4])))


def test_the_command_line_offers_exactly_the_environments_rewards():
    from codrone.scheduler.env import REWARDS
    from codrone.training import train_scheduler

    assert train_scheduler.REWARDS == REWARDS

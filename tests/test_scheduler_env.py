"""The scheduler's gymnasium environment: passes gymnasium's checker, is seeded, and
rewards QoN per decision."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from codrone.scheduler.env import SchedulerEnv


@pytest.fixture(scope="module")
def env():
    e = SchedulerEnv(episode_s=3.0, seeds=[100, 101])
    yield e
    e.close()


def test_passes_gymnasiums_env_checker(env):
    check_env(env, skip_render_check=True)


def test_reset_is_seeded_and_steps_are_decisions(env):
    obs_a, info_a = env.reset(seed=5)
    obs_b, info_b = env.reset(seed=5)
    np.testing.assert_array_equal(obs_a, obs_b)
    assert info_a == info_b
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, term, trunc, info = env.step(0)  # onboard: about 10 Hz
        assert env.observation_space.contains(obs) and reward in (0.0, 1.0)
        total, steps, done = total + reward, steps + 1, term or trunc
    assert trunc and info["end_reason"] == "time_limit"
    assert 25 <= steps <= 31 and total > 0.8 * steps  # 3 s at 10 Hz, open road ahead


def test_adadrone_family_has_four_actions():
    e = SchedulerEnv(family="adadrone", episode_s=1.0, seeds=[100], reward="qon+safety")
    try:
        assert e.action_space.n == 4
        e.reset(seed=0)
        _, reward, *_ = e.step(3)  # edge RGB q60
        assert np.isfinite(reward)
    finally:
        e.close()


@pytest.mark.parametrize("runtime", ["torch", "onnx"])
def test_extended_state_sees_novelty_speed_and_the_depth_reply(runtime):
    e = SchedulerEnv(episode_s=2.0, seeds=[100], state="extended", nav_runtime=runtime)
    try:
        check_env(e, skip_render_check=True)
        obs, _ = e.reset(seed=1)
        assert obs.shape == (8,) and obs[4] == -1.0 and obs[6] == 1.0  # nothing seen yet
        for _ in range(3):
            obs, *_ = e.step(1)  # onboard + depth (the Jetson profile has a depth entry)
        assert obs[4] > -1.0  # NavNet scored its frames
        assert obs[7] > -1.0  # a speed command was given
        assert obs[6] < 1.0  # a depth reply, recent
    finally:
        e.close()


def test_safe_rate_pays_the_commanded_speed_where_the_commanded_way_is_clear():
    e = SchedulerEnv(episode_s=3.0, seeds=[100], reward="safe-rate", caa="steer")
    try:
        e.reset(seed=5)
        assert e.flight is not None and e.flight.caa_mode == "steer"
        rewards, done = [], False
        while not done:
            _, reward, term, trunc, _ = e.step(0)  # onboard, every frame
            rewards.append(reward)
            done = term or trunc
        assert all(0.0 <= r <= 1.0 for r in rewards)
        # From rest the command ramps up: the first decision earns a fraction of the last.
        assert rewards[0] < 0.5 < rewards[-1]
    finally:
        e.close()


def test_progress_rate_pays_speed_along_the_road_and_sums_to_the_distance_flown():
    e = SchedulerEnv(episode_s=3.0, seeds=[100], reward="progress-rate", caa="steer")
    try:
        e.reset(seed=5)
        assert e.flight is not None
        total, t_prev, done = 0.0, 0.0, False
        rewards = []
        while not done:
            _, reward, term, trunc, info = e.step(1)  # onboard + depth: slow decisions
            rewards.append(reward)
            # reward × step time × V_max is the road gained in the step
            total += reward * (e.flight.t - t_prev) * e.control.v_max_m_s
            t_prev = e.flight.t
            done = term or trunc
        assert info["end_reason"] == "time_limit"
        assert total == pytest.approx(info["distance_m"], rel=1e-6)
        assert rewards[0] < 0.5 < rewards[-1] <= 1.05  # from rest to about V_max
    finally:
        e.close()


def test_an_unknown_caa_is_refused():
    with pytest.raises(ValueError):
        SchedulerEnv(episode_s=1.0, seeds=[100], caa="swerve")

"""The novelty score: Mahalanobis distance on NavNet's penultimate features, loaded
strictly; the shipped statistics load, and NavNet gives the features it scores."""

import numpy as np
import pytest

from codrone.training.novelty_stats import roc_auc
from navcore.novelty import NoveltyModel, default_stats, fit_stats, save_stats


def test_fitted_score_is_one_at_the_99th_percentile_and_rises_off_distribution(tmp_path):
    rng = np.random.default_rng(0)
    train = rng.normal(size=(2000, 128)) * np.linspace(0.1, 2.0, 128)
    mean, whiten, d_ref = fit_stats(train)
    path = save_stats(tmp_path / "s.npz", mean, whiten, d_ref, {"colour": "gray"})
    m = NoveltyModel(path)
    scores = m.scores(train)
    assert np.mean(scores <= 1.0) == pytest.approx(0.99, abs=0.005)
    assert m.score(train[0]) == pytest.approx(scores[0], rel=1e-5)
    far = train[:200] + 3.0
    assert roc_auc(m.scores(far), scores[:200]) > 0.95
    assert m.flops() == 2 * 128 * 128 + 3 * 128


def test_stats_load_strictly(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"nope")
    with pytest.raises(ValueError, match="junk.npz"):
        NoveltyModel(tmp_path / "junk.npz")
    bad = save_stats(tmp_path / "b.npz", np.zeros(64), np.eye(64), 1.0, {})
    with pytest.raises(ValueError, match="shapes"):
        NoveltyModel(bad)
    neg = save_stats(tmp_path / "n.npz", np.zeros(128), np.eye(128), -1.0, {})
    with pytest.raises(ValueError, match="d_ref"):
        NoveltyModel(neg)


def test_roc_auc_is_the_rank_statistic():
    assert roc_auc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0
    assert roc_auc(np.array([0.0]), np.array([1.0])) == 0.0
    assert roc_auc(np.array([1.0, 1.0]), np.array([1.0])) == 0.5  # ties count half


def test_shipped_stats_score_navnet_features():
    from navcore.navnet import NavNetPolicy

    m = NoveltyModel(default_stats("gray"))
    frame = np.full((200, 200, 3), 127, np.uint8)
    policy = NavNetPolicy("gray")
    s, p, f = policy.predict_features(frame)
    assert (s, p) == pytest.approx(policy.predict(frame), abs=1e-6)
    assert f.shape == (128,) and np.isfinite(m.score(f)) and m.score(f) > 0

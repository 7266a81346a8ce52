"""The novelty score's variants on synthetic feature maps: each is 1.0 at its training
frames' 99th percentile, and the per-position score sees what the 7×7 average hides."""

import numpy as np
import pytest

from codrone.training.novelty_stats import roc_auc
from navcore.novelty import VARIANTS, NoveltyModel, fit_stats, save_stats, score_flops


def _world(rng, n, pattern):
    """Maps whose every position has its own typical vector (``pattern``, (128, 7, 7)) plus
    noise, as a camera's fixed view gives sky on top and road below."""
    return (pattern + rng.normal(scale=0.3, size=(n, 128, 7, 7))).astype(np.float32)


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(7)
    pattern = rng.normal(size=(128, 7, 7))
    return pattern, _world(rng, 400, pattern)


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_scores_one_at_the_99th_percentile(tmp_path, world, variant):
    _, train = world
    m = NoveltyModel(save_stats(tmp_path / "s.npz", fit_stats(train, variant), {}))
    scores = m.scores(train)
    assert np.mean(scores <= 1.0 + 1e-6) == pytest.approx(0.99, abs=0.006)
    assert m.score(train[3]) == pytest.approx(scores[3], rel=1e-5)
    assert m.flops() == score_flops(m.stats) > 0


def mean_and_position(tmp_path, train) -> dict[str, NoveltyModel]:
    return {v: NoveltyModel(save_stats(tmp_path / f"{v}.npz", fit_stats(train, v), {}))
            for v in ("mean", "position")}  # fmt: skip


def test_an_obstacle_in_an_unseen_place_scores_under_position_not_mean(tmp_path, world):
    pattern, train = world
    rng = np.random.default_rng(8)  # each test its own draws
    models = mean_and_position(tmp_path, train)
    normal = _world(rng, 300, pattern)
    moved = _world(rng, 300, pattern)
    for x in moved:  # one patch shows what another position shows: the average is unchanged
        a, b = rng.choice(49, size=2, replace=False)
        ra, ca, rb, cb = a // 7, a % 7, b // 7, b % 7
        x[:, ra, ca], x[:, rb, cb] = x[:, rb, cb].copy(), x[:, ra, ca].copy()
    auc = {v: roc_auc(m.scores(moved), m.scores(normal)) for v, m in models.items()}
    assert auc["mean"] < 0.6 < 0.95 < auc["position"]


def test_one_off_distribution_position_counts_more_under_position(tmp_path, world):
    pattern, train = world
    rng = np.random.default_rng(8)  # each test its own draws
    models = mean_and_position(tmp_path, train)
    normal = _world(rng, 300, pattern)
    planted = normal.copy()
    direction = rng.normal(size=128)
    for x in planted:  # a vector no training frame had, at one position
        q = rng.integers(49)
        x[:, q // 7, q % 7] += 1.5 * direction / np.linalg.norm(direction) * np.sqrt(128) * 0.3
    auc = {v: roc_auc(m.scores(planted), m.scores(normal)) for v, m in models.items()}
    assert auc["position"] > auc["mean"] + 0.1


def test_fit_refuses_what_it_cannot_use(world):
    _, train = world
    with pytest.raises(ValueError, match="variant"):
        fit_stats(train, "pca")
    with pytest.raises(ValueError, match="at least"):
        fit_stats(train[:100], "mean")
    with pytest.raises(ValueError, match="feature maps"):
        fit_stats(train.reshape(400, -1), "mean")
    with pytest.raises(ValueError, match="k must"):
        fit_stats(train, "knn", k=400)


def test_flops_of_the_first_score_are_unchanged():
    stats = fit_stats(np.random.default_rng(0).random((300, 128, 7, 7), dtype=np.float32), "mean")
    assert score_flops(stats) == 128 * 49 + 2 * 128 * 128 + 3 * 128  # 39 424, as before

"""The novelty score's files: loaded strictly (both formats), the shipped statistics load,
and NavNet gives the feature map they score without changing its outputs."""

import json

import numpy as np
import pytest

from codrone.training.novelty_stats import _cached, roc_auc
from navcore.novelty import (
    DEFAULT_VARIANT,
    FORMAT_V1,
    NoveltyModel,
    NoveltyStats,
    default_stats,
    fit_stats,
    save_stats,
)


def _maps(rng, n):
    return rng.random((n, 128, 7, 7), dtype=np.float32)


@pytest.fixture(scope="module")
def fitted():
    maps = _maps(np.random.default_rng(0), 300)
    return {v: fit_stats(maps, v) for v in ("mean", "position", "knn")}


def _rewrite(path, out, drop=(), **changes):
    """Copy a stats file with arrays dropped or replaced and meta keys changed."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    for k in drop:
        arrays.pop(k)
    for k, v in changes.items():
        (arrays if k in arrays else meta)[k] = v
    np.savez(out, meta=np.array(json.dumps(meta)), **arrays)
    return out


def test_junk_and_unknown_formats_are_refused_naming_the_file(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"nope")
    with pytest.raises(ValueError, match="junk.npz"):
        NoveltyModel(tmp_path / "junk.npz")
    np.savez(tmp_path / "nometa.npz", mean=np.zeros(128))
    with pytest.raises(ValueError, match="nometa.npz"):
        NoveltyModel(tmp_path / "nometa.npz")
    stats = NoveltyStats("mean", {"mean": np.zeros(128), "whiten": np.eye(128)}, 1.0)
    good = save_stats(tmp_path / "good.npz", stats, {})
    for name, change in [("fmt", {"format": "codrone-novelty/9"}), ("var", {"variant": "pca"})]:
        with pytest.raises(ValueError, match="expected format"):
            NoveltyModel(_rewrite(good, tmp_path / f"{name}.npz", **change))


def test_each_variant_checks_its_arrays(tmp_path, fitted):
    paths = {v: save_stats(tmp_path / f"{v}.npz", s, {}) for v, s in fitted.items()}
    cases = [
        ("mean", {"whiten": np.eye(64, dtype=np.float32)}, (), "shape"),
        ("mean", {}, ("whiten",), "holds mean, whiten and meta"),
        ("position", {"mean": np.zeros((128,), np.float32)}, (), "shape"),
        ("position", {"d_pos": np.zeros(49, np.float32)}, (), "d_pos must be > 0"),
        ("position", {"whiten": np.full((128, 128), np.nan, np.float32)}, (), "non-finite"),
        ("position", {"d_ref": -1.0}, (), "d_ref"),
        ("knn", {"k": 0}, (), "k must be"),
        ("knn", {"k": 2.5}, (), "k must be"),
    ]
    for i, (variant, changes, drop, match) in enumerate(cases):
        bad = _rewrite(paths[variant], tmp_path / f"bad{i}.npz", drop, **changes)
        with pytest.raises(ValueError, match=match):
            NoveltyModel(bad)
    for v, p in paths.items():
        assert NoveltyModel(p).variant == v


def test_the_first_format_loads_as_the_mean_variant(tmp_path, fitted):
    s = fitted["mean"]
    old = tmp_path / "v1.npz"  # the first file's layout: mean, whiten, meta (format /1)
    meta = {"format": FORMAT_V1, "d_ref": s.d_ref}
    np.savez(old, mean=s.arrays["mean"], whiten=s.arrays["whiten"], meta=np.array(json.dumps(meta)))
    m = NoveltyModel(old)
    maps = _maps(np.random.default_rng(1), 5)
    assert m.variant == "mean"
    new = NoveltyModel(save_stats(tmp_path / "v2.npz", s, {}))
    assert np.array_equal(m.scores(maps), new.scores(maps))


def test_a_cache_of_other_frames_is_refused(tmp_path):
    cache = tmp_path / "c.npz"
    made = _cached(cache, {"seeds": [1]}, lambda: {"maps": np.ones(3)})
    again = _cached(cache, {"seeds": [1]}, lambda: pytest.fail("rendered again"))
    assert np.array_equal(made["maps"], again["maps"])
    with pytest.raises(ValueError, match="another run"):
        _cached(cache, {"seeds": [2]}, lambda: {"maps": np.ones(3)})


def test_roc_auc_is_the_rank_statistic():
    assert roc_auc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0
    assert roc_auc(np.array([0.0]), np.array([1.0])) == 0.0
    assert roc_auc(np.array([1.0, 1.0]), np.array([1.0])) == 0.5  # ties count half


def test_shipped_stats_score_navnet_maps_and_navnet_outputs_are_unchanged():
    import torch

    from navcore.navnet import NavNetPolicy, to_input

    policy = NavNetPolicy("gray")
    frame = np.full((200, 200, 3), 127, np.uint8)
    s, p, fmap = policy.predict_map(frame)
    assert (s, p) == policy.predict(frame)  # the same pass, bit for bit
    x = to_input(np.random.default_rng(0).integers(0, 256, (3, 200, 200), dtype=np.uint8))
    with torch.inference_mode():
        s2, logit, f = policy.model.forward_features(x)
        s3, logit3 = policy.model(x)
        _, _, h = policy.model.forward_map(x)
    assert torch.equal(s2, s3) and torch.equal(logit, logit3)
    assert torch.equal(f, h.mean(dim=(2, 3))) and h.shape == (3, 128, 7, 7)
    for variant in ("mean", DEFAULT_VARIANT):
        m = NoveltyModel(default_stats("gray", variant))
        assert m.variant == variant and np.isfinite(m.score(fmap)) and m.score(fmap) > 0
    assert default_stats("gray") == default_stats("gray", "position")

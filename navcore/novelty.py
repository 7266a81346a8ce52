"""How far the current frame is from what NavNet was trained on: a distance of NavNet's
last feature map to statistics of its training frames, shipped beside the weights.

NavNet's collision probability stays low in front of an obstacle kind it has never seen —
that is what makes such obstacles dangerous — so p cannot tell the scheduler "ask for
depth now". The novelty score can: the features of an unseen kind lie away from the
training frames' feature distribution.

The input is the ReLU'd 128×7×7 map both heads read (:meth:`navcore.navnet.NavNet.forward_map`);
each variant (``VARIANTS``) is a choice of what to measure on it:

- ``mean`` (the first score, ``novelty_gray.npz``): the map averaged over its 49
  positions, (128,); distance ``d = ‖(f − μ) W‖`` with ``W Wᵀ`` the inverse of the shrunk
  covariance of the training frames' features;
- ``centre``: the same on the average of the centre columns 2–4 only (where the road
  ahead is);
- ``position`` (the default, ``novelty_gray_position.npz``): every position's (128,)
  vector keeps where in the image it looks, so each position ``q`` gets its own mean
  ``μ_q`` and the training spread ``r_q`` (99th percentile) of its distance, with one
  whitening ``W`` fitted on all positions' centred vectors; the frame's distance is the
  mean over positions of ``‖(h_q − μ_q) W‖ / r_q``. Averaging the map first lets an
  obstacle's few unusual positions drown among the ordinary ones;
- ``knn``: one minus the cosine similarity of the (L2-normalised) averaged features to
  their ``k``-th nearest training frame.

Every score is its distance over ``d_ref``, that distance's 99th percentile on the
training frames: 1.0 at the edge of the training distribution. Pure numpy; loading is
strict, like the scheduler's weights: a bad file is a ValueError naming it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

STATS_FORMAT = "codrone-novelty/2"
FORMAT_V1 = "codrone-novelty-mahalanobis/1"  # the first file: a `mean` variant
VARIANTS = ("mean", "centre", "position", "knn")
DEFAULT_VARIANT = "position"
FEATURES, SIDE = 128, 7
POSITIONS = SIDE * SIDE
CENTRE_COLS = slice(2, 5)  # of the 7 columns: the middle three, where the road ahead is
_ARRAYS = {"mean": ("mean", "whiten"), "centre": ("mean", "whiten"),
           "position": ("mean", "whiten", "d_pos"), "knn": ("bank",)}  # fmt: skip


@dataclass(frozen=True)
class NoveltyStats:
    """One variant's statistics (module doc): its arrays, ``d_ref`` and parameters."""

    variant: str
    arrays: dict[str, np.ndarray]
    d_ref: float
    params: dict[str, Any] = field(default_factory=dict)


def _pooled(maps: np.ndarray, variant: str) -> np.ndarray:
    """(N, 128) averaged features: over the whole map, or its centre columns."""
    region = maps[:, :, :, CENTRE_COLS] if variant == "centre" else maps
    out: np.ndarray = region.mean(axis=(2, 3), dtype=np.float32)
    return out


def _positions(maps: np.ndarray) -> np.ndarray:
    """(N, 49, 128): each position's feature vector, row-major over the 7×7 map."""
    return maps.reshape(len(maps), FEATURES, POSITIONS).transpose(0, 2, 1)


def _check_maps(maps: np.ndarray) -> np.ndarray:
    x = np.asarray(maps, np.float32)
    if x.ndim == 3:
        x = x[None]
    if x.shape[1:] != (FEATURES, SIDE, SIDE):
        raise ValueError(f"expected ({FEATURES}, {SIDE}, {SIDE}) feature maps, got {x.shape}")
    return x


def distances(stats: NoveltyStats, maps: np.ndarray) -> np.ndarray:
    """(N,) distances before the ``d_ref`` scale, of feature maps (N, 128, 7, 7)."""
    x, a = _check_maps(maps), stats.arrays
    if stats.variant == "position":
        z = (_positions(x) - a["mean"]) @ a["whiten"]
        per_position = np.sqrt(np.einsum("nqi,nqi->nq", z, z)) / a["d_pos"]
        mean: np.ndarray = per_position.mean(axis=1)
        return mean
    f = _pooled(x, stats.variant)
    if stats.variant == "knn":
        q = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
        k = int(stats.params["k"])
        sims: np.ndarray = np.partition(q @ a["bank"].T, -k, axis=1)[:, -k]  # k-th most similar
        d: np.ndarray = 1.0 - sims
        return d
    z = (f - a["mean"]) @ a["whiten"]
    out: np.ndarray = np.sqrt(np.einsum("ij,ij->i", z, z))
    return out


class NoveltyModel:
    """The shipped statistics of one variant and the score (module doc)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.stats, self.meta = load_stats(self.path)
        self.variant = self.stats.variant

    def score(self, fmap: np.ndarray) -> float:
        """The novelty of one (128, 7, 7) feature map: 1.0 at the training frames' 99th
        percentile."""
        return float(self.scores(np.asarray(fmap)[None])[0])

    def scores(self, maps: np.ndarray) -> np.ndarray:
        """:meth:`score` for a batch (N, 128, 7, 7)."""
        out: np.ndarray = distances(self.stats, maps) / self.stats.d_ref
        return out

    def flops(self) -> int:
        return score_flops(self.stats)


def score_flops(stats: NoveltyStats) -> int:
    """Arithmetic of one frame's score, the averaging of the map included."""
    n, mac = FEATURES, 2 * FEATURES * FEATURES
    if stats.variant == "position":  # centre, whiten, square-sum, root and divide, mean
        return POSITIONS * (n + mac + 2 * n + 2) + POSITIONS + 1
    pool = n * (SIDE * 3 if stats.variant == "centre" else POSITIONS)
    if stats.variant == "knn":  # normalise, dot with the bank, select
        m = int(stats.arrays["bank"].shape[0])
        return pool + 3 * n + 2 * n * m + 2 * m
    return pool + mac + 3 * n  # centre, whiten (multiply-add), square-sum


def _whitening(x: np.ndarray, shrinkage: float) -> np.ndarray:
    """W with W Wᵀ the inverse of the covariance of ``x``, shrunk towards its mean
    variance (``shrinkage`` share) so that a channel that barely varies in training (some
    never fire) does not blow every distance up."""
    cov = np.cov(x, rowvar=False)
    cov = (1 - shrinkage) * cov + shrinkage * np.trace(cov) / cov.shape[0] * np.eye(cov.shape[0])
    w: np.ndarray = np.linalg.cholesky(np.linalg.inv(cov))
    return w


def fit_stats(maps: np.ndarray, variant: str = DEFAULT_VARIANT, shrinkage: float = 0.1,
              k: int = 20) -> NoveltyStats:  # fmt: skip
    """One variant's statistics of training feature maps (N, 128, 7, 7) (module doc)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    x = _check_maps(maps).astype(np.float64)
    if len(x) < 2 * FEATURES:
        raise ValueError(f"need at least {2 * FEATURES} training maps, got {len(x)}")
    if not 0.0 < shrinkage <= 1.0:
        raise ValueError(f"shrinkage must be in (0, 1], got {shrinkage}")
    if variant == "position":
        pos = _positions(x)
        mean = pos.mean(axis=0)
        whiten = _whitening((pos - mean).reshape(-1, FEATURES), shrinkage)
        z = (pos - mean) @ whiten
        d_pos = np.percentile(np.sqrt(np.einsum("nqi,nqi->nq", z, z)), 99, axis=0)
        arrays = {"mean": mean, "whiten": whiten, "d_pos": d_pos}
        params: dict[str, Any] = {"shrinkage": shrinkage}
    elif variant == "knn":
        if not 1 <= k < len(x):
            raise ValueError(f"k must be in [1, {len(x)}), got {k}")
        f = _pooled(x, variant).astype(np.float64)
        arrays, params = {"bank": f / np.linalg.norm(f, axis=1, keepdims=True)}, {"k": k}
    else:
        f = _pooled(x, variant).astype(np.float64)
        arrays = {"mean": f.mean(axis=0), "whiten": _whitening(f, shrinkage)}
        params = {"shrinkage": shrinkage}
    arrays = {n: v.astype(np.float32) for n, v in arrays.items()}
    stats = NoveltyStats(variant, arrays, 1.0, params)
    if variant == "knn":  # a training frame's nearest neighbour is itself: leave it out
        fk = _pooled(x.astype(np.float32), variant)
        sims = (fk / np.linalg.norm(fk, axis=1, keepdims=True)) @ arrays["bank"].T
        d = 1.0 - np.partition(sims, -(k + 1), axis=1)[:, -(k + 1)]
    else:
        d = distances(stats, x)
    return NoveltyStats(variant, arrays, float(np.percentile(d, 99)), params)


def save_stats(path: str | Path, stats: NoveltyStats, meta: dict[str, Any]) -> Path:
    path = Path(path)
    meta = {**meta, "format": STATS_FORMAT, "variant": stats.variant, "d_ref": stats.d_ref,
            **stats.params}  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:
        arrays = {**stats.arrays, "meta": np.array(json.dumps(meta, sort_keys=True))}
        np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy's stub misreads **kwargs
    return path


def _expected_shapes(variant: str, arrays: dict[str, np.ndarray]) -> dict[str, tuple[int, ...]]:
    if variant == "position":
        return {"mean": (POSITIONS, FEATURES), "whiten": (FEATURES, FEATURES),
                "d_pos": (POSITIONS,)}  # fmt: skip
    if variant == "knn":
        bank = arrays["bank"]
        return {"bank": (bank.shape[0], FEATURES) if bank.ndim == 2 else (-1, FEATURES)}
    return {"mean": (FEATURES,), "whiten": (FEATURES, FEATURES)}


def load_stats(path: Path) -> tuple[NoveltyStats, dict[str, Any]]:
    """A stats file of format ``codrone-novelty/2`` (any variant) or the first
    ``codrone-novelty-mahalanobis/1`` (``mean``); anything else is a ValueError naming it."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: cannot read novelty statistics: {exc}") from None
    fmt = meta.get("format") if isinstance(meta, dict) else None
    variant = "mean" if fmt == FORMAT_V1 else meta.get("variant") if fmt == STATS_FORMAT else None
    if variant not in VARIANTS:
        raise ValueError(f"{path}: expected format {STATS_FORMAT!r} with a variant of "
                         f"{', '.join(VARIANTS)} (or {FORMAT_V1!r}), "
                         f"got {fmt!r} / {variant!r}")  # fmt: skip
    names = _ARRAYS[variant]
    if set(arrays) != set(names):
        raise ValueError(f"{path}: a {variant!r} file holds {', '.join(names)} and meta, "
                         f"got {', '.join(sorted(arrays))}")  # fmt: skip
    shapes = _expected_shapes(variant, arrays)
    for n in names:
        if arrays[n].shape != shapes[n]:
            raise ValueError(f"{path}: {n} has shape {arrays[n].shape}, expected {shapes[n]}")
        if not np.all(np.isfinite(arrays[n])):
            raise ValueError(f"{path}: non-finite {n}")
    d_ref = meta.get("d_ref")
    if not (isinstance(d_ref, float) and math.isfinite(d_ref) and d_ref > 0):
        raise ValueError(f"{path}: d_ref must be a finite number > 0, got {d_ref!r}")
    params: dict[str, Any] = {}
    if variant == "position" and not np.all(arrays["d_pos"] > 0):
        raise ValueError(f"{path}: d_pos must be > 0 at every position")
    if variant == "knn":
        k, m = meta.get("k"), len(arrays["bank"])
        if not (isinstance(k, int) and 1 <= k <= m):
            raise ValueError(f"{path}: k must be an integer in [1, {m}], got {k!r}")
        params["k"] = k
    stats = NoveltyStats(variant, {n: arrays[n].astype(np.float32) for n in names}, d_ref, params)
    return stats, meta


def default_stats(colour: str = "gray", variant: str = DEFAULT_VARIANT) -> Path:
    """The shipped statistics: ``novelty_{colour}.npz`` for ``mean`` (the first file),
    ``novelty_{colour}_{variant}.npz`` for another variant."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    name = f"novelty_{colour}.npz" if variant == "mean" else f"novelty_{colour}_{variant}.npz"
    return Path(__file__).resolve().parent / "weights" / name

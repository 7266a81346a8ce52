"""How far the current frame is from what NavNet was trained on: a Mahalanobis distance of
NavNet's penultimate features to statistics of its training frames, shipped beside the
weights (``navcore/weights/novelty_gray.npz``).

NavNet's collision probability stays low in front of an obstacle kind it has never seen —
that is what makes such obstacles dangerous — so p cannot tell the scheduler "ask for
depth now". The novelty score can: the features of an unseen kind lie away from the
training frames' feature distribution.

- features ``f``: the (128,) ReLU'd last feature map averaged over its 7×7 positions
  (:meth:`navcore.navnet.NavNet.forward_features`);
- distance ``d = ‖(f − μ) W‖`` with ``W`` the whitening matrix (``W Wᵀ`` = the inverse of
  the shrunk covariance of the training frames' features);
- score ``d / d₉₉``, with ``d₉₉`` the 99th percentile of ``d`` on the training frames:
  1.0 at the edge of the training distribution, ≈ 0.5–0.7 typical of it.

Pure numpy (2·128² + 3·128 FLOPs a frame); loading is strict, like the scheduler's weights.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

STATS_FORMAT = "codrone-novelty-mahalanobis/1"
FEATURES = 128


class NoveltyModel:
    """The shipped statistics and the score (module doc). A bad file is a ValueError
    naming it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.mean, self.whiten, self.d_ref, self.meta = load_stats(self.path)

    def distance(self, f: np.ndarray) -> float:
        z = (np.asarray(f, np.float32).reshape(-1) - self.mean) @ self.whiten
        return float(math.sqrt(float(z @ z)))

    def score(self, f: np.ndarray) -> float:
        """Mahalanobis distance over the training frames' 99th percentile (module doc)."""
        return self.distance(f) / self.d_ref

    def scores(self, fs: np.ndarray) -> np.ndarray:
        """:meth:`score` for a batch (N, 128)."""
        z = (np.asarray(fs, np.float32) - self.mean) @ self.whiten
        out: np.ndarray = np.sqrt(np.einsum("ij,ij->i", z, z)) / self.d_ref
        return out

    def flops(self) -> int:
        n = int(self.mean.shape[0])
        return 2 * n * n + 3 * n  # centre, whiten (multiply-add), square-sum


def fit_stats(features: np.ndarray, shrinkage: float = 0.1) -> tuple[np.ndarray, np.ndarray, float]:
    """(μ, W, d₉₉) of training features (N, 128). The covariance is shrunk towards its
    mean variance (``shrinkage`` share) so that a dimension that barely varies in
    training does not blow every distance up."""
    x = np.asarray(features, np.float64)
    if x.ndim != 2 or x.shape[0] < 2 * x.shape[1]:
        raise ValueError(f"need (N, k) features with N ≥ 2k, got {x.shape}")
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False)
    cov = (1 - shrinkage) * cov + shrinkage * np.trace(cov) / cov.shape[0] * np.eye(cov.shape[0])
    whiten = np.linalg.cholesky(np.linalg.inv(cov))  # W Wᵀ = cov⁻¹
    z = (x - mean) @ whiten
    d_ref = float(np.percentile(np.sqrt(np.einsum("ij,ij->i", z, z)), 99))
    return mean.astype(np.float32), whiten.astype(np.float32), d_ref


def save_stats(path: str | Path, mean: np.ndarray, whiten: np.ndarray, d_ref: float,
               meta: dict[str, Any]) -> Path:  # fmt: skip
    path = Path(path)
    meta = {"format": STATS_FORMAT, "d_ref": float(d_ref), **meta}
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:
        np.savez(fh, mean=np.asarray(mean, np.float32), whiten=np.asarray(whiten, np.float32),
                 meta=np.array(json.dumps(meta, sort_keys=True)))  # fmt: skip
    return path


def load_stats(path: Path) -> tuple[np.ndarray, np.ndarray, float, dict[str, Any]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays["meta"]))
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: cannot read novelty statistics: {exc}") from None
    if set(arrays) != {"mean", "whiten", "meta"} or meta.get("format") != STATS_FORMAT:
        raise ValueError(f"{path}: expected mean, whiten and meta of format {STATS_FORMAT!r}")
    mean, whiten, d_ref = arrays["mean"], arrays["whiten"], meta.get("d_ref")
    if mean.shape != (FEATURES,) or whiten.shape != (FEATURES, FEATURES):
        raise ValueError(f"{path}: shapes {mean.shape} / {whiten.shape}, expected "
                         f"({FEATURES},) / ({FEATURES}, {FEATURES})")  # fmt: skip
    if not (isinstance(d_ref, float) and math.isfinite(d_ref) and d_ref > 0):
        raise ValueError(f"{path}: d_ref must be a finite number > 0, got {d_ref!r}")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(whiten))):
        raise ValueError(f"{path}: non-finite statistics")
    return mean.astype(np.float32), whiten.astype(np.float32), d_ref, meta


def default_stats(colour: str = "gray") -> Path:
    return Path(__file__).resolve().parent / "weights" / f"novelty_{colour}.npz"

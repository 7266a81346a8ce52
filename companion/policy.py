"""Navigation policies: one camera frame in, the paper's (s, p) out.

``s`` ∈ [-1, 1] is the steering command (s > 0 steers right), ``p`` ∈ [0, 1] the
probability of a collision ahead. A policy is a plain synchronous object: the decision loop
runs it in a worker thread so that the setpoint stream never waits for it.

``SimDepthSimplePolicy`` ("sim-simple") is a stand-in: it reads the simulator's
ground-truth depth, which no real camera gives, and the road's colour. It exists so the
flight spine can be flown and tested before the learned NavNet takes over.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from companion.camera import CameraFrame


@dataclass(frozen=True)
class NavDecision:
    s: float  # steering, [-1, 1], positive = right
    p: float  # collision probability, [0, 1]
    # DEGAGE's one-dimensional occupancy grid, W values in [0, 1] (column 0 = left), when
    # depth assisted this decision; CAA then refines the speed with it.
    occupancy: np.ndarray | None = field(default=None, compare=False, repr=False)


class PolicyError(RuntimeError):
    """The policy cannot decide on this frame (e.g. it needs depth and there is none)."""


class Policy(Protocol):
    name: str

    def decide(self, frame: CameraFrame) -> NavDecision: ...


@dataclass(frozen=True)
class SimDepthSimpleParams:
    band_half_rows: int = 6  # rows each side of the horizon: obstacles at flight altitude
    safe_depth_m: float = 8.0  # clearance at which p reaches 0
    stop_depth_m: float = 1.5  # clearance at which p reaches 1
    road_weight: float = 0.6  # share of steering taken from the road's position
    window_cols: int = 21  # ≈ the drone's width at a few metres, 200-px frame


class SimDepthSimplePolicy:
    """Stand-in policy on privileged sim depth: keep to the road, steer to open space.

    Steering blends two cues: where the road is in the lower half of the image (grey,
    unsaturated pixels), and which column window at flight altitude has the most
    clearance. The collision probability falls linearly with the clearance straight ahead.
    """

    name = "sim-simple"

    def __init__(self, params: SimDepthSimpleParams | None = None) -> None:
        self.params = params or SimDepthSimpleParams()

    def decide(self, frame: CameraFrame) -> NavDecision:
        if frame.depth_m is None:
            raise PolicyError("sim-simple needs the simulator's depth; this frame has none")
        prm = self.params
        depth = np.asarray(frame.depth_m, dtype=np.float32)
        h, w = depth.shape
        mid = h // 2
        band = depth[max(0, mid - prm.band_half_rows) : mid + prm.band_half_rows + 1]
        # Cap first: past twice the safe distance, more depth is not more safety.
        clearance = np.minimum(band.min(axis=0), 2.0 * prm.safe_depth_m)
        k = max(1, min(prm.window_cols, w))
        window = np.convolve(clearance, np.ones(k) / k, mode="same")
        # A centred preference keeps the drone from wandering when everything is open.
        cols = np.arange(w)
        centre_bias = 1.0 - 0.3 * np.abs(cols - (w - 1) / 2) / (w / 2)
        best = int(np.argmax(window * centre_bias))
        s_open = 2.0 * best / (w - 1) - 1.0

        road_col = _road_centroid(frame.rgb)
        s_road = s_open if road_col is None else 2.0 * road_col / (w - 1) - 1.0
        ahead = float(np.min(window[w // 2 - k // 2 : w // 2 + k // 2 + 1]))
        blocked = ahead < prm.safe_depth_m
        # Near an obstacle the open-space cue must win; in the clear the road does.
        road_weight = prm.road_weight * (0.3 if blocked else 1.0)
        s = float(np.clip(road_weight * s_road + (1.0 - road_weight) * s_open, -1.0, 1.0))
        span = prm.safe_depth_m - prm.stop_depth_m
        p = float(np.clip((prm.safe_depth_m - ahead) / span, 0.0, 1.0))
        return NavDecision(s=s, p=p)


def _road_centroid(rgb: np.ndarray) -> float | None:
    """Column of the road's centre in the lower half of the image, or None if unseen."""
    lower = rgb[rgb.shape[0] // 2 :].astype(np.int16)
    spread = lower.max(axis=2) - lower.min(axis=2)
    value = lower.mean(axis=2)
    mask = (spread < 18) & (value > 35) & (value < 130)
    counts = mask.sum(axis=0).astype(float)
    if counts.sum() < 0.02 * mask.size:
        return None
    return float((counts * np.arange(mask.shape[1])).sum() / counts.sum())


def _navnet_gray() -> Policy:
    # Imported on demand: NavNet pulls in torch, which sim-only runs never need.
    from companion.navnet import NavNetPolicy

    return NavNetPolicy("gray")


def _navnet_rgb() -> Policy:
    from companion.navnet import NavNetPolicy

    return NavNetPolicy("rgb")


def _navnet_depth() -> Policy:
    # NavNet + the stand-in depth network (a stand-in for Depth Anything V2) + DEGAGE.
    from edge.assisted import navnet_with_depth

    return navnet_with_depth("standin")


def _navnet_gtdepth() -> Policy:
    # NavNet + the simulator's true depth + DEGAGE: the oracle (simulator only).
    from edge.assisted import navnet_with_depth

    return navnet_with_depth("gt")


POLICIES = {
    SimDepthSimplePolicy.name: SimDepthSimplePolicy,
    "navnet": _navnet_gray,  # CoDrone's grayscale NavNet, shipped weights
    "navnet-rgb": _navnet_rgb,  # the AdaDrone baseline: same network on RGB
    "navnet+depth": _navnet_depth,  # occupancy in the decision; CAA refines the speed
    "navnet+gtdepth": _navnet_gtdepth,  # the oracle: ground-truth depth
}


def make_policy(name: str) -> Policy:
    try:
        return POLICIES[name]()
    except KeyError:
        raise PolicyError(f"unknown policy {name!r}; choose from {sorted(POLICIES)}") from None

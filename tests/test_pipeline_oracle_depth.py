"""The scheduled pipeline can fly the depth oracle (``gt``): the bound on what depth buys."""

from __future__ import annotations

import numpy as np
import pytest

from codrone.sim.latency_files import make_latency
from codrone.sim.pipeline import Pipeline
from edge.depth.base import DepthBackendError
from navcore.frame import CameraFrame
from navcore.scheduler import Action


def _frame(depth_m: np.ndarray | None) -> CameraFrame:
    rgb = np.full((96, 128, 3), 128, np.uint8)  # uniform grey: no image model could see a wall
    return CameraFrame(0, 0.0, rgb, depth_m)


def test_the_oracle_reads_the_frames_true_depth_on_the_edge():
    depth = np.full((96, 128), 40.0, np.float32)
    depth[:, :40] = 1.0  # a wall one metre ahead on the left, invisible in the pixels
    pipeline = Pipeline(make_latency(trace="none"), depth_spec="gt")
    out = pipeline.run(_frame(depth), Action("edge", True, 95), 0.0, np.random.default_rng(0))
    assert out.where == "edge" and out.decision.occupancy is not None
    occ = np.asarray(out.decision.occupancy)
    left, right = occ[: len(occ) // 4], occ[-len(occ) // 4 :]
    assert left.mean() > right.mean()


def test_the_oracle_without_the_simulators_depth_is_a_clear_error():
    pipeline = Pipeline(make_latency(trace="none"), depth_spec="gt")
    with pytest.raises(DepthBackendError, match="simulator's depth"):
        pipeline.run(_frame(None), Action("edge", True, 95), 0.0, np.random.default_rng(0))

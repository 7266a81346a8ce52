"""QoN (Eq. 2) and its direction mapping g."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from navcore.caa import occupancy_window
from navcore.degage import column_clearance
from navcore.qon import QonMeter, clear_at_speed, direction_column, direction_depth, qon


def scene(obstacle_cols: slice, dist: float) -> np.ndarray:
    d = np.full((200, 200), 50.0, np.float32)
    d[80:120, obstacle_cols] = dist
    return d


@given(s=st.floats(-1.0, 1.0), w=st.integers(1, 500))
def test_g_is_in_range_and_inside_the_caa_window(s, w):
    col = direction_column(s, w)
    assert 0 <= col < w
    win = occupancy_window(s, w, 2.0)
    assert win.start <= col <= max(win.start, win.stop - 1) + 1


@given(a=st.floats(-1.0, 1.0), b=st.floats(-1.0, 1.0))
def test_g_is_monotonic(a, b):
    lo, hi = min(a, b), max(a, b)
    assert direction_column(lo, 200) <= direction_column(hi, 200)


def test_commanded_direction_reads_the_obstacle_there():
    depth = scene(slice(0, 50), 1.0)  # obstacle on the left quarter
    assert direction_depth(depth, -0.9) == pytest.approx(1.0)
    assert direction_depth(depth, 0.5) == pytest.approx(50.0)


def test_qon_share():
    assert qon([5.0, 1.0, 3.0, 2.9], eps_m=3.0) == pytest.approx(0.5)
    assert math.isnan(qon([]))
    meter = QonMeter(eps_m=3.0)
    depth = scene(slice(0, 50), 1.0)
    meter.add(depth, -0.9)
    meter.add(depth, 0.0)
    assert meter.value == pytest.approx(0.5)


def test_non_finite_steering_raises():
    with pytest.raises(ValueError):
        direction_column(math.nan, 200)


class StraightAhead:
    """Test double for NavNet: always straight ahead, no collision expected."""

    def predict(self, rgb):
        return 0.0, 0.0


@pytest.mark.parametrize("with_depth", [False, True])
def test_caa_with_true_depth_stops_before_a_wall_that_navnet_flies_into(with_depth):
    from codrone.sim.assisted import DepthAssistedPolicy
    from codrone.sim.flight import fly
    from edge.depth.ground_truth import GroundTruthDepthBackend
    from navcore.caa import ControlParams
    from sitl_bridge.world import wall_world

    class Blind:
        name = "straight"

        def decide(self, frame):
            from navcore.decision import NavDecision

            return NavDecision(0.0, 0.0)

    policy = (DepthAssistedPolicy(StraightAhead(), GroundTruthDepthBackend(), "straight+gt")
              if with_depth else Blind())  # fmt: skip
    record = fly(wall_world(15.0), policy, ControlParams(v_max_m_s=2.0), time_limit_s=20.0,
                 stop_window_s=5.0)  # fmt: skip
    if with_depth:
        assert record.end_reason == "stopped" and record.distance_m < 14.0
        assert record.qon > 0.9  # it stopped before the wall came within 3 m
    else:
        assert record.end_reason == "collision"


def test_clear_at_speed_scales_the_clearance_with_the_command():
    assert clear_at_speed(3.5, 1.0)  # below 1.5 m/s the paper's 3 m holds
    assert not clear_at_speed(5.0, 3.0)  # at 3 m/s two seconds ahead is 6 m
    assert clear_at_speed(6.0, 3.0)
    assert not clear_at_speed(2.9, 0.0)  # a stop still needs the paper's ε
    with pytest.raises(ValueError):
        clear_at_speed(10.0, float("nan"))


def test_meter_on_a_computed_clearance_matches_the_depth_map():
    depth = scene(slice(40, 60), 2.0)
    a, b = QonMeter(), QonMeter()
    assert a.add(depth, -0.5) == b.add_clearance(column_clearance(depth, b.params), -0.5)
    assert a.value == b.value

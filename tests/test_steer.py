"""Our CAA, ``steer`` (navcore.steer): free-gap steering, closing rate, the paper kept."""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navcore.caa import CaaParams, ControlParams, ControlState, caa, low_pass
from navcore.degage import DegageParams, occupancy_clearance_m, risk_floor
from navcore.steer import (
    CaaState,
    SteerParams,
    adjust,
    check_mode,
    clearance_of,
    find_gap,
    grid_points,
    remember,
    stopping_time_s,
)

CONTROL = ControlParams(v_max_m_s=2.0)
CP = CaaParams(drone_width_cols=20, t_low=0.3, t_high=0.7)
SP = SteerParams()
CRUISE = CaaState(control=ControlState(v_m_s=2.0, theta_rad=0.0), t_s=0.0)


def grid(value: float, cols: slice, w: int = 200, base: float = 0.0) -> np.ndarray:
    o = np.full(w, base, np.float32)
    o[cols] = value
    return o


def occ_at(distance_m: float, cols: slice, w: int = 200) -> np.ndarray:
    """A still grid: an obstacle at ``distance_m`` in ``cols`` (DEGAGE's floor, no growth)."""
    o = np.zeros(w, np.float32)
    o[cols] = float(risk_floor(np.array([distance_m]), DegageParams())[0])
    return o


@pytest.mark.parametrize("mode", ["paper", "steer"])
def test_no_occupancy_is_the_low_pass_alone(mode):
    out = adjust(mode, CRUISE, 0.3, 0.2, None, 0.1, CONTROL, CP)
    assert out.state.control == low_pass(CRUISE.control, 0.3, 0.2, CONTROL)
    assert (out.branch, out.risk, out.s_flown) == ("follow", None, 0.3)


@pytest.mark.parametrize(("risk", "branch"), [(0.0, "follow"), (0.5, "slow"), (0.9, "stop")])
def test_paper_mode_is_algorithm_2_exactly(risk, branch):
    occ = grid(risk, slice(0, 200))
    out = adjust("paper", CRUISE, 0.0, 0.1, occ, 0.1, CONTROL, CP)
    assert out.state.control == caa(CRUISE.control, 0.0, 0.1, occ, CONTROL, CP)
    assert out.branch == branch


def test_blocked_window_steers_into_the_nearest_gap_at_reduced_speed():
    occ = grid(0.9, slice(60, 140))  # a wall in the middle; free on both sides
    out = adjust("steer", CRUISE, 0.1, 0.0, occ, 0.1, CONTROL, CP)
    assert out.branch == "gap"
    assert out.s_flown > 0.1  # the right gap is nearer to a right-leaning command
    centre = (out.s_flown + 1) / 2 * 200
    assert centre >= 140 + (CP.drone_width_cols + SP.margin_cols) / 2 - 1e-9
    free = low_pass(CRUISE.control, out.s_flown, 0.0, CONTROL)
    assert out.state.control.v_m_s == pytest.approx(SP.gap_speed * free.v_m_s)
    assert out.state.control.theta_rad == pytest.approx(free.theta_rad)
    assert out.state.gap_bearing_rad is not None


@pytest.mark.parametrize(("risk", "branch"), [(0.9, "stop"), (0.5, "slow")])
def test_no_gap_falls_back_to_the_paper(risk, branch):
    occ = grid(risk, slice(0, 200))
    out = adjust("steer", CRUISE, 0.0, 0.0, occ, 0.1, CONTROL, CP)
    assert out.branch == branch
    assert out.state.control.v_m_s == pytest.approx(
        caa(CRUISE.control, 0.0, 0.0, occ, CONTROL, CP).v_m_s
    )


def test_narrow_gap_and_far_gap_are_not_taken():
    narrow = grid(0.9, slice(0, 200))
    narrow[95:110] = 0.0  # 15 columns: narrower than the drone plus margin
    assert find_gap(narrow, 0.0, None, CP, SP) is None
    far = grid(0.9, slice(0, 170))  # the only gap is 70+ columns off the command
    assert find_gap(far, -0.2, None, CP, SP) is None


def test_clear_window_gives_the_steering_back_to_the_network():
    blocked = grid(0.9, slice(60, 140))
    first = adjust("steer", CRUISE, 0.0, 0.0, blocked, 0.1, CONTROL, CP)
    clear = adjust("steer", first.state, 0.2, 0.0, np.zeros(200), 0.2, CONTROL, CP)
    assert (clear.branch, clear.s_flown, clear.state.gap_bearing_rad) == ("follow", 0.2, None)


def test_hysteresis_keeps_the_gap_it_chose():
    occ = grid(0.9, slice(60, 140))
    left_centre = 60 - 13.0  # the left gap's nearest fitting centre
    right_centre = 140 + 13.0
    # A command a little nearer the right gap still keeps the left one it flies into …
    assert find_gap(occ, 0.02, left_centre, CP, SP) == pytest.approx(left_centre)
    assert find_gap(occ, 0.02, None, CP, SP) == pytest.approx(right_centre)
    # … until the other is nearer by more than the hysteresis.
    assert find_gap(occ, 0.3, left_centre, CP, SP) == pytest.approx(right_centre)


def test_gap_is_held_as_a_bearing_across_decisions():
    occ = grid(0.9, slice(60, 140))
    state, sides = CRUISE, []
    for k in range(6):  # the command wavers around the middle; the gap does not
        s = 0.03 if k % 2 else -0.03
        out = adjust("steer", state, s, 0.0, occ, 0.1 * (k + 1), CONTROL, CP)
        sides.append(out.s_flown > 0)
        state = replace_heading(out.state)
    assert len(set(sides)) == 1


def replace_heading(state: CaaState) -> CaaState:
    """The test grid does not turn with the drone: hold the heading still."""
    return replace(state, heading_rad=0.0, control=ControlState(2.0, 0.0))


def test_still_obstacle_closes_at_the_drone_speed():
    params = SteerParams()
    state = CRUISE
    for k, d in enumerate([7.0, 6.8, 6.6, 6.4]):
        out = adjust(
            "steer", state, 0.0, 0.0, occ_at(d, slice(150, 160)), 0.1 * k, CONTROL, CP, params
        )
        state = replace_heading(out.state)
    # 0.6 m in 0.3 s: 2 m/s; 6.4 m away → 3.2 s, well over the stopping time: no branch.
    assert out.ttc_s is None or out.ttc_s > 2 * stopping_time_s(2.0, params)
    assert out.branch == "follow"


def test_wide_obstacle_coming_head_on_stops_the_drone_before_the_paper_would():
    # A van 1.5 m/s head-on, the drone at 2 m/s: 0.35 m nearer per 0.1 s; no gap beside it.
    occs = [occ_at(7.0 - 0.35 * k, slice(40, 160)) for k in range(7)]
    state = CRUISE
    for k, occ in enumerate(occs):
        out = adjust("steer", state, 0.0, 0.0, occ, 0.1 * k, CONTROL, CP)
        state = replace_heading(out.state)
    ours = out.state.control.v_m_s
    theirs = caa(ControlState(2.0, 0.0), 0.0, 0.0, occs[-1], CONTROL, CP).v_m_s
    assert out.risk < CP.t_high  # the paper only halves the speed at 4.9 m
    assert out.branch == "closing" and ours < theirs


def test_turning_drone_does_not_read_its_own_yaw_as_closing():
    params = SteerParams()
    # The drone yaws right at 0.5 rad/s; a still pole at 6 m drifts left in the image.
    state = CaaState(control=ControlState(v_m_s=0.0, theta_rad=0.5), t_s=0.0)
    f = 100.0
    for k in range(4):
        angle = 0.3 - 0.05 * k  # the pole's bearing relative to the heading
        col = int(100 + f * math.tan(angle))
        out = adjust(
            "steer",
            state,
            0.32,
            0.0,
            occ_at(6.0, slice(col - 5, col + 5)),
            0.1 * k,
            CONTROL,
            CP,
            params,
        )
        state = replace(out.state, control=ControlState(0.0, 0.5))
    assert out.ttc_s is None


def test_clock_step_back_forgets_the_grids_and_bad_time_is_refused():
    out = adjust("steer", CRUISE, 0.0, 0.0, np.zeros(200), 5.0, CONTROL, CP)
    back = adjust("steer", out.state, 0.0, 0.0, np.zeros(200), 1.0, CONTROL, CP)
    assert len(back.state.grids) == 1
    with pytest.raises(ValueError):
        adjust("steer", CRUISE, 0.0, 0.0, np.zeros(200), math.nan, CONTROL, CP)
    with pytest.raises(ValueError):
        adjust("steer", CRUISE, 2.0, 0.0, np.zeros(200), 1.0, CONTROL, CP)
    with pytest.raises(ValueError):
        adjust("steer", CRUISE, 0.0, 0.0, np.full(200, np.nan), 1.0, CONTROL, CP)
    with pytest.raises(ValueError):
        check_mode("fast")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"gap_speed": 0.0},
        {"history": 1},
        {"brake_m_s2": 0.0},
        {"margin_cols": -1.0},
        {"reaction_s": math.inf},
    ],
)
def test_bad_steer_params_are_rejected(kwargs):
    with pytest.raises(ValueError):
        SteerParams(**kwargs)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=200, max_size=200))
def test_clearance_of_matches_the_scalar_inverse(values):
    dg = DegageParams()
    got = clearance_of(np.array(values), dg)
    want = [occupancy_clearance_m(v, dg) for v in values]
    assert np.allclose(got, want)


occupancy_lists = st.lists(st.floats(0, 1), min_size=40, max_size=200)


@settings(max_examples=60, deadline=None)
@given(
    occ=occupancy_lists,
    s=st.floats(-1, 1),
    p=st.floats(0, 1),
    v=st.floats(0, 2),
    theta=st.floats(-1.5, 1.5),
    n=st.integers(1, 5),
)
def test_steer_never_flies_faster_than_the_filter_and_stays_bounded(occ, s, p, v, theta, n):
    state = CaaState(control=ControlState(v, theta), t_s=0.0)
    arr = np.array(occ)
    for k in range(n):
        out = adjust("steer", state, s, p, arr, 0.1 * (k + 1), CONTROL, CP)
        free = low_pass(state.control, out.s_flown, p, CONTROL)
        v = out.state.control.v_m_s
        assert -SP.closing.back_m_s <= v <= max(free.v_m_s, 0.0) + 1e-12  # never faster ahead
        # Only a back-off flies backwards (or the filter, slowing from one).
        assert v >= min(0.0, free.v_m_s) - 1e-12 or out.branch == "closing"
        assert -1.0 <= out.s_flown <= 1.0
        assert len(out.state.grids) <= SP.history
        assert out.branch in ("follow", "gap", "slow", "closing", "stop")
        state = out.state


@settings(max_examples=60, deadline=None)
@given(occ=occupancy_lists, s=st.floats(-1, 1))
def test_a_gap_is_free_wide_enough_and_near(occ, s):
    arr = np.array(occ)
    centre = find_gap(arr, s, None, CP, SP)
    if centre is None:
        return
    need = CP.drone_width_cols + SP.margin_cols
    lo, hi = math.floor(centre - need / 2 + 1e-9), math.ceil(centre + need / 2 - 1e-9)
    assert np.all(arr[max(lo, 0) : hi] < CP.t_low)
    assert abs(centre - (s + 1) / 2 * len(arr)) <= SP.max_offset_cols + 1e-9


@settings(max_examples=60, deadline=None)
@given(occ=occupancy_lists, s=st.floats(-1, 1), p=st.floats(0, 1))
def test_steer_stops_only_where_no_gap_exists(occ, s, p):
    arr = np.array(occ)
    out = adjust("steer", CRUISE, s, p, arr, 0.1, CONTROL, CP)
    if out.branch == "stop":
        assert find_gap(arr, s, None, CP, SP) is None
        assert out.risk > CP.t_high


def test_one_grid_gives_no_older_points_to_read_motion_from():
    occ = np.zeros(200, np.float32)
    occ[90:110] = float(risk_floor(np.array([3.0]), DegageParams())[0])
    (only,) = remember((), occ, 0.0, params=SP)
    new_world, old_world, span_s = grid_points((only,), SP)
    assert np.isfinite(new_world[95]).all() and np.isnan(old_world).all() and span_s == 0.0

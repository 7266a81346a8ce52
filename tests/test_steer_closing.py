"""``steer``'s rule for what closes in (navcore.closing): a collision course of the drone's
box, from points of the grids moving against the pose integrated from the commands."""

from dataclasses import replace

import numpy as np
import pytest

from navcore.caa import CaaParams, ControlParams, ControlState, caa, low_pass
from navcore.closing import ClosingParams, first_hit, travel
from navcore.degage import DegageParams, risk_floor
from navcore.steer import CaaState, SteerParams, adjust

CONTROL = ControlParams(v_max_m_s=2.0)
CP = CaaParams()
SP = SteerParams()
DT = 0.1  # s between grids: the decision rate


def occ_object(x_m: float, y_m: float, half_width_m: float, w: int = 200) -> np.ndarray:
    """A still grid (DEGAGE's floor, no growth) with a surface ``x_m`` ahead spanning
    ``y_m ± half_width_m`` (right-positive)."""
    o = np.zeros(w, np.float32)
    lo = int(np.floor(w / 2 + 100.0 * (y_m - half_width_m) / x_m))
    hi = int(np.ceil(w / 2 + 100.0 * (y_m + half_width_m) / x_m))
    o[max(lo, 0) : min(hi, w)] = float(risk_floor(np.array([x_m]), DegageParams())[0])
    return o


def cruise(state: CaaState, v: float = 2.0) -> CaaState:
    """The drone flies on at ``v`` straight ahead (the heading held; the pose integrates)."""
    return replace(state, heading_rad=0.0, control=ControlState(v, 0.0))


def fly(scene, steps: int, v: float = 2.0):
    """Decisions on ``scene(t_s, x_drone_m)`` grids; the drone's own x from its commands."""
    state, out = CaaState(control=ControlState(v, 0.0), t_s=0.0), []
    for k in range(steps):
        t = DT * k
        step = adjust("steer", state, 0.0, 0.0, scene(t, v * t), t, CONTROL, CP)
        out.append(step)
        state = cruise(step.state, v)
    return out


def test_crossing_cart_on_a_constant_bearing_slows_the_drone_the_paper_does_not():
    # A cart from the right at 1.2 m/s toward where the drone will be in 3 s, at a
    # bearing of about 30°: outside the paper's window until it is inside stopping range.
    def scene(t, x_drone):
        return occ_object(6.0 - x_drone, 3.6 - 1.2 * t, 0.6)

    steps = fly(scene, 12)
    assert all(s.risk == 0.0 for s in steps)  # the paper's window never sees it
    paper = caa(ControlState(2.0, 0.0), 0.0, 0.0, scene(1.1, 2.2), CONTROL, CP)
    assert paper.v_m_s == pytest.approx(2.0)
    acted = [s for s in steps if s.branch == "closing"]
    assert acted and acted[0].state.control.v_m_s < paper.v_m_s
    assert acted[0].ttc_s is not None and acted[0].ttc_s <= 2.0


def test_still_pole_beside_the_corridor_is_passed_at_full_speed():
    def scene(t, x_drone):
        return occ_object(7.0 - x_drone, 1.2, 0.05)

    for step in fly(scene, 25):
        assert step.branch == "follow" and step.ttc_s is None
        assert step.state.control.v_m_s == pytest.approx(2.0)


def test_walker_into_a_hovering_drone_backs_it_off():
    # A row of walkers 1.5 m/s head-on, no gap beside them: a stop would be walked into.
    def scene(t, x_drone):
        return occ_object(3.2 - 1.5 * t, 0.0, 3.0)

    steps = fly(scene, 8, v=0.0)
    assert steps[-1].branch == "closing"
    assert steps[-1].state.control.v_m_s == -SP.closing.back_m_s


def test_a_growth_spike_beside_the_corridor_is_not_read_as_contact():
    def scene(t, x_drone):
        o = occ_object(7.0 - x_drone, 2.5, 0.3)
        if t > 0.25:
            o[125:128] = 1.0  # an edge just covered: DEGAGE reads it as touching
        return o

    for step in fly(scene, 5):
        assert step.branch == "follow"
        assert step.state.control == low_pass(ControlState(2.0, 0.0), 0.0, 0.0, CONTROL)


def test_travel_and_first_hit():
    t = np.array([0.0, 0.3, 5.0])
    stop = travel(2.0, 0.0, t, SP.reaction_s, SP.brake_m_s2)
    assert stop == pytest.approx([0.0, 0.6, 0.6 + 4.0 / 6.0])
    p = ClosingParams()
    pole = np.array([[2.0, 0.0]])  # a still surface 2 m dead ahead
    still = np.zeros((1, 2))
    args = (SP.reaction_s, SP.brake_m_s2, p)
    assert first_hit(pole, still, 2.0, 0.0, 0.0, 3.0, *args) is None  # stops 0.13 m short
    hit = first_hit(pole, still, 2.0, 2.0, 0.0, 3.0, *args)
    assert hit == pytest.approx((2.0 - p.box_half_m) / 2.0, abs=p.step_s)
    turning = first_hit(pole, still, 2.0, 2.0, 1.5, 3.0, *args)  # a hard turn misses it
    assert turning is None


@pytest.mark.parametrize("kwargs", [{"box_half_m": 0.0}, {"step_s": 0.0}, {"back_m_s": -1.0},
                                    {"horizon_s": float("nan")}])  # fmt: skip
def test_bad_closing_params_are_refused(kwargs):
    with pytest.raises(ValueError):
        ClosingParams(**kwargs)

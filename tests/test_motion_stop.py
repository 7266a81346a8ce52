"""CAA's depth stop for flight primitives (navcore.motion_stop): the pure rule."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from navcore.caa import CaaParams
from navcore.degage import DegageParams, occupancy_clearance_m, risk_floor
from navcore.motion_stop import (
    bearing_steer,
    check_motion,
    grid_pose,
    motion_in_body,
    stop_result,
)
from navcore.pose import Pose
from navcore.steer import remember

W = 200
START = Pose(0.0, 0.0, -2.0, 90.0)  # facing east


def grid(cols: slice, value: float) -> np.ndarray:
    occ = np.zeros(W, np.float32)
    occ[cols] = value
    return occ


def wall_at(metres: float) -> float:
    return float(risk_floor(np.array([metres]), DegageParams())[0])


def test_the_motion_is_read_in_the_body_frame():
    f, r, u = motion_in_body(START, Pose(0.0, 2.0, -2.5, 90.0))  # 2 m east, 0.5 m up
    assert (f, r, u) == pytest.approx((2.0, 0.0, 0.5))
    f, r, _ = motion_in_body(START, Pose(-1.0, 0.0, -2.0, 90.0))  # south = right of east
    assert (f, r) == pytest.approx((0.0, 1.0))


def test_a_bearing_maps_onto_the_pinhole_column():
    assert bearing_steer(0.0, 90.0) == 0.0
    assert bearing_steer(45.0, 90.0) == pytest.approx(1.0)
    assert bearing_steer(-26.565, 90.0) == pytest.approx(-0.5, abs=1e-4)  # tan = 0.5
    assert bearing_steer(60.0, 90.0) is None and bearing_steer(180.0, 90.0) is None


def test_a_forward_move_toward_a_near_obstacle_is_stopped():
    occ = grid(slice(95, 105), wall_at(2.0))
    check = check_motion(START, Pose(0.0, 3.0, -2.0, 90.0), occ)
    assert check.status == "stop" and check.bearing_deg == pytest.approx(0.0)
    assert check.risk > CaaParams().t_high
    assert check.obstacle_m == pytest.approx(2.0, abs=1e-3)
    result = stop_result(check)
    assert result["status"] == "stopped" and result["obstacle_m"] == 2.0
    assert "obstacle at 2.0 m" in result["reason"]


def test_beyond_the_stop_distance_or_off_the_path_it_flies_on():
    far = grid(slice(95, 105), wall_at(5.0))  # low risk: CAA slows, it does not stop
    assert check_motion(START, Pose(0.0, 3.0, -2.0, 90.0), far).status == "clear"
    left = grid(slice(0, 40), wall_at(1.0))  # near, but at the left edge of the image
    assert check_motion(START, Pose(0.0, 3.0, -2.0, 90.0), left).status == "clear"
    # A diagonal move toward that left edge is stopped by it.
    diag = Pose(1.5, 1.5, -2.0, 90.0)  # north-east = 45° left of east
    assert bearing_steer(check_motion(START, diag, left).bearing_deg, 90.0) == pytest.approx(-1)
    assert check_motion(START, diag, left).status == "stop"


def test_turns_are_not_stopped_and_unseen_moves_are_said_to_be():
    wall = grid(slice(0, W), 0.95)
    assert check_motion(START, Pose(0.0, 0.0, -2.0, 180.0), wall).status == "turn"
    assert check_motion(START, Pose(0.0, 0.0, -3.0, 90.0), wall).status == "unseen"  # up
    assert check_motion(START, Pose(-2.0, 0.0, -2.0, 90.0), wall).status == "unseen"  # right
    assert check_motion(START, Pose(0.0, -2.0, -2.0, 90.0), wall).status == "unseen"  # back
    assert check_motion(START, Pose(0.0, 2.0, -2.0, 90.0), None).status == "no_depth"
    with pytest.raises(ValueError):
        check_motion(START, Pose(0.0, 2.0, -2.0, 90.0), grid(slice(95, 105), np.nan))


def test_the_clearance_inverts_degages_risk_floor():
    dg = DegageParams()
    for metres in (0.2, 1.0, 2.0, 3.4, 3.6, 5.0, 7.9):
        assert occupancy_clearance_m(wall_at(metres), dg) == pytest.approx(metres, abs=1e-3)
    assert occupancy_clearance_m(0.0, dg) == dg.d_low_m
    assert occupancy_clearance_m(1.0, dg) == 0.0


async def test_issue27_the_grid_ages_on_the_monotonic_clock_not_the_wall_clock(monkeypatch):
    """A wall-clock step back (NTP) after a grid came must not make it fresh again."""
    import asyncio
    import time

    from companion.decision_log import DecisionLog
    from companion.decision_loop import DecisionLoop
    from companion.setpoints import SetpointStreamer
    from companion.vlm_executor import CompanionVlmExecutor
    from navcore.caa import ControlParams
    from navcore.decision import NavDecision
    from navcore.frame import CameraFrame
    from runtime_kit.notify import ServiceNotifier
    from tests.test_setpoints import RecordingSink, fly_while_fresh

    occ = grid(slice(90, 110), 0.9)

    class Camera:
        def latest(self):
            return CameraFrame(1, time.time(), np.zeros((8, W, 3), np.uint8))

    class Policy:
        name = "with-depth"

        def decide(self, frame):
            return NavDecision(0.0, 0.1, occ)

    streamer = SetpointStreamer(RecordingSink(), 30.0, fly_while_fresh(0.3))
    loop = DecisionLoop(Camera(), Policy(), streamer, ControlParams(), 10.0, 0.5,
                        DecisionLog(None), ServiceNotifier())  # fmt: skip
    mono = [1000.0]
    loop.monotonic = lambda: mono[0]
    await loop._tick(asyncio.get_running_loop())
    assert loop.latest_occupancy() is not None
    executor = CompanionVlmExecutor(streamer, None, None, depth=loop)
    assert executor._fresh_occupancy() is not None  # fresh now
    mono[0] += 2.0  # two seconds later, and the wall clock stepped back an hour meanwhile
    wall = time.time() - 3600.0
    monkeypatch.setattr(time, "time", lambda: wall)
    latest = loop.latest_occupancy()
    assert latest is not None and latest[1] == pytest.approx(2.0, abs=0.2)
    assert executor._fresh_occupancy() is None  # too old for the obstacle stop


# steer: the swept-box rule along the move, on grids remembered with the pose seen from.


def seen_from(pose: Pose, occs: list[np.ndarray], dt_s: float = 0.1) -> tuple:
    grids: tuple = ()
    heading, position = grid_pose(pose)
    for k, occ in enumerate(occs):
        grids = remember(grids, occ, dt_s * k, heading, position_m=position)
    return grids


def ahead(pose: Pose, metres: float) -> Pose:
    yaw = math.radians(pose.yaw_deg)
    return replace(pose, north_m=pose.north_m + metres * math.cos(yaw),
                   east_m=pose.east_m + metres * math.sin(yaw))  # fmt: skip


@pytest.mark.parametrize("pose", [START, Pose(10.0, -5.0, -2.0, 217.0)])
def test_a_cart_coming_head_on_stops_the_move_a_still_wall_there_does_not(pose):
    # Just past the paper's stop distance (3.5 m): the paper's rule lets both moves fly.
    cart = [grid(slice(90, 110), wall_at(d)) for d in (4.0, 3.85, 3.7, 3.55)]  # 1.5 m/s
    still = [grid(slice(90, 110), wall_at(3.55))] * 4
    target = ahead(pose, 3.0)
    assert check_motion(pose, target, cart[-1]).status == "clear"
    hit = check_motion(pose, target, cart[-1], grids=seen_from(pose, cart), speed_m_s=0.8)
    assert hit.status == "stop"
    # Closing at 2.3 m/s, the box's front and the cart's face meet 1.35 s on (0.1 s steps).
    assert hit.ttc_s == pytest.approx(1.4)
    calm = check_motion(pose, target, still[-1], grids=seen_from(pose, still), speed_m_s=0.8)
    assert calm.status == "clear" and calm.ttc_s is None


def walker(direction: float) -> list[np.ndarray]:
    """A 0.4 m wide walker 1.5 m ahead, crossing at 1.2 m/s (negative: right to left)."""
    occs = []
    for k in range(4):
        y = (1.2 if direction < 0 else 0.9) + direction * 1.2 * 0.1 * k
        lo, hi = (round(100 + 100 * (y + e) / 1.5) for e in (-0.2, 0.2))
        occs.append(grid(slice(lo, min(hi, W)), wall_at(1.5)))
    return occs


def test_a_walker_crossing_onto_the_moves_path_stops_it_one_walking_away_does_not():
    start = Pose(0.0, 0.0, -2.0, 0.0)
    target = ahead(start, 3.0)
    towards, away = walker(-1.0), walker(+1.0)
    assert check_motion(start, target, towards[-1]).status == "clear"  # off the window
    onto = check_motion(start, target, towards[-1], grids=seen_from(start, towards),
                        speed_m_s=0.8)  # fmt: skip
    assert onto.status == "stop" and onto.ttc_s is not None
    off = check_motion(start, target, away[-1], grids=seen_from(start, away), speed_m_s=0.8)
    assert off.status == "clear"

"""CAA's depth stop for flight primitives (a VLM session's moves).

While the navigation network flies, CAA (:func:`navcore.caa.caa`) stops the drone when the
occupancy window it heads into reads over ``t_high``: an obstacle nearer than DEGAGE's
``d_high_m`` (3.5 m by default). A VLM primitive flies to a position target instead, so
the same check is made along the direction of the remaining motion: that direction, in
the body frame, becomes the steering value whose occupancy window looks along it
(``s = tan(bearing) / tan(HFOV / 2)``: image column of a pinhole camera), and the move is
stopped when :func:`navcore.caa.window_risk` there is over ``t_high``. With our CAA
(``steer``, :mod:`navcore.steer`) the last grids are passed too, remembered with the
drone's pose at each (:func:`grid_pose`), and the move also stops when something would
enter the drone's box if it flew on: the same swept-box rule as in flight
(:mod:`navcore.closing`), with the box swept along the move's direction at the move's
speed for the stopping time and the rule's horizon. A primitive is never slowed, steered
into a gap or backed off: the model chose it, and a stop hands the choice back.

The front camera sees only ±HFOV/2 around the heading: sideways, backward and vertical
moves are outside its view and cannot be checked (``unseen``). Turns on the spot move
nothing (``turn``: never stopped). Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from navcore import closing
from navcore.caa import CaaParams, window_risk
from navcore.degage import DegageParams, occupancy_clearance_m
from navcore.pose import Pose
from navcore.steer import Grid, SteerParams, grid_points, stopping_time_s

Status = Literal["clear", "stop", "turn", "unseen", "no_depth"]
MIN_MOVE_M = 0.1  # less horizontal motion left than this: nothing to check
UNSEEN_NOTE = "not checked for obstacles: the move is outside the front camera's view"


@dataclass(frozen=True)
class MotionCheck:
    """``status``: clear, stop (an obstacle inside the stop distance along the motion),
    turn (no motion left to check), unseen (the motion is outside the camera's view),
    no_depth (no occupancy to check with). ``bearing_deg``: the motion's direction in the
    body frame (right positive); ``risk`` and ``obstacle_m`` (the clearance the risk
    stands for, m) when checked."""

    status: Status
    bearing_deg: float | None = None
    risk: float | None = None
    obstacle_m: float | None = None
    ttc_s: float | None = None  # steer: when flying on would first touch something, s


def motion_in_body(pose: Pose, target: Pose) -> tuple[float, float, float]:
    """What is left to fly from ``pose`` to ``target``: (forward m, right m, up m) in the
    drone's body frame (heading ``pose.yaw_deg``, clockwise from north)."""
    dn, de = target.north_m - pose.north_m, target.east_m - pose.east_m
    yaw = math.radians(pose.yaw_deg)
    forward = dn * math.cos(yaw) + de * math.sin(yaw)
    right = -dn * math.sin(yaw) + de * math.cos(yaw)
    return forward, right, pose.down_m - target.down_m


def bearing_steer(bearing_deg: float, hfov_deg: float) -> float | None:
    """The steering value s ∈ [-1, 1] whose occupancy window (CAA's ``(s+1)/2·w``) looks
    along ``bearing_deg`` (body frame, right positive); None outside the field of view."""
    half = hfov_deg / 2.0
    if not abs(bearing_deg) <= half:
        return None
    return max(-1.0, min(1.0, math.tan(math.radians(bearing_deg)) / math.tan(math.radians(half))))


def check_motion(
    pose: Pose,
    target: Pose,
    occupancy: Sequence[float] | np.ndarray | None,
    caa_params: CaaParams | None = None,
    degage_params: DegageParams | None = None,
    min_move_m: float = MIN_MOVE_M,
    grids: Sequence[Grid] | None = None,
    speed_m_s: float = 0.0,
    steer_params: SteerParams | None = None,
) -> MotionCheck:
    """CAA's stop along the motion from ``pose`` to ``target``, on the newest occupancy
    grid (DEGAGE's, column 0 = left; None when there is none). ``grids``: steer CAA's
    last grids (:func:`navcore.steer.remember`), flown at ``speed_m_s``; None: the paper's
    rule alone. Raises ValueError on a non-finite grid."""
    forward, right, up = motion_in_body(pose, target)
    if math.hypot(forward, right) < min_move_m:
        return MotionCheck("unseen" if abs(up) >= min_move_m else "turn")
    bearing = math.degrees(math.atan2(right, forward))
    dg = degage_params or DegageParams()
    s = bearing_steer(bearing, dg.hfov_deg)
    if s is None:
        return MotionCheck("unseen", bearing)
    if occupancy is None or len(occupancy) == 0:
        return MotionCheck("no_depth", bearing)
    prm = caa_params or CaaParams()
    risk = window_risk(s, occupancy, prm)
    status: Status = "stop" if risk > prm.t_high else "clear"
    ttc = None
    if grids:
        sp = steer_params or SteerParams(degage=dg)
        ttc = swept_hit(grids, pose, math.radians(bearing), speed_m_s, sp)
        if ttc is not None:
            status = "stop"
    return MotionCheck(status, bearing, risk, occupancy_clearance_m(risk, dg), ttc)


def grid_pose(pose: Pose) -> tuple[float, tuple[float, float]]:
    """(heading rad, (x m, y m)) to remember a grid with (:func:`navcore.steer.remember`):
    the swept-box frame is north (x), east (y), heading clockwise from north, as NED."""
    return math.radians(pose.yaw_deg), (pose.north_m, pose.east_m)


def swept_hit(
    grids: Sequence[Grid],
    pose: Pose,
    bearing_rad: float,
    speed_m_s: float,
    params: SteerParams,
) -> float | None:
    """When (s) a surface of the last ``grids`` (remembered with :func:`grid_pose`), moving
    as they show, would first be inside the drone's box if it flew on at ``speed_m_s``
    along ``bearing_rad`` (body frame, right positive) from ``pose``; None when nothing
    would be within the stopping time plus the rule's horizon."""
    heading, (x, y) = grid_pose(pose)
    new_world, old_world, span_s = grid_points(grids, params)
    # The frame that looks along the motion: the box is swept along its x axis.
    along = closing.Pose(x, y, heading + bearing_rad)
    points, u = closing.moving_points(new_world, old_world, span_s, along, params.closing)
    v = max(speed_m_s, 0.0)
    t_end = stopping_time_s(v, params) + params.closing.horizon_s
    return closing.first_hit(points, u, v, v, 0.0, t_end, params.reaction_s, params.brake_m_s2,
                             params.closing)  # fmt: skip


def stop_result(check: MotionCheck) -> dict[str, Any]:
    """The tool result's words for a stopped move: the model reads them next."""
    metres = check.obstacle_m if check.obstacle_m is not None else 0.0
    return {"status": "stopped",
            "reason": f"stopped by an obstacle at {metres:.1f} m in the direction of motion: "
                      "the drone holds here; choose another move",
            "obstacle_m": round(metres, 1)}  # fmt: skip

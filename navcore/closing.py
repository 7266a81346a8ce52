"""What closes in, on a collision course: ``steer``'s rule for things that move.

A one-dimensional occupancy grid read back as clearance gives, per column, one point of
the nearest surface at flight height: ``x`` = the clearance (z-depth, ahead), ``y`` =
``x · tan(bearing)`` (right of the heading). The core integrates the drone's own pose
from the commanded speed and yaw rate (no clock: the capture times are passed in), so the
points of an older grid can be laid over the newest in one frame: a still surface lands
on itself, a moving one is displaced. Each point's motion is its displacement from the
nearest older point, over the time between the grids (the nearest: a face that slides
along itself shows no motion, its leading edge does).

The paper's window is an angle: ŵ columns are ±0.2 m at 2 m ahead, narrower than the
drone, and a walker or cart that crosses at a constant bearing of 20-45° (a collision
course) stays out of it until it is inside the stopping distance. Here the test is the
drone's own box, swept along the arc it will fly: for each candidate speed (the one asked
for, half of it, a stop, a back-off) the drone's path is flown forward, braking at
``brake_m_s2`` after ``reaction_s``, and each point along its own straight motion; the
first candidate that keeps every point out of the box for ``horizon_s`` past the stopping
time is flown. When even a stop is hit (a mover walking into a hovering drone) the drone
backs off: that is the one thing a front camera's grid can still do.

Columns that were drivable in the previous grid are not used, readings nearer than the
previous grid's by more than anything could have come are raised to that bound, and a
point already inside the box is dropped: DEGAGE's growth term makes a column read as
touching on the frame an obstacle's edge first covers it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from navcore.degage import DegageParams, focal_px


@dataclass(frozen=True)
class ClosingParams:
    """m, s, m/s, m/s². ``box_half_m``: the drone's half-size plus a margin."""

    box_half_m: float = 0.45
    horizon_s: float = 1.0
    step_s: float = 0.1
    max_mover_m_s: float = 4.0  # farther displacements are not the same surface
    still_m_s: float = 0.3  # slower estimated motion is read as still (pose drift)
    match_slack_m: float = 0.2
    back_m_s: float = 1.0
    min_span_s: float = 0.15

    def __post_init__(self) -> None:
        for name in ("box_half_m", "horizon_s", "step_s", "max_mover_m_s", "still_m_s",
                     "match_slack_m", "back_m_s", "min_span_s"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if self.step_s <= 0.0 or self.box_half_m <= 0.0:
            raise ValueError("step_s and box_half_m must be positive")


@dataclass(frozen=True)
class Pose:
    """The drone's pose integrated from its commands: x, y (m; x along heading 0, y to
    its right) and heading (rad, clockwise)."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0


def advance(pose: Pose, v_m_s: float, yaw_rate_rad_s: float, dt_s: float) -> Pose:
    """``pose`` after ``dt_s`` at ``v_m_s`` forward and ``yaw_rate_rad_s``."""
    mid = pose.heading_rad + 0.5 * yaw_rate_rad_s * dt_s
    return Pose(pose.x_m + v_m_s * dt_s * math.cos(mid), pose.y_m + v_m_s * dt_s * math.sin(mid),
                pose.heading_rad + yaw_rate_rad_s * dt_s)  # fmt: skip


def body_points(clearance_m: np.ndarray, degage: DegageParams) -> np.ndarray:
    """(W, 2) body-frame points (ahead, right) of a clearance row; NaN where the column is
    drivable (``>= d_low_m``) or unknown."""
    c = np.asarray(clearance_m, dtype=np.float64)
    w = len(c)
    tan = (np.arange(w) + 0.5 - w / 2.0) / focal_px(w, degage.hfov_deg)
    c = np.where(c < degage.d_low_m, c, np.nan)
    return np.stack([c, c * tan], axis=1)


def to_world(points: np.ndarray, pose: Pose) -> np.ndarray:
    """Body-frame points of ``pose`` in the frame the poses are integrated in."""
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    x, y = points[:, 0], points[:, 1]
    return np.stack([pose.x_m + x * c - y * s, pose.y_m + x * s + y * c], axis=1)


def to_body(points: np.ndarray, pose: Pose, translate: bool = True) -> np.ndarray:
    """World points (or, ``translate`` False, vectors) in the body frame of ``pose``."""
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    dx = points[:, 0] - (pose.x_m if translate else 0.0)
    dy = points[:, 1] - (pose.y_m if translate else 0.0)
    return np.stack([dx * c + dy * s, -dx * s + dy * c], axis=1)


def motions(new: np.ndarray, old: np.ndarray, span_s: float, params: ClosingParams) -> np.ndarray:
    """(N, 2) world velocity of each of the ``new`` world points (NaN rows kept NaN): the
    displacement from the nearest ``old`` point, zero when under ``still_m_s`` or when no
    old point is within reach (a surface just come into view: read as still)."""
    out = np.full_like(new, np.nan)
    ok_new = np.isfinite(new).all(axis=1)
    ok_old = np.isfinite(old).all(axis=1)
    if not ok_new.any():
        return out
    out[ok_new] = 0.0
    if not ok_old.any() or span_s <= 0.0:
        return out
    a, b = new[ok_new], old[ok_old]
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    j = np.argmin(d, axis=1)
    disp = a - b[j]
    speed = np.hypot(disp[:, 0], disp[:, 1]) / span_s
    reach = d[np.arange(len(a)), j] <= params.max_mover_m_s * span_s + params.match_slack_m
    moving = reach & (speed >= params.still_m_s)
    out[np.flatnonzero(ok_new)[moving]] = disp[moving] / span_s
    return out


def travel(v0: float, v1: float, t: np.ndarray, reaction_s: float, brake: float) -> np.ndarray:
    """Distance along the path (m) at times ``t`` (s): ``v0`` for ``reaction_s``,
    then a ramp at ``brake`` m/s² to ``v1``."""
    ramp = abs(v1 - v0) / brake
    sign = 1.0 if v1 >= v0 else -1.0
    tr = np.clip(t - reaction_s, 0.0, ramp)
    dist = v0 * np.minimum(t, reaction_s) + v0 * tr + 0.5 * sign * brake * tr**2
    out: np.ndarray = dist + v1 * np.maximum(t - reaction_s - ramp, 0.0)
    return out


def first_hit(
    points: np.ndarray,
    velocity: np.ndarray,
    v0: float,
    v1: float,
    yaw_rate_rad_s: float,
    t_end_s: float,
    reaction_s: float,
    brake_m_s2: float,
    params: ClosingParams,
) -> float | None:
    """The first time (s) a body-frame point, moving at its world ``velocity`` (body axes
    now), is inside the drone's box while it flies from ``v0`` to ``v1`` on its yaw rate;
    None when none is within ``t_end_s``."""
    ok = np.isfinite(points).all(axis=1) & np.isfinite(velocity).all(axis=1)
    if not ok.any():
        return None
    p, u = points[ok], velocity[ok]
    t = np.arange(0.0, t_end_s + 1e-9, params.step_s)
    s = travel(v0, v1, t, reaction_s, brake_m_s2)
    psi = yaw_rate_rad_s * t
    if abs(yaw_rate_rad_s) > 1e-6:  # on the arc: the heading turns at the yaw rate
        ds = np.diff(s, prepend=0.0)
        mid = psi - 0.5 * yaw_rate_rad_s * params.step_s
        dx, dy = np.cumsum(ds * np.cos(mid)), np.cumsum(ds * np.sin(mid))
    else:
        dx, dy = s, np.zeros_like(s)
    px = p[:, None, 0] + u[:, None, 0] * t[None, :] - dx[None, :]
    py = p[:, None, 1] + u[:, None, 1] * t[None, :] - dy[None, :]
    c, sn = np.cos(psi)[None, :], np.sin(psi)[None, :]
    bx, by = px * c + py * sn, -px * sn + py * c
    h = params.box_half_m
    inside = (np.abs(bx) <= h) & (np.abs(by) <= h)
    hit = inside.any(axis=0)
    return float(t[np.argmax(hit)]) if hit.any() else None


def choose_speed(
    candidates: Sequence[float],
    hit_at: Sequence[float | None],
) -> int:
    """Index of the first candidate with no hit; if all are hit, the latest hit."""
    for i, h in enumerate(hit_at):
        if h is None:
            return i
    return int(np.argmax([h if h is not None else math.inf for h in hit_at]))


def moving_points(
    new_world: np.ndarray,
    old_world: np.ndarray,
    span_s: float,
    pose: Pose,
    params: ClosingParams,
) -> tuple[np.ndarray, np.ndarray]:
    """(points, velocities), both (N, 2) in the body frame of ``pose``: the newest grid's
    points ``new_world`` and their motion read against the older ``old_world`` (module
    doc), with the readings already inside the drone's box dropped (NaN)."""
    if span_s < params.min_span_s:
        old_world = np.full_like(old_world, np.nan)  # no motion from a span this short
    u_world = motions(new_world, old_world, span_s, params)
    points, u = to_body(new_world, pose), to_body(u_world, pose, translate=False)
    # A reading inside the box already is DEGAGE's growth term on a column an edge has
    # just covered (it reads as touching), or a contact nothing can undo: not a target.
    inside = (np.abs(points) <= params.box_half_m).all(axis=1)
    points[inside] = np.nan
    return points, u


def react(
    new_world: np.ndarray,
    old_world: np.ndarray,
    span_s: float,
    pose: Pose,
    v0_m_s: float,
    v_m_s: float,
    slow_factor: float,
    yaw_rate_rad_s: float,
    reaction_s: float,
    brake_m_s2: float,
    params: ClosingParams,
) -> tuple[float, float | None]:
    """(the speed to fly, the first hit at the asked speed ``v_m_s`` in s or None) for the
    newest grid's points ``new_world`` against the older ``old_world`` (module doc).
    ``v0_m_s``: the speed flown now; candidates: ``v_m_s``, ``slow_factor`` of it, a stop,
    a back-off at ``back_m_s``."""
    points, u = moving_points(new_world, old_world, span_s, pose, params)
    v_ask = max(v_m_s, -params.back_m_s)
    candidates = [v_ask]
    for v in (slow_factor * v_ask, 0.0, -params.back_m_s):
        if v < candidates[-1] - 1e-9:
            candidates.append(v)
    t_end = reaction_s + max(abs(v0_m_s), 0.0) / brake_m_s2 + params.horizon_s
    hits = [first_hit(points, u, v0_m_s, v, yaw_rate_rad_s, t_end, reaction_s, brake_m_s2,
                      params) for v in candidates]  # fmt: skip
    return candidates[choose_speed(candidates, hits)], hits[0]

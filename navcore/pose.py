"""A drone's pose as both runtimes report it to the VLM module."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Pose:
    """Local NED position (m, origin at home) and heading (deg clockwise from north)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_deg: float

    @property
    def altitude_m(self) -> float:
        """Height above home, m."""
        return -self.down_m


def is_finite(pose: Pose) -> bool:
    """Every coordinate and the heading are finite numbers (a lost estimate is not)."""
    return all(math.isfinite(x) for x in (pose.north_m, pose.east_m, pose.down_m, pose.yaw_deg))


def heading_error_deg(a_deg: float, b_deg: float) -> float:
    """The smaller angle between two headings, deg in [0, 180]."""
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


def off_target(pose: Pose, target: Pose) -> tuple[float, float]:
    """How far ``pose`` is from ``target``: (metres in 3-D, degrees of heading)."""
    metres = ((pose.north_m - target.north_m) ** 2 + (pose.east_m - target.east_m) ** 2
              + (pose.down_m - target.down_m) ** 2) ** 0.5  # fmt: skip
    return metres, heading_error_deg(pose.yaw_deg, target.yaw_deg)


def primitive_timeout_s(
    start: Pose, target: Pose, speed_m_s: float, yaw_rate_deg_s: float, margin_s: float
) -> float:
    """How long a flight primitive from ``start`` to ``target`` may take before it is
    given up: the move at ``speed_m_s``, the turn at ``yaw_rate_deg_s``, plus a margin.
    Both runtimes' executors size their timeouts with it."""
    metres, degrees = off_target(start, target)
    return metres / speed_m_s + degrees / yaw_rate_deg_s + margin_s

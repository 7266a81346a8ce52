"""Conversions between MAVLink's local NED frame and the PyBullet world frame.

The PyBullet world is z-up with x pointing north and y pointing west (right-handed), and
its origin is the local NED origin (the drone's home, at the start of the road). Yaw in
NED turns clockwise seen from above; yaw in the world frame turns counter-clockwise.
"""

from __future__ import annotations

import numpy as np


def ned_to_world(position_ned: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    n, e, d = position_ned
    return np.array([n, -e, -d], dtype=float)


def world_to_ned(position_world: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    x, y, z = position_world
    return np.array([x, -y, -z], dtype=float)


def yaw_ned_to_world(yaw_ned_rad: float) -> float:
    return -yaw_ned_rad


def yaw_world_to_ned(yaw_world_rad: float) -> float:
    return -yaw_world_rad

"""What the world holds around the drone, for tests that judge where a pilot left it (the
test may read the world; the perception pilot cannot)."""

from __future__ import annotations

import math

import numpy as np

from sitl_bridge.world import WorldSpec


def clear_ahead_m(
    world: WorldSpec, north: float, east: float, yaw_deg: float, half_m: float
) -> float:
    """Metres ahead of the drone, along its heading, to the first static obstacle within
    ``half_m`` of its track (the test may read the world; the pilot cannot)."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    boxes = [o for o in world.obstacles if not o.moving]
    for d in np.arange(0.0, 12.0, 0.1):
        for lat in (-half_m, 0.0, half_m):
            x, y = north + d * c - lat * s, -(east + d * s + lat * c)  # world y is west
            for o in boxes:
                cy, sy = math.cos(o.yaw), math.sin(o.yaw)
                lx, ly = (x - o.x) * cy + (y - o.y) * sy, -(x - o.x) * sy + (y - o.y) * cy
                if abs(lx) <= o.size[0] / 2 and abs(ly) <= o.size[1] / 2:
                    return float(d)
    return math.inf

"""The obstacles of a world and how they stand on its road, as plain data.

An :class:`Obstacle` is a kind, a pose, a size and, for the moving ones, a :class:`Motion`
(:func:`obstacle_pose` gives its pose at a simulated time). The placement helpers put one
on a 1 m-spaced centreline with a free gap left; :func:`_seen_at` draws one obstacle of
the levels' kinds. ``world.py`` (the levels) and ``world_mixes.py`` (the mixes) both
build on them. Frame and units: those of :mod:`sitl_bridge.world`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

# Kinds NavNet's training set holds ("seen"), and kinds held out from it ("novel"): other
# shapes, sizes, colours or textures, and the moving ones. ``panel`` (a partition that
# appears) looks like a wall and is seen; its motion is what is new.
SEEN_KINDS = ("pole", "barrier", "vehicle", "wall", "tree", "bush", "rock", "panel")
NOVEL_KINDS = (
    "trailer", "wire", "thin_pole", "striped_barrier", "road_block", "branch",
    "person", "cart", "van",
)  # fmt: skip
OBSTACLE_KINDS = SEEN_KINDS + NOVEL_KINDS
NOVELTIES = ("seen", "novel")
# patrol: walks a polyline there and back for ever; rise / slide: a partition that comes
# up from the ground or in from the road's edge once the drone is within trigger_m.
MOTION_MODES = ("patrol", "rise", "slide")

TAKEOFF_CLEAR_M = 15.0  # no on-road obstacle reaches into the first 15 m of road
MIN_GAP_M = 2.5  # the narrowest free gap an on-road obstacle may leave
GAP_MARGIN_M = 0.3  # placed gaps are at least MIN_GAP_M + this, so rounding never closes one

# The levels' on-road kinds: their weights, and a few discrete sizes per kind (so
# scene.py can share collision/visual shapes).
_ONROAD_WEIGHTS = {
    "easy": {"pole": 0.35, "barrier": 0.3, "vehicle": 0.25, "wall": 0.1},
    "medium": {"pole": 0.3, "barrier": 0.3, "vehicle": 0.25, "wall": 0.15},
    "hard": {"pole": 0.2, "barrier": 0.25, "vehicle": 0.2, "wall": 0.35},
}
_BARRIER_WIDTHS_M = (1.5, 2.0, 2.5)
_POLE_SIZE = (0.3, 0.3, 3.0)
_VEHICLE_SIZE = (4.2, 1.8, 1.5)
_WALL_THICKNESS_M, _WALL_HEIGHT_M = 0.3, 3.0


def novelty_of(kind: str) -> str:
    """``"novel"`` for kinds held out from NavNet's training set, else ``"seen"``."""
    return "novel" if kind in NOVEL_KINDS else "seen"


@dataclass(frozen=True)
class Motion:
    """Kinematic motion, a pure function of simulated time (see :func:`obstacle_pose`).

    ``patrol``: ``path`` is a world polyline walked there and back at ``speed_m_s``,
    ``phase_m`` along the there-and-back cycle at t = 0. ``rise``: from below the ground
    up to the obstacle's pose at ``speed_m_s``. ``slide``: from ``path[0]`` (the centre's
    start, off the road) to the obstacle's pose at ``speed_m_s``. Rise and slide start when
    the drone first comes within ``trigger_m`` (horizontal) of the obstacle's pose."""

    mode: str
    path: tuple[tuple[float, float], ...] = ()
    speed_m_s: float = 1.0
    phase_m: float = 0.0
    trigger_m: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "path": [list(q) for q in self.path],
            "speed_m_s": self.speed_m_s,
            "phase_m": self.phase_m,
            "trigger_m": self.trigger_m,
        }


@dataclass(frozen=True)
class Obstacle:
    """One object. World frame metres; ``size`` = full extents (sx, sy, sz) in the
    object's own frame (x along ``yaw``); the base rests on the ground (z = 0).

    ``motion`` None: static. A patrol's (x, y, yaw) is its pose at t = 0; a rising or
    sliding partition's is where it ends up. ``group``: obstacles of one dead-end cluster
    share it (planners treat them as one)."""

    kind: str
    x: float
    y: float
    yaw: float
    size: tuple[float, float, float]
    on_road: bool
    motion: Motion | None = None
    group: int | None = None

    @property
    def novel(self) -> bool:
        return self.kind in NOVEL_KINDS

    @property
    def moving(self) -> bool:
        return self.motion is not None

    def pose_at(self, t_s: float, t_trigger_s: float | None = None) -> tuple[float, ...]:
        """(x, y, z, yaw) at simulated time ``t_s``; see :func:`obstacle_pose`."""
        return obstacle_pose(self, t_s, t_trigger_s)

    def corners(self) -> np.ndarray:
        """The footprint's four corners in the world frame, shape (4, 2), metres."""
        hx, hy = self.size[0] / 2.0, self.size[1] / 2.0
        local = np.array([[hx, hy], [hx, -hy], [-hx, -hy], [-hx, hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.array([self.x, self.y])


# -- motion ----------------------------------------------------------------------------

_BURIED_M = 0.05  # a risen partition waits this far below the ground's surface


@lru_cache(maxsize=4096)
def _path_cumlen(path: tuple[tuple[float, float], ...]) -> tuple[float, ...]:
    out = [0.0]
    for (ax, ay), (bx, by) in zip(path[:-1], path[1:], strict=True):
        out.append(out[-1] + math.hypot(bx - ax, by - ay))
    return tuple(out)


def obstacle_pose(
    o: Obstacle, t_s: float, t_trigger_s: float | None = None
) -> tuple[float, float, float, float]:
    """World (x, y, z of the base, yaw) of ``o`` at simulated time ``t_s`` (s).

    Static: its own pose. Patrol: a pure function of ``t_s``. Rise / slide: waiting
    (buried / off the road) until ``t_trigger_s`` (None: not triggered yet), then moving
    at ``speed_m_s`` to the obstacle's pose and staying there."""
    m = o.motion
    if m is None:
        return (o.x, o.y, 0.0, o.yaw)
    if m.mode == "patrol":
        cum = _path_cumlen(m.path)
        length = cum[-1]
        d = (m.phase_m + m.speed_m_s * t_s) % (2.0 * length)
        back = d > length
        u = 2.0 * length - d if back else d
        i = min(max(bisect.bisect_right(cum, u) - 1, 0), len(cum) - 2)
        (ax, ay), (bx, by) = m.path[i], m.path[i + 1]
        seg = cum[i + 1] - cum[i]
        f = (u - cum[i]) / seg if seg > 0.0 else 0.0
        yaw = math.atan2(by - ay, bx - ax) + (math.pi if back else 0.0)
        return (ax + f * (bx - ax), ay + f * (by - ay), 0.0, yaw)
    moved = 0.0 if t_trigger_s is None else max(0.0, m.speed_m_s * (t_s - t_trigger_s))
    if m.mode == "rise":
        depth = o.size[2] + _BURIED_M
        return (o.x, o.y, -depth + min(depth, moved), o.yaw)
    (x0, y0) = m.path[0]
    dist = math.hypot(o.x - x0, o.y - y0)
    f = 1.0 if dist <= 0.0 else min(1.0, moved / dist)
    return (x0 + f * (o.x - x0), y0 + f * (o.y - y0), 0.0, o.yaw)


def advance_patrol(o: Obstacle, fraction: float) -> Obstacle:
    """``o`` with its patrol started ``fraction`` of a there-and-back cycle later (its
    t = 0 pose moved to match); static, rising and sliding obstacles are returned as they
    are. The same world at several fractions pairs flights over where the walkers and
    vehicles are when the drone arrives, which a seed alone fixes once."""
    if not (math.isfinite(fraction) and 0.0 <= fraction < 1.0):
        raise ValueError(f"fraction must be in [0, 1), got {fraction}")
    m = o.motion
    if m is None or m.mode != "patrol" or fraction == 0.0:
        return o
    cycle_m = 2.0 * _path_cumlen(m.path)[-1]
    moved = replace(o, motion=replace(m, phase_m=(m.phase_m + fraction * cycle_m) % cycle_m))
    x, y, _, yaw = obstacle_pose(moved, 0.0)
    return replace(moved, x=x, y=y, yaw=yaw)


def _frame_at(line: np.ndarray, s: float) -> tuple[np.ndarray, float]:
    """Point and heading at arc length s on a 1 m-spaced polyline."""
    i = min(int(s), len(line) - 2)
    d = line[i + 1] - line[i]
    return line[i] + d * (s - i), math.atan2(d[1], d[0])


def _place(line: np.ndarray, s: float, lateral: float, heading: float) -> tuple[float, float]:
    p, h = _frame_at(line, s)
    # Right of the direction of travel is the heading turned clockwise by 90 deg.
    return (float(p[0] + lateral * math.sin(h)), float(p[1] - lateral * math.cos(h)))


def _across_extent(size: tuple[float, float, float], yaw_rel: float) -> float:
    """Width of a rotated footprint measured across the road."""
    return abs(size[0] * math.sin(yaw_rel)) + abs(size[1] * math.cos(yaw_rel))


def _lateral_with_gap(rng: np.random.Generator, half_w: float, across: float) -> float:
    """A lateral centre (right-positive) that keeps one free gap >= MIN_GAP_M + margin."""
    g = MIN_GAP_M + GAP_MARGIN_M
    lo, hi = -half_w + across / 2.0, half_w - across / 2.0
    if rng.random() < 0.5:  # gap on the left: the object sits to the right
        return float(rng.uniform(min(lo + g, hi), hi))
    return float(rng.uniform(lo, max(hi - g, lo)))


def _seen_at(
    rng: np.random.Generator, line: np.ndarray, width: float, s: float, kind: str
) -> Obstacle:
    """One on-road obstacle of a seen kind at arc length ``s`` (the levels' draws, in the
    levels' order: changing them changes every level's worlds)."""
    half_w = width / 2.0
    _, heading = _frame_at(line, s)
    yaw_rel = 0.0
    if kind == "pole":
        size = _POLE_SIZE
    elif kind == "barrier":
        size = (0.5, float(rng.choice(_BARRIER_WIDTHS_M)), 1.0)
    elif kind == "vehicle":
        size = _VEHICLE_SIZE
        yaw_rel = float(rng.normal(0.0, 0.05)) + (math.pi if rng.random() < 0.5 else 0.0)
    else:  # partition wall: from one edge across most of the road
        gap = float(rng.uniform(MIN_GAP_M + GAP_MARGIN_M, 3.5))
        size = (_WALL_THICKNESS_M, round(width - gap, 2), _WALL_HEIGHT_M)
    across = _across_extent(size, yaw_rel)
    if kind == "wall":
        lateral = (half_w - across / 2.0) * (1.0 if rng.random() < 0.5 else -1.0)
    else:
        lateral = _lateral_with_gap(rng, half_w, across)
    x, y = _place(line, s, lateral, heading)
    return Obstacle(kind, x, y, heading + yaw_rel, size, True)

"""Road geometry: arc length and lateral offset of a world position.

The centreline is a polyline in the PyBullet world frame (x north, y west, metres).
Lateral offsets are positive to the RIGHT of the direction of travel; headings are world
yaw, counter-clockwise from +x, radians.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Road markings (m): edge lines LINE_W_M wide, LINE_INSET_M in from each edge; a dashed
# centre line, DASH_M painted then DASH_M clear.
LINE_W_M, LINE_INSET_M, DASH_M = 0.15, 0.1, 3.0
# A hinted search looks this far along the road either side of the hint (metres); wide
# enough for any drone between two calls, small enough to stay a few microseconds.
_HINT_WINDOW_M = 40.0


@dataclass(frozen=True)
class RoadPoint:
    """Where a point is relative to the road: arc length ``s_m`` from the start (m),
    ``lateral_m`` (m, positive right of travel), ``heading_rad`` of the road there (world)."""

    s_m: float
    lateral_m: float
    heading_rad: float


class Road:
    """A road of constant width along a polyline centreline."""

    def __init__(self, centreline: Sequence[Sequence[float]], width_m: float) -> None:
        pts = np.asarray(centreline, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError("centreline must be at least 2 (x, y) points")
        if width_m <= 0.0:
            raise ValueError(f"width_m must be positive, got {width_m}")
        seg = np.diff(pts, axis=0)
        keep = np.hypot(seg[:, 0], seg[:, 1]) > 1e-9  # repeated points carry no direction
        pts = np.vstack([pts[0], pts[1:][keep]])
        if len(pts) < 2:
            raise ValueError("centreline has no extent")
        seg = np.diff(pts, axis=0)
        self._a = pts[:-1]
        self._seg = seg
        self._len = np.hypot(seg[:, 0], seg[:, 1])
        self._len2 = self._len**2
        self._s0 = np.concatenate([[0.0], np.cumsum(self._len)])
        self._heading = np.arctan2(seg[:, 1], seg[:, 0])
        unit = seg / self._len[:, None]
        self._right = np.stack([unit[:, 1], -unit[:, 0]], axis=1)
        # Plain-float copies for the scalar fast path.
        self._a_list = self._a.tolist()
        self._seg_list = seg.tolist()
        self._len_list = self._len.tolist()
        self._len2_list = self._len2.tolist()
        self._s0_list = self._s0.tolist()
        self._heading_list = self._heading.tolist()
        self._right_list = self._right.tolist()
        self.points = pts
        self.width_m = float(width_m)

    @property
    def length_m(self) -> float:
        """Arc length of the centreline, metres."""
        return float(self._s0[-1])

    @property
    def half_width_m(self) -> float:
        return self.width_m / 2.0

    def project(self, x: float, y: float, hint_s: float | None = None) -> RoadPoint:
        """Nearest point of the centreline to world (x, y).

        ``hint_s`` (m) limits the search to +-40 m of road around it, for callers that
        track a moving point; a hinted answer at the window's edge falls back to a full
        search, so a bad hint costs time, not correctness.
        """
        n = len(self._len)
        lo, hi = 0, n
        if hint_s is not None:
            # Fast path: a few segments around the hint in plain Python (numpy's per-call
            # overhead would dominate at this size), valid when the best is interior.
            c = bisect.bisect_right(self._s0_list, hint_s) - 1
            i, t = self._nearest_py(x, y, max(0, c - 3), min(n, c + 4))
            if (i > max(0, c - 3) or i == 0) and (i < min(n, c + 4) - 1 or i == n - 1):
                return self._point(x, y, i, t)
            lo = max(0, int(np.searchsorted(self._s0, hint_s - _HINT_WINDOW_M)) - 1)
            hi = min(len(self._len), int(np.searchsorted(self._s0, hint_s + _HINT_WINDOW_M)) + 1)
        i, t = self._nearest(x, y, lo, hi)
        if hint_s is not None and (i == lo and lo > 0) or (i == hi - 1 and hi < len(self._len)):
            i, t = self._nearest(x, y, 0, len(self._len))
        return self._point(x, y, i, t)

    def _point(self, x: float, y: float, i: int, t: float) -> RoadPoint:
        ax, ay = self._a_list[i]
        rx, ry = self._right_list[i]
        return RoadPoint(
            self._s0_list[i] + t * self._len_list[i],
            (x - ax) * rx + (y - ay) * ry,
            self._heading_list[i],
        )

    def _nearest_py(self, x: float, y: float, lo: int, hi: int) -> tuple[int, float]:
        best, best_i, best_t = math.inf, lo, 0.0
        for i in range(lo, hi):
            ax, ay = self._a_list[i]
            sx, sy = self._seg_list[i]
            px, py = x - ax, y - ay
            t = min(1.0, max(0.0, (px * sx + py * sy) / self._len2_list[i]))
            dx, dy = px - t * sx, py - t * sy
            d2 = dx * dx + dy * dy
            if d2 < best:
                best, best_i, best_t = d2, i, t
        return best_i, best_t

    def _nearest(self, x: float, y: float, lo: int, hi: int) -> tuple[int, float]:
        a, seg = self._a[lo:hi], self._seg[lo:hi]
        px, py = x - a[:, 0], y - a[:, 1]
        t = np.clip((px * seg[:, 0] + py * seg[:, 1]) / self._len2[lo:hi], 0.0, 1.0)
        dx, dy = px - t * seg[:, 0], py - t * seg[:, 1]
        k = int(np.argmin(dx * dx + dy * dy))
        return lo + k, float(t[k])

    def point_at(self, s_m: float) -> tuple[float, float, float]:
        """World (x, y, heading_rad) of the centreline at arc length ``s_m`` (clamped to
        the road's ends)."""
        s = min(max(float(s_m), 0.0), self.length_m)
        i = min(int(np.searchsorted(self._s0, s, side="right")) - 1, len(self._len) - 1)
        t = (s - self._s0[i]) / self._len[i]
        x, y = self._a[i] + t * self._seg[i]
        return (float(x), float(y), float(self._heading[i]))

    def offset_point(self, s_m: float, lateral_m: float) -> tuple[float, float]:
        """World (x, y) at arc length ``s_m`` and ``lateral_m`` right of the centreline."""
        x, y, h = self.point_at(s_m)
        return (x + lateral_m * math.sin(h), y - lateral_m * math.cos(h))

"""Classical vision for the VLM stand-in's perception pilot: what one front-camera JPEG
shows, from its pixels alone (OpenCV and NumPy; no world, road or obstacle list).

The scene is a road seen from a forward camera with zero pitch: a pinhole of known field of
view (:class:`CameraModel`), the horizon on the middle row. Each pixel is labelled by its
nearest reference colour — asphalt, lane paint, grass, sea, sky — or *other* when none is
near (an obstacle, the cliff, a tree). Below the horizon a ground pixel at row ``r`` lies
``h · f / (r + ½ − H/2)`` m ahead (``h``: the camera's height), so the image gives a
top-down map in the drone's body frame (x ahead, y to the right):

- **free distance per column**: scanning each column up from the bottom, the first run of
  *other* pixels that stands up to the flight band (its top at most ``band_m`` below the
  camera) is an obstacle; its lowest pixel gives its distance. A low run (a barrier, a car
  roof below the drone) is looked past. Nothing: the column is free to the horizon;
- **the road**: per row, the leftmost and rightmost road pixel; an edge counts when grass
  or sea lies beyond it (not the image border or an obstacle). Row centres (both edges, or
  one edge and the road's width measured on rows that show both) give a line
  ``y = y0 + k x``: the road's direction off the nose (atan k) and its centre abeam (y0).

Limitations, by design of a pixel-only pilot: an obstacle of the road's own colour is
road; one that does not touch the ground (a wire, a branch) is not seen; white paint and a
white vehicle look alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

# Reference colours (RGB): what the ground and sky of these scenes are painted with.
GROUND_COLOURS = {
    "asphalt": (72, 72, 78),
    "line": (238, 238, 228),
    "grass": (84, 150, 62),
    "sea": (28, 92, 186),
}
SKY_COLOUR = (178, 206, 235)
ROAD, PAINT, GRASS, SEA, SKY, OTHER = range(6)
_REFERENCE = np.array([*GROUND_COLOURS.values(), SKY_COLOUR], dtype=np.float32)
FAR_M = 30.0  # a column with nothing in it is free this far
SEA_TOL = 20.0


@dataclass(frozen=True)
class CameraModel:
    """The front camera: horizontal field of view (deg), zero pitch and roll."""

    hfov_deg: float = 90.0

    def focal_px(self, width: int) -> float:
        return (width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)


@dataclass(frozen=True)
class VisionParams:
    colour_tol: float = 30.0  # RGB distance to a reference colour (JPEG at quality 80)
    min_run_px: int = 3  # an obstacle is at least this many pixels tall in its column
    band_m: float = 0.3  # an obstacle whose top is this close below the camera counts
    road_rows_max_m: float = 12.0  # road rows beyond this are too coarse to fit
    default_width_m: float = 7.0  # a road's width when no row shows both edges
    min_road_rows: int = 6
    min_road_px: int = 150  # fewer road-coloured pixels than this: no road in view


@dataclass(frozen=True)
class Scene:
    """What one image shows. Body frame, metres: x ahead, y to the right.

    ``block_m[c]``: distance to the first obstacle in column ``c`` (``FAR_M`` if none);
    ``ray[c]``: that column's lateral slope y / x. ``road_dir_deg``: the road's direction
    off the nose (> 0: it runs to the right), ``road_centre_m``: its centre abeam (> 0:
    right of the drone), ``road_width_m``; all three None when no road is seen.
    ``road_left_share``: the share of road pixels in the left half (None: none at all)."""

    block_m: np.ndarray
    ray: np.ndarray
    road_dir_deg: float | None
    road_centre_m: float | None
    road_width_m: float | None
    road_left_share: float | None
    near_fill: float  # share of the columns blocked within 2.5 m
    ground_from_m: float  # the nearest ground the camera sees (the bottom row)

    @property
    def has_road(self) -> bool:
        return self.road_dir_deg is not None

    def nearest_in_lane(self, y: float, clearance_m: float) -> float:
        """Distance to the nearest obstacle seen within ``clearance_m`` of lateral ``y``."""
        lateral = self.ray * self.block_m
        hit = (np.abs(lateral - y) < clearance_m) & (self.block_m < FAR_M)
        return float(self.block_m[hit].min()) if hit.any() else FAR_M

    def lane_free(self, y: float, reach_m: float, clearance_m: float) -> bool | None:
        """Whether a lane at lateral ``y`` (m) is free to ``reach_m`` ahead: no obstacle
        seen within ``clearance_m`` of it. What a nearer obstacle hides beside it (the
        side of a long vehicle, the ground behind a wall) counts as free: the next image,
        after the move, shows it. None: the lane is not in view that far."""
        x0 = max(self.ground_from_m, abs(y) + clearance_m)
        if x0 >= reach_m - 0.5:
            return None
        lateral = self.ray * self.block_m
        near = (self.block_m < reach_m) & (np.abs(lateral - y) < clearance_m)
        return not bool(near.any())


def labels(rgb: np.ndarray, tol: float) -> np.ndarray:
    """Per pixel: ROAD, PAINT, GRASS, SEA, SKY or OTHER (nearest reference colour)."""
    d = np.linalg.norm(rgb[:, :, None, :].astype(np.float32) - _REFERENCE, axis=3)
    out = np.argmin(d, axis=2).astype(np.int8)
    out[np.min(d, axis=2) > tol] = OTHER
    # The sea is one flat colour (JPEG keeps it within ~20) and a blue vehicle's shaded
    # face comes within ~35 of it: a tighter match keeps the vehicle an obstacle.
    out[(out == SEA) & (d[:, :, SEA] > SEA_TOL)] = OTHER
    return out


def analyse(rgb: np.ndarray, altitude_m: float, camera: CameraModel | None = None,
            params: VisionParams | None = None) -> Scene:  # fmt: skip
    """The scene in one RGB uint8 image taken at ``altitude_m`` above the ground."""
    cam, q = camera or CameraModel(), params or VisionParams()
    h_px, w_px = rgb.shape[:2]
    f = cam.focal_px(w_px)
    horizon = h_px / 2.0
    lab = labels(rgb, q.colour_tol)
    rows = np.arange(h_px) + 0.5 - horizon  # > 0 below the horizon
    ray = (np.arange(w_px) + 0.5 - w_px / 2.0) / f
    with np.errstate(divide="ignore"):
        dist = np.where(rows > 0, altitude_m * f / np.maximum(rows, 1e-9), np.inf)
    block = np.full(w_px, FAR_M)
    other = lab == OTHER
    first_ground = int(np.argmax(rows > 0))
    for c in range(w_px):
        block[c] = _column_block(other[:, c], dist, first_ground, f, q)
    centre, direction, width, left_share = _road(lab, dist, ray, q)
    near = float(np.mean(block < 2.5))
    return Scene(block, ray, direction, centre, width, left_share, near, float(dist[-1]))


def _column_block(col: np.ndarray, dist: np.ndarray, first_ground: int, f: float,
                  q: VisionParams) -> float:  # fmt: skip
    """Distance to the first obstacle standing up to the flight band in one column."""
    r = col.size - 1
    while r >= first_ground:
        if not col[r]:
            r -= 1
            continue
        bottom = r
        while r >= 0 and col[r]:
            r -= 1
        top = r + 1  # the run is rows top..bottom
        if bottom - top + 1 >= q.min_run_px:
            x = float(dist[bottom])
            # Row of a point band_m below the camera at that distance: the run's top must
            # reach it for the obstacle to stand in the flight band.
            band_row = col.size / 2.0 + f * q.band_m / x - 0.5
            if top <= band_row + 1.0:
                return min(x, FAR_M)
    return FAR_M


def _road(lab: np.ndarray, dist: np.ndarray, ray: np.ndarray, q: VisionParams
          ) -> tuple[float | None, float | None, float | None, float | None]:  # fmt: skip
    """(centre abeam m, direction deg, width m, left share) of the road, from its rows."""
    road = (lab == ROAD) | (lab == PAINT)
    ground_off = (lab == GRASS) | (lab == SEA)
    w = lab.shape[1]
    cols = np.flatnonzero(road.any(axis=0))
    left_share = None
    if road.sum() >= q.min_road_px:
        left_share = float(road[:, : w // 2].sum() / road.sum())
    spans: list[tuple[float, float | None, float | None]] = []
    for r in np.flatnonzero((dist <= q.road_rows_max_m) & road.any(axis=1)):
        on = np.flatnonzero(road[r])
        lo, hi = int(on[0]), int(on[-1])
        x = float(dist[r])
        left = x * ray[lo] if lo >= 4 and ground_off[r, lo - 4 : lo].any() else None
        right = x * ray[hi] if hi <= w - 5 and ground_off[r, hi + 1 : hi + 5].any() else None
        spans.append((x, left, right))
    if len(spans) < q.min_road_rows or cols.size == 0:
        return None, None, None, left_share
    both = [b - a for _, a, b in spans if a is not None and b is not None]
    width = float(np.median(both)) if len(both) >= 3 else q.default_width_m
    centres: list[tuple[float, float]] = []
    for x, a, b in spans:
        if a is not None and b is not None:
            centres.append((x, (a + b) / 2.0))
        elif a is not None:
            centres.append((x, a + width / 2.0))
        elif b is not None:
            centres.append((x, b - width / 2.0))
    xs, ys = [c[0] for c in centres], [c[1] for c in centres]
    if len(xs) < q.min_road_rows:
        return None, None, width, left_share
    k, y0 = np.polyfit(np.asarray(xs), np.asarray(ys), 1)
    return float(y0), math.degrees(math.atan(float(k))), width, left_share


@lru_cache(maxsize=64)
def analyse_jpeg(jpeg: bytes, altitude_m: float) -> Scene | None:
    """:func:`analyse` on JPEG bytes; None when they do not decode to a colour image.
    Cached: a session's history sends the same images again each round."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None or bgr.ndim != 3 or min(bgr.shape[:2]) < 16:
        return None
    return analyse(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), altitude_m)

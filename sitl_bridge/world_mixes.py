"""Difficulty mixes: worlds that test perception, on the roads of the levels.

A mix keeps the level generator's road (same seed, same road as ``medium``) and its
roadside vegetation, and fills the road with *features* instead of the levels' obstacles.
Features follow one another along the road: the next one starts ``U(15, 30)`` m of road
after the end of the last one (a point feature ends where it starts; a patrol along the
road or a dead-end cluster ends where its extent does). Each feature is drawn by the mix's
weights:

- ``seen``: one obstacle of the levels' kinds, with ``medium``'s kind weights;
- ``novel``: one held-out kind (trailer, wire, thin pole, striped barrier, road-coloured
  block, overhanging branch), uniformly;
- ``crossing``: a person or a cart walking across the road and back at 0.5-1.5 m/s;
- ``along``: a person or a van walking along the road and back at 0.5-1.5 m/s, over
  8-16 m of road, leaving a gap of >= 2.8 m;
- ``partition``: a panel that rises from the ground or slides in from the edge when the
  drone comes within 8-15 m of it (seeded per panel), leaving a gap of 2.8-3.5 m;
- ``dead_end``: a cluster (two staggered wall sections and two poles, 2.5 m deep)
  blocking the road from one edge, leaving a gap of 2.3-2.8 m at the other.

``verge`` and ``mixed`` also line the outside of curves with tall bushes (2.2-2.6 m, in
the flight band) right at the road's edge: see :func:`verges`.

Every random draw comes from the world's own generator, after the road and before the
vegetation, so the same seed gives the same world.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from sitl_bridge.obstacles import (
    _ONROAD_WEIGHTS,
    GAP_MARGIN_M,
    MIN_GAP_M,
    TAKEOFF_CLEAR_M,
    Motion,
    Obstacle,
    _across_extent,
    _frame_at,
    _lateral_with_gap,
    _place,
    _seen_at,
)

FEATURES = ("seen", "novel", "crossing", "along", "partition", "dead_end")
MIX_FEATURE_WEIGHTS: dict[str, dict[str, float]] = {
    "novel": {"seen": 0.5, "novel": 0.5},
    "dynamic": {"seen": 0.4, "crossing": 0.25, "along": 0.2, "partition": 0.15},
    "verge": {"seen": 0.8, "dead_end": 0.2},
    "mixed": {"seen": 0.3, "novel": 0.25, "crossing": 0.15, "along": 0.1,
              "partition": 0.1, "dead_end": 0.1},
}  # fmt: skip
MIX_SPACING_M = (15.0, 30.0)  # free road between the end of a feature and the next
MIX_VERGES = {"verge": 0.8, "mixed": 0.6}  # share of curves with a verge belt
NOVEL_STATIC_KINDS = ("trailer", "wire", "thin_pole", "striped_barrier", "road_block", "branch")
DEAD_END_GAP_M = (2.3, 2.8)  # the way round a dead-end cluster (the promise: >= 2 m)
DEAD_END_DEPTH_M = 2.5
WALK_SPEED_M_S = (0.5, 1.5)
TRIGGER_M = (8.0, 15.0)
VERGE_CURVATURE = 1.0 / 80.0  # a curve: |curvature| above this (1/m)

# Sizes (full extents, m: along the obstacle's x, across, height); all reach the 2 m band.
TRAILER_SIZE = (4.0, 2.3, 2.15)
WIRE_DIAMETER_M, WIRE_HEIGHT_M = 0.04, 2.0
THIN_POLE_DIAMETERS_M = (0.06, 0.08, 0.1)
STRIPED_WIDTHS_M = (2.0, 2.5, 3.0)
ROAD_BLOCK_SIZES = ((1.0, 1.5, 2.3), (1.5, 2.0, 2.4))
BRANCH_REACHES_M = (1.5, 2.0, 2.5, 3.0)
PERSON_SIZE = (0.45, 0.45, 2.0)
CART_SIZE = (1.2, 0.8, 2.1)
VAN_SIZE = (4.5, 2.0, 2.6)
PANEL_THICKNESS_M, PANEL_HEIGHT_M = 0.3, 3.0
VERGE_BUSH_SIZES = ((1.4, 1.4, 2.2), (1.8, 1.8, 2.6))


def mix_on_road(
    rng: np.random.Generator, line: np.ndarray, width: float, mix: str
) -> list[Obstacle]:
    """The on-road features of ``mix`` along the 1 m-spaced centreline ``line``."""
    weights = MIX_FEATURE_WEIGHTS[mix]
    names, probs = list(weights), np.array(list(weights.values()))
    seen_w = _ONROAD_WEIGHTS["medium"]
    seen_kinds, seen_p = list(seen_w), np.array(list(seen_w.values()))
    length = len(line) - 1
    lo, hi = MIX_SPACING_M
    out: list[Obstacle] = []
    s = TAKEOFF_CLEAR_M + rng.uniform(lo, hi) * 0.5 + 3.0
    group = 0
    while s < length - 25.0:
        feature = str(rng.choice(names, p=probs / probs.sum()))
        if feature == "seen":
            kind = str(rng.choice(seen_kinds, p=seen_p / seen_p.sum()))
            made, s_end = [_seen_at(rng, line, width, s, kind)], s
        elif feature == "novel":
            kind = NOVEL_STATIC_KINDS[int(rng.integers(len(NOVEL_STATIC_KINDS)))]
            made, s_end = [_novel_at(rng, line, width, s, kind)], s
        elif feature == "crossing":
            made, s_end = [_crossing_at(rng, line, width, s)], s
        elif feature == "along":
            made, s_end = _along_at(rng, line, width, s)
        elif feature == "partition":
            made, s_end = [_partition_at(rng, line, width, s)], s
        else:
            made, s_end = _dead_end_at(rng, line, width, s, group), s + DEAD_END_DEPTH_M
            group += 1
        out += made
        s = s_end + float(rng.uniform(lo, hi))
    return out


def _side(rng: np.random.Generator) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def _novel_at(
    rng: np.random.Generator, line: np.ndarray, width: float, s: float, kind: str
) -> Obstacle:
    half_w = width / 2.0
    _, heading = _frame_at(line, s)
    yaw_rel = 0.0
    if kind == "trailer":
        size = TRAILER_SIZE
        yaw_rel = float(rng.normal(0.0, 0.05)) + (math.pi if rng.random() < 0.5 else 0.0)
    elif kind == "wire":  # a wire at flight height from a post at one edge into the road
        gap = float(rng.uniform(MIN_GAP_M + GAP_MARGIN_M, 3.5))
        size = (WIRE_DIAMETER_M * 2.0, round(width - gap, 2), WIRE_HEIGHT_M + 0.1)
    elif kind == "thin_pole":
        d = float(rng.choice(THIN_POLE_DIAMETERS_M))
        size = (d, d, 3.0)
    elif kind == "striped_barrier":
        size = (0.1, float(rng.choice(STRIPED_WIDTHS_M)), 2.25)
    elif kind == "road_block":
        size = ROAD_BLOCK_SIZES[int(rng.integers(len(ROAD_BLOCK_SIZES)))]
    else:  # branch: a trunk on the verge, a limb over the road at flight height
        reach = float(rng.choice(BRANCH_REACHES_M))
        size = (0.8, reach + 0.9, 2.6)
    across = _across_extent(size, yaw_rel)
    if kind == "wire":
        lateral = (half_w - across / 2.0) * _side(rng)
    elif kind == "branch":
        # The footprint runs from 0.9 m off the edge (the trunk) to ``reach`` into the road;
        # the trunk sits at the obstacle's +y (left), so a branch on the right turns round.
        side = _side(rng)
        lateral = (half_w + 0.9 - across / 2.0) * side
        yaw_rel = math.pi if side > 0 else 0.0
    else:
        lateral = _lateral_with_gap(rng, half_w, across)
    x, y = _place(line, s, lateral, heading)
    return Obstacle(kind, x, y, heading + yaw_rel, size, True)


def _patrol(o: Obstacle, path: list[tuple[float, float]], speed: float, phase: float) -> Obstacle:
    motion = Motion("patrol", tuple(path), speed, phase, 0.0)
    with_motion = replace(o, motion=motion)
    x, y, _, yaw = with_motion.pose_at(0.0)
    return replace(with_motion, x=x, y=y, yaw=yaw)


def _crossing_at(rng: np.random.Generator, line: np.ndarray, width: float, s: float) -> Obstacle:
    half_w = width / 2.0
    kind = "person" if rng.random() < 0.6 else "cart"
    size = PERSON_SIZE if kind == "person" else CART_SIZE
    side = _side(rng)
    _, heading = _frame_at(line, s)
    a = _place(line, s, side * (half_w + 1.0), heading)
    b = _place(line, s, -side * (half_w + 1.0), heading)
    speed = round(float(rng.uniform(*WALK_SPEED_M_S)), 2)
    phase = float(rng.uniform(0.0, 2.0 * (width + 2.0)))
    return _patrol(Obstacle(kind, a[0], a[1], 0.0, size, True), [a, b], speed, phase)


def _along_at(
    rng: np.random.Generator, line: np.ndarray, width: float, s: float
) -> tuple[list[Obstacle], float]:
    half_w = width / 2.0
    kind = "person" if rng.random() < 0.5 else "van"
    size = PERSON_SIZE if kind == "person" else VAN_SIZE
    run = float(rng.uniform(8.0, 16.0))
    # 0.2 m for the bow of a long body on a curve (chord sagitta of 4.5 m at R >= 20 m).
    lateral = _lateral_with_gap(rng, half_w, size[1] + 0.2)
    s_end = min(s + run, len(line) - 2.0)
    path = [_place(line, float(v), lateral, 0.0) for v in np.arange(s, s_end + 1e-9, 1.0)]
    speed = round(float(rng.uniform(*WALK_SPEED_M_S)), 2)
    phase = float(rng.uniform(0.0, 2.0 * (s_end - s)))
    o = _patrol(Obstacle(kind, path[0][0], path[0][1], 0.0, size, True), path, speed, phase)
    return [o], s_end + size[0] / 2.0


def _partition_at(rng: np.random.Generator, line: np.ndarray, width: float, s: float) -> Obstacle:
    half_w = width / 2.0
    _, heading = _frame_at(line, s)
    gap = float(rng.uniform(MIN_GAP_M + GAP_MARGIN_M, 3.5))
    size = (PANEL_THICKNESS_M, round(width - gap, 2), PANEL_HEIGHT_M)
    side = _side(rng)
    lateral = (half_w - size[1] / 2.0) * side
    x, y = _place(line, s, lateral, heading)
    trigger = round(float(rng.uniform(*TRIGGER_M)), 2)
    if rng.random() < 0.5:
        motion = Motion("rise", (), round(float(rng.uniform(1.5, 2.5)), 2), 0.0, trigger)
    else:  # slide in from the verge on the panel's own side
        start = _place(line, s, lateral + side * (size[1] + 0.3), heading)
        motion = Motion("slide", (start,), round(float(rng.uniform(1.5, 2.5)), 2), 0.0, trigger)
    return Obstacle("panel", x, y, heading, size, True, motion)


def _dead_end_at(
    rng: np.random.Generator, line: np.ndarray, width: float, s: float, group: int
) -> list[Obstacle]:
    """Two staggered wall sections and two poles closing the road from one edge; the way
    round (>= 2 m) is at the other edge."""
    half_w = width / 2.0
    gap = float(rng.uniform(*DEAD_END_GAP_M))
    side = _side(rng)  # the side the cluster stands on
    blocked = width - gap  # from the edge on ``side`` inwards
    first = round(blocked * float(rng.uniform(0.5, 0.65)), 2)
    second = round(blocked - first + 0.5, 2)  # overlaps the first by 0.5 m, seen from ahead
    out = []
    # Row one at s against the edge; row two DEAD_END_DEPTH_M further, up to the gap.
    for s_row, span, lat in (
        (s, first, side * (half_w - first / 2.0)),
        (s + DEAD_END_DEPTH_M, second, side * (half_w - blocked + second / 2.0)),
    ):
        _, h = _frame_at(line, s_row)
        x, y = _place(line, s_row, lat, h)
        out.append(Obstacle("wall", x, y, h, (0.3, span, 3.0), True, None, group))
    for k in range(2):
        s_pole = s + DEAD_END_DEPTH_M * (0.3 + 0.4 * k)
        lat = side * (half_w - blocked * float(rng.uniform(0.2, 0.8)))
        _, h = _frame_at(line, s_pole)
        x, y = _place(line, s_pole, lat, h)
        out.append(Obstacle("pole", x, y, h, (0.3, 0.3, 3.0), True, None, group))
    return out


def verges(rng: np.random.Generator, line: np.ndarray, width: float, mix: str) -> list[Obstacle]:
    """Tall bushes touching the outside edge of curves (where a late turn drifts), one
    every 1.5 m over 10-25 m of a share ``MIX_VERGES[mix]`` of the curves."""
    share = MIX_VERGES.get(mix)
    if share is None:
        return []
    half_w = width / 2.0
    d = np.diff(line, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    kappa = np.diff(heading)  # per metre: points are 1 m apart
    curved = np.abs(kappa) > VERGE_CURVATURE
    out: list[Obstacle] = []
    i, n = 0, len(kappa)
    while i < n:
        if not curved[i]:
            i += 1
            continue
        j = i
        while j < n and curved[j] and np.sign(kappa[j]) == np.sign(kappa[i]):
            j += 1
        if j - i >= 10 and rng.random() < share:
            # Left turn (kappa > 0, counter-clockwise) drifts right: the outside is right.
            outside = 1.0 if kappa[i] > 0 else -1.0
            run = float(rng.uniform(10.0, 25.0))
            start = float(i + rng.uniform(0.0, max(0.0, j - i - run)))
            size = VERGE_BUSH_SIZES[int(rng.integers(len(VERGE_BUSH_SIZES)))]
            for sb in np.arange(start, min(start + run, j), 1.5):
                _, h = _frame_at(line, float(sb))
                lat = outside * (half_w + size[0] / 2.0 + 0.05)  # footprint just off the road
                x, y = _place(line, float(sb), lat, h)
                out.append(Obstacle("bush", x, y, h, size, False))
        i = j
    return out

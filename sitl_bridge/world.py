"""Seeded "coastline road" worlds, as plain data.

A world is a winding road with a sea on one side and a cliff on the other, roadside
vegetation and rocks, and obstacles standing on the road. Everything here is numbers:
``scene.py`` turns a :class:`WorldSpec` into PyBullet bodies, ``road.py`` measures
positions against its centreline.

Frame: the PyBullet world frame (x north, y west, z up, metres), origin at the start of
the road, which heads +x. Yaw is counter-clockwise from +x, in radians.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

# Obstacles and their placement live in obstacles.py, shared with world_mixes.py; the
# names other modules read from here are re-exported.
from sitl_bridge.obstacles import (
    _ONROAD_WEIGHTS,
    MOTION_MODES,
    OBSTACLE_KINDS,
    TAKEOFF_CLEAR_M,
    Motion,
    Obstacle,
    _frame_at,
    _path_cumlen,
    _place,
    _seen_at,
    advance_patrol,
    novelty_of,
)
from sitl_bridge.obstacles import GAP_MARGIN_M as GAP_MARGIN_M
from sitl_bridge.obstacles import MIN_GAP_M as MIN_GAP_M

# Levels: the original worlds (their generation is frozen: same seed, same bytes).
DIFFICULTIES = ("easy", "medium", "hard")
# Mixes (sitl_bridge.world_mixes): the road of the same seed's level, other on-road content.
MIXES = ("novel", "dynamic", "verge", "mixed")
WORLD_DIFFICULTIES = DIFFICULTIES + MIXES
# Hand-made worlds (tests, collision checks) carry this label instead of a difficulty.
CUSTOM_DIFFICULTY = "custom"
SEA_SIDES = ("left", "right")

MIN_CURVE_RADIUS_M = 25.0  # generator target; the contract promises >= 20 m
VERGE_NEAR_M, VERGE_FAR_M = 1.0, 3.0  # vegetation centres sit this far off the road edge
CLIFF_OFFSET_M = 5.0  # cliff face / sea shore, measured from the road edge

# Mean spacing of on-road obstacles comes from a uniform draw per gap (metres).
_SPACING_M = {"easy": (45.0, 75.0), "medium": (15.0, 30.0), "hard": (10.0, 15.0)}
# A few discrete sizes per kind, so scene.py can share collision/visual shapes.
_TREE_SIZES = ((1.2, 1.2, 4.0), (1.6, 1.6, 5.0), (2.0, 2.0, 6.0))
_BUSH_SIZES = ((0.6, 0.6, 0.5), (0.9, 0.9, 0.7), (1.2, 1.2, 0.9))
_ROCK_SIZES = ((0.6, 0.5, 0.4), (0.9, 0.7, 0.5), (1.2, 1.0, 0.7))
# Side weights for vegetation: trees crowd under the cliff, rocks line the shore.
_VEGETATION_WEIGHTS = {
    "cliff": {"tree": 0.5, "bush": 0.3, "rock": 0.2},
    "sea": {"tree": 0.15, "bush": 0.4, "rock": 0.45},
}


@dataclass(frozen=True)
class WorldSpec:
    """A whole world as data. ``centreline``: world (x, y) points about 1 m apart, from
    (0, 0) heading +x. ``sea_side``: which side of the direction of travel has the sea."""

    seed: int
    difficulty: str
    road_width_m: float
    centreline: tuple[tuple[float, float], ...]
    obstacles: tuple[Obstacle, ...]
    sea_side: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "difficulty": self.difficulty,
            "road_width_m": self.road_width_m,
            "sea_side": self.sea_side,
            "centreline": [list(p) for p in self.centreline],
            "obstacles": [self._obstacle_dict(o) for o in self.obstacles],
        }

    def _obstacle_dict(self, o: Obstacle) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": o.kind,
            "x": o.x,
            "y": o.y,
            "yaw": o.yaw,
            "size": list(o.size),
            "on_road": o.on_road,
        }
        # Levels' JSON stays byte for byte what it was: the new keys appear only in mixes
        # or where they say something (a novel kind, a motion, a cluster).
        if self.difficulty in MIXES or o.novel:
            d["novelty"] = novelty_of(o.kind)
        if o.motion is not None:
            d["motion"] = o.motion.to_dict()
        if o.group is not None:
            d["group"] = o.group
        return d

    @classmethod
    def from_dict(cls, d: Any) -> WorldSpec:
        """Rebuild a spec from :meth:`to_dict` output. Raises ValueError on bad input."""
        if not isinstance(d, dict):
            raise ValueError(f"world spec must be a dict, got {type(d).__name__}")
        missing = {"seed", "difficulty", "road_width_m", "sea_side", "centreline", "obstacles"}
        missing -= d.keys()
        if missing:
            raise ValueError(f"world spec is missing keys: {sorted(missing)}")
        seed = d["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed must be an int, got {seed!r}")
        difficulty = d["difficulty"]
        if difficulty not in (*WORLD_DIFFICULTIES, CUSTOM_DIFFICULTY):
            raise ValueError(f"unknown difficulty {difficulty!r}")
        width = _number(d["road_width_m"], "road_width_m")
        if width <= 0.0:
            raise ValueError(f"road_width_m must be positive, got {width}")
        if d["sea_side"] not in SEA_SIDES:
            raise ValueError(f"sea_side must be 'left' or 'right', got {d['sea_side']!r}")
        raw_line = d["centreline"]
        if not isinstance(raw_line, list | tuple) or len(raw_line) < 2:
            raise ValueError("centreline must be a list of at least 2 (x, y) points")
        centreline = tuple(_point(p, i) for i, p in enumerate(raw_line))
        if not isinstance(d["obstacles"], list | tuple):
            raise ValueError("obstacles must be a list")
        obstacles = tuple(_obstacle(o, i) for i, o in enumerate(d["obstacles"]))
        return cls(seed, difficulty, width, centreline, obstacles, d["sea_side"])

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"))

    @classmethod
    def from_json(cls, s: str) -> WorldSpec:
        try:
            d = json.loads(s)
        except json.JSONDecodeError as e:
            raise ValueError(f"world spec is not valid JSON: {e}") from e
        return cls.from_dict(d)


def _number(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


def _point(p: Any, i: int) -> tuple[float, float]:
    if not isinstance(p, list | tuple) or len(p) != 2:
        raise ValueError(f"centreline[{i}] must be an (x, y) pair, got {p!r}")
    return (_number(p[0], f"centreline[{i}].x"), _number(p[1], f"centreline[{i}].y"))


def _obstacle(o: Any, i: int) -> Obstacle:
    where = f"obstacles[{i}]"
    if not isinstance(o, dict):
        raise ValueError(f"{where} must be a dict")
    missing = {"kind", "x", "y", "yaw", "size", "on_road"} - o.keys()
    if missing:
        raise ValueError(f"{where} is missing keys: {sorted(missing)}")
    if o["kind"] not in OBSTACLE_KINDS:
        raise ValueError(f"{where}.kind must be one of {OBSTACLE_KINDS}, got {o['kind']!r}")
    size = o["size"]
    if not isinstance(size, list | tuple) or len(size) != 3:
        raise ValueError(f"{where}.size must be (sx, sy, sz)")
    sx, sy, sz = (_number(v, f"{where}.size") for v in size)
    if min(sx, sy, sz) <= 0.0:
        raise ValueError(f"{where}.size must be positive, got {size!r}")
    if not isinstance(o["on_road"], bool):
        raise ValueError(f"{where}.on_road must be a bool")
    if "novelty" in o and o["novelty"] != novelty_of(o["kind"]):
        # Novelty belongs to the kind: a spec cannot smuggle a held-out kind in as seen.
        raise ValueError(
            f"{where}.novelty is {o['novelty']!r} but kind {o['kind']!r} is "
            f"{novelty_of(o['kind'])!r}"
        )
    group = o.get("group")
    if group is not None and (isinstance(group, bool) or not isinstance(group, int)):
        raise ValueError(f"{where}.group must be an int")
    motion = _motion(o["motion"], where) if o.get("motion") is not None else None
    return Obstacle(
        o["kind"],
        _number(o["x"], f"{where}.x"),
        _number(o["y"], f"{where}.y"),
        _number(o["yaw"], f"{where}.yaw"),
        (sx, sy, sz),
        o["on_road"],
        motion,
        group,
    )


def _motion(m: Any, where: str) -> Motion:
    where = f"{where}.motion"
    if not isinstance(m, dict):
        raise ValueError(f"{where} must be a dict")
    if m.get("mode") not in MOTION_MODES:
        raise ValueError(f"{where}.mode must be one of {MOTION_MODES}, got {m.get('mode')!r}")
    raw = m.get("path", [])
    if not isinstance(raw, list | tuple):
        raise ValueError(f"{where}.path must be a list of (x, y) points")
    path = tuple(_point(q, i) for i, q in enumerate(raw))
    speed = _number(m.get("speed_m_s"), f"{where}.speed_m_s")
    if speed <= 0.0:
        raise ValueError(f"{where}.speed_m_s must be positive, got {speed}")
    phase = _number(m.get("phase_m", 0.0), f"{where}.phase_m")
    trigger = _number(m.get("trigger_m", 0.0), f"{where}.trigger_m")
    if trigger < 0.0:
        raise ValueError(f"{where}.trigger_m must be >= 0, got {trigger}")
    mode = m["mode"]
    if mode == "patrol" and (len(path) < 2 or _path_cumlen(path)[-1] <= 0.0):
        raise ValueError(f"{where}: a patrol needs a path of at least 2 distinct points")
    if mode == "slide" and len(path) != 1:
        raise ValueError(f"{where}: a slide needs its start point as a 1-point path")
    return Motion(mode, path, speed, phase, trigger)


# -- generation ------------------------------------------------------------------------


def _centreline(rng: np.random.Generator, length_m: float) -> np.ndarray:
    """Points 1 m apart. Curvature is piecewise constant with linear ramps between
    pieces; |curvature| <= 1/MIN_CURVE_RADIUS_M everywhere, and the heading stays within
    ~60 deg of north so the road never folds back onto itself."""
    n = int(math.ceil(length_m)) + 1
    kappa = np.zeros(n - 1)
    i = 30  # a straight start: takeoff zone plus some run-up
    k_prev = 0.0
    heading = 0.0
    while i < n - 1:
        piece = int(rng.uniform(25.0, 90.0))
        if rng.random() < 0.3:
            k_next = 0.0
        else:
            k_next = float(
                rng.choice((-1.0, 1.0)) * rng.uniform(1.0 / 150.0, 1.0 / MIN_CURVE_RADIUS_M)
            )
        # Steer back towards north when the heading wanders too far.
        if abs(heading) > 0.6 and k_next * heading > 0.0:
            k_next = -k_next
        ramp = 8
        for j in range(piece):
            if i >= n - 1:
                break
            k = k_prev + (k_next - k_prev) * min(1.0, (j + 1) / ramp)
            if abs(heading) > 1.05 and k * heading > 0.0:
                k = 0.0  # hard stop on the heading bound
            kappa[i] = k
            heading += k
            i += 1
        k_prev = k_next if abs(heading) <= 1.05 else 0.0
    headings = np.concatenate([[0.0], np.cumsum(kappa)])
    # Chord i -> i+1 follows the mid heading, so consecutive points are exactly 1 m apart.
    mid = 0.5 * (headings[:-1] + headings[1:])
    steps = np.stack([np.cos(mid), np.sin(mid)], axis=1)
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def _on_road(
    rng: np.random.Generator, line: np.ndarray, width: float, difficulty: str
) -> list[Obstacle]:
    lo_gap, hi_gap = _SPACING_M[difficulty]
    weights = _ONROAD_WEIGHTS[difficulty]
    kinds, probs = list(weights), np.array(list(weights.values()))
    length = len(line) - 1
    out: list[Obstacle] = []
    s = TAKEOFF_CLEAR_M + rng.uniform(lo_gap, hi_gap) * 0.5 + 3.0
    while s < length - 5.0:
        kind = str(rng.choice(kinds, p=probs / probs.sum()))
        out.append(_seen_at(rng, line, width, s, kind))
        s += rng.uniform(lo_gap, hi_gap)
    return out


def _vegetation(
    rng: np.random.Generator, line: np.ndarray, width: float, sea_side: str
) -> list[Obstacle]:
    half_w = width / 2.0
    length = len(line) - 1
    out: list[Obstacle] = []
    for side_sign in (1.0, -1.0):  # +1 right, -1 left
        side = "right" if side_sign > 0 else "left"
        weights = _VEGETATION_WEIGHTS["sea" if side == sea_side else "cliff"]
        kinds, probs = list(weights), np.array(list(weights.values()))
        s = float(rng.uniform(0.0, 5.0))
        # Spacing >= 4 m along the road keeps neighbours (<= 2 m across) from overlapping.
        while s < length:
            kind = str(rng.choice(kinds, p=probs / probs.sum()))
            table = {"tree": _TREE_SIZES, "bush": _BUSH_SIZES, "rock": _ROCK_SIZES}[kind]
            size = table[int(rng.integers(len(table)))]
            _, heading = _frame_at(line, s)
            # Round plants face along the road so their square footprint stays off it.
            yaw = float(rng.uniform(-math.pi, math.pi)) if kind == "rock" else heading
            radius = math.hypot(size[0], size[1]) / 2.0 if kind == "rock" else size[0] / 2.0
            off_edge = float(rng.uniform(max(VERGE_NEAR_M, radius + 0.2), VERGE_FAR_M))
            x, y = _place(line, s, side_sign * (half_w + off_edge), heading)
            out.append(Obstacle(kind, x, y, yaw, size, False))
            s += float(rng.uniform(4.0, 9.0))
    return out


def generate_world(seed: int, difficulty: str = "medium", length_m: float = 1000.0) -> WorldSpec:
    """A seeded coastline road of ``length_m`` metres (same seed -> same spec).

    Road 6-8 m wide, curve radius >= 20 m, first 15 m clear of on-road obstacles, every
    on-road obstacle leaves a gap >= 2.5 m (a dead-end cluster of a mix: >= 2 m). A mix
    (``MIXES``) has the same road as the level of the same seed. Raises ValueError on an
    unknown difficulty or a length under 50 m.
    """
    if difficulty not in WORLD_DIFFICULTIES:
        raise ValueError(f"unknown difficulty {difficulty!r}; expected one of {WORLD_DIFFICULTIES}")
    if length_m < 50.0:
        raise ValueError(f"length_m must be >= 50 m, got {length_m}")
    rng = np.random.default_rng(seed)
    width = round(float(rng.uniform(6.0, 8.0)), 2)
    sea_side = str(rng.choice(SEA_SIDES))
    line = _centreline(rng, length_m)
    if difficulty in MIXES:
        from sitl_bridge import world_mixes  # the mixes build on this module's helpers

        on_road = world_mixes.mix_on_road(rng, line, width, difficulty)
        vegetation = _vegetation(rng, line, width, sea_side)
        verges = world_mixes.verges(rng, line, width, difficulty)
        obstacles = on_road + vegetation + verges
    else:
        obstacles = _on_road(rng, line, width, difficulty) + _vegetation(rng, line, width, sea_side)
    centreline = tuple((float(x), float(y)) for x, y in line)
    return WorldSpec(int(seed), difficulty, width, centreline, tuple(obstacles), sea_side)


def with_patrols_advanced(world: WorldSpec, fraction: float) -> WorldSpec:
    """``world`` with every patrolling obstacle ``fraction`` of its cycle further on
    (:func:`~sitl_bridge.obstacles.advance_patrol`); everything else is unchanged."""
    moved = tuple(advance_patrol(o, fraction) for o in world.obstacles)
    return replace(world, obstacles=moved)


def _straight_line(length_m: float) -> tuple[tuple[float, float], ...]:
    return tuple((float(x), 0.0) for x in np.arange(0.0, math.floor(length_m) + 1.0))


def straight_world(
    length_m: float = 200.0, road_width_m: float = 7.0, obstacles: tuple[Obstacle, ...] = ()
) -> WorldSpec:
    """An empty straight road along +x (for tests); sea on the right."""
    return WorldSpec(
        0, CUSTOM_DIFFICULTY, road_width_m, _straight_line(length_m), obstacles, "right"
    )


def wall_world(distance_m: float = 15.0, road_width_m: float = 7.0) -> WorldSpec:
    """A straight road closed by a wall across the full width (and 5 m beyond each edge)
    at ``distance_m`` along +x: flying straight ahead must collide."""
    wall = Obstacle("wall", distance_m, 0.0, 0.0, (0.3, road_width_m + 10.0, 4.0), True)
    return straight_world(max(100.0, distance_m + 50.0), road_width_m, (wall,))

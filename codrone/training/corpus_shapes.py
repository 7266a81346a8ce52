"""The depth corpus's variety-3 shapes: high-contrast patterns, bent thin shapes, lattices.

What a foundation model's training images hold and the first two corpus varieties lack,
each on generic geometry of random size, pose and colour:

- ``striped``: a box, board or post painted in 4-24 stripes (a post 4-16), or a board in
  a checker of cells, the two colours of any hue but far apart in brightness (one dark,
  one light), at any period; boards stand on the ground, lean, or are raised on legs;
- ``bent``: an irregular polyline of thin segments (1.5-12 cm, tapering) that wanders in
  any direction, from the ground or hanging in the air, sometimes forking;
- ``lattice``: a fence of thin uprights and rails with the background showing through.

None of them is a held-out kind's generator or copies one: the stripes' colours, counts
and carriers, the polyline's turns and the lattice's spacing are all drawn at random.
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Callable

import numpy as np
import pybullet as p

# A primitive: (shape, dims, centre xyz in the world, quaternion, rgba), as in depth_corpus.
Prim = tuple[str, tuple[float, ...], tuple[float, float, float], tuple[float, ...], tuple]
Colour = Callable[[np.random.Generator], tuple[float, float, float, float]]
SHAPES_3 = ("striped", "bent", "lattice")


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    q = p.getQuaternionFromEuler((roll, pitch, yaw))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _luma(rgb: tuple[float, ...]) -> float:
    return 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]


def contrast_pair(rng: np.random.Generator, colour: Colour) -> tuple[tuple, tuple]:
    """Two RGBA colours at least 0.45 apart in luma: one from ``colour`` (the corpus's
    draw, which holds near-ground colours), the other dark or light of any hue."""
    first = colour(rng)
    light = _luma(first) < 0.5
    for _ in range(20):
        v = rng.uniform(0.8, 1.0) if light else rng.uniform(0.0, 0.25)
        rgb = colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.0, 1.0), v)
        if abs(_luma(rgb) - _luma(first)) >= 0.45:
            break
    else:  # a saturated colour whose luma stays near the other's: fall back on grey
        rgb = (0.95, 0.95, 0.95) if light else (0.05, 0.05, 0.05)
    second = (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)
    return (first, second) if rng.random() < 0.5 else (second, first)


def _to_world(centre: np.ndarray, quat: tuple[float, ...], local: np.ndarray) -> tuple:
    rot = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    return tuple((centre + rot @ local).tolist())


def _cells(dims: tuple[float, float, float], centre: np.ndarray, quat: tuple[float, ...],
           splits: tuple[int, int, int], pair: tuple[tuple, tuple]) -> list[Prim]:  # fmt: skip
    """The box ``dims`` cut into a grid of ``splits`` cells, coloured alternately."""
    size = np.array(dims) / np.array(splits)
    out: list[Prim] = []
    for i in range(splits[0]):
        for j in range(splits[1]):
            for k in range(splits[2]):
                local = -np.array(dims) / 2.0 + size * (np.array([i, j, k]) + 0.5)
                out.append(("box", tuple(size.tolist()), _to_world(centre, quat, local), quat,
                            pair[(i + j + k) % 2]))  # fmt: skip
    return out


def striped(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """A box, board or post in high-contrast stripes, or a board in a checker."""
    pair = contrast_pair(rng, colour)
    yaw = float(rng.uniform(-math.pi, math.pi))
    carrier = ("box", "board", "board", "post")[int(rng.integers(4))]
    if carrier == "post":
        r, h = _log_uniform(rng, 0.03, 0.4), float(rng.uniform(0.6, 3.5))
        n = int(rng.integers(4, 17))
        quat = _quat(float(rng.normal(0.0, 0.15)), 0.0, yaw)
        base = np.array([x, y, 0.0])
        return [("cylinder", (r, h / n), _to_world(base, quat, np.array([0, 0, h * (k + 0.5) / n])),
                 quat, pair[k % 2]) for k in range(n)]  # fmt: skip
    if carrier == "box":
        dims = (_log_uniform(rng, 0.2, 3.0), _log_uniform(rng, 0.2, 3.0),
                _log_uniform(rng, 0.3, 2.5))  # fmt: skip
        lift = 0.0
    else:
        dims = (_log_uniform(rng, 0.02, 0.25), float(rng.uniform(0.6, 5.0)),
                float(rng.uniform(0.2, 2.0)))  # fmt: skip
        lift = float(rng.uniform(0.2, 1.8)) if rng.random() < 0.6 else 0.0
    roll = float(rng.normal(0.0, 0.35)) if rng.random() < 0.3 else 0.0  # diagonal bands
    quat = _quat(roll, 0.0, yaw)
    centre = np.array([x, y, lift + dims[2] / 2.0])
    if carrier == "board" and rng.random() < 0.35:  # a checker on the board's face
        splits = (1, int(rng.integers(2, 9)), int(rng.integers(2, 5)))
    else:
        axis = int(rng.integers(1, 3)) if carrier == "board" else int(rng.integers(3))
        splits_l = [1, 1, 1]
        splits_l[axis] = int(rng.integers(4, 25))
        splits = (splits_l[0], splits_l[1], splits_l[2])
    prims = _cells(dims, centre, quat, splits, pair)
    if lift > 0.0:  # two legs under the board's ends, of either stripe colour or another
        leg_w, leg_c = _log_uniform(rng, 0.03, 0.12), pair[int(rng.integers(2))]
        c, s = math.cos(yaw), math.sin(yaw)
        for sign in (-1.0, 1.0):
            off = sign * (dims[1] / 2.0 - leg_w)
            prims.append(("box", (leg_w, leg_w, lift), (x - s * off, y + c * off, lift / 2.0),
                          _quat(0.0, 0.0, yaw), leg_c))  # fmt: skip
    return prims


def _along(direction: np.ndarray) -> tuple[float, float, float, float]:
    """The quaternion that turns local +z onto ``direction`` (a unit vector)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    s, c = float(np.linalg.norm(axis)), float(np.dot(z, direction))
    if s < 1e-9:
        return (0.0, 0.0, 0.0, 1.0) if c > 0 else (1.0, 0.0, 0.0, 0.0)
    axis = axis / s
    half = math.atan2(s, c) / 2.0
    return (*(axis * math.sin(half)).tolist(), math.cos(half))  # type: ignore[return-value]


def _polyline(rng: np.random.Generator, start: np.ndarray, heading: np.ndarray, r: float,
              segments: int, paint: tuple) -> tuple[list[Prim], list[tuple]]:  # fmt: skip
    prims: list[Prim] = []
    joints: list[tuple] = []
    point, d = start.copy(), heading / np.linalg.norm(heading)
    for _ in range(segments):
        d = d + rng.normal(0.0, 0.55, 3)
        d = d / np.linalg.norm(d)
        length = _log_uniform(rng, 0.25, 1.6)
        end = point + d * length
        if end[2] < 0.05:  # bounce off the ground: it wanders, it does not dig
            d[2] = abs(d[2])
            end = point + d * length
        mid = tuple(((point + end) / 2.0).tolist())
        prims.append(("cylinder", (r, length), mid, _along(d), paint))
        prims.append(("sphere", (r,), tuple(end.tolist()), (0.0, 0.0, 0.0, 1.0), paint))
        joints.append((end.copy(), d.copy(), r))
        point, r = end, max(0.008, r * float(rng.uniform(0.7, 1.0)))
    return prims, joints


def bent(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """A thin polyline wandering from the ground or hanging in the air, maybe forked."""
    paint = colour(rng)
    r = _log_uniform(rng, 0.015, 0.12)
    grounded = rng.random() < 0.5
    start = np.array([x, y, 0.0 if grounded else float(rng.uniform(0.6, 3.5))])
    yaw = rng.uniform(-math.pi, math.pi)
    heading = np.array([math.cos(yaw), math.sin(yaw), rng.uniform(0.5, 2.0) if grounded
                        else rng.normal(0.0, 0.5)])  # fmt: skip
    prims, joints = _polyline(rng, start, heading, r, int(rng.integers(2, 7)), paint)
    for _ in range(int(rng.integers(0, 3))):  # forks from a joint
        point, d, rj = joints[int(rng.integers(len(joints)))]
        side = np.cross(d, rng.normal(0.0, 1.0, 3))
        more, _ = _polyline(rng, point, d + side, rj * 0.7, int(rng.integers(1, 4)), paint)
        prims.extend(more)
    return prims


def lattice(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """A fence of thin uprights and rails, with gaps the background shows through."""
    width, height = float(rng.uniform(1.0, 5.0)), float(rng.uniform(0.5, 3.0))
    lift = float(rng.uniform(0.2, 1.2)) if rng.random() < 0.3 else 0.0
    gap, bar = float(rng.uniform(0.08, 0.6)), _log_uniform(rng, 0.01, 0.05)
    yaw = float(rng.uniform(-math.pi, math.pi))
    quat = _quat(0.0, 0.0, yaw)
    paint, rail_paint = colour(rng), colour(rng) if rng.random() < 0.5 else None
    centre = np.array([x, y, 0.0])
    prims: list[Prim] = []
    n_up = min(30, max(2, int(width / gap) + 1))
    for k in range(n_up):
        u = -width / 2.0 + width * k / (n_up - 1)
        h = lift + height
        prims.append(("box", (bar, bar, h), _to_world(centre, quat, np.array([0, u, h / 2.0])),
                      quat, paint))  # fmt: skip
    rails = int(rng.integers(1, 4))
    for k in range(rails):  # the top rail, and any others evenly below it
        z = lift + height * (k + 1) / rails
        prims.append(("box", (bar, width, bar * 1.5),
                      _to_world(centre, quat, np.array([0, 0, z])), quat,
                      rail_paint or paint))  # fmt: skip
    return prims


DRAW_3 = {"striped": striped, "bent": bent, "lattice": lattice}

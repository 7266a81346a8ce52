"""The depth corpus's variety 4: upright figures, and shapes against a near backdrop.

What the bench's per-kind split showed the first three varieties lack (docs/edge.md): the
stand-ins read a board or a limb a few metres ahead at the distance of the cliff face
behind it, and read no person at all. A foundation model's images are full of both
situations; ours held them rarely, because the corpus put its shapes on the road, where
the backdrop is mostly far road and sky. Variety 4 adds, on generic geometry drawn at
random:

- ``figure``: an upright composite of a body of any width and height on one to four
  legs, with or without a head and hanging arms, every part its own colour (0.6-2.4 m
  tall): people, animals, bins, signs on a stand all have that outline;
- backdrop frames (:func:`backdrop_layout`): in a share of the frames the shapes stand
  near the verge under the cliff, with the camera turned toward it, or in front of a
  wall of any colour and banding across the view 8-40 m ahead.

None of it calls a held-out kind's generator or the movers' (``tests/test_depth_corpus.py``
checks that for every variety); the figure's proportions are drawn over a range far
wider than any one kind's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from codrone.training.corpus_shapes import Colour, Prim, _log_uniform, _quat, _to_world

SHAPES_4 = ("figure",)
BACKDROP_SHARE = 0.45  # frames of variety 4 laid out against a backdrop
WALL_SHARE = 0.4  # of those: a wall across the view; the rest: the cliff-side verge


def figure(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """An upright composite: a body on legs, maybe a head and arms, each part a colour."""
    yaw = float(rng.uniform(-math.pi, math.pi))
    quat = _quat(0.0, 0.0, yaw)
    base = np.array([x, y, 0.0])
    width, depth = float(rng.uniform(0.2, 0.9)), float(rng.uniform(0.12, 0.6))
    leg_h, body_h = float(rng.uniform(0.15, 1.0)), float(rng.uniform(0.3, 1.1))
    legs = int(rng.choice((1, 2, 2, 2, 4)))
    leg_w = min(_log_uniform(rng, 0.04, 0.2), width / 2.0)
    leg_colour = colour(rng)
    prims: list[Prim] = []
    for k in range(legs):
        u = 0.0 if legs == 1 else (width / 2.0 - leg_w / 2.0) * (1.0 if k % 2 else -1.0)
        v = 0.0 if legs < 4 else (depth / 2.0 - leg_w / 2.0) * (1.0 if k < 2 else -1.0)
        at = _to_world(base, quat, np.array([v, u, leg_h / 2.0]))
        prims.append(("box", (leg_w, leg_w, leg_h), at, quat, leg_colour))
    body_colour = colour(rng)
    centre = np.array([0.0, 0.0, leg_h + body_h / 2.0])
    if rng.random() < 0.5:
        prims.append(("box", (depth, width, body_h), _to_world(base, quat, centre), quat,
                      body_colour))  # fmt: skip
    else:
        prims.append(("cylinder", (width / 2.0, body_h), _to_world(base, quat, centre), quat,
                      body_colour))  # fmt: skip
    top = leg_h + body_h
    if rng.random() < 0.7:
        r = float(rng.uniform(0.3, 0.7)) * min(width, 0.5) / 2.0 + 0.05
        prims.append(("sphere", (r,), _to_world(base, quat, np.array([0.0, 0.0, top + r])),
                      (0.0, 0.0, 0.0, 1.0), colour(rng)))  # fmt: skip
    if rng.random() < 0.5:
        arm_w, arm_l = _log_uniform(rng, 0.03, 0.12), body_h * float(rng.uniform(0.6, 1.1))
        arm_colour = body_colour if rng.random() < 0.5 else colour(rng)
        for sign in (-1.0, 1.0):
            local = np.array([0.0, sign * (width / 2.0 + arm_w / 2.0), top - arm_l / 2.0])
            prims.append(("box", (arm_w, arm_w, arm_l), _to_world(base, quat, local), quat,
                          arm_colour))  # fmt: skip
    return prims


def wall(rng: np.random.Generator, x: float, y: float, heading: float,
         colour: Colour) -> list[Prim]:  # fmt: skip
    """A wall across the view at (x, y), facing back along ``heading``: plain, or in
    bands of two colours (a cliff, a hedge, a building front, a hoarding)."""
    width, height = float(rng.uniform(8.0, 40.0)), float(rng.uniform(2.5, 10.0))
    thick = float(rng.uniform(0.2, 1.0))
    quat = _quat(0.0, 0.0, heading + float(rng.normal(0.0, 0.25)))
    centre = np.array([x, y, 0.0])
    a = colour(rng)
    bands = int(rng.integers(1, 13)) if rng.random() < 0.5 else 1
    b = colour(rng)
    vertical = rng.random() < 0.5
    out: list[Prim] = []
    for k in range(bands):
        if vertical:
            w = width / bands
            local = np.array([0.0, -width / 2.0 + w * (k + 0.5), height / 2.0])
            dims = (thick, w, height)
        else:
            h = height / bands
            local = np.array([0.0, 0.0, h * (k + 0.5)])
            dims = (thick, width, h)
        out.append(("box", dims, _to_world(centre, quat, local), quat, a if k % 2 == 0 else b))
    return out


@dataclass(frozen=True)
class Layout:
    """Where a frame's shapes go: ``across`` (m right of the road's centreline, lo-hi) or
    None for the corpus's usual spread; ``ahead_m`` their distances along the road's
    heading; ``turn_rad`` added to the camera's heading once they are placed;
    ``backdrop`` primitives drawn behind them."""

    across: tuple[float, float] | None
    ahead_m: tuple[float, float]
    turn_rad: float
    backdrop: list[Prim]


def backdrop_layout(
    rng: np.random.Generator, x: float, y: float, heading: float, half_width_m: float,
    cliff_sign: float, cliff_offset_m: float, ahead_m: tuple[float, float], colour: Colour,
) -> Layout:  # fmt: skip
    """A frame's layout for variety 4. ``cliff_sign``: +1 when the cliff is right of the
    road, -1 when left; ``cliff_offset_m``: the cliff face's distance from the road edge."""
    u = rng.random()
    if u >= BACKDROP_SHARE:
        return Layout(None, ahead_m, 0.0, [])
    if u < BACKDROP_SHARE * WALL_SHARE:  # a wall across the view, the shapes before it
        d = float(rng.uniform(8.0, 40.0))
        wx, wy = x + d * math.cos(heading), y + d * math.sin(heading)
        return Layout(None, (ahead_m[0], max(ahead_m[0] + 1.0, d - 1.5)), 0.0,
                      wall(rng, wx, wy, heading, colour))  # fmt: skip
    # The verge under the cliff, the camera turned toward it (right: heading decreases).
    lo, hi = half_width_m + 0.3, half_width_m + cliff_offset_m - 0.5
    across = (lo, hi) if cliff_sign > 0 else (-hi, -lo)
    turn = -cliff_sign * float(rng.uniform(0.15, 0.6))
    return Layout(across, (2.0, min(ahead_m[1], 15.0)), turn, [])

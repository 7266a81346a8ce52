"""The depth corpus's variety 5: things held up off the ground, at and around flight height.

What the frames showed the first four varieties lack (docs/edge.md, "Variety 5"): every
broad stand-in reads a board on legs or a limb reaching over the road at the distance of
the ground row under its lower edge, as if it stood there: about 3x too far for a board
whose lower edge is 0.65 m under the camera. Monocular networks learn that ground-contact
cue first, and the first four varieties rarely held anything to unlearn it on: most of
their shapes stand on the ground, and the raised ones sit low (0.2-1.8 m), where the cue
errs little. A foundation model's images are full of the opposite: road signs, gantries,
shop signs, overhanging boughs, hanging lamps. Variety 5 adds, on generic geometry drawn
at random, with lower edges drawn around the camera's height (0.8-3.2 m):

- ``sign``: a board of any size and thickness, painted plain, banded, striped or in a
  checker, on one post, two posts or none (floating);
- ``gantry``: a beam across, on posts at both ends or held out from one post;
- ``bough``: a post or trunk off to one side with a limb reaching across, carrying
  clumps (boxes or spheres) along it;
- ``hanging``: a box, sphere or cylinder hanging from a thin cord, or floating.

None of it calls a held-out kind's generator or the movers' (``tests/test_depth_corpus.py``
checks that for every variety); sizes, heights, carriers and paint are drawn over ranges
far wider than any one kind's.
"""

from __future__ import annotations

import math

import numpy as np

from codrone.training.corpus_shapes import (
    Colour,
    Prim,
    _cells,
    _log_uniform,
    _quat,
    _to_world,
    contrast_pair,
)

SHAPES_5 = ("sign", "gantry", "bough", "hanging")
LOW_EDGE_M = (0.8, 3.2)  # the lower edge of what is held up: around the camera's 1.6-2.4 m


def _low_edge(rng: np.random.Generator) -> float:
    return float(rng.uniform(*LOW_EDGE_M))


def _post(base: np.ndarray, quat: tuple, u: float, height: float, width: float,
          paint: tuple) -> Prim:  # fmt: skip
    """An upright of ``height`` at local offset ``u`` across the carrier's face."""
    return ("box", (width, width, height), _to_world(base, quat, np.array([0.0, u, height / 2.0])),
            quat, paint)  # fmt: skip


def _painted_board(rng: np.random.Generator, dims: tuple[float, float, float],
                   centre: np.ndarray, quat: tuple, colour: Colour) -> list[Prim]:  # fmt: skip
    """A board plain (a third), in bands or stripes along its width, or in a checker."""
    u = rng.random()
    if u < 0.33:
        return [("box", dims, tuple(centre.tolist()), quat, colour(rng))]
    pair = contrast_pair(rng, colour) if u < 0.8 else (colour(rng), colour(rng))
    if rng.random() < 0.3:
        splits = (1, int(rng.integers(2, 9)), int(rng.integers(2, 5)))
    else:
        splits = (
            (1, int(rng.integers(2, 17)), 1)
            if rng.random() < 0.75
            else (1, 1, int(rng.integers(2, 7)))
        )
    return _cells(dims, centre, quat, splits, pair)


def sign(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """A board held up with its lower edge near flight height, on 0-2 posts."""
    yaw = (
        float(rng.uniform(-math.pi, math.pi)) if rng.random() < 0.4 else float(rng.normal(0.0, 0.5))
    )  # mostly facing +x: the roads start along +x and stay within about 60° of it
    quat = _quat(0.0, 0.0, yaw)
    dims = (_log_uniform(rng, 0.02, 0.3), _log_uniform(rng, 0.4, 4.5),
            _log_uniform(rng, 0.25, 1.6))  # fmt: skip
    low = _low_edge(rng)
    base = np.array([x, y, 0.0])
    centre = np.array(_to_world(base, quat, np.array([0.0, 0.0, low + dims[2] / 2.0])))
    prims = _painted_board(rng, dims, centre, quat, colour)
    posts = int(rng.choice((0, 1, 2, 2)))
    w, paint = _log_uniform(rng, 0.03, 0.15), colour(rng)
    offsets = {0: (), 1: (0.0,), 2: (-dims[1] / 2 + w, dims[1] / 2 - w)}[posts]
    prims += [_post(base, quat, u, low, w, paint) for u in offsets]
    return prims


def gantry(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """A beam across at flight height: on two posts, or held out from one."""
    yaw = float(rng.normal(0.0, 0.6))  # its span along local y: mostly across the road
    quat = _quat(0.0, 0.0, yaw)
    span = float(rng.uniform(2.0, 9.0))
    thick = _log_uniform(rng, 0.05, 0.6)
    low = _low_edge(rng)
    base = np.array([x, y, 0.0])
    beam = (_log_uniform(rng, 0.05, 0.5), span, thick)
    centre = _to_world(base, quat, np.array([0.0, 0.0, low + thick / 2.0]))
    prims = _painted_board(rng, beam, np.array(centre), quat, colour)
    w, paint = _log_uniform(rng, 0.05, 0.3), colour(rng)
    ends = (-span / 2 + w / 2, span / 2 - w / 2)
    for u in ends if rng.random() < 0.6 else ends[int(rng.integers(2)) :][:1]:
        prims.append(_post(base, quat, u, low + thick, w, paint))
    return prims


def bough(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """A trunk off to one side, a limb reaching across it, clumps along the limb."""
    yaw = float(rng.normal(0.0, 0.6))
    quat = _quat(0.0, 0.0, yaw)
    reach = float(rng.uniform(1.5, 6.0))
    side = 1.0 if rng.random() < 0.5 else -1.0
    low = _low_edge(rng)
    base = np.array([x, y, 0.0])
    limb_r = _log_uniform(rng, 0.04, 0.25)
    bark, leaves = colour(rng), colour(rng)
    trunk_w = max(limb_r * 2.0, _log_uniform(rng, 0.1, 0.5))
    top = low + float(rng.uniform(0.5, 2.5))
    prims: list[Prim] = [_post(base, quat, side * reach / 2.0, top, trunk_w, bark)]
    tilt = float(rng.normal(0.0, 0.12))
    limb_quat = _quat(math.pi / 2.0 + tilt, 0.0, yaw)  # the cylinder's axis across the view
    mid = _to_world(base, quat, np.array([0.0, 0.0, low + limb_r]))
    prims.append(("cylinder", (limb_r, reach), mid, limb_quat, bark))
    for _ in range(int(rng.integers(1, 5))):  # clumps hang from the limb, below or around it
        u = float(rng.uniform(-reach / 2.0, reach / 2.0))
        size = _log_uniform(rng, 0.3, 1.6)
        z = max(low + limb_r + float(rng.uniform(-0.6, 0.3)) * size, 0.5 + size / 2.0)
        at = _to_world(base, quat, np.array([float(rng.normal(0.0, 0.2)), u, z]))
        if rng.random() < 0.5:
            dims = (size * float(rng.uniform(0.4, 1.0)), size, size * float(rng.uniform(0.3, 0.8)))
            prims.append(("box", dims, at, quat, leaves))
        else:
            prims.append(("sphere", (size / 2.0,), at, (0.0, 0.0, 0.0, 1.0), leaves))
    return prims


def hanging(rng: np.random.Generator, x: float, y: float, colour: Colour) -> list[Prim]:
    """A box, sphere or cylinder in the air, on a thin cord from above or on nothing."""
    low = _low_edge(rng)
    size = _log_uniform(rng, 0.15, 1.5)
    paint = colour(rng)
    u = rng.random()
    if u < 0.4:
        dims = (size * float(rng.uniform(0.3, 1.0)), size, size * float(rng.uniform(0.3, 1.2)))
        prims: list[Prim] = [
            (
                "box",
                dims,
                (x, y, low + dims[2] / 2.0),
                _quat(0.0, 0.0, float(rng.uniform(-math.pi, math.pi))),
                paint,
            )
        ]
        top = low + dims[2]
    elif u < 0.7:
        prims = [("sphere", (size / 2.0,), (x, y, low + size / 2.0), (0.0, 0.0, 0.0, 1.0), paint)]
        top = low + size
    else:
        h = size * float(rng.uniform(0.5, 2.0))
        prims = [("cylinder", (size / 3.0, h), (x, y, low + h / 2.0), (0.0, 0.0, 0.0, 1.0), paint)]
        top = low + h
    if rng.random() < 0.6:
        cord = float(rng.uniform(0.5, 3.0))
        prims.append(("cylinder", (_log_uniform(rng, 0.005, 0.03), cord),
                      (x, y, top + cord / 2.0), (0.0, 0.0, 0.0, 1.0), colour(rng)))  # fmt: skip
    return prims


DRAW_5 = {"sign": sign, "gantry": gantry, "bough": bough, "hanging": hanging}

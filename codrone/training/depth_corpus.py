"""A broad, domain-randomised RGB → depth corpus for the stand-in depth network.

Depth Anything V2 recognises obstacles it was never shown because it learnt depth from
tens of millions of varied images. This corpus stands in for that variety: the road
scenes of the levels (``easy`` / ``medium`` / ``hard``: the seen kinds and the roadside
vegetation), filled at random poses with procedurally generated shapes of random size,
colour, banding and orientation:

- ``box``: any extents, on the ground, partly sunk (as if rising), tipped over, or raised
  off the ground (floating, or on two to four thin legs: nothing under it but road);
- ``cylinder``: posts of any thickness (from 3 cm across), upright or leaning;
- ``bar``: thin bars and wires (1-6 cm thick) at any angle and height, with or without
  posts at their ends;
- ``panel``: thin boards, on the ground or raised on two legs;
- ``sphere``: on the ground or in the air;
- ``clutter``: heaps of small primitives.

Variety 3 adds high-contrast stripes and checkers, bent thin shapes and lattices
(:mod:`codrone.training.corpus_shapes`) and nearer shapes occluding farther ones; variety 4
upright figures and near backdrops (:mod:`codrone.training.corpus_backdrops`); variety 5
things held up at and around flight height: signs, gantries, boughs, hanging shapes
(:mod:`codrone.training.corpus_overhead`).

Colours are uniform in hue, greys, or (a quarter of them) close to the asphalt and the
other ground colours, so "looks like the road" is not "is the road"; a third of the shapes
are banded in two colours. Lighting varies by a per-frame gain, gamma and colour cast.

What it never holds: the held-out ``novel`` kinds (their generators in
:mod:`sitl_bridge.world_mixes` and their drawing in :mod:`sitl_bridge.scene` are never
called: only the levels' generator is) and any world the evaluation flies: its seeds
(``CORPUS_SEEDS``) lie far above every evaluation, bench, training or documented seed
(all below ``EVALUATION_SEED_CEILING``). ``tests/test_depth_corpus.py`` checks both.
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as p
from tqdm import tqdm

from codrone.training.corpus_backdrops import SHAPES_4, backdrop_layout, figure
from codrone.training.corpus_overhead import DRAW_5, SHAPES_5
from codrone.training.corpus_shapes import DRAW_3, SHAPES_3
from sitl_bridge.camera import PALETTE
from sitl_bridge.frames import yaw_world_to_ned
from sitl_bridge.sim import SimConfig, SimCore
from sitl_bridge.world import CLIFF_OFFSET_M, DIFFICULTIES, WorldSpec, generate_world

CORPUS_SEEDS = tuple(range(60000, 61000))
EVALUATION_SEED_CEILING = 10000  # every world seed flown or benched in the docs is below
SHAPES = ("box", "cylinder", "bar", "panel", "sphere", "clutter")
_SHAPE_WEIGHTS = {
    1: (0.22, 0.14, 0.2, 0.18, 0.1, 0.16),
    2: (0.22, 0.16, 0.22, 0.16, 0.08, 0.16),
    3: (0.12, 0.09, 0.12, 0.08, 0.05, 0.1, 0.22, 0.14, 0.08),  # SHAPES + SHAPES_3
    4: (0.1, 0.08, 0.1, 0.07, 0.04, 0.08, 0.2, 0.12, 0.06, 0.15),  # ... + SHAPES_4
    # ... + SHAPES_5: variety 4's draw at 0.6 of its weight, things held up at 0.4
    5: (0.06, 0.048, 0.06, 0.042, 0.024, 0.048, 0.12, 0.072, 0.036, 0.09,
        0.14, 0.08, 0.1, 0.08),
}  # fmt: skip
VARIETIES = (1, 2, 3, 4, 5)
OCCLUDER_SHARE = 0.3  # variety 3: shapes that get a second one nearer, on about the same ray


@dataclass(frozen=True)
class CorpusConfig:
    """Frames per world, stored sizes (px), the pose draw (m, rad), the shapes per frame
    and the shape ``variety``: 1 is the first broad corpus (``standin_depth_broad``), 2
    adds raised boxes and thinner posts (``random_shape``) and denser frames
    (:meth:`dense`), 3 adds high-contrast stripes and checkers, bent thin shapes and
    lattices (:mod:`codrone.training.corpus_shapes`) and occluding pairs (:meth:`broad3`),
    4 upright figures and backdrops (:meth:`broad4`), 5 things held up at flight height
    (:meth:`broad5`)."""

    frames_per_world: int = 50
    rgb_size: int = 96
    depth_size: int = 48
    world_length_m: float = 300.0
    altitude_m: float = 2.0
    altitude_jitter_m: float = 0.4
    lateral_m: float = 3.0
    yaw_rad: float = 0.6
    max_shapes: int = 8
    empty_share: float = 0.15  # frames with the level's content only
    ahead_m: tuple[float, float] = (0.8, 25.0)
    variety: int = 1
    min_shapes: int = 1

    def __post_init__(self) -> None:
        if self.variety not in VARIETIES:
            raise ValueError(f"variety must be one of {VARIETIES}, got {self.variety}")
        if not 1 <= self.min_shapes <= self.max_shapes:
            raise ValueError(f"need 1 <= min_shapes <= max_shapes, got {self.min_shapes}, "
                             f"{self.max_shapes}")  # fmt: skip

    @classmethod
    def dense(cls, **kw: int) -> CorpusConfig:
        """Variety 2 with 3-12 shapes in nine frames of ten: the frames of the first
        corpus often held one small far shape, a few pixels of supervision."""
        return cls(variety=2, min_shapes=3, max_shapes=12, empty_share=0.1, **kw)

    @classmethod
    def broad3(cls, **kw: int) -> CorpusConfig:
        """Variety 3 at the density of :meth:`dense`."""
        return cls(variety=3, min_shapes=3, max_shapes=12, empty_share=0.1, **kw)

    @classmethod
    def broad4(cls, **kw: int) -> CorpusConfig:
        """Variety 4 (:mod:`codrone.training.corpus_backdrops`) at the same density."""
        return cls(variety=4, min_shapes=3, max_shapes=12, empty_share=0.1, **kw)

    @classmethod
    def broad5(cls, **kw: int) -> CorpusConfig:
        """Variety 5 (:mod:`codrone.training.corpus_overhead`, with variety 4's backdrops)
        at the same density."""
        return cls(variety=5, min_shapes=3, max_shapes=12, empty_share=0.1, **kw)


def corpus_world(seed: int, cfg: CorpusConfig) -> WorldSpec:
    """The road scene of corpus world ``seed``: a level (cycling easy / medium / hard)."""
    if seed < EVALUATION_SEED_CEILING:
        raise ValueError(f"corpus seeds must be >= {EVALUATION_SEED_CEILING}, got {seed}")
    return generate_world(seed, DIFFICULTIES[seed % len(DIFFICULTIES)], cfg.world_length_m)


def random_colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """An RGBA colour: a quarter near a ground colour (mostly the asphalt), some greys,
    the rest any hue at any saturation and brightness."""
    u = rng.random()
    if u < 0.25:
        names = ("asphalt", "asphalt", "asphalt", "grass", "cliff", "sea", "line")
        base = np.array(PALETTE[names[int(rng.integers(len(names)))]], float)
        rgb = np.clip(base + rng.normal(0.0, 10.0, 3), 0, 255) / 255.0
    elif u < 0.4:
        rgb = np.full(3, rng.uniform(0.05, 0.95))
    else:
        rgb = np.array(colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.1, 1.0),
                                           rng.uniform(0.15, 1.0)))  # fmt: skip
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    q = p.getQuaternionFromEuler((roll, pitch, yaw))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


# A primitive: (shape, dims, centre xyz in the world, quaternion, rgba). dims as in scene.
_Prim = tuple[str, tuple[float, ...], tuple[float, float, float], tuple[float, ...], tuple]


def _banded_box(rng, dims, centre, quat, colour) -> list[_Prim]:
    """A box cut into 2-8 bands of two colours along one of its own axes."""
    axis = int(rng.integers(3))
    n = int(rng.integers(2, 9))
    other = random_colour(rng)
    rot = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    out: list[_Prim] = []
    for k in range(n):
        d = list(dims)
        d[axis] = dims[axis] / n
        off = np.zeros(3)
        off[axis] = -dims[axis] / 2.0 + d[axis] * (k + 0.5)
        c = np.array(centre) + rot @ off
        out.append(("box", tuple(d), tuple(c.tolist()), quat, colour if k % 2 else other))
    return out


def random_shape(
    rng: np.random.Generator, x: float, y: float, variety: int = 1
) -> list[_Prim]:
    """One procedural shape standing at (or hanging over) world (x, y): its primitives
    (``variety`` as in :class:`CorpusConfig`; 1 draws exactly as the first corpus did)."""
    kinds = SHAPES + SHAPES_3 if variety >= 3 else SHAPES
    kinds = kinds + SHAPES_4 if variety >= 4 else kinds
    kinds = kinds + SHAPES_5 if variety >= 5 else kinds
    kind = kinds[int(rng.choice(len(kinds), p=_SHAPE_WEIGHTS[variety]))]
    if kind in DRAW_3:
        return DRAW_3[kind](rng, x, y, random_colour)
    if kind in DRAW_5:
        return DRAW_5[kind](rng, x, y, random_colour)
    if kind == "figure":
        return figure(rng, x, y, random_colour)
    colour = random_colour(rng)
    yaw = float(rng.uniform(-math.pi, math.pi))
    banded = rng.random() < 0.33
    if kind == "box":
        dims = (_log_uniform(rng, 0.15, 4.5), _log_uniform(rng, 0.15, 4.5),
                _log_uniform(rng, 0.2, 3.5))  # fmt: skip
        tilt = (rng.normal(0.0, 0.4), rng.normal(0.0, 0.4)) if rng.random() < 0.2 else (0, 0)
        u = rng.random()
        sunk = rng.uniform(0.0, dims[2]) if u < 0.15 else 0.0  # rising
        lift = float(rng.uniform(0.3, 1.6)) if u > 0.8 and variety > 1 else 0.0  # in the air
        quat = _quat(float(tilt[0]), float(tilt[1]), yaw) if not lift else _quat(0, 0, yaw)
        centre = (x, y, lift + dims[2] / 2.0 - sunk)
        prims = (_banded_box(rng, dims, centre, quat, colour) if banded
                 else [("box", dims, centre, quat, colour)])  # fmt: skip
        if not lift:
            return prims
        legs = int(rng.choice((0, 2, 4)))
        c, s = math.cos(yaw), math.sin(yaw)
        leg_colour, leg_w = random_colour(rng), _log_uniform(rng, 0.04, 0.3)
        for k in range(legs):  # under the corners (two: under one end's corners)
            ax = (dims[0] / 2.0 - leg_w / 2.0) * (1.0 if k % 2 else -1.0)
            ay = (dims[1] / 2.0 - leg_w / 2.0) * (1.0 if k < 2 or legs == 2 else -1.0)
            prims.append(("box", (leg_w, leg_w, lift),
                          (x + c * ax - s * ay, y + s * ax + c * ay, lift / 2.0), quat,
                          leg_colour))  # fmt: skip
        return prims
    if kind == "cylinder":
        r_min = 0.03 if variety == 1 else 0.015
        r, h = _log_uniform(rng, r_min, 0.6), float(rng.uniform(0.5, 4.5))
        lean = rng.normal(0.0, 0.25) if rng.random() < 0.3 else 0.0
        prims: list[_Prim] = [("cylinder", (r, h), (x, y, h / 2.0), _quat(lean, 0, yaw), colour)]
        if banded:  # a band of another colour, as on a marker post
            prims.append(("cylinder", (r * 1.05, h * rng.uniform(0.1, 0.4)),
                          (x, y, h * rng.uniform(0.3, 0.8)), _quat(lean, 0, yaw),
                          random_colour(rng)))  # fmt: skip
        return prims
    if kind == "bar":
        r, length = _log_uniform(rng, 0.01, 0.06), float(rng.uniform(1.0, 7.0))
        z = float(rng.uniform(0.3, 3.6))
        # Mostly near-horizontal (wires, rails), any yaw; some at any angle.
        pitch = rng.normal(0.0, 0.25) if rng.random() < 0.6 else rng.uniform(-1.5, 1.5)
        quat = _quat(0.0, math.pi / 2.0 + float(pitch), yaw)  # cylinder axis: local z
        prims = [("cylinder", (r, length), (x, y, z), quat, colour)]
        if rng.random() < 0.5:  # posts under both ends
            axis = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)[:, 2]
            post_r = _log_uniform(rng, 0.02, 0.12)
            post_c = random_colour(rng)
            for sign in (-1.0, 1.0):
                end = np.array([x, y, z]) + sign * axis * length / 2.0
                if end[2] > 0.2:
                    prims.append(("cylinder", (post_r, float(end[2])),
                                  (float(end[0]), float(end[1]), float(end[2]) / 2.0),
                                  (0.0, 0.0, 0.0, 1.0), post_c))  # fmt: skip
        return prims
    if kind == "panel":
        dims = (_log_uniform(rng, 0.02, 0.3), float(rng.uniform(0.5, 6.0)),
                float(rng.uniform(0.3, 3.2)))  # fmt: skip
        lift = float(rng.uniform(0.3, 1.5)) if rng.random() < 0.35 else 0.0
        quat = _quat(0.0, 0.0, yaw)
        centre = (x, y, lift + dims[2] / 2.0)
        prims = (_banded_box(rng, dims, centre, quat, colour) if banded
                 else [("box", dims, centre, quat, colour)])  # fmt: skip
        if lift > 0.0:  # two legs
            c, s = math.cos(yaw), math.sin(yaw)
            for sign in (-1.0, 1.0):
                off = sign * (dims[1] / 2.0 - 0.05)
                prims.append(("box", (0.06, 0.06, lift), (x - s * off, y + c * off, lift / 2.0),
                              quat, random_colour(rng)))  # fmt: skip
        return prims
    if kind == "sphere":
        r = _log_uniform(rng, 0.1, 1.5)
        z = r if rng.random() < 0.6 else float(rng.uniform(r, 3.5))
        return [("sphere", (r,), (x, y, z), (0.0, 0.0, 0.0, 1.0), colour)]
    prims = []
    for _ in range(int(rng.integers(3, 8))):  # clutter: a heap of small things
        cx, cy = x + float(rng.normal(0.0, 0.6)), y + float(rng.normal(0.0, 0.6))
        sub = ("box", "cylinder", "sphere")[int(rng.integers(3))]
        paint = random_colour(rng) if rng.random() < 0.6 else colour
        z0 = float(rng.uniform(0.0, 1.2)) if rng.random() < 0.3 else 0.0
        if sub == "box":
            d = tuple(_log_uniform(rng, 0.1, 0.9) for _ in range(3))
            prims.append(("box", d, (cx, cy, z0 + d[2] / 2.0),
                          _quat(0, 0, float(rng.uniform(-3.14, 3.14))), paint))  # fmt: skip
        elif sub == "cylinder":
            r, h = _log_uniform(rng, 0.05, 0.4), _log_uniform(rng, 0.2, 1.5)
            prims.append(("cylinder", (r, h), (cx, cy, z0 + h / 2.0), (0.0, 0.0, 0.0, 1.0), paint))
        else:
            r = _log_uniform(rng, 0.08, 0.5)
            prims.append(("sphere", (r,), (cx, cy, z0 + r), (0.0, 0.0, 0.0, 1.0), paint))
    return prims


def _radius(prim: _Prim) -> float:
    shape, dims = prim[0], prim[1]
    if shape == "box":
        return 0.5 * math.sqrt(sum(d * d for d in dims))
    if shape == "cylinder":
        return math.hypot(dims[0], dims[1] / 2.0)
    return dims[0]


def _add_body(client: int, prim: _Prim) -> int:
    shape, dims, centre, quat, colour = prim
    if shape == "box":
        kw = {"shapeType": p.GEOM_BOX, "halfExtents": [d / 2.0 for d in dims]}
    elif shape == "cylinder":
        kw = {"shapeType": p.GEOM_CYLINDER, "radius": dims[0], "length": dims[1]}
    else:
        kw = {"shapeType": p.GEOM_SPHERE, "radius": dims[0]}
    visual = p.createVisualShape(rgbaColor=colour, physicsClientId=client, **kw)
    # Visual only: the corpus never steps physics.
    return p.createMultiBody(0.0, -1, visual, centre, quat, physicsClientId=client)


def relight(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per-frame lighting: a gain, a gamma and a colour cast (uint8 in, uint8 out)."""
    x = rgb.astype(np.float32) / 255.0
    x = x ** float(rng.uniform(0.7, 1.4))
    x = x * float(rng.uniform(0.7, 1.25)) * rng.uniform(0.9, 1.1, 3).astype(np.float32)
    return (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _clear(world: WorldSpec, x: float, y: float, margin_m: float) -> bool:
    for ob in world.obstacles:
        reach = 0.5 * math.hypot(ob.size[0], ob.size[1]) + margin_m
        if (ob.x - x) ** 2 + (ob.y - y) ** 2 < reach**2:
            return False
    return True


def _resize(img: np.ndarray, size: int, interp: int) -> np.ndarray:
    return img if img.shape[0] == size else cv2.resize(img, (size, size), interpolation=interp)


def record_corpus_world(seed: int, cfg: CorpusConfig) -> dict[str, np.ndarray]:
    """``cfg.frames_per_world`` (rgb uint8, depth float16 m) pairs in corpus world ``seed``
    (seeded: the same seed gives the same frames)."""
    world = corpus_world(seed, cfg)
    # Varieties 1 and 2 keep the stream their shipped weights were trained on.
    rng = np.random.default_rng([seed, 4242] if cfg.variety < 3 else [seed, 4242, cfg.variety])
    rgbs: list[np.ndarray] = []
    depths: list[np.ndarray] = []
    with SimCore(world, SimConfig()) as sim:
        road, cid = sim.road, sim.client_id
        hw = road.half_width_m
        cliff_sign = 1.0 if world.sea_side == "left" else -1.0  # the cliff: the other side
        while len(rgbs) < cfg.frames_per_world:
            s = float(rng.uniform(0.0, road.length_m - 30.0))
            lat = float(rng.uniform(-cfg.lateral_m, cfg.lateral_m))
            x, y = road.offset_point(s, lat)
            if not _clear(world, x, y, 0.6):
                continue
            heading = road.point_at(s)[2] + float(rng.uniform(-cfg.yaw_rad, cfg.yaw_rad))
            alt = cfg.altitude_m + float(rng.uniform(-cfg.altitude_jitter_m, cfg.altitude_jitter_m))
            bodies = []
            layout = None
            if cfg.variety >= 4:
                layout = backdrop_layout(rng, x, y, heading, hw, cliff_sign, CLIFF_OFFSET_M,
                                         cfg.ahead_m, random_colour)  # fmt: skip
                bodies += [_add_body(cid, prim) for prim in layout.backdrop]
            if rng.random() >= cfg.empty_share:
                for _ in range(int(rng.integers(cfg.min_shapes, cfg.max_shapes + 1))):
                    lo, hi = cfg.ahead_m if layout is None else layout.ahead_m
                    d = lo + (hi - lo) * float(rng.random()) ** 2  # more near than far
                    # Ahead along the camera's heading, spread across the road and verges.
                    if layout is not None and layout.across is not None:
                        across = float(rng.uniform(*layout.across)) - lat  # road -> camera
                    else:
                        across = float(np.clip(rng.normal(0.0, hw), -hw - 2.5, hw + 2.5))
                    ox = x + d * math.cos(heading) + across * math.sin(heading)
                    oy = y + d * math.sin(heading) - across * math.cos(heading)
                    shapes = random_shape(rng, ox, oy, cfg.variety)
                    if cfg.variety >= 3 and rng.random() < OCCLUDER_SHARE:
                        # Another shape nearer on about the same ray: occlusion, overlap.
                        k = float(rng.uniform(0.35, 0.85))
                        jx, jy = rng.normal(0.0, 0.4, 2)
                        shapes += random_shape(rng, x + k * (ox - x) + float(jx),
                                               y + k * (oy - y) + float(jy), cfg.variety)
                    for prim in shapes:
                        # Never around the lens: the camera would see a shape's inside.
                        if math.dist(prim[2], (x, y, alt)) > _radius(prim) + 0.4:
                            bodies.append(_add_body(cid, prim))
            if layout is not None:
                heading += layout.turn_rad
            st = sim.vehicle.state
            st.position_ned[:] = (x, -y, -alt)
            st.yaw_rad = yaw_world_to_ned(heading)
            sim.scene.update(s)
            frame = sim.render()
            for b in bodies:
                p.removeBody(b, physicsClientId=cid)
            rgbs.append(_resize(relight(frame.rgb, rng), cfg.rgb_size, cv2.INTER_AREA))
            depths.append(
                _resize(frame.depth_m, cfg.depth_size, cv2.INTER_NEAREST).astype(np.float16)
            )
    return {"rgb": np.stack(rgbs), "depth": np.stack(depths)}


def record_corpus(
    seeds: Sequence[int], cfg: CorpusConfig, progress: bool = True
) -> dict[str, np.ndarray]:
    """Concatenate :func:`record_corpus_world` over ``seeds`` (in order)."""
    parts = [record_corpus_world(s, cfg)
             for s in tqdm(seeds, desc="depth corpus", disable=not progress)]  # fmt: skip
    return {k: np.concatenate([q[k] for q in parts]) for k in ("rgb", "depth")}

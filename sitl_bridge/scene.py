"""PyBullet bodies for a :class:`~sitl_bridge.world.WorldSpec`, streamed around the drone.

TinyRenderer's cost grows with every visual shape in the client, in view or not, so the
scene keeps only a window of road around the drone (by arc length) in the client: bodies
entering the window are created, bodies leaving it are removed. Shapes are created once
per kind and size and shared by every body that uses them.

Ground, road, lane lines, sea and cliff come as one textured triangle mesh per road chunk
(a palette texture, one texel per colour) so a chunk costs a single visual shape; the
cliff face of each chunk is also its (concave, static) collision mesh. Road and ground
have no collision: the vehicle model clamps at z = 0.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as p

from sitl_bridge.camera import PALETTE
from sitl_bridge.road import DASH_M, LINE_INSET_M, LINE_W_M, Road
from sitl_bridge.world import CLIFF_OFFSET_M, Obstacle, WorldSpec

PALETTE_INDEX = {name: i for i, name in enumerate(PALETTE)}
_TEXEL_BLOCK_PX = 8
# Heights (m) that keep coplanar layers apart in TinyRenderer's depth buffer.
_Z_SEA, _Z_ROAD, _Z_LINE = 0.0, 0.0, 0.03
_SEA_WIDTH_M = 25.0
_CLIFF_HEIGHT_M = 8.0

_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "pole": (0.85, 0.1, 0.1, 1.0),
    "white": (0.95, 0.95, 0.95, 1.0),
    "barrier": (1.0, 0.5, 0.05, 1.0),
    "wall": (0.92, 0.8, 0.2, 1.0),
    "trunk": (0.42, 0.27, 0.12, 1.0),
    "canopy": (0.16, 0.55, 0.18, 1.0),
    "bush": (0.08, 0.36, 0.12, 1.0),
    "rock": (0.55, 0.55, 0.55, 1.0),
    "glass": (0.2, 0.25, 0.3, 1.0),
    # Held-out kinds: colours and textures NavNet's training set never shows.
    "trailer": (0.86, 0.86, 0.8, 1.0),
    "trailer_stripe": (0.25, 0.3, 0.22, 1.0),
    "metal": (0.6, 0.62, 0.65, 1.0),
    "wire": (0.12, 0.12, 0.12, 1.0),
    "stripe_dark": (0.08, 0.08, 0.08, 1.0),
    "stripe_light": (0.98, 0.85, 0.05, 1.0),
    "road_block": (72 / 255, 72 / 255, 78 / 255, 1.0),  # the asphalt's own colour
    "bark": (0.3, 0.22, 0.15, 1.0),
    "leaves": (0.35, 0.45, 0.12, 1.0),
    "skin": (0.85, 0.65, 0.5, 1.0),
    "trousers": (0.15, 0.18, 0.35, 1.0),
    "cart": (0.45, 0.45, 0.48, 1.0),
    "load": (0.6, 0.45, 0.25, 1.0),
    "van": (0.92, 0.92, 0.95, 1.0),
}
_JACKETS = ((0.9, 0.2, 0.2, 1.0), (0.2, 0.7, 0.3, 1.0), (0.95, 0.55, 0.1, 1.0))
_STRIPE_M = 0.25
_VEHICLE_COLOURS = (
    (0.1, 0.3, 0.95, 1.0),
    (0.95, 0.9, 0.1, 1.0),
    (0.9, 0.1, 0.6, 1.0),
    (0.1, 0.85, 0.85, 1.0),
)


@dataclass(frozen=True)
class _Part:
    """One primitive of an obstacle, in the obstacle's frame (base at z = 0)."""

    shape: str  # "box" | "cylinder" | "sphere"
    dims: tuple[float, ...]  # box: full extents; cylinder: (radius, length); sphere: (radius,)
    offset: tuple[float, float, float]
    colour: tuple[float, float, float, float]


def obstacle_parts(o: Obstacle, index: int = 0) -> list[_Part]:
    """The primitives that draw and collide obstacle ``o`` (``index`` picks a colour)."""
    sx, sy, sz = o.size
    if o.kind == "pole":
        r = sx / 2.0
        return [
            _Part("cylinder", (r, sz), (0.0, 0.0, sz / 2.0), _COLOURS["pole"]),
            # A slightly fatter band overdraws the red: a red-white pole from two shapes.
            _Part("cylinder", (r * 1.05, sz * 0.25), (0.0, 0.0, sz * 0.6), _COLOURS["white"]),
        ]
    if o.kind == "barrier":
        return [
            _Part("box", (sx, sy, sz * 0.7), (0.0, 0.0, sz * 0.35), _COLOURS["barrier"]),
            _Part("box", (sx, sy, sz * 0.3), (0.0, 0.0, sz * 0.85), _COLOURS["white"]),
        ]
    if o.kind == "vehicle":
        paint = _VEHICLE_COLOURS[index % len(_VEHICLE_COLOURS)]
        return [
            _Part("box", (sx, sy, sz * 0.55), (0.0, 0.0, sz * 0.275), paint),
            _Part(
                "box",
                (sx * 0.55, sy * 0.92, sz * 0.45),
                (-sx * 0.05, 0.0, sz * 0.775),
                _COLOURS["glass"],
            ),
        ]
    if o.kind in ("wall", "panel"):
        return [_Part("box", (sx, sy, sz), (0.0, 0.0, sz / 2.0), _COLOURS["wall"])]
    novel = _novel_parts(o, index)
    if novel is not None:
        return novel
    if o.kind == "tree":
        r = sx / 2.0
        trunk_h = sz - r
        return [
            _Part("cylinder", (0.15, trunk_h), (0.0, 0.0, trunk_h / 2.0), _COLOURS["trunk"]),
            _Part("sphere", (r,), (0.0, 0.0, sz - r), _COLOURS["canopy"]),
        ]
    if o.kind == "bush":
        r = sx / 2.0
        return [_Part("sphere", (r,), (0.0, 0.0, sz - r), _COLOURS["bush"])]
    if o.kind == "rock":
        return [_Part("box", (sx, sy, sz), (0.0, 0.0, sz / 2.0), _COLOURS["rock"])]
    raise ValueError(f"unknown obstacle kind {o.kind!r}")


def _novel_parts(o: Obstacle, index: int) -> list[_Part] | None:
    """Primitives of the held-out kinds (None for any other kind)."""
    sx, sy, sz = o.size
    if o.kind == "trailer":  # a covered trailer: pale box, dark band, low chassis
        return [
            _Part("box", (sx, sy, sz - 0.5), (0.0, 0.0, 0.5 + (sz - 0.5) / 2), _COLOURS["trailer"]),
            _Part("box", (sx * 1.01, sy * 1.01, 0.25), (0.0, 0.0, sz - 0.6),
                  _COLOURS["trailer_stripe"]),
            _Part("box", (sx * 0.9, sy * 0.6, 0.5), (0.0, 0.0, 0.25), _COLOURS["wire"]),
        ]  # fmt: skip
    if o.kind == "wire":  # posts at both ends, a wire between them at flight height
        r, top = sx / 4.0, sz
        post = lambda y: _Part("cylinder", (r, top), (0.0, y, top / 2.0), _COLOURS["metal"])  # noqa: E731
        wire = _Part("box", (sx / 2.0, sy, sx / 2.0), (0.0, 0.0, top - 0.1), _COLOURS["wire"])
        return [wire, post(sy / 2.0 - r), post(-sy / 2.0 + r)]
    if o.kind == "thin_pole":
        return [_Part("cylinder", (sx / 2.0, sz), (0.0, 0.0, sz / 2.0), _COLOURS["metal"])]
    if o.kind == "striped_barrier":  # a board of black and yellow stripes on two legs
        board_h, leg_h = 0.9, sz - 0.9
        n = max(2, round(sy / _STRIPE_M))
        w = sy / n
        parts = [
            _Part("box", (sx, w, board_h), (0.0, -sy / 2 + w * (k + 0.5), leg_h + board_h / 2),
                  _COLOURS["stripe_dark" if k % 2 else "stripe_light"])
            for k in range(n)
        ]  # fmt: skip
        for y in (sy / 2 - 0.1, -sy / 2 + 0.1):
            parts.append(_Part("box", (0.08, 0.08, leg_h), (0.0, y, leg_h / 2), _COLOURS["metal"]))
        return parts
    if o.kind == "road_block":
        return [_Part("box", (sx, sy, sz), (0.0, 0.0, sz / 2.0), _COLOURS["road_block"])]
    if o.kind == "branch":  # the trunk stands at local +y, off the road; the limb reaches -y
        trunk_y = sy / 2.0 - 0.3
        return [
            _Part("box", (0.2, sy - 0.3, 0.2), (0.0, -0.15, 2.05), _COLOURS["bark"]),
            _Part("cylinder", (0.15, sz), (0.0, trunk_y, sz / 2.0), _COLOURS["bark"]),
            _Part("box", (sx, 1.0, 0.5), (0.0, -sy / 2.0 + 0.5, 2.2), _COLOURS["leaves"]),
            _Part("box", (sx * 0.8, 1.2, 0.6), (0.0, trunk_y - 0.3, 2.35), _COLOURS["leaves"]),
        ]
    if o.kind == "person":
        jacket = _JACKETS[index % len(_JACKETS)]
        return [
            _Part("box", (0.3, 0.35, 0.9), (0.0, 0.0, 0.45), _COLOURS["trousers"]),
            _Part("box", (sx * 0.7, sy, 0.8), (0.0, 0.0, 1.3), jacket),
            _Part("sphere", (0.15,), (0.0, 0.0, sz - 0.15), _COLOURS["skin"]),
        ]
    if o.kind == "cart":
        return [
            _Part("box", (sx, sy, 0.5), (0.0, 0.0, 0.45), _COLOURS["cart"]),
            _Part("box", (sx * 0.85, sy * 0.9, sz - 0.7), (0.0, 0.0, 0.7 + (sz - 0.7) / 2),
                  _COLOURS["load"]),
        ]  # fmt: skip
    if o.kind == "van":
        return [
            _Part("box", (sx * 0.72, sy, sz), (-sx * 0.14, 0.0, sz / 2.0), _COLOURS["van"]),
            _Part("box", (sx * 0.28, sy, sz * 0.6), (sx * 0.36, 0.0, sz * 0.3), _COLOURS["glass"]),
        ]
    return None


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


class Scene:
    """The bodies of one world in one PyBullet client, streamed by road arc length."""

    def __init__(
        self,
        world: WorldSpec,
        road: Road,
        client_id: int,
        window_behind_m: float = 25.0,
        window_ahead_m: float = 90.0,
        chunk_m: float = 10.0,
        mesh_ground: bool = False,
    ) -> None:
        """``mesh_ground``: also draw verges, road, lines and sea as meshes (TinyRenderer
        only, ~2x slower frames); by default the camera composites them from
        :func:`build_ground_map` and chunks hold only the cliff face."""
        self.world, self.road, self.client_id = world, road, client_id
        self.mesh_ground = mesh_ground
        self.window_behind_m, self.window_ahead_m = window_behind_m, window_ahead_m
        self._chunk_m = chunk_m
        self._visual_cache: dict[tuple, int] = {}
        self._collision_cache: dict[tuple, int] = {}
        self._chunk_shapes: dict[int, tuple[int, int]] = {}
        self._texture = self._load_palette()
        n_chunks = max(1, math.ceil(road.length_m / chunk_m))
        # Items to stream: chunks (ids 0..n-1), then obstacles (ids n..); each with an
        # arc-length interval, active while it overlaps the window.
        # A moving obstacle streams over the whole stretch of road it can be on.
        extents = [_road_extent(road, o) for o in world.obstacles]
        obstacle_lo = np.array([e[0] for e in extents])
        obstacle_hi = np.array([e[1] for e in extents])
        chunk_lo = np.arange(n_chunks) * chunk_m
        self._lo = np.concatenate([chunk_lo, obstacle_lo])
        self._hi = np.concatenate([chunk_lo + chunk_m, obstacle_hi])
        self._n_chunks = n_chunks
        self._active: dict[int, list[int]] = {}
        # Moving obstacles: their poses follow ``set_time``; bodies map back to obstacles.
        self.body_obstacle: dict[int, int] = {}
        self._moving = {i for i, o in enumerate(world.obstacles) if o.motion is not None}
        self._t_s = 0.0
        self._triggers: dict[int, float] = {}

    # -- streaming -------------------------------------------------------------------
    def _wanted(self, s_m: float) -> set[int]:
        inside = (self._hi >= s_m - self.window_behind_m) & (self._lo <= s_m + self.window_ahead_m)
        return set(np.flatnonzero(inside).tolist())

    def would_change(self, s_m: float) -> bool:
        """Whether :meth:`update` at ``s_m`` would create or remove any item."""
        return self._wanted(s_m) != self._active.keys()

    def update(self, s_m: float) -> tuple[int, int]:
        """Make the client hold the items within [s - behind, s + ahead] of road (m).
        Returns (items created, items removed)."""
        wanted = self._wanted(s_m)
        leaving = [k for k in self._active if k not in wanted]
        for k in leaving:
            for body in self._active.pop(k):
                p.removeBody(body, physicsClientId=self.client_id)
                self.body_obstacle.pop(body, None)
        entering = [k for k in wanted if k not in self._active]
        for k in sorted(entering):
            self._active[k] = self._build_item(k)
        return len(entering), len(leaving)

    @property
    def active_items(self) -> int:
        return len(self._active)

    def active_obstacles(self) -> list[int]:
        """Indices (into ``world.obstacles``) of the obstacles in the client now."""
        return sorted(k - self._n_chunks for k in self._active if k >= self._n_chunks)

    def set_time(self, t_s: float, triggers: dict[int, float]) -> None:
        """Move every streamed moving obstacle to its pose at simulated time ``t_s`` (s);
        ``triggers``: obstacle index -> trigger time (s) of the partitions set off."""
        self._t_s, self._triggers = t_s, triggers
        for k, bodies in self._active.items():
            i = k - self._n_chunks
            if i in self._moving:
                pos, quat = self._base_pose(self.world.obstacles[i], i)
                p.resetBasePositionAndOrientation(
                    bodies[0], pos, quat, physicsClientId=self.client_id
                )

    @contextlib.contextmanager
    def at_time(self, t_s: float, triggers: dict[int, float]) -> Iterator[None]:
        """Inside: the moving obstacles posed as :meth:`set_time` (``t_s``, ``triggers``)
        poses them; after: back at the scene's time. Poses are pure functions of time and
        triggers, so the way back sets the very same values."""
        if not self._moving or (t_s == self._t_s and triggers == self._triggers):
            yield
            return
        saved = self._t_s, self._triggers
        self.set_time(t_s, triggers)
        try:
            yield
        finally:
            self.set_time(*saved)

    def obstacle_pose(self, i: int) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) of obstacle ``i`` at the scene's time (see ``set_time``)."""
        return self.world.obstacles[i].pose_at(self._t_s, self._triggers.get(i))

    @property
    def item_count(self) -> int:
        """Chunks plus obstacles in the whole world."""
        return len(self._lo)

    def _build_item(self, k: int) -> list[int]:
        if k < self._n_chunks:
            return [self._build_chunk(k)]
        i = k - self._n_chunks
        body = self._build_obstacle(self.world.obstacles[i], i)
        self.body_obstacle[body] = i
        return [body]

    # -- obstacles -------------------------------------------------------------------
    def _visual(self, part: _Part) -> int:
        key = (part.shape, part.dims, part.colour)
        if key not in self._visual_cache:
            kw = self._shape_kwargs(part)
            self._visual_cache[key] = p.createVisualShape(
                rgbaColor=part.colour, physicsClientId=self.client_id, **kw
            )
        return self._visual_cache[key]

    def _collision(self, part: _Part) -> int:
        key = (part.shape, part.dims)
        if key not in self._collision_cache:
            kw = self._shape_kwargs(part)
            if part.shape == "cylinder":  # createCollisionShape names the length "height"
                kw["height"] = kw.pop("length")
            self._collision_cache[key] = p.createCollisionShape(
                physicsClientId=self.client_id, **kw
            )
        return self._collision_cache[key]

    @staticmethod
    def _shape_kwargs(part: _Part) -> dict:
        if part.shape == "box":
            return {"shapeType": p.GEOM_BOX, "halfExtents": [d / 2.0 for d in part.dims]}
        if part.shape == "cylinder":
            return {"shapeType": p.GEOM_CYLINDER, "radius": part.dims[0], "length": part.dims[1]}
        return {"shapeType": p.GEOM_SPHERE, "radius": part.dims[0]}

    def _build_obstacle(self, o: Obstacle, index: int) -> int:
        """One static multibody: the first part is the base, the others fixed links."""
        parts = obstacle_parts(o, index)
        base = parts[0]
        base_pos, quat = self._base_pose(o, index, base)
        bx, by, bz = base.offset
        links = parts[1:]
        rel = [(q.offset[0] - bx, q.offset[1] - by, q.offset[2] - bz) for q in links]
        return p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=self._collision(base),
            baseVisualShapeIndex=self._visual(base),
            basePosition=base_pos,
            baseOrientation=quat,
            linkMasses=[0.0] * len(links),
            linkCollisionShapeIndices=[self._collision(q) for q in links],
            linkVisualShapeIndices=[self._visual(q) for q in links],
            linkPositions=rel,
            linkOrientations=[(0.0, 0.0, 0.0, 1.0)] * len(links),
            linkInertialFramePositions=[(0.0, 0.0, 0.0)] * len(links),
            linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)] * len(links),
            linkParentIndices=[0] * len(links),
            linkJointTypes=[p.JOINT_FIXED] * len(links),
            linkJointAxis=[(0.0, 0.0, 1.0)] * len(links),
            physicsClientId=self.client_id,
        )

    def _base_pose(
        self, o: Obstacle, index: int, base: _Part | None = None
    ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """World pose of the base primitive of obstacle ``o`` at the scene's time."""
        base = base or obstacle_parts(o, index)[0]
        x, y, z, yaw = o.pose_at(self._t_s, self._triggers.get(index))
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by, bz = base.offset
        return (x + c * bx - s * by, y + s * bx + c * by, z + bz), _yaw_quat(yaw)

    # -- ground, road, sea and cliff --------------------------------------------------
    def _load_palette(self) -> int:
        colours = np.array(list(PALETTE.values()), dtype=np.uint8)[None, :, ::-1]  # BGR
        image = np.repeat(np.repeat(colours, _TEXEL_BLOCK_PX, axis=1), _TEXEL_BLOCK_PX, axis=0)
        fd, path = tempfile.mkstemp(suffix=".png", prefix="codrone-palette-")
        os.close(fd)
        try:
            cv2.imwrite(path, image)
            return p.loadTexture(path, physicsClientId=self.client_id)
        finally:
            os.unlink(path)

    def _uv(self, colour: str) -> list[float]:
        return [(PALETTE_INDEX[colour] + 0.5) / len(PALETTE), 0.5]

    def _textured_instance(self, visual: int, collision: int = -1) -> int:
        body = p.createMultiBody(0.0, collision, visual, physicsClientId=self.client_id)
        p.changeVisualShape(
            body,
            -1,
            textureUniqueId=self._texture,
            rgbaColor=[1, 1, 1, 1],
            physicsClientId=self.client_id,
        )
        return body

    def _build_chunk(self, k: int) -> int:
        if k not in self._chunk_shapes:  # re-entering the window reuses the mesh
            self._chunk_shapes[k] = self._chunk_meshes(k)
        visual, collision = self._chunk_shapes[k]
        return self._textured_instance(visual, collision)

    def _chunk_meshes(self, k: int) -> tuple[int, int]:
        road, hw = self.road, self.road.half_width_m
        s = np.arange(k * self._chunk_m, (k + 1) * self._chunk_m + 1e-6, 1.0)
        s = np.unique(np.clip(np.append(s, (k + 1) * self._chunk_m), 0.0, road.length_m))
        centre = np.array([road.point_at(v)[:2] for v in s])
        # Offsets follow the mean of neighbouring segment normals so chunks meet cleanly.
        heading = np.array([_mean_heading(road, v) for v in s])
        right = np.stack([np.sin(heading), -np.cos(heading)], axis=1)
        sea = 1.0 if self.world.sea_side == "right" else -1.0
        shore = hw + CLIFF_OFFSET_M
        mesh = _Mesh()
        if self.mesh_ground:
            mesh.ribbon(centre, right, -hw, hw, _Z_ROAD, self._uv("asphalt"))
            for lo in (-hw + LINE_INSET_M, hw - LINE_INSET_M - LINE_W_M):
                mesh.ribbon(centre, right, lo, lo + LINE_W_M, _Z_LINE, self._uv("line"))
            dashed = (np.floor(s[:-1] / DASH_M) % 2) == 0
            mesh.ribbon(centre, right, -0.06, 0.06, _Z_LINE, self._uv("line"), keep=dashed)
            far = sea * (shore + _SEA_WIDTH_M)
            mesh.ribbon(centre, right, *sorted((sea * shore, far)), _Z_SEA, self._uv("sea"))
            # Verges abut road and sea rather than lying under them: TinyRenderer pays per
            # drawn pixel, so a ground plane's overdraw would cost a whole extra layer.
            for side in (-1.0, 1.0):
                lo, hi = sorted((side * hw, side * shore))
                mesh.ribbon(centre, right, lo, hi, _Z_SEA, self._uv("grass"))
        cliff = _Mesh()
        cliff.wall(centre, right, -sea * shore, _CLIFF_HEIGHT_M, self._uv("cliff"))
        mesh.extend(cliff)
        visual = p.createVisualShape(
            p.GEOM_MESH,
            vertices=mesh.vertices,
            indices=mesh.indices,
            uvs=mesh.uvs,
            normals=mesh.normals,
            physicsClientId=self.client_id,
        )
        collision = p.createCollisionShape(
            p.GEOM_MESH,
            vertices=cliff.vertices,
            indices=cliff.indices,
            flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=self.client_id,
        )
        return visual, collision


def _road_extent(road: Road, o: Obstacle) -> tuple[float, float]:
    """Arc-length interval (m) a (possibly moving) obstacle's centre can be found in."""
    points = [(o.x, o.y)]
    if o.motion is not None:
        points += list(o.motion.path)
    s = [road.project(float(x), float(y)).s_m for x, y in points]
    return min(s), max(s)


def _mean_heading(road: Road, s: float) -> float:
    a = road.point_at(max(s - 0.5, 0.0))[2]
    b = road.point_at(min(s + 0.5, road.length_m))[2]
    return a + math.remainder(b - a, 2.0 * math.pi) / 2.0


class _Mesh:
    """Triangles with per-vertex uv and normal, built from strips along the road."""

    def __init__(self) -> None:
        self.vertices: list[list[float]] = []
        self.indices: list[int] = []
        self.uvs: list[list[float]] = []
        self.normals: list[list[float]] = []

    def extend(self, other: _Mesh) -> None:
        base = len(self.vertices)
        self.vertices += other.vertices
        self.uvs += other.uvs
        self.normals += other.normals
        self.indices += [base + i for i in other.indices]

    def _quad(self, corners: np.ndarray, uv: list[float], normal: np.ndarray) -> None:
        """corners (4, 3) counter-clockwise seen from the side ``normal`` points to."""
        b = len(self.vertices)
        self.vertices += corners.tolist()
        self.uvs += [uv] * 4
        self.normals += [normal.tolist()] * 4
        self.indices += [b, b + 1, b + 2, b, b + 2, b + 3]

    def ribbon(self, centre, right, lat0, lat1, z, uv, keep=None) -> None:
        """A flat strip between lateral offsets lat0 < lat1 (m, right-positive), facing up."""
        up = np.array([0.0, 0.0, 1.0])
        for i in range(len(centre) - 1):
            if keep is not None and not keep[i]:
                continue
            a0, a1 = centre[i] + lat0 * right[i], centre[i] + lat1 * right[i]
            b0, b1 = centre[i + 1] + lat0 * right[i + 1], centre[i + 1] + lat1 * right[i + 1]
            # Travel x right-turn: (a0, a1, b1, b0) runs counter-clockwise seen from above.
            quad = np.array([[*a0, z], [*a1, z], [*b1, z], [*b0, z]])
            self._quad(quad, uv, up)

    def wall(self, centre, right, lat, height, uv) -> None:
        """A vertical face at lateral ``lat`` (m), facing the road centre."""
        inward = -math.copysign(1.0, lat)
        for i in range(len(centre) - 1):
            a, b = centre[i] + lat * right[i], centre[i + 1] + lat * right[i + 1]
            quad = np.array([[*a, 0.0], [*b, 0.0], [*b, height], [*a, height]])
            normal = np.array([*(inward * right[i]), 0.0])
            e1, e2 = quad[1] - quad[0], quad[2] - quad[0]
            if np.dot(np.cross(e1, e2), normal) < 0.0:
                quad = quad[::-1].copy()
            self._quad(quad, uv, normal)

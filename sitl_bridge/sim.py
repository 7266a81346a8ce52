"""The simulated-time core of the SITL bridge.

:class:`SimCore` steps a :class:`~sitl_bridge.vehicle.QuadrotorModel` in a streamed
PyBullet world on a virtual clock: no MAVLink, no wall clock, no threads. The real-time
bridge calls :meth:`SimCore.step` from its own loop; a fast simulator calls it as fast as
it can. Every PyBullet call names this core's own DIRECT client, so several cores live in
one process without seeing each other.

Frames: the vehicle lives in local NED; PyBullet bodies live in the world frame (x north,
y west, z up), converted with :mod:`sitl_bridge.frames`. Units: metres, seconds, radians.
"""

from __future__ import annotations

import contextlib
import math
import weakref
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as p

from sitl_bridge.camera import CameraConfig, ForwardCamera, Frame, build_ground_map
from sitl_bridge.frames import ned_to_world, yaw_ned_to_world, yaw_world_to_ned
from sitl_bridge.road import Road
from sitl_bridge.scene import Scene
from sitl_bridge.vehicle import QuadrotorModel, VehicleParams
from sitl_bridge.world import WorldSpec

END_COLLISION = "collision"
END_DEVIATION = "deviation"
END_TIME_LIMIT = "time_limit"
END_STOPPED = "stopped"

# Stream the scene this often (sim s) or after this much travel (m), whichever first.
_STREAM_PERIOD_S = 0.5
_STREAM_MOVE_M = 3.0
_DRONE_MASS_KG = 1.0  # Bullet skips static-static pairs: the drone must be dynamic


@dataclass(frozen=True)
class SimConfig:
    """Physics rate (Hz), camera, deviation margin beyond the road edge (m), optional
    episode time limit (sim s), streaming window (m of road behind / ahead of the drone),
    drone collision box full extents (m); ``mesh_ground`` renders the ground as meshes
    instead of compositing it analytically (same picture, about twice the frame cost);
    ``bump_on_collision``: a contact stops the vehicle against what it touched and it
    flies on (a bump), instead of freezing it there with its motors off (a crash);
    ``render_on_demand``: captures render when first read (single-threaded use: the read
    poses the scene's moving obstacles back to the capture's time for the render)."""

    physics_hz: float = 100.0
    camera: CameraConfig = field(default_factory=CameraConfig)
    deviation_margin_m: float = 3.0
    time_limit_s: float | None = None
    window_behind_m: float = 25.0
    window_ahead_m: float = 90.0
    drone_size_m: tuple[float, float, float] = (0.5, 0.5, 0.15)
    # True draws the flat ground with TinyRenderer too (slower; for cross-checks).
    mesh_ground: bool = False
    bump_on_collision: bool = False
    # True: a step's capture is a DeferredFrame, rendered when first read (see SimCore).
    render_on_demand: bool = False

    def __post_init__(self) -> None:
        if self.physics_hz <= 0.0:
            raise ValueError(f"physics_hz must be positive, got {self.physics_hz}")
        if self.time_limit_s is not None and self.time_limit_s <= 0.0:
            raise ValueError(f"time_limit_s must be positive or None, got {self.time_limit_s}")
        if min(self.drone_size_m) <= 0.0:
            raise ValueError(f"drone_size_m must be positive, got {self.drone_size_m}")


@dataclass(frozen=True)
class GroundTruth:
    """Privileged state after a step. ``distance_m``: arc length flown along the road
    (m); ``lateral_offset_m``: from the road centre, positive right of travel (m)."""

    t_s: float
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    yaw_rad: float
    collision: bool
    distance_m: float
    lateral_offset_m: float
    end_reason: str | None
    # The obstacle nearest the drone's centre (3-D distance to its box, m; inf when none
    # is streamed), its kind, and whether that kind is held out from training or moves.
    nearest_obstacle_m: float = math.inf
    nearest_kind: str | None = None
    nearest_novel: bool = False
    nearest_moving: bool = False
    # What the airframe touched on this step: an obstacle kind, "cliff", or None.
    hit_kind: str | None = None


@dataclass(frozen=True)
class _Capture:
    """What a deferred frame is rendered from: the drone's pose and the time of the step
    that captured it, its frame number, the partitions set off by then, the stream epoch
    (the set of bodies in the client) it belongs to, and the airframe body's pose (its
    collision box has a visual: TinyRenderer draws it wherever it is not behind the eye)."""

    position_world: tuple[float, float, float]
    yaw_world_rad: float
    t_s: float
    seq: int
    triggers: dict[int, float]
    epoch: int
    body_pose: tuple[list[float], tuple[float, float, float, float]]


class DeferredFrame:
    """A capture of a :class:`SimCore` with ``render_on_demand``: ``seq`` and
    ``t_capture_s`` now, ``rgb`` and ``depth_m`` (as :class:`Frame`'s) rendered on the
    first read, from the capture's pose in the scene as it was then: the same pixels as
    rendering at the capture, paid only for frames somebody reads."""

    __slots__ = ("seq", "t_capture_s", "_core", "_capture", "_frame", "__weakref__")

    def __init__(self, core: SimCore, capture: _Capture) -> None:
        self.seq, self.t_capture_s = capture.seq, capture.t_s
        self._core: SimCore | None = core
        self._capture = capture
        self._frame: Frame | None = None

    @property
    def rendered(self) -> bool:
        return self._frame is not None

    def frame(self) -> Frame:
        """The rendered frame (rendered now if it was not yet)."""
        if self._frame is None:
            assert self._core is not None
            self._frame = self._core._render_capture(self._capture)
            self._core._unrendered.discard(self)
            self._core = None
        return self._frame

    @property
    def rgb(self) -> np.ndarray:
        return self.frame().rgb

    @property
    def depth_m(self) -> np.ndarray:
        return self.frame().depth_m


@dataclass(frozen=True)
class StepResult:
    truth: GroundTruth
    frame: Frame | DeferredFrame | None  # set only on steps where the camera fired


def _tilt_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of intrinsic Z-Y-X (yaw, pitch, roll) Euler angles."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


class SimCore:
    """One simulated drone in one world, stepped in simulated time."""

    def __init__(
        self,
        world: WorldSpec,
        config: SimConfig | None = None,
        vehicle_params: VehicleParams | None = None,
    ) -> None:
        self.world = world
        self.config = config or SimConfig()
        self.road = Road(world.centreline, world.road_width_m)
        self.dt_s = 1.0 / self.config.physics_hz
        self.client_id = p.connect(p.DIRECT)
        try:
            self._setup(vehicle_params)
        except Exception:
            p.disconnect(physicsClientId=self.client_id)
            raise

    def _setup(self, vehicle_params: VehicleParams | None) -> None:
        cfg, cid = self.config, self.client_id
        x0, y0, heading0 = self.road.point_at(0.0)
        self._s0 = self.road.project(x0, y0).s_m
        self.vehicle = QuadrotorModel(
            vehicle_params, position_ned=(0.0, 0.0, 0.0), yaw_rad=yaw_world_to_ned(heading0)
        )
        half = [d / 2.0 for d in cfg.drone_size_m]
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        # No visual: the camera sits inside the airframe's box and must not see it.
        self.drone_body = p.createMultiBody(
            _DRONE_MASS_KG, shape, -1, self._body_position(), physicsClientId=cid
        )
        self.scene = Scene(
            self.world,
            self.road,
            cid,
            cfg.window_behind_m,
            cfg.window_ahead_m,
            mesh_ground=cfg.mesh_ground,
        )
        ground = None if cfg.mesh_ground else build_ground_map(self.world, self.road)
        self.camera = ForwardCamera(cid, cfg.camera, ground)
        self._steps = 0
        self._frames_taken = 0
        self._end_reason: str | None = None
        self._frozen = False
        self._s_hint = self._s0
        obstacles = self.world.obstacles
        # Per-obstacle arrays for the nearest-obstacle distance (static poses; moving ones
        # are overwritten with their pose of the step).
        self._ob_pose = np.array([[o.x, o.y, 0.0, o.yaw] for o in obstacles]).reshape(-1, 4)
        self._ob_half = np.array([[o.size[0] / 2, o.size[1] / 2] for o in obstacles]).reshape(-1, 2)
        self._ob_height = np.array([o.size[2] for o in obstacles])
        self._ob_moving = np.array([o.motion is not None for o in obstacles], dtype=bool)
        self._partitions = [
            i for i, o in enumerate(obstacles) if o.motion is not None and o.motion.mode != "patrol"
        ]
        self._patrols = [
            i for i, o in enumerate(obstacles) if o.motion is not None and o.motion.mode == "patrol"
        ]
        self.triggers: dict[int, float] = {}  # partition index -> sim time it was set off
        self._active_ob = np.zeros(0, dtype=np.intp)
        self._near: tuple[np.ndarray, ...] | None = None
        self.hit_obstacle: int | None = None  # first obstacle the airframe touched
        self._stream_t = -math.inf
        self._stream_s = -math.inf
        # render_on_demand: deferred frames not rendered yet (while anyone holds them), and
        # a counter of stream updates that changed the bodies (a frame renders in its own).
        self._unrendered: weakref.WeakSet[DeferredFrame] = weakref.WeakSet()
        self._stream_epoch = 0
        self._update_stream(self._s0)
        self._place_body()
        self.last_truth = self._truth(collision=False)

    # -- properties ------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated seconds since construction."""
        return self._steps * self.dt_s  # a product, not a running sum: no drift

    @property
    def end_reason(self) -> str | None:
        return self._end_reason

    @property
    def done(self) -> bool:
        return self._end_reason is not None

    def body_count(self) -> int:
        """Bodies in this core's client now (drone, ground, streamed items)."""
        return p.getNumBodies(physicsClientId=self.client_id)

    # -- stepping --------------------------------------------------------------------
    def step(self) -> StepResult:
        """One physics tick of ``dt_s``: vehicle, body pose, contacts, end conditions,
        streaming, and the camera when the clock crosses its next k / rate_hz instant."""
        bump = self.config.bump_on_collision
        before = self.vehicle.state.position_ned.copy() if bump else None
        if not self._frozen:
            self.vehicle.step(self.dt_s)
        self._steps += 1
        self._place_body()
        self._move_obstacles()
        collision, hit_kind = self._in_contact()
        if collision and before is not None:
            # A bump: back to where this step began, stopped; the controller flies on and
            # presses against the obstacle until it is told to go elsewhere.
            st = self.vehicle.state
            st.position_ned[:] = before
            st.velocity_ned[:] = 0.0
            st.acceleration_ned[:] = 0.0
            self._place_body()
        elif collision and not self._frozen:
            # Freeze where it hit: motors off, no falling through whatever it touched.
            self.vehicle.idle()
            st = self.vehicle.state
            st.velocity_ned[:] = 0.0
            st.acceleration_ned[:] = 0.0
            st.yaw_rate_rad_s = 0.0
            self._frozen = True
        truth = self._truth(collision, hit_kind)
        if self._end_reason is None:
            reason = self._check_end(truth)
            if reason is not None:
                self._end_reason = reason
                truth = replace(truth, end_reason=reason)
        self.last_truth = truth
        s = truth.distance_m + self._s0
        if (
            self.t_s - self._stream_t >= _STREAM_PERIOD_S
            or abs(s - self._stream_s) >= _STREAM_MOVE_M
        ):
            self._update_stream(s)
        frame = None
        # Capture k fires at k / rate_hz; integer bookkeeping keeps the cadence exact.
        next_capture_s = (self._frames_taken + 1) / self.config.camera.rate_hz
        if self.t_s + 1e-9 >= next_capture_s:
            self._frames_taken = math.floor((self.t_s + 1e-9) * self.config.camera.rate_hz)
            frame = self._defer() if self.config.render_on_demand else self.render()
        return StepResult(truth, frame)

    def render(self) -> Frame:
        """Render the forward camera now, at the current simulated time."""
        pos, yaw = self._eye()
        return self.camera.render(pos, yaw, self.t_s)

    def _eye(self) -> tuple[tuple[float, float, float], float]:
        st = self.vehicle.state
        pos = ned_to_world(st.position_ned)
        return (float(pos[0]), float(pos[1]), float(pos[2])), yaw_ned_to_world(st.yaw_rad)

    def _defer(self) -> DeferredFrame:
        """Capture now, render on the first read: a frame that is never read (superseded
        by the next one before any decision, QoN or VLM check looks) costs nothing."""
        pos, yaw = self._eye()
        triggers = dict(self.triggers) if self._partitions else self.triggers
        capture = _Capture(pos, yaw, self.t_s, self.camera.reserve_seq(), triggers,
                           self._stream_epoch, self._body_pose)  # fmt: skip
        frame = DeferredFrame(self, capture)
        self._unrendered.add(frame)
        return frame

    def _render_capture(self, capture: _Capture) -> Frame:
        if self.client_id < 0:
            raise RuntimeError("frame read after its SimCore was closed")
        if capture.epoch != self._stream_epoch:  # _update_stream renders them first
            raise RuntimeError("deferred frame read after the scene's bodies changed")
        with self.scene.at_time(capture.t_s, capture.triggers), self._body_at(capture.body_pose):
            return self.camera.render(capture.position_world, capture.yaw_world_rad,
                                      capture.t_s, seq=capture.seq)  # fmt: skip

    @contextlib.contextmanager
    def _body_at(self, pose: tuple[list[float], tuple[float, ...]]) -> Iterator[None]:
        """Inside: the airframe body where ``pose`` puts it; after: back where it is (the
        same values: the same transform, and no physics step sees the detour)."""
        now = self._body_pose
        if pose == now:
            yield
            return
        p.resetBasePositionAndOrientation(self.drone_body, *pose, physicsClientId=self.client_id)
        try:
            yield
        finally:
            p.resetBasePositionAndOrientation(self.drone_body, *now,
                                              physicsClientId=self.client_id)  # fmt: skip

    def end_episode(self, reason: str) -> None:
        """End the episode from outside (e.g. "time_limit", "stopped"); first reason sticks."""
        if self._end_reason is None:
            self._end_reason = reason

    # -- internals -------------------------------------------------------------------
    def _body_position(self) -> list[float]:
        n, e, d = self.vehicle.state.position_ned.tolist()
        return [n, -e, -d]  # frames.ned_to_world, without a numpy round trip per tick

    def _place_body(self) -> None:
        st = self.vehicle.state
        roll, pitch = st.roll_pitch()
        # NED -> world (z up, y left): roll keeps its sign, pitch and yaw flip.
        quat = _tilt_quaternion(roll, -pitch, yaw_ned_to_world(st.yaw_rad))
        pos = self._body_position()
        # The ground has no collision shape; keep the box's bottom at z >= 0 anyway so a
        # landed drone never reaches into the low items around it.
        pos[2] = max(pos[2], self.config.drone_size_m[2] / 2.0)
        p.resetBasePositionAndOrientation(
            self.drone_body, pos, quat, physicsClientId=self.client_id
        )
        self._body_pose = (pos, quat)

    def _move_obstacles(self) -> None:
        """Set off partitions the drone has come near, then pose every moving obstacle
        for this step's time (a pure function of sim time and the trigger times)."""
        if not (self._partitions or self._patrols):
            return
        n, e, _ = self.vehicle.state.position_ned.tolist()
        x, y = n, -e
        for i in self._partitions:
            if i not in self.triggers:
                o = self.world.obstacles[i]
                if math.hypot(o.x - x, o.y - y) <= o.motion.trigger_m:  # type: ignore[union-attr]
                    self.triggers[i] = self.t_s
        self.scene.set_time(self.t_s, self.triggers)

    def _in_contact(self) -> tuple[bool, str | None]:
        p.performCollisionDetection(physicsClientId=self.client_id)
        contacts = p.getContactPoints(bodyA=self.drone_body, physicsClientId=self.client_id)
        # Bullet reports points within its contact margin too: only penetration counts.
        hit = [c[2] for c in contacts if c[8] <= 0.0]
        if not hit:
            return False, None
        index = next((self.scene.body_obstacle[b] for b in hit if b in self.scene.body_obstacle),
                     None)  # fmt: skip
        if index is None:
            return True, "cliff"
        if self.hit_obstacle is None:
            self.hit_obstacle = index
        return True, self.world.obstacles[index].kind

    def _near_arrays(self) -> tuple[np.ndarray, ...]:
        """The streamed obstacles' poses, yaw cosines and sines, half extents and heights,
        gathered once per stream update (static poses; moving rows are refreshed per step)
        and the rows that move: per step only those are recomputed."""
        if self._near is None:
            idx = self._active_ob
            pose = self._ob_pose[idx]
            self._near = (pose, np.cos(pose[:, 3]), np.sin(pose[:, 3]), self._ob_half[idx],
                          self._ob_height[idx], np.flatnonzero(self._ob_moving[idx]))  # fmt: skip
        return self._near

    def _nearest(self, x: float, y: float, z: float) -> tuple[float, int]:
        """(3-D distance in m, index) of the streamed obstacle nearest world (x, y, z)."""
        idx = self._active_ob
        if len(idx) == 0:
            return math.inf, -1
        pose, c, s, half, height, moving = self._near_arrays()
        if len(moving):
            for j in moving.tolist():
                pose[j] = self.scene.obstacle_pose(int(idx[j]))
            c[moving], s[moving] = np.cos(pose[moving, 3]), np.sin(pose[moving, 3])
        rx, ry = x - pose[:, 0], y - pose[:, 1]
        dx = np.maximum(np.abs(rx * c + ry * s) - half[:, 0], 0.0)
        dy = np.maximum(np.abs(-rx * s + ry * c) - half[:, 1], 0.0)
        z0 = pose[:, 2]
        dz = np.maximum(np.maximum(z0 - z, z - (z0 + height)), 0.0)
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        k = int(np.argmin(d))
        return float(d[k]), int(idx[k])

    def _truth(self, collision: bool, hit_kind: str | None = None) -> GroundTruth:
        st = self.vehicle.state
        n, e, d = st.position_ned.tolist()
        rp = self.road.project(n, -e, hint_s=self._s_hint)  # world x = north, y = -east
        self._s_hint = rp.s_m
        vn, ve, vd = st.velocity_ned.tolist()
        near_m, near_i = self._nearest(n, -e, -d)
        near = self.world.obstacles[near_i] if near_i >= 0 else None
        return GroundTruth(
            t_s=self.t_s,
            position_ned=(n, e, d),
            velocity_ned=(vn, ve, vd),
            yaw_rad=float(st.yaw_rad),
            collision=collision,
            distance_m=rp.s_m - self._s0,
            lateral_offset_m=rp.lateral_m,
            end_reason=self._end_reason,
            nearest_obstacle_m=near_m,
            nearest_kind=near.kind if near is not None else None,
            nearest_novel=near.novel if near is not None else False,
            nearest_moving=near.moving if near is not None else False,
            hit_kind=hit_kind,
        )

    def _check_end(self, truth: GroundTruth) -> str | None:
        if truth.collision:
            return END_COLLISION
        if abs(truth.lateral_offset_m) > self.road.half_width_m + self.config.deviation_margin_m:
            return END_DEVIATION
        limit = self.config.time_limit_s
        if limit is not None and self.t_s >= limit - 1e-9:
            return END_TIME_LIMIT
        return None

    def _update_stream(self, s_m: float) -> None:
        if self._unrendered and self.scene.would_change(s_m):
            # Bodies are about to come or go: frames still held render in their scene now.
            for frame in list(self._unrendered):
                frame.frame()
        if any(self.scene.update(s_m)):
            self._stream_epoch += 1
        self._active_ob = np.array(self.scene.active_obstacles(), dtype=np.intp)
        self._near = None
        self._stream_t, self._stream_s = self.t_s, s_m

    # -- lifetime --------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect this core's PyBullet client (idempotent)."""
        if self.client_id >= 0:
            p.disconnect(physicsClientId=self.client_id)
            self.client_id = -1

    def __enter__(self) -> SimCore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown: pybullet may be gone
            self.close()

    @property
    def position_world(self) -> np.ndarray:
        """Drone centre in the world frame (m)."""
        return ned_to_world(self.vehicle.state.position_ned)

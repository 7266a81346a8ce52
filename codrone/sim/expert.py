"""The privileged expert: it knows the road and the obstacles, and flies like NavNet should.

It speaks the network's language — steering ``s ∈ [-1, 1]`` (s > 0 = right) and
collision probability ``p ∈ [0, 1]`` — so that its commands are the dataset's steering
labels and it flies through the very same low-pass filter and control law
(:mod:`navcore.caa`) as the network: yaw rate and forward speed, no sideways velocity.

Plan: a desired lateral offset along the road, 0 (the centre) except around each
obstacle that reaches the flight band, where it moves to the centre of the wider free gap
(ramping in over ``swerve_start_m .. swerve_full_m`` before it, out after it). Steering
is pursuit of the point ``lookahead`` metres down the road on that plan.

Collision label rule (:func:`collision_label`): 1 when the footprint of any obstacle
tall enough to reach the flight band (top above ``altitude - 0.3 m``) intersects the
corridor ``[0, corridor_length_m]`` ahead of the drone along its heading and
``± corridor_half_width_m`` across it (the drone's 0.5 m width plus 0.35 m each side);
else 0. Low objects (barriers 1 m, parked vehicles 1.5 m) are flown over at 2 m and are
not collisions.

World frame throughout: x north, y west, yaw counter-clockwise (see :mod:`.frames`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sitl_bridge.frames import yaw_ned_to_world
from sitl_bridge.road import Road
from sitl_bridge.sim import GroundTruth
from sitl_bridge.vehicle import wrap_pi
from sitl_bridge.world import Obstacle, WorldSpec

FLIGHT_BAND_MARGIN_M = 0.3  # an obstacle whose top is this close below the drone counts


@dataclass(frozen=True)
class ExpertParams:
    """Distances in metres, gain in steering units per radian of heading error."""

    altitude_m: float = 2.0
    lookahead_min_m: float = 3.0
    lookahead_s: float = 2.0  # lookahead grows with speed: this many seconds of travel
    heading_gain: float = 1.4  # s per rad; with CAA's pi/2 and k_yaw=1, ≈ 2.2 rad/s per rad
    swerve_start_m: float = 13.0  # begin moving to the gap this far before the obstacle
    swerve_full_m: float = 6.0  # be on the gap's line from here ...
    swerve_hold_m: float = 1.5  # ... until this far past it
    swerve_release_m: float = 5.0  # back to the centre line over this distance
    edge_margin_m: float = 0.9  # never plan closer than this to the road's edge
    corridor_length_m: float = 5.0  # collision label: look this far ahead ...
    corridor_half_width_m: float = 0.6  # ... and this far either side of the heading
    brake_p: float = 0.5  # the expert's own p when its corridor is blocked


def reaches_flight_band(o: Obstacle, altitude_m: float) -> bool:
    """True when the obstacle's top is high enough to hit a drone at ``altitude_m``."""
    return o.size[2] >= altitude_m - FLIGHT_BAND_MARGIN_M


def _overlaps(poly: np.ndarray, length: float, half_w: float) -> bool:
    """Separating-axis test of a convex polygon (body frame: x forward, y left) against
    the box [0, length] × [-half_w, half_w]."""
    if poly[:, 0].max() < 0.0 or poly[:, 0].min() > length:
        return False
    if poly[:, 1].max() < -half_w or poly[:, 1].min() > half_w:
        return False
    box = np.array([[0.0, -half_w], [length, -half_w], [length, half_w], [0.0, half_w]])
    for i in range(len(poly)):
        edge = poly[(i + 1) % len(poly)] - poly[i]
        axis = np.array([-edge[1], edge[0]])
        a, b = poly @ axis, box @ axis
        if a.max() < b.min() or b.max() < a.min():
            return False
    return True


class CollisionOracle:
    """The collision-label rule over one world's tall obstacles (see the module doc).

    Partitions that appear count where they end up (the oracle is privileged and knows
    they will); patrolling obstacles count where they are at the ``t_s`` asked about,
    except those in ``left_out`` (the expert's crossers, which it times instead)."""

    def __init__(
        self,
        world: WorldSpec,
        params: ExpertParams | None = None,
        left_out: tuple[Obstacle, ...] = (),
    ) -> None:
        self.params = params or ExpertParams()
        band = [o for o in world.obstacles if reaches_flight_band(o, self.params.altitude_m)]
        tall = [o for o in band if o.motion is None or o.motion.mode != "patrol"]
        skip = {id(o) for o in left_out}
        self._patrols = [o for o in band if o.motion is not None and o.motion.mode == "patrol"
                         and id(o) not in skip]  # fmt: skip
        self._corners = np.array([o.corners() for o in tall]).reshape(-1, 4, 2)
        self._centres = np.array([[o.x, o.y] for o in tall]).reshape(-1, 2)
        self._radii = np.array([math.hypot(o.size[0], o.size[1]) / 2 for o in tall])
        self._yaw = np.array([o.yaw for o in tall])
        self._half = np.array([[o.size[0] / 2, o.size[1] / 2] for o in tall]).reshape(-1, 2)

    def clearance(self, x: float, y: float) -> float:
        """Distance (m) from world (x, y) to the nearest tall obstacle's footprint."""
        if len(self._radii) == 0:
            return math.inf
        rx, ry = x - self._centres[:, 0], y - self._centres[:, 1]
        c, s = np.cos(self._yaw), np.sin(self._yaw)
        lx, ly = np.abs(rx * c + ry * s), np.abs(-rx * s + ry * c)  # obstacle's own frame
        dx = np.maximum(lx - self._half[:, 0], 0.0)
        dy = np.maximum(ly - self._half[:, 1], 0.0)
        return float(np.hypot(dx, dy).min())

    def label(self, x: float, y: float, yaw_world: float, t_s: float | None = None) -> int:
        """1 if a tall obstacle lies in the corridor ahead of world pose (x, y, yaw);
        patrolling obstacles are placed at sim time ``t_s`` (None: left out)."""
        prm = self.params
        if t_s is not None and self._patrols and self._patrol_label(x, y, yaw_world, t_s):
            return 1
        if len(self._radii) == 0:
            return 0
        reach = prm.corridor_length_m + prm.corridor_half_width_m
        d = np.hypot(self._centres[:, 0] - x, self._centres[:, 1] - y) - self._radii
        c, s = math.cos(yaw_world), math.sin(yaw_world)
        for k in np.flatnonzero(d <= reach):
            rel = self._corners[k] - (x, y)
            body = np.stack([rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c], 1)
            if _overlaps(body, prm.corridor_length_m, prm.corridor_half_width_m):
                return 1
        return 0

    def _patrol_label(self, x: float, y: float, yaw_world: float, t_s: float) -> bool:
        prm = self.params
        c, s = math.cos(yaw_world), math.sin(yaw_world)
        for o in self._patrols:
            ox, oy, _, oyaw = o.pose_at(t_s)
            if math.hypot(ox - x, oy - y) > prm.corridor_length_m + 4.0:
                continue
            moved = replace(o, x=ox, y=oy, yaw=oyaw, motion=None)
            rel = moved.corners() - (x, y)
            body = np.stack([rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c], 1)
            if _overlaps(body, prm.corridor_length_m, prm.corridor_half_width_m):
                return True
        return False


def collision_label(world: WorldSpec, x: float, y: float, yaw_world: float) -> int:
    """One-off form of :meth:`CollisionOracle.label` (builds the oracle each call)."""
    return CollisionOracle(world).label(x, y, yaw_world)


@dataclass(frozen=True)
class _Crossing:
    """A patrol across the road: where it crosses (arc length, m), the zone of road the
    drone must keep out of while it is in the drone's lane, and how to read its lateral."""

    obstacle: Obstacle
    s_m: float
    zone: tuple[float, float]
    centre: tuple[float, float]
    right: tuple[float, float]
    half_across_m: float  # the crosser's half-extent across the road (along its walk)

    def lateral(self, t_s: float) -> float:
        x, y, _, _ = self.obstacle.pose_at(t_s)
        return (x - self.centre[0]) * self.right[0] + (y - self.centre[1]) * self.right[1]


_DRONE_HALF_M = 0.25
_CROSS_MARGIN_S_M = 0.5  # along the road, beyond footprints, kept clear of a crossing
_CROSS_MARGIN_LAT_M = 0.5  # across it: how near a crosser may pass the drone's line
# From rest, the drone lags a flight at V_max by about CAA's filter (alpha = 0.5 at 10 Hz:
# 0.14 s) plus the vehicle's velocity lag (0.25 s) plus up to a decision period.
_START_LAG_S = 0.5
_CROSS_MARGIN_T_S = 0.15  # timing margin at each end of the passage
_EXTENT_HOLD_M = 4.0  # a deep plan item (cluster, patrol) is held this much longer


class Expert:
    """Privileged steering for one world. Call :meth:`command` with the drone's pose.

    Moving obstacles: a patrol along the road and a partition that appears are planned
    around like static obstacles, over the whole stretch of road they can occupy (it
    knows where they will be). A patrol across the road is waited for: when the drone
    would be in the crossing zone while the crosser is in its lane, it stops before the
    zone (p = 1) until the way is clear for the whole passage."""

    def __init__(
        self, world: WorldSpec, params: ExpertParams | None = None, v_max_m_s: float = 2.0
    ) -> None:
        self.params = prm = params or ExpertParams()
        self.v_max_m_s = v_max_m_s
        self.road = Road(world.centreline, world.road_width_m)
        hw = self.road.half_width_m
        limit = hw - prm.edge_margin_m
        # (s mid, s from, s to, target lateral, obstacle lateral)
        plan: list[tuple[float, float, float, float, float]] = []
        groups: dict[int, list[Obstacle]] = {}
        self._crossings: list[_Crossing] = []
        for o in world.obstacles:
            if not (o.on_road and reaches_flight_band(o, prm.altitude_m)):
                continue
            if o.group is not None:
                groups.setdefault(o.group, []).append(o)
                continue
            if o.motion is not None and o.motion.mode == "patrol":
                item = self._patrol_item(o)
                if item is not None:
                    plan.append(item)
                continue
            pts = [self.road.project(float(cx), float(cy)) for cx, cy in o.corners()]
            lo, hi = min(q.lateral_m for q in pts), max(q.lateral_m for q in pts)
            s_mid = sum(q.s_m for q in pts) / 4.0
            # The wider gap; its centre, kept off the road's edge.
            target = (lo - hw) / 2.0 if lo + hw >= hw - hi else (hi + hw) / 2.0
            plan.append((s_mid, s_mid, s_mid, float(np.clip(target, -limit, limit)),
                         (lo + hi) / 2.0))  # fmt: skip
        for members in groups.values():  # a dead-end cluster: one item over its extent
            corners = [c for o in members for c in o.corners()]
            pts = [self.road.project(float(cx), float(cy)) for cx, cy in corners]
            plan.append(self._extent_item(pts))
        # Crossers are waited for and timed, not braked for: a brake on one the drone has
        # been let past would keep it in the crosser's way for longer.
        self.oracle = CollisionOracle(world, prm, tuple(c.obstacle for c in self._crossings))
        self._committed: set[int] = set()  # crossings the drone has been let past
        plan.sort()
        self._plan_s = np.array([p[0] for p in plan])
        self._plan_lo = np.array([p[1] for p in plan])
        self._plan_hi = np.array([p[2] for p in plan])
        self._plan_lat = np.array([p[3] for p in plan])
        self._obstacle_lat = np.array([p[4] for p in plan])
        self._hint: float | None = None

    def _extent_item(self, pts: list) -> tuple[float, float, float, float, float]:
        hw = self.road.half_width_m
        limit = hw - self.params.edge_margin_m
        lo, hi = min(q.lateral_m for q in pts), max(q.lateral_m for q in pts)
        s_lo, s_hi = min(q.s_m for q in pts), max(q.s_m for q in pts)
        target = (lo - hw) / 2.0 if lo + hw >= hw - hi else (hi + hw) / 2.0
        return ((s_lo + s_hi) / 2.0, s_lo, s_hi + _EXTENT_HOLD_M,
                float(np.clip(target, -limit, limit)), (lo + hi) / 2.0)  # fmt: skip

    def _patrol_item(self, o: Obstacle) -> tuple[float, float, float, float, float] | None:
        """A patrol along the road becomes a plan item over its path's stretch; one across
        the road becomes a crossing to wait for (returns None)."""
        assert o.motion is not None
        path = [self.road.project(float(x), float(y)) for x, y in o.motion.path]
        lats = [q.lateral_m for q in path]
        if max(lats) - min(lats) > 2.0:
            s_c = sum(q.s_m for q in path) / len(path)
            x, y, h = self.road.point_at(s_c)
            # A crosser walks along its own x (its yaw is its walking direction), so its
            # footprint is size[1] deep along the road and size[0] wide across it; the
            # bound is its footprint rotated by its path's angle to the road's normal.
            skew = abs(wrap_pi(math.atan2(path[-1].s_m - path[0].s_m,
                                          path[-1].lateral_m - path[0].lateral_m)))  # fmt: skip
            skew = min(skew, math.pi - skew)
            along = (o.size[1] * math.cos(skew) + o.size[0] * math.sin(skew)) / 2.0
            across = (o.size[0] * math.cos(skew) + o.size[1] * math.sin(skew)) / 2.0
            pad = along + _DRONE_HALF_M + _CROSS_MARGIN_S_M
            right = (math.sin(h), -math.cos(h))
            self._crossings.append(_Crossing(o, s_c, (s_c - pad, s_c + pad), (x, y), right, across))
            return None
        half = o.size[1] / 2.0 + 0.1  # its width, plus the bow of a long body on a curve
        pts = [
            self.road.project(float(cx), float(cy))
            for q in path
            for cx, cy in (self.road.offset_point(q.s_m, q.lateral_m - half),
                           self.road.offset_point(q.s_m, q.lateral_m + half))
        ]  # fmt: skip
        s_lo, s_hi = min(q.s_m for q in path), max(q.s_m for q in path)
        pts.append(self.road.project(*self.road.offset_point(s_lo - o.size[0] / 2, lats[0])))
        pts.append(self.road.project(*self.road.offset_point(s_hi + o.size[0] / 2, lats[-1])))
        return self._extent_item(pts)

    @property
    def obstacle_s(self) -> np.ndarray:
        """Arc lengths (m) of the on-road obstacles the plan swerves around."""
        return self._plan_s

    @property
    def obstacle_lateral(self) -> np.ndarray:
        """Lateral centres (m, + right) of those obstacles' footprints."""
        return self._obstacle_lat

    def reset(self) -> None:
        """Forget the tracked road position and the crossings it was let past (call after
        the drone is moved by a jump)."""
        self._hint = None
        self._committed.clear()

    def target_lateral(self, s_m: float) -> float:
        """Planned lateral offset (m, + right) at arc length ``s_m``."""
        prm = self.params
        best_w, best_lat = 0.0, 0.0
        start = prm.swerve_start_m
        near = np.flatnonzero((s_m >= self._plan_lo - start) & (s_m <= self._plan_hi + start))
        for k in near:
            ahead = self._plan_lo[k] - s_m  # > 0: obstacle still ahead
            past = s_m - self._plan_hi[k]  # > 0: behind the drone
            if ahead >= prm.swerve_full_m:
                w = (prm.swerve_start_m - ahead) / (prm.swerve_start_m - prm.swerve_full_m)
            elif past <= prm.swerve_hold_m:
                w = 1.0
            else:
                w = 1.0 - (past - prm.swerve_hold_m) / prm.swerve_release_m
            w = min(max(w, 0.0), 1.0)
            if w > best_w:  # the obstacle that matters most right here wins
                best_w, best_lat = w, float(self._plan_lat[k])
        return best_w * best_lat

    def command(
        self,
        x: float,
        y: float,
        yaw_world: float,
        speed_m_s: float,
        t_s: float | None = None,
    ) -> tuple[float, float]:
        """Expert (s, p) at world pose (x, y, yaw) flying at ``speed_m_s`` (m/s), at sim
        time ``t_s`` (s; None: moving obstacles are not looked at).

        s: steering toward the pursuit point on the plan, in [-1, 1];
        p: 1 when waiting for a crossing, ``brake_p`` when the collision corridor is
        blocked, else 0.
        """
        prm = self.params
        rp = self.road.project(x, y, hint_s=self._hint)
        self._hint = rp.s_m
        look = max(prm.lookahead_min_m, prm.lookahead_s * speed_m_s)
        s_t = rp.s_m + look
        tx, ty = self.road.offset_point(s_t, self.target_lateral(s_t))
        bearing = math.atan2(ty - y, tx - x)
        err = wrap_pi(bearing - yaw_world)  # > 0: target is to the left (world CCW)
        s = float(np.clip(-prm.heading_gain * err, -1.0, 1.0))
        if t_s is not None and self._must_wait(rp.s_m, rp.lateral_m, speed_m_s, t_s):
            return s, 1.0
        p = prm.brake_p * self.oracle.label(x, y, yaw_world, t_s)
        return s, p

    def _must_wait(self, s_m: float, lateral_m: float, speed_m_s: float, t_s: float) -> bool:
        """True when a crosser would be in the drone's lane while the drone passes its
        crossing zone, and the zone is still ahead.

        The passage is timed as a flight at V_max from the current speed: in the zone no
        earlier than at the larger of the two speeds, out of it no later than at V_max
        after the start lag. Once a go is given for a crossing, the drone is committed to
        it and does not brake for it again (a stop half-way would keep it in the zone
        longer than the check allowed for); once in the zone, it goes on."""
        u = max(self.v_max_m_s, 0.5)
        for k, c in enumerate(self._crossings):
            lo, hi = c.zone
            if s_m >= lo or lo - s_m > 25.0 or k in self._committed:
                continue
            stop_m = 1.0 + speed_m_s + speed_m_s * speed_m_s / 4.0
            if lo - s_m > stop_m + 1.5:
                continue  # no need to decide yet: it can still stop later
            lag = _START_LAG_S * max(0.0, 1.0 - speed_m_s / u)
            t_in = max(0.0, (lo - s_m) / max(u, speed_m_s) - _CROSS_MARGIN_T_S)
            t_out = (hi - s_m) / u + lag + _CROSS_MARGIN_T_S
            lanes = (self.target_lateral(c.s_m), lateral_m)
            reach = c.half_across_m + _DRONE_HALF_M + _CROSS_MARGIN_LAT_M
            for tau in np.arange(t_in, t_out + 1e-9, 0.05):
                lat = c.lateral(t_s + float(tau))
                if min(abs(lat - lane) for lane in lanes) < reach:
                    return True
            self._committed.add(k)
        return False

    def command_from_truth(self, truth: GroundTruth) -> tuple[float, float]:
        """:meth:`command` from a sim ground-truth record (NED pose)."""
        n, e, _ = truth.position_ned
        vn, ve, _ = truth.velocity_ned
        yaw = yaw_ned_to_world(truth.yaw_rad)
        return self.command(n, -e, yaw, math.hypot(vn, ve), truth.t_s)


class ExpertPolicy:
    """The expert as a :class:`companion.policy.Policy` for the simulated-time evaluator:
    it ignores the image and reads the pose handed to :meth:`observe` (privileged)."""

    name = "expert"

    def __init__(
        self, world: WorldSpec, params: ExpertParams | None = None, v_max_m_s: float = 2.0
    ) -> None:
        self.expert = Expert(world, params, v_max_m_s)
        self._truth: GroundTruth | None = None

    def observe(self, truth: GroundTruth) -> None:
        self._truth = truth

    def decide(self, frame: object):  # -> companion.policy.NavDecision
        from navcore.decision import NavDecision

        if self._truth is None:
            raise RuntimeError("ExpertPolicy.decide called before observe(truth)")
        s, p = self.expert.command_from_truth(self._truth)
        return NavDecision(s=s, p=p)

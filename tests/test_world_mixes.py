"""Difficulty mixes: held-out kinds, moving obstacles, partitions, verges, dead ends."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from codrone.sim.expert import Expert
from codrone.training.dataset import HeldOutWorldError, check_trainable, make_dataset
from sitl_bridge.road import Road
from sitl_bridge.sim import SimConfig, SimCore
from sitl_bridge.world import (
    MIXES,
    TAKEOFF_CLEAR_M,
    Motion,
    Obstacle,
    WorldSpec,
    generate_world,
    straight_world,
)
from sitl_bridge.world_mixes import NOVEL_STATIC_KINDS

LEGACY = json.loads((Path(__file__).parent / "data" / "legacy_worlds.json").read_text())


@pytest.mark.parametrize("key", sorted(LEGACY["worlds"]))
def test_levels_are_byte_identical_to_the_worlds_made_before_the_mixes(key):
    level, seed = key.split("/")
    text = generate_world(int(seed), level).to_json()
    assert hashlib.sha256(text.encode()).hexdigest() == LEGACY["worlds"][key]


@pytest.mark.parametrize("key", sorted(LEGACY["expert"]))
def test_expert_commands_on_levels_are_unchanged(key):
    level, seed = key.split("/")
    expert = Expert(generate_world(int(seed), level))
    vals = []
    for s in np.arange(0, 300, 0.7):
        for lat in (-1.0, 0.0, 1.3):
            x, y = expert.road.offset_point(float(s), lat)
            cmd = expert.command(x, y, expert.road.point_at(float(s))[2] + 0.1, 2.0)
            vals.append([round(cmd[0], 9), round(cmd[1], 9)])
    assert hashlib.sha256(json.dumps(vals).encode()).hexdigest() == LEGACY["expert"][key]


@pytest.mark.parametrize("mix", MIXES)
def test_mixes_generate_deterministically_and_round_trip(mix):
    a, b = generate_world(11, mix), generate_world(11, mix)
    assert a.to_json() == b.to_json()
    assert WorldSpec.from_json(a.to_json()) == a
    assert a.centreline == generate_world(11, "medium").centreline  # the level's road
    assert all("novelty" in o for o in json.loads(a.to_json())["obstacles"])
    road = Road(a.centreline, a.road_width_m)
    for o in a.obstacles:
        if o.on_road and o.motion is None:
            s_min = min(road.project(float(x), float(y)).s_m for x, y in o.corners())
            assert s_min >= TAKEOFF_CLEAR_M, o


def test_each_mix_holds_its_features():
    kinds = {m: [o for o in generate_world(3, m).obstacles] for m in MIXES}
    novel = {o.kind for seed in (3, 4) for o in generate_world(seed, "novel").obstacles}
    assert novel >= set(NOVEL_STATIC_KINDS)
    assert not any(o.moving for o in kinds["novel"])
    dyn = kinds["dynamic"] + list(generate_world(4, "dynamic").obstacles)
    assert {o.motion.mode for o in dyn if o.moving} == {"patrol", "rise", "slide"}
    assert {o.kind for o in dyn if o.moving} >= {"person", "panel"}
    verge = kinds["verge"]
    assert not any(o.novel or o.moving for o in verge)  # the verge mix is trainable
    assert any(o.group is not None for o in verge)
    assert sum(o.kind == "bush" and o.size[2] >= 2.0 for o in verge) > 10
    mixed = kinds["mixed"]
    assert any(o.novel for o in mixed) and any(o.moving for o in mixed)
    assert any(o.group is not None for o in mixed)


@pytest.mark.parametrize("mix", MIXES)
def test_static_obstacles_and_clusters_leave_a_way_round(mix):
    w = generate_world(21, mix)
    road = Road(w.centreline, w.road_width_m)
    hw = road.half_width_m
    groups: dict[int, list[Obstacle]] = {}
    for o in w.obstacles:
        if not o.on_road or (o.motion is not None and o.motion.mode == "patrol"):
            continue
        if o.group is not None:
            groups.setdefault(o.group, []).append(o)
            continue
        lats = [road.project(float(x), float(y)).lateral_m for x, y in o.corners()]
        assert max(min(lats) + hw, hw - max(lats)) >= 2.5, o
    for members in groups.values():
        lats = [road.project(float(x), float(y)).lateral_m for o in members for x, y in o.corners()]
        gap = max(min(lats) + hw, hw - max(lats))
        assert 2.0 <= gap < 3.0, members  # blocks the lane, leaves a way round


def test_verge_bushes_touch_the_road_edge_without_reaching_onto_it():
    w = generate_world(3, "verge")
    road = Road(w.centreline, w.road_width_m)
    verge = [o for o in w.obstacles if o.kind == "bush" and o.size[2] >= 2.0]
    for o in verge:
        corner = min(abs(road.project(float(x), float(y)).lateral_m) for x, y in o.corners())
        assert road.half_width_m < corner < road.half_width_m + 0.3, o


def test_obstacle_motion_is_a_pure_function_of_time_at_walking_speed():
    a = [o for o in generate_world(5, "dynamic").obstacles if o.moving]
    b = [o for o in generate_world(5, "dynamic").obstacles if o.moving]
    assert a == b
    for o in a:
        if o.motion.mode != "patrol":
            continue
        assert 0.5 <= o.motion.speed_m_s <= 1.5
        poses = [o.pose_at(t) for t in np.arange(0.0, 60.0, 0.5)]
        assert poses == [o.pose_at(t) for t in np.arange(0.0, 60.0, 0.5)]
        steps = [
            math.hypot(q[0] - p[0], q[1] - p[1]) for p, q in zip(poses[:-1], poses[1:], strict=True)
        ]
        assert max(steps) <= o.motion.speed_m_s * 0.5 + 1e-9
        assert o.pose_at(0.0)[:2] == (o.x, o.y)


def _person_crossing(x: float = 10.0) -> Obstacle:
    motion = Motion("patrol", ((x, 4.5), (x, -4.5)), 1.0, 0.0)
    o = Obstacle("person", x, 4.5, 0.0, (0.45, 0.45, 2.0), True, motion)
    px, py, _, yaw = o.pose_at(0.0)
    return replace(o, x=px, y=py, yaw=yaw)


def _hover(sim: SimCore, until_s: float):
    sim.vehicle.set_position(0.0, 0.0, -2.0)
    result = None
    while sim.t_s < until_s - 1e-9:
        result = sim.step()
    return result


def test_a_moving_obstacle_shows_in_the_true_depth():
    with SimCore(straight_world(obstacles=(_person_crossing(),)), SimConfig()) as sim:
        sim.vehicle.state.position_ned[:] = (0.0, 0.0, -2.0)
        _hover(sim, 0.5)  # the person stands 4 m to the left
        away = sim.render().depth_m[80:100, 95:105].min()
        truth = _hover(sim, 4.5).truth  # now on the road's centre line, 10 m ahead
        ahead = sim.render().depth_m[80:100, 95:105].min()
    assert away > 15.0
    assert ahead == pytest.approx(10.0 - 0.15 - 0.225, abs=0.3)
    assert truth.nearest_kind == "person" and truth.nearest_moving and truth.nearest_novel
    assert truth.nearest_obstacle_m == pytest.approx(10.0 - 0.225, abs=0.2)


def test_a_walker_that_reaches_the_hovering_drone_is_a_collision_with_its_kind():
    with SimCore(straight_world(obstacles=(_person_crossing(0.0),)), SimConfig()) as sim:
        sim.vehicle.state.position_ned[:] = (0.0, 0.0, -2.0)
        while not sim.done and sim.t_s < 10.0:
            truth = _hover(sim, sim.t_s + 0.01).truth
    assert sim.end_reason == "collision"
    assert truth.hit_kind == "person"


@pytest.mark.parametrize("mode", ["rise", "slide"])
def test_a_partition_appears_when_the_drone_comes_within_its_trigger(mode):
    path = ((30.0, 8.0),) if mode == "slide" else ()
    panel = Obstacle("panel", 30.0, 1.5, 0.0, (0.3, 4.0, 3.0), True, Motion(mode, path, 2.0, 0, 12))
    with SimCore(straight_world(obstacles=(panel,)), SimConfig()) as sim:
        sim.vehicle.state.position_ned[:] = (10.0, 0.0, -2.0)
        sim.vehicle.set_position(10.0, 0.0, -2.0)
        for _ in range(300):
            sim.step()
        clear = sim.render().depth_m[95:105, 100:110].min()
        assert not sim.triggers
        sim.vehicle.set_position(19.0, 0.0, -2.0)  # 11 m from the panel: inside 12 m
        for _ in range(600):
            sim.step()
        blocked = sim.render().depth_m[95:105, 100:110].min()
    assert sim.triggers and clear > 25.0
    assert blocked == pytest.approx(30.0 - 19.0 - 0.15 - 0.15, abs=0.5)


def test_same_seed_same_motion_in_the_simulator():
    world = generate_world(5, "dynamic")

    def run() -> list:
        with SimCore(world, SimConfig()) as sim:
            sim.vehicle.state.position_ned[:] = (30.0, 0.0, -2.0)
            sim.vehicle.set_position(30.0, 0.0, -2.0)
            out = []
            for _ in range(200):
                t = sim.step().truth
                out.append((t.nearest_obstacle_m, t.nearest_kind))
            return out

    assert run() == run()


@pytest.mark.parametrize("mix", ["novel", "dynamic", "mixed"])
def test_novel_kinds_never_reach_a_dataset(mix, tmp_path):
    with pytest.raises(HeldOutWorldError, match="novel kinds"):
        check_trainable(generate_world(0, mix))
    with pytest.raises(HeldOutWorldError):
        make_dataset(tmp_path / "d", [0, 1], difficulty=mix, workers=1)
    assert not (tmp_path / "d").exists()  # refused before anything was written
    check_trainable(generate_world(0, "verge"))  # bushes and clusters of seen kinds pass


def test_spec_cannot_mark_a_novel_kind_seen():
    d = json.loads(generate_world(3, "novel").to_json())
    k = next(i for i, o in enumerate(d["obstacles"]) if o["novelty"] == "novel")
    d["obstacles"][k]["novelty"] = "seen"
    with pytest.raises(ValueError, match="novelty"):
        WorldSpec.from_dict(d)
    d = json.loads(generate_world(3, "dynamic").to_json())
    k = next(i for i, o in enumerate(d["obstacles"]) if "motion" in o)
    d["obstacles"][k]["motion"]["speed_m_s"] = -1.0
    with pytest.raises(ValueError, match="speed_m_s"):
        WorldSpec.from_dict(d)


class _Straight:
    """A stand-in policy: straight ahead at a fixed collision probability."""

    name = "straight-stand-in"

    def __init__(self, p: float) -> None:
        self.p = p

    def decide(self, frame):
        from navcore.decision import NavDecision

        return NavDecision(s=0.0, p=self.p)


def test_flight_records_name_the_obstacle_hit_and_the_one_stopped_at():
    from codrone.sim.flight import fly
    from navcore.caa import ControlParams
    from sitl_bridge.world import wall_world

    hit = fly(wall_world(8.0), _Straight(0.0), ControlParams(v_max_m_s=3.0), time_limit_s=10.0)
    assert hit.end_reason == "collision" and hit.end_obstacle_kind == "wall"
    assert not hit.end_obstacle_novel and hit.off_road_s == 0.0
    block = Obstacle("road_block", 6.0, 0.0, 0.0, (1.5, 2.0, 2.4), True)
    stop = fly(straight_world(obstacles=(block,)), _Straight(1.0), ControlParams(),
               time_limit_s=10.0, stop_window_s=3.0)  # fmt: skip
    assert stop.end_reason == "stopped" and stop.end_obstacle_kind == "road_block"
    assert stop.end_obstacle_novel and not stop.end_obstacle_moving

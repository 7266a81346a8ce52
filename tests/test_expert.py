"""The privileged expert: the collision-label rule and the steering it labels with."""

import math

import pytest

from codrone.sim.expert import CollisionOracle, Expert, ExpertPolicy, collision_label
from codrone.sim.flight import fly
from navcore.caa import ControlParams
from sitl_bridge.camera import CameraConfig
from sitl_bridge.sim import SimConfig
from sitl_bridge.world import Obstacle, generate_world, straight_world


def pole(x, y=0.0, height=3.0):
    return Obstacle("pole", x, y, 0.0, (0.3, 0.3, height), True)


@pytest.mark.parametrize(
    "obstacle,label",
    [
        (pole(3.0), 1),  # in the corridor, 3 m ahead
        (pole(4.9), 1),  # its near face is inside the 5 m corridor
        (pole(8.0), 0),  # too far ahead
        (pole(3.0, y=1.5), 0),  # beside the corridor (world y = left)
        (pole(-2.0), 0),  # behind
        (pole(3.0, height=1.0), 0),  # a low object is flown over at 2 m
    ],
)
def test_collision_label_is_the_corridor_rule(obstacle, label):
    world = straight_world(obstacles=(obstacle,))
    assert collision_label(world, 0.0, 0.0, 0.0) == label


def test_collision_label_follows_the_heading():
    world = straight_world(obstacles=(pole(0.0, y=3.0),))  # 3 m to the left (world +y)
    oracle = CollisionOracle(world)
    assert oracle.label(0.0, 0.0, 0.0) == 0
    assert oracle.label(0.0, 0.0, math.pi / 2) == 1  # turned left, facing it


def test_expert_steers_back_to_the_centre():
    expert = Expert(straight_world())
    s_left, _ = expert.command(10.0, 1.5, 0.0, 2.0)  # 1.5 m left of centre (world +y)
    s_right, _ = expert.command(10.0, -1.5, 0.0, 2.0)
    assert s_left > 0.1 and s_right < -0.1  # s > 0 steers right
    assert expert.command(10.0, 0.0, 0.0, 2.0)[0] == pytest.approx(0.0, abs=1e-6)


def test_expert_plans_around_a_pole_and_back():
    expert = Expert(straight_world(obstacles=(pole(40.0, y=0.5),)))  # slightly left
    assert expert.target_lateral(10.0) == 0.0
    assert expert.target_lateral(38.0) > 1.0  # into the wider gap on the right
    assert expert.target_lateral(60.0) == 0.0


def test_expert_brakes_only_when_its_corridor_is_blocked():
    expert = Expert(straight_world(obstacles=(pole(23.0),)))
    assert expert.command(10.0, 0.0, 0.0, 2.0)[1] == 0.0
    assert expert.command(20.0, 0.0, 0.0, 2.0)[1] == expert.params.brake_p


def test_expert_flies_a_medium_world_without_collision():
    world = generate_world(1000, "medium")
    record = fly(world, ExpertPolicy(world), ControlParams(v_max_m_s=2.0), time_limit_s=40.0)
    assert record.end_reason == "time_limit"
    assert record.distance_m > 70.0


# A fast cart (1.46 m/s) across a 6.5 m road: before the passage was timed from rest,
# the wait for it never ended on these tuning seeds (the drone hovered until "stopped").
FAST_CART_SEEDS = ((2, 117.8), (35, None))


def _crossing_near(expert: Expert, s_m: float):
    return min(expert._crossings, key=lambda c: abs(c.s_m - s_m))


def test_a_wait_at_a_fast_crossing_cart_ends_within_one_of_its_passes():
    world = generate_world(2, "dynamic")
    expert = Expert(world, v_max_m_s=2.0)
    c = _crossing_near(expert, FAST_CART_SEEDS[0][1])
    assert c.obstacle.kind == "cart" and c.obstacle.motion.speed_m_s > 1.4
    x, y, h = expert.road.point_at(c.zone[0] - 2.5)  # hovering 2.5 m before its zone
    walk = 2.0 * math.dist(*c.obstacle.motion.path) / c.obstacle.motion.speed_m_s
    waits = []
    for k in range(int(walk / 0.1) + 1):
        expert.reset()
        waits.append(expert.command(x, y, h, 0.0, 60.0 + 0.1 * k)[1] == 1.0)
    assert any(waits) and not all(waits)  # it does wait, and the way opens in one period


def test_the_expert_is_not_braked_for_a_crosser_it_was_let_past():
    world = generate_world(2, "dynamic")
    expert = Expert(world, v_max_m_s=2.0)
    c = _crossing_near(expert, FAST_CART_SEEDS[0][1])
    assert all(o is not c.obstacle for o in expert.oracle._patrols)


def test_the_expert_flies_past_fast_crossing_carts():
    # The camera is 8 x 8: the expert reads the ground truth, never the image.
    world = generate_world(FAST_CART_SEEDS[1][0], "dynamic")
    config = SimConfig(camera=CameraConfig(width=8, height=8))
    record = fly(world, ExpertPolicy(world, v_max_m_s=2.0), ControlParams(v_max_m_s=2.0),
                 time_limit_s=75.0, sim_config=config)  # fmt: skip
    assert record.end_reason == "time_limit"  # it stopped at 54.8 m (57.8 s) before
    assert record.distance_m > 120.0

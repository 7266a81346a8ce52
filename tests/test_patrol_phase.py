"""Advancing a world's patrols (sitl_bridge.obstacles.advance_patrol): the same walkers and
vehicles, met at another point of their cycle; nothing else in the world moves."""

from __future__ import annotations

import pytest

from sitl_bridge.obstacles import advance_patrol
from sitl_bridge.world import generate_world, with_patrols_advanced


def _patrols(world):
    return [o for o in world.obstacles if o.motion is not None and o.motion.mode == "patrol"]


def test_an_advanced_patrol_is_the_same_motion_later_in_its_cycle():
    world = generate_world(8500, "mixed")
    patrols = _patrols(world)
    assert patrols, "a mixed world has walkers or vehicles"
    for o in patrols:
        later = advance_patrol(o, 0.25)
        dt = (
            0.25
            * 2.0
            * sum(
                ((bx - ax) ** 2 + (by - ay) ** 2) ** 0.5
                for (ax, ay), (bx, by) in zip(o.motion.path[:-1], o.motion.path[1:], strict=True)
            )
            / o.motion.speed_m_s
        )
        for t in (0.0, 3.0, 17.5):
            assert later.pose_at(t) == pytest.approx(o.pose_at(t + dt), abs=1e-6)
        assert (later.x, later.y, later.yaw) == pytest.approx(
            later.pose_at(0.0)[:2] + (later.pose_at(0.0)[3],)
        )


def test_only_patrols_move_and_fraction_zero_is_the_world_itself():
    world = generate_world(8500, "mixed")
    assert with_patrols_advanced(world, 0.0) == world
    moved = with_patrols_advanced(world, 0.5)
    assert len(moved.obstacles) == len(world.obstacles)
    changed = [a for a, b in zip(world.obstacles, moved.obstacles, strict=True) if a != b]
    assert changed and all(o.motion is not None and o.motion.mode == "patrol" for o in changed)
    assert moved.centreline == world.centreline and moved.seed == world.seed


@pytest.mark.parametrize("bad", [-0.1, 1.0, float("nan")])
def test_a_fraction_outside_one_cycle_is_refused(bad):
    o = _patrols(generate_world(8500, "mixed"))[0]
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        advance_patrol(o, bad)

"""World generation and road geometry."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sitl_bridge.road import Road
from sitl_bridge.world import (
    MIN_GAP_M,
    TAKEOFF_CLEAR_M,
    Obstacle,
    WorldSpec,
    generate_world,
    straight_world,
    wall_world,
)


@pytest.fixture(scope="module")
def medium() -> WorldSpec:
    return generate_world(7, "medium")


def test_same_seed_gives_same_json_and_other_seeds_differ():
    assert generate_world(3).to_json() == generate_world(3).to_json()
    assert generate_world(3).to_json() != generate_world(4).to_json()


def test_json_round_trip_is_lossless(medium):
    assert WorldSpec.from_json(medium.to_json()) == medium


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.pop("centreline"), "missing"),
        (lambda d: d.update(difficulty="insane"), "difficulty"),
        (lambda d: d.update(road_width_m=-1.0), "road_width_m"),
        (lambda d: d.update(sea_side="up"), "sea_side"),
        (lambda d: d.update(centreline=[[0.0, 0.0]]), "centreline"),
        (lambda d: d["obstacles"][0].update(kind="ufo"), "kind"),
        (lambda d: d["obstacles"][0].update(size=[1.0, 0.0, 1.0]), "size"),
        (lambda d: d["obstacles"][0].update(x="north"), "x"),
    ],
)
def test_from_dict_rejects_bad_input_with_value_error(medium, mutate, message):
    d = json.loads(medium.to_json())
    mutate(d)
    with pytest.raises(ValueError, match=message):
        WorldSpec.from_dict(d)


def test_from_json_rejects_garbage():
    with pytest.raises(ValueError):
        WorldSpec.from_json("{not json")
    with pytest.raises(ValueError):
        WorldSpec.from_json("[1, 2]")


def test_unknown_difficulty_raises():
    with pytest.raises(ValueError, match="difficulty"):
        generate_world(0, "nightmare")


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_road_geometry_width_radius_and_length(seed):
    w = generate_world(seed)
    assert 6.0 <= w.road_width_m <= 8.0
    pts = np.array(w.centreline)
    assert np.allclose(pts[0], (0.0, 0.0))
    assert pts[1][0] > 0.99 and abs(pts[1][1]) < 1e-9  # heads north (+x)
    step = np.hypot(*np.diff(pts, axis=0).T)
    assert np.allclose(step, 1.0, atol=0.05)
    assert Road(w.centreline, w.road_width_m).length_m >= 800.0
    # Circumradius of every three consecutive points.
    a, b, c = pts[:-2], pts[1:-1], pts[2:]
    ab, bc, ca = (np.hypot(*(q - r).T) for q, r in ((a, b), (b, c), (c, a)))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore"):
        radius = ab * bc * ca / (2.0 * cross)
    assert radius.min() >= 20.0


def _on_road(w: WorldSpec) -> list[Obstacle]:
    return [o for o in w.obstacles if o.on_road]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_medium_on_road_spacing_is_15_to_30_m(seed):
    w = generate_world(seed, "medium")
    road = Road(w.centreline, w.road_width_m)
    s = np.sort([road.project(o.x, o.y).s_m for o in _on_road(w)])
    assert 15.0 <= float(np.mean(np.diff(s))) <= 30.0


def test_difficulty_orders_obstacle_density():
    counts = [len(_on_road(generate_world(5, d))) for d in ("easy", "medium", "hard")]
    assert counts[0] < counts[1] < counts[2]
    walls = [
        sum(o.kind == "wall" for o in _on_road(generate_world(5, d))) for d in ("medium", "hard")
    ]
    assert walls[1] > walls[0]


@pytest.mark.parametrize("difficulty", ["easy", "medium", "hard"])
def test_no_on_road_obstacle_closes_the_road(difficulty):
    w = generate_world(11, difficulty)
    road = Road(w.centreline, w.road_width_m)
    hw = road.half_width_m
    for o in _on_road(w):
        lats = [road.project(float(x), float(y)).lateral_m for x, y in o.corners()]
        gap = max(min(lats) + hw, hw - max(lats))
        assert gap >= MIN_GAP_M, (o, gap)
        s_min = min(road.project(float(x), float(y)).s_m for x, y in o.corners())
        assert s_min >= TAKEOFF_CLEAR_M


def test_vegetation_stands_1_to_3_m_off_the_road_edge(medium):
    road = Road(medium.centreline, medium.road_width_m)
    veg = [o for o in medium.obstacles if o.kind in ("tree", "bush", "rock")]
    assert len(veg) > 100
    assert {o.kind for o in veg} == {"tree", "bush", "rock"}
    for o in veg:
        off_edge = abs(road.project(o.x, o.y).lateral_m) - road.half_width_m
        assert 1.0 - 0.05 <= off_edge <= 3.0 + 0.05, o
        # The footprint stays off the road too.
        corner_lats = [abs(road.project(float(x), float(y)).lateral_m) for x, y in o.corners()]
        assert min(corner_lats) > road.half_width_m, o
        assert not o.on_road


def test_straight_and_wall_worlds():
    s = straight_world(120.0, 6.5)
    assert s.centreline[0] == (0.0, 0.0) and s.centreline[-1] == (120.0, 0.0)
    assert s.obstacles == () and s.road_width_m == 6.5
    w = wall_world(15.0, 7.0)
    (wall,) = w.obstacles
    assert wall.kind == "wall" and wall.x == 15.0 and wall.size[1] > 7.0


def test_project_on_straight_road_right_is_positive():
    road = Road(straight_world(100.0).centreline, 7.0)
    p = road.project(30.0, -2.0)  # world y = west, so y = -2 is 2 m east = right of north
    assert p.s_m == pytest.approx(30.0)
    assert p.lateral_m == pytest.approx(2.0)
    assert p.heading_rad == pytest.approx(0.0)
    assert road.project(30.0, 1.5).lateral_m == pytest.approx(-1.5)
    assert road.point_at(42.5) == pytest.approx((42.5, 0.0, 0.0))


def test_project_on_circle_arc():
    # Counter-clockwise (left-turning) arc of radius 50 m from (0, 0) heading +x.
    r = 50.0
    th = np.arange(0.0, math.pi / 2, 1.0 / r)
    line = np.stack([r * np.sin(th), r - r * np.cos(th)], axis=1)
    road = Road(line, 7.0)
    q = 0.6
    for radius, lateral in ((r + 2.0, 2.0), (r - 3.0, -3.0)):  # outside of a left turn is right
        x, y = radius * math.sin(q), r - radius * math.cos(q)
        for hint in (None, q * r):
            p = road.project(x, y, hint_s=hint)
            assert p.s_m == pytest.approx(q * r, abs=0.05)
            assert p.lateral_m == pytest.approx(lateral, abs=0.02)
            assert p.heading_rad == pytest.approx(q, abs=0.02)


def test_project_with_a_wrong_hint_still_finds_the_nearest_point():
    road = Road(straight_world(300.0).centreline, 7.0)
    assert road.project(250.0, 0.0, hint_s=10.0).s_m == pytest.approx(250.0)

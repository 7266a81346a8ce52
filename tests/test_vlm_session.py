"""VLM sessions with a kinematic fake drone and the in-process stand-in (no HTTP)."""

from __future__ import annotations

import math

import pytest

from cloud_tools.client import VlmError
from cloud_tools.governor import GovernorLimits
from cloud_tools.session import SessionParams, VlmSession
from cloud_tools.standin import StandinBrain, StandinEndpoint, StandinErrors, StandinLatency
from codrone.vlm.standin_pilot import MapPilot
from navcore.pose import Pose
from sitl_bridge.road import Road
from sitl_bridge.world import Obstacle, straight_world
from tests.vlm_fakes import FakeDrone


def standin(drone, world, rate=0.0, seed=0, text_mode=False):
    brain = StandinBrain(MapPilot(world), StandinErrors(rate), seed)
    return StandinEndpoint(brain, StandinLatency(2.5, 0.5), drone.wait, text_mode)


def road_state(world, pose):
    road = Road(world.centreline, world.road_width_m)
    rp = road.project(pose.north_m, -pose.east_m)
    yaw_err = (-math.degrees(rp.heading_rad) - pose.yaw_deg + 180.0) % 360.0 - 180.0
    return rp, yaw_err


@pytest.mark.parametrize("text_mode", [False, True])
async def test_drifted_into_the_verge_the_standin_brings_it_back(text_mode):
    world = straight_world()
    drone = FakeDrone(Pose(30.0, -4.2, -2.0, -110.0))  # left verge, nose towards the sea
    records = []
    report = await VlmSession(drone, standin(drone, world, text_mode=text_mode),
                              sink=records.append).run("collision_swing")  # fmt: skip
    assert report.outcome == "done" and report.rejected == 0
    rp, yaw_err = road_state(world, drone.pose)
    assert abs(rp.lateral_m) <= 0.6 and abs(yaw_err) <= 6.0
    names = [c.name for c in drone.flown]
    assert names[0] == "turn_right" and "move_right" in names
    events = [r["event"] for r in records]
    assert events[0] == "session_start" and events[-1] == "session_end"
    assert events.count("proposed") == events.count("applied") + events.count("rejected")
    assert report.usage.prompt_tokens > 0 and drone.held == 1


async def test_a_blocked_road_is_flown_round():
    block = Obstacle("vehicle", 34.0, 0.0, 0.0, (4.2, 3.6, 2.5), True)  # centre, tall
    world = straight_world(obstacles=(block,))
    drone = FakeDrone(Pose(29.0, 0.0, -2.0, 0.0))
    report = await VlmSession(drone, standin(drone, world)).run("stalled")
    assert report.outcome == "done"
    assert drone.pose.north_m > 36.1 + 1.0  # past the vehicle's far end
    rp, _ = road_state(world, drone.pose)
    assert abs(rp.lateral_m) <= 0.6
    for t in drone.targets:  # no target inside the vehicle's footprint (+ clearance)
        assert not (31.4 < t.north_m < 36.6 and abs(t.east_m) < 1.8 + 0.25)


class DownEndpoint:
    def __init__(self, drone, delay_s):
        self.drone, self.delay_s, self.asked = drone, delay_s, 0

    async def ask(self, build):
        build(False)
        self.asked += 1
        await self.drone.wait(self.delay_s)
        raise VlmError("connection", "refused")


@pytest.mark.parametrize("delay_s", [0.0, 1.5])
async def test_endpoint_down_hovers_the_set_time_then_ends(delay_s):
    drone = FakeDrone(Pose(0.0, 0.0, -2.0, 0.0))
    endpoint = DownEndpoint(drone, delay_s)
    report = await VlmSession(drone, endpoint, SessionParams(fallback_hover_s=5.0)).run("x")
    assert report.outcome == "fallback_connection" and endpoint.asked == 2
    assert report.duration_s == pytest.approx(5.0)  # waiting counted into the hover
    assert [c.name for c in drone.flown] == ["hover"]


async def test_the_fallback_hover_never_outlasts_the_session_budget():
    drone = FakeDrone(Pose(0.0, 0.0, -2.0, 0.0))
    params = SessionParams(limits=GovernorLimits(max_session_s=3.0), fallback_hover_s=10.0)
    report = await VlmSession(drone, DownEndpoint(drone, 0.5), params).run("x")
    assert report.duration_s == pytest.approx(3.0)


async def test_no_vlm_is_the_papers_ablation_hover():
    drone = FakeDrone(Pose(0.0, 0.0, -2.0, 0.0))
    report = await VlmSession(drone, None, SessionParams(fallback_hover_s=4.0)).run("x")
    assert (report.outcome, report.duration_s, report.rounds) == ("fallback_no_vlm", 4.0, 0)


async def test_garbage_replies_are_rejected_and_nothing_leaves_the_geofence():
    world = straight_world()
    start = Pose(30.0, -4.2, -2.0, -110.0)
    limits = GovernorLimits(geofence_radius_m=6.0)
    for seed in range(6):
        drone = FakeDrone(start)
        session = VlmSession(drone, standin(drone, world, rate=1.0, seed=seed),
                             SessionParams(limits=limits))  # fmt: skip
        report = await session.run("collision_swing")
        assert report.rejected > 0
        assert report.outcome in ("done", "fallback_rejected", "budget_calls",
                                  "budget_seconds", "budget_rounds")  # fmt: skip
        for t in drone.targets:
            assert math.hypot(t.north_m - start.north_m, t.east_m - start.east_m) <= 6.0 + 1e-6
            assert 1.0 - 1e-6 <= -t.down_m <= 4.0 + 1e-6


async def test_the_call_budget_ends_a_session():
    world = straight_world()
    drone = FakeDrone(Pose(30.0, -4.2, -2.0, -110.0))
    params = SessionParams(limits=GovernorLimits(max_calls=3))
    report = await VlmSession(drone, standin(drone, world), params).run("x")
    assert report.outcome == "budget_calls" and report.proposed == 3

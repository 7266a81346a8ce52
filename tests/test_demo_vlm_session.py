"""The demo's VLM session in simulated time: in the demo's world, from where its sessions
began, the perception pilot takes the drone round the dead end within the issue's bound
and leaves the way ahead clear, with the demo's executor tolerance and the slowest answer
the demo's stand-in gives (its latency plus the whole jitter), so no draw is slower.

The poses are those the demo's `collision_swing` sessions started from in `make demo`
runs (the companion's `vlm_calls.jsonl`): before the dead-end cluster at 33 m, NavNet
swinging right. The whole stack, over MAVSDK, is flown in tests/test_demo.py."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from cloud_tools.session import VlmSession
from cloud_tools.standin import StandinBrain, StandinEndpoint, StandinErrors, StandinLatency
from cloud_tools.standin_perception import PerceptionPilot
from codrone.demo.run import (
    DEFAULT_DIFFICULTY,
    DEFAULT_SEED,
    DEFAULT_VLM_LATENCY_S,
    VLM_JITTER_SHARE,
)
from codrone.sim.flight import take_off
from codrone.sim.vlm import SimExecutor, SimVlmParams
from companion.vlm_executor import ExecutorParams
from sitl_bridge.road import Road
from sitl_bridge.sim import SimCore
from sitl_bridge.vehicle import VehicleState
from sitl_bridge.world import generate_world
from tests.world_probe import clear_ahead_m

SESSION_BOUND_S = 15.0  # the demo's session leaves most of its minute for flying
SLOWEST_ANSWER_S = DEFAULT_VLM_LATENCY_S * (1.0 + VLM_JITTER_SHARE)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("north, east, yaw_deg", [(31.0, 1.44, -13.3), (30.9, 1.47, -7.9)])
def test_the_demo_session_ends_within_its_bound_and_leaves_the_way_clear(north, east, yaw_deg):
    world = generate_world(DEFAULT_SEED, DEFAULT_DIFFICULTY)
    road = Road(world.centreline, world.road_width_m)
    params = SimVlmParams(position_tolerance_m=ExecutorParams().position_tolerance_m)
    with SimCore(world) as sim:
        take_off(sim, 1.8)
        yaw = math.radians(yaw_deg)
        sim.vehicle.state = VehicleState(position_ned=np.array([north, east, -1.8]),
                                         yaw_rad=yaw, on_ground=False)  # fmt: skip
        sim.vehicle.set_position(north, east, -1.8, yaw)
        last = {"frame": sim.step().frame}
        last["frame"] = last["frame"] or sim.render()

        def advance() -> None:
            last["frame"] = sim.step().frame or last["frame"]

        ex = SimExecutor(sim, sim.t_s, advance, lambda: last["frame"], params)
        brain = StandinBrain(PerceptionPilot(), StandinErrors())
        endpoint = StandinEndpoint(brain, StandinLatency(SLOWEST_ANSWER_S, 0.0), ex.wait)
        report = asyncio.run(VlmSession(ex, endpoint, sink=lambda r: None).run("collision_swing"))
        pos, yaw_end = sim.vehicle.state.position_ned, math.degrees(sim.vehicle.state.yaw_rad)
        assert sim.end_reason is None  # no collision on the way
    assert report.outcome == "done" and report.rejected == 0
    assert report.duration_s <= SESSION_BOUND_S, report.steps  # simulated seconds
    end = road.project(pos[0], -pos[1])
    assert abs(end.lateral_m) < world.road_width_m / 2.0  # still over the road
    assert clear_ahead_m(world, pos[0], pos[1], yaw_end, 0.5) > 6.0  # the way on is free

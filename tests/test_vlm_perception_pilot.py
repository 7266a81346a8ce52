"""The VLM stand-in's perception pilot on rendered frames: what it sees, what it calls,
and a whole session round a dead end in simulated time.

Frames are rendered in a tuning world (``verge`` seed 6000; not one of the held-out seeds
the figures use) with the drone put at a road distance, lateral offset (m, < 0: left)
and heading off the road (deg, > 0: right)."""

from __future__ import annotations

import asyncio
import json
import math
from functools import cache

import numpy as np
import pytest

from cloud_tools.prompt import Step, build_messages, encode_jpeg
from cloud_tools.session import VlmSession
from cloud_tools.standin import (
    DONE_TEXT,
    StandinBrain,
    StandinEndpoint,
    StandinErrors,
    StandinLatency,
)
from cloud_tools.standin_perception import PerceptionPilot, read_rounds
from cloud_tools.standin_vision import FAR_M, analyse
from cloud_tools.tools import ToolCall
from codrone.sim.flight import take_off
from codrone.sim.vlm import SimExecutor, SimVlmParams
from sitl_bridge.road import Road
from sitl_bridge.sim import SimCore
from sitl_bridge.vehicle import VehicleState
from sitl_bridge.world import generate_world
from tests.world_probe import clear_ahead_m

SEED, MIX = 6000, "verge"
DEAD_END_M = 183.1  # the first wall of this world's first dead end; the gap is on the left


def _put(sim: SimCore, road: Road, s_m: float, lateral_m: float, facing_deg: float) -> None:
    _, _, heading = road.point_at(s_m)
    x, y = road.offset_point(s_m, lateral_m)
    yaw = -heading + math.radians(facing_deg)  # NED yaw; world y is west
    sim.vehicle.state = VehicleState(position_ned=np.array([x, -y, -2.0]), yaw_rad=yaw,
                                     on_ground=False)  # fmt: skip
    sim.vehicle.set_position(x, -y, -2.0, yaw)
    sim.step()  # streams the scene around the new place


@cache
def frames() -> dict[tuple[float, float, float], np.ndarray]:
    world = generate_world(SEED, MIX)
    road = Road(world.centreline, world.road_width_m)
    poses = [(DEAD_END_M - 2.5, 0.0, 0.0), (DEAD_END_M - 12.0, 0.0, 0.0),
             (DEAD_END_M - 12.0, 0.0, 35.0), (DEAD_END_M - 12.0, -4.5, -110.0),
             (DEAD_END_M - 1.2, 1.5, 0.0)]  # fmt: skip
    out = {}
    with SimCore(world) as sim:
        take_off(sim, 2.0)
        for pose in poses:
            _put(sim, road, *pose)
            out[pose] = sim.render().rgb
    return out


def _ask(rgb: np.ndarray, history: list[Step] | None = None, text_mode: bool = False):
    messages = build_messages(history or [], encode_jpeg(rgb), text_mode)
    return PerceptionPilot().decide_request(messages)


def test_sees_the_road_and_the_dead_end_ahead() -> None:
    near = analyse(frames()[(DEAD_END_M - 2.5, 0.0, 0.0)], 2.0)
    assert near.has_road and abs(near.road_dir_deg) < 8.0
    assert abs(near.road_centre_m) < 0.6  # the drone is on the road's centre line
    # The first wall (2.5 m ahead) stands right of the drone's lane, the second in it.
    assert 1.8 < near.nearest_in_lane(1.5, 0.5) < 3.2
    assert 4.0 < near.nearest_in_lane(0.0, 0.75) < 5.8
    assert near.lane_free(0.0, 6.0, 0.75) is False
    assert near.lane_free(-2.0, 5.5, 0.75)  # the gap on the left
    assert near.lane_free(2.0, 5.5, 0.75) is False  # the staggered walls on the right


def test_an_open_road_is_handed_back_with_the_done_text() -> None:
    far = frames()[(DEAD_END_M - 12.0, 0.0, 0.0)]
    assert analyse(far, 2.0).nearest_in_lane(0.0, 0.75) > 6.0
    assert _ask(far).text == DONE_TEXT and _ask(far).name is None


def test_a_blocked_centre_moves_to_the_free_side() -> None:
    move = _ask(frames()[(DEAD_END_M - 2.5, 0.0, 0.0)])
    assert move.name == "move_left" and 1.5 <= move.arguments["metres"] <= 3.0


def test_a_road_off_the_nose_turns_along_it() -> None:
    move = _ask(frames()[(DEAD_END_M - 12.0, 0.0, 35.0)])
    assert move.name == "turn_left" and 20 <= move.arguments["degrees"] <= 55


def test_no_road_in_view_turns_to_look_and_a_wall_close_ahead_backs_off() -> None:
    assert not analyse(frames()[(DEAD_END_M - 12.0, -4.5, -110.0)], 2.0).has_road
    assert _ask(frames()[(DEAD_END_M - 12.0, -4.5, -110.0)]).name in ("turn_left", "turn_right")
    close = frames()[(DEAD_END_M - 1.2, 1.5, 0.0)]
    assert analyse(close, 2.0).near_fill > 0.6
    assert _ask(close).name == "move_backward"


def test_same_request_same_answer_in_both_wire_modes() -> None:
    rgb = frames()[(DEAD_END_M - 2.5, 0.0, 0.0)]
    assert _ask(rgb) == _ask(rgb) == _ask(rgb, text_mode=True)


def _step(rgb: np.ndarray, name: str, args: dict, result: dict) -> Step:
    return Step(encode_jpeg(rgb), "", [(ToolCall(name, json.dumps(args), "c1"),
                                        json.dumps(result))])  # fmt: skip


def test_reads_rounds_and_hands_back_after_two_refusals() -> None:
    rgb = frames()[(DEAD_END_M - 2.5, 0.0, 0.0)]
    refused = {"status": "rejected", "reason": "rejected: outside the geofence"}
    history = [_step(rgb, "move_left", {"metres": 2}, refused)] * 2
    for text_mode in (False, True):
        rounds = read_rounds(build_messages(history, encode_jpeg(rgb), text_mode))
        assert len(rounds) == 3 and all(r.image for r in rounds)
        assert [c.name for c in rounds[0].calls] == ["move_left"] and not rounds[-1].calls
        move = _ask(rgb, history, text_mode)
        assert move.name is None and "refused" in move.text


def test_a_side_step_round_a_blocked_centre_is_followed_by_flying_past() -> None:
    blocked, clear = frames()[(DEAD_END_M - 2.5, 0.0, 0.0)], frames()[(DEAD_END_M - 12.0, 0.0, 0.0)]
    history = [_step(blocked, "move_left", {"metres": 2.3}, {"status": "done"})]
    move = _ask(clear, history)
    assert move.name == "move_forward" and move.arguments["metres"] == 3.0


def test_an_image_that_does_not_decode_hands_back() -> None:
    messages = build_messages([], b"not a jpeg")
    move = PerceptionPilot().decide_request(messages)
    assert move.name is None and "decode" in move.text


def test_a_flat_grey_image_has_no_road_rows_and_no_obstacle() -> None:
    sky = np.zeros((200, 200, 3), np.uint8)
    sky[:] = (178, 206, 235)
    scene = analyse(sky, 2.0)
    assert not scene.has_road and np.all(scene.block_m == FAR_M)


@pytest.mark.timeout(240)
def test_a_session_takes_the_drone_round_a_dead_end_in_a_few_calls() -> None:
    world = generate_world(SEED, MIX)
    road = Road(world.centreline, world.road_width_m)
    with SimCore(world) as sim:
        take_off(sim, 2.0)
        _put(sim, road, DEAD_END_M - 2.5, 0.0, 0.0)
        last = {"frame": sim.render()}

        def advance() -> None:
            last["frame"] = sim.step().frame or last["frame"]

        ex = SimExecutor(sim, sim.t_s, advance, lambda: last["frame"], SimVlmParams())
        brain = StandinBrain(PerceptionPilot(), StandinErrors())
        endpoint = StandinEndpoint(brain, StandinLatency(2.5, 0.0), ex.wait)
        report = asyncio.run(VlmSession(ex, endpoint, sink=lambda r: None).run("stalled"))
        pos, yaw_deg = sim.vehicle.state.position_ned, math.degrees(sim.vehicle.state.yaw_rad)
        end = road.project(pos[0], -pos[1])
        assert sim.end_reason is None  # no collision on the way
    assert report.outcome == "done" and report.rounds <= 4 and report.rejected == 0
    assert end.s_m > DEAD_END_M  # beside the first wall, past its face
    assert -3.3 < end.lateral_m < -1.2  # in the gap on the left, still on the road
    assert clear_ahead_m(world, pos[0], pos[1], yaw_deg, 0.5) > 6.0  # the way on is free
    assert report.duration_s < 15.0


async def test_the_endpoint_over_http_answers_from_the_image_and_names_its_pilot() -> None:
    import aiohttp

    from cloud_tools.client import VlmClient, VlmConfig
    from cloud_tools.standin import serve, standin_app

    rgb = frames()[(DEAD_END_M - 2.5, 0.0, 0.0)]
    app = standin_app(PerceptionPilot(), "tools", StandinLatency(0.0, 0.0))
    async with serve(app, "127.0.0.1", 0) as port:
        vlm = VlmClient(VlmConfig(base_url=f"http://127.0.0.1:{port}/v1", timeout_s=5.0))
        try:
            reply = await vlm.ask(lambda text_mode: build_messages([], encode_jpeg(rgb), text_mode))
        finally:
            await vlm.close()
        async with (
            aiohttp.ClientSession() as http,
            http.get(f"http://127.0.0.1:{port}/health") as r,
        ):
            health = await r.json()
    assert [c.name for c in reply.calls] == ["move_left"]
    assert health["pilot"].startswith("perception-pilot (stand-in")

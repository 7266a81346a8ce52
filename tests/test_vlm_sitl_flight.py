"""VLM sessions in real-time SITL flights through MAVSDK: the bridge process, the
companion with its VLM executor, and the VLM stand-in over HTTP (a map pilot, not a VLM).

A tall vehicle blocks the middle of a straight road; the test policy stops in front of
anything closer than 4 m (the navigation deadlock of a network that can only slow
down), so only the stalled trigger (switched on here) and a session can get it past.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cloud_tools.client import VlmClient, VlmConfig
from cloud_tools.governor import GovernorLimits
from cloud_tools.session import JsonlCallLog, SessionParams, VlmSession
from cloud_tools.standin import StandinErrors, StandinLatency, serve, standin_app
from codrone.vlm.standin_pilot import MapPilot
from navcore.decision import NavDecision
from navcore.invocation import InvocationParams
from sitl_bridge.world import Obstacle, straight_world
from tests.sitl_harness import companion_for, free_port, north_m, running, start_bridge, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

WORLD = straight_world(150.0, obstacles=(Obstacle("vehicle", 22.0, 0.0, 0.0, (4.2, 3.4, 3.0),
                                                  True),))  # fmt: skip
INVOCATION = InvocationParams(stalled_enabled=True, stall_window_s=4.0, cooldown_s=10.0)


class StopBeforeObstacles:
    """Steers back to the straight road's line (north, east 0) from telemetry, and stops
    where the true depth ahead is under 4 m."""

    name = "stop-before-obstacles (test stand-in)"

    def __init__(self) -> None:
        self.telemetry = None

    def decide(self, frame) -> NavDecision:
        d = frame.depth_m
        h, w = d.shape
        ahead = float(np.min(d[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3]))
        t = self.telemetry
        s = 0.0
        if t is not None and t.yaw_deg is not None and t.position_ned is not None:
            s = float(np.clip(-(t.yaw_deg + 8.0 * t.position_ned[1]) / 30.0, -1.0, 1.0))
        return NavDecision(s, 1.0 if ahead < 4.0 else 0.0)


def fly_with_vlm(tmp_path, base_url: str, limits: GovernorLimits | None = None,
                 world=WORLD, policy=None):  # fmt: skip
    world_file = tmp_path / "world.json"
    world_file.write_text(world.to_json())
    bridge = start_bridge(tmp_path, str(world_file))
    log = JsonlCallLog(tmp_path / "vlm.jsonl")
    params = SessionParams(limits=limits or GovernorLimits())

    def make_session(executor):
        return VlmSession(executor, VlmClient(VlmConfig(base_url=base_url, timeout_s=5.0,
                                                        retries=0)), params, sink=log)  # fmt: skip

    app = companion_for(bridge, tmp_path, v_max_m_s=1.5)
    policy = policy or StopBeforeObstacles()
    app = type(app)(app.settings, policy=policy, vlm=make_session, invocation=INVOCATION)
    policy.telemetry = app.link.telemetry
    position_setpoints: list[tuple[float, float, float]] = []
    original = app.link.set_position_ned

    async def recording(north, east, down, yaw_deg):
        position_setpoints.append((north, east, down))
        await original(north, east, down, yaw_deg)

    app.link.set_position_ned = recording
    return bridge, app, log, position_setpoints


def records(tmp_path) -> list[dict]:
    return [json.loads(line) for line in (tmp_path / "vlm.jsonl").read_text().splitlines()]


async def test_a_blocked_road_is_flown_round_by_the_standin(tmp_path):
    app_ = standin_app(MapPilot(WORLD), "tools", StandinLatency(0.5, 0.1))
    async with serve(app_, "127.0.0.1", 0) as port:
        bridge, app, log, targets = fly_with_vlm(tmp_path, f"http://127.0.0.1:{port}/v1")
        try:
            async with running(app):
                await wait_for(lambda: north_m(app) >= 30.0, 150.0, "past the vehicle at 22 m")
            result = bridge.result()
        finally:
            bridge.kill()
            log.close()
    assert result["collisions"] == 0
    assert app.vlm.sessions >= 1 and app.vlm.last_report.outcome == "done"
    assert targets, "the session flew position targets"
    events = [r["event"] for r in records(tmp_path)]
    assert "applied" in events and events.count("session_start") >= 1


async def test_endpoint_down_hovers_the_set_time_then_navigation_resumes(tmp_path):
    bridge, app, log, targets = fly_with_vlm(tmp_path, f"http://127.0.0.1:{free_port(1)}/v1")
    try:
        async with running(app):
            await wait_for(lambda: app.vlm.sessions >= 1, 120.0, "a first session")
            decisions = app.loop.stats.decisions
            await wait_for(lambda: app.loop.stats.decisions > decisions + 5, 10.0,
                           "decisions flown again")  # fmt: skip
        bridge.result()
    finally:
        bridge.kill()
        log.close()
    report = app.vlm.last_report
    assert report.outcome == "fallback_connection"
    assert report.duration_s == pytest.approx(5.0, abs=1.0)  # the ablation's hover
    guard_holds = [t for t in app.authority.transitions if t.after.value == "guard_hold"]
    assert not guard_holds, "the setpoint stream went stale during the session"


async def test_error_mode_sends_no_setpoint_outside_the_geofence(tmp_path):
    # The geofence keeps every move short of the vehicle the drone stopped ~3 m before.
    limits = GovernorLimits(geofence_radius_m=2.0)
    standin = standin_app(MapPilot(WORLD), "tools", StandinLatency(0.3, 0.1),
                          StandinErrors(0.8), seed=5)  # fmt: skip
    async with serve(standin, "127.0.0.1", 0) as port:
        bridge, app, log, targets = fly_with_vlm(tmp_path, f"http://127.0.0.1:{port}/v1", limits)
        try:
            async with running(app):
                await wait_for(lambda: app.vlm.sessions >= 2, 150.0, "two sessions")
            bridge.result()
        finally:
            bridge.kill()
            log.close()
    starts = [r["pose"] for r in records(tmp_path) if r["event"] == "session_start"]
    rejected = [r for r in records(tmp_path) if r["event"] == "rejected"]
    assert rejected, "the error mode's calls were rejected"
    for n, e, d in targets:  # every position setpoint, checked against its session's start
        assert min(math.hypot(n - s["north_m"], e - s["east_m"]) for s in starts) <= 2.0 + 0.01
        assert 0.8 - 0.01 <= -d <= max(-s["down_m"] for s in starts) + 2.0 + 0.01


class DriftIntoTheVerge(StopBeforeObstacles):
    """Steers right into the verge; once 1 m past the road's edge its p jumps and its
    steering swings (the paper's first trigger); after the session it flies normally."""

    name = "drift-into-the-verge (test stand-in)"

    def __init__(self) -> None:
        super().__init__()
        self.phase = "drift"

    def decide(self, frame) -> NavDecision:
        t = self.telemetry
        east = t.position_ned[1] if t is not None and t.position_ned else 0.0
        if self.phase == "drift" and east > 4.5:
            self.phase = "alarm"
        if self.phase == "drift":  # hold a heading 35° right of the road's
            yaw = t.yaw_deg if t is not None and t.yaw_deg is not None else 0.0
            return NavDecision(float(np.clip((35.0 - yaw) / 30.0, -1.0, 1.0)), 0.0)
        if self.phase == "alarm":
            return NavDecision(-0.9, 0.95)
        return super().decide(frame)


async def test_drifted_into_the_verge_a_session_brings_it_back_and_it_flies_on(tmp_path):
    world = straight_world(150.0)
    standin = standin_app(MapPilot(world), "tools", StandinLatency(0.5, 0.1))
    policy = DriftIntoTheVerge()
    async with serve(standin, "127.0.0.1", 0) as port:
        bridge, app, log, targets = fly_with_vlm(tmp_path, f"http://127.0.0.1:{port}/v1",
                                                 world=world, policy=policy)  # fmt: skip
        try:
            async with running(app):
                await wait_for(lambda: app.vlm.sessions >= 1, 120.0, "a session")
                policy.phase = "fly"
                east_after = app.link.telemetry.position_ned[1]
                north_after = north_m(app)
                await wait_for(lambda: north_m(app) >= north_after + 10.0, 60.0, "10 m more")
            result = bridge.result()
        finally:
            bridge.kill()
            log.close()
    starts = [r for r in records(tmp_path) if r["event"] == "session_start"]
    assert starts[0]["trigger"] == "collision_swing" and starts[0]["pose"]["east_m"] > 4.0
    assert app.vlm.last_report.outcome == "done" and abs(east_after) < 1.0
    assert result["collisions"] == 0 and result["end_reason"] == "stopped"  # ended by us

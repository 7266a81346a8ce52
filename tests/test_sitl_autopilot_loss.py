"""When the autopilot goes away, through MAVSDK against the real-time SITL bridge: the
companion notices within 3 s, goes quiet, waits, and never takes control back by itself."""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections import Counter

import pytest
from mavsdk.plugins.telemetry import FlightMode

from navcore.authority import State
from tests.sitl_harness import (
    ScriptedPolicy,
    companion_for,
    free_port,
    north_m,
    record_setpoints,
    running,
    start_bridge,
    wait_for,
)
from tests.udp_proxy import UdpFaultProxy

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


async def fly_by_start_command(app) -> None:
    """The operator's start command (autostart off), then cruising."""
    await wait_for(lambda: app.authority.state is State.PARKED and app.driver.view().link_up,
                   30.0, "companion ready")  # fmt: skip
    assert app.driver.request_start()
    await wait_for(lambda: app.link.telemetry.flight_mode == FlightMode.OFFBOARD, 60.0, "offboard")
    await wait_for(lambda: north_m(app) >= 2.0, 20.0, "cruising")


def entered_s(app, state: State) -> float:
    """The companion's own stamp (its monotonic clock) of its last entry into ``state``."""
    return next(t.t_s for t in reversed(app.authority.transitions) if t.after is state)


def lines_between(caplog, t0: float, t1: float) -> list[str]:
    return [r.getMessage() for r in caplog.records if t0 <= r.created <= t1]


async def test_bridge_gone_mid_flight_then_a_new_one_on_the_ground(tmp_path, caplog):
    caplog.set_level(logging.INFO)
    bridge = start_bridge(tmp_path, "straight")
    second = None
    try:
        app = companion_for(bridge, tmp_path, policy=ScriptedPolicy(), autostart=False)
        sent = record_setpoints(app)
        async with running(app):
            await fly_by_start_command(app)
            bridge.kill()  # the autopilot vanishes (a reboot, a loose cable)
            gone_at, gone_wall = time.monotonic(), time.time()
            # The wait is longer than the bound: the bound is checked on the companion's
            # stamp of the transition, not on when this test's 50 ms poll saw it.
            await wait_for(lambda: app.authority.state is State.LINK_LOST, 10.0, "loss")
            assert entered_s(app, State.LINK_LOST) - gone_at <= 3.0
            sends_at_loss = len(sent.sent)
            await asyncio.sleep(8.0)
            quiet_end = time.time()
            # One zero overwrites MAVSDK's copy of the last command; nothing else is sent.
            after = sent.sent[sends_at_loss:]
            assert len(after) <= 1 and all(fwd == 0.0 for _, fwd in after)
            lines = lines_between(caplog, gone_wall, quiet_end)
            assert sum("autopilot lost" in line for line in lines) == 1
            repeats = Counter(lines).most_common(1)
            assert not repeats or repeats[0][1] <= 1, repeats  # no line repeats within 10 s
            assert len(lines) <= 20, lines
            commands_before = len(app.driver.commands_sent)
            # A new bridge on the same ports: a new episode, the vehicle on the ground.
            second = start_bridge(
                tmp_path, "straight", mavlink_port=bridge.mavlink_port,
                camera_port=bridge.camera_port, name="bridge2",
            )  # fmt: skip
            await wait_for(lambda: app.authority.state is State.PARKED, 60.0, "reconnected")
            await asyncio.sleep(3.0)
            assert app.authority.state is State.PARKED  # waits for the operator
            assert len(app.driver.commands_sent) == commands_before
            assert app.link.telemetry.armed is False
        result = second.result()
        assert result["armed_at_end"] is False
        assert result["flight_duration_s"] == 0.0  # the companion never flew it by itself
    finally:
        bridge.kill()
        if second is not None:
            second.kill()


async def test_link_cut_for_10_s_mid_flight_the_autopilot_holds_and_keeps_it(tmp_path, caplog):
    caplog.set_level(logging.INFO)
    companion_port = free_port(socket.SOCK_DGRAM)
    with UdpFaultProxy(companion_port, seed=1) as proxy:
        bridge = start_bridge(tmp_path, "straight", mavlink_port=proxy.listen_port)
        try:
            app = companion_for(
                bridge, tmp_path, policy=ScriptedPolicy(), listen_port=companion_port,
                autostart=False,
            )  # fmt: skip
            async with running(app):
                await fly_by_start_command(app)
                commands_before = len(app.driver.commands_sent)
                proxy.blackout(10.0)
                cut_at = time.monotonic()
                await wait_for(lambda: app.authority.state is State.LINK_LOST, 10.0, "loss")
                assert entered_s(app, State.LINK_LOST) - cut_at <= 3.0
                # The link returns after 10 s; the companion checks the autopilot again.
                await wait_for(
                    lambda: app.authority.state is State.HANDED_OVER, 40.0, "back, in the air"
                )
                assert app.link.telemetry.flight_mode == FlightMode.HOLD  # PX4's failsafe
                assert app.link.telemetry.in_air
                await asyncio.sleep(5.0)
                assert app.link.telemetry.flight_mode == FlightMode.HOLD
                assert app.authority.state is State.HANDED_OVER
                assert len(app.driver.commands_sent) == commands_before  # no arm, no OFFBOARD
                assert sum("autopilot lost" in r.getMessage() for r in caplog.records) == 1
            result = bridge.result()
            assert result["offboard_loss_events"] == 1
            assert result["final_mode"] == "HOLD"  # the companion did not land the pilot's
            assert proxy.stats.dropped > 0
        finally:
            bridge.kill()

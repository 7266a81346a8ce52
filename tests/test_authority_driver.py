"""The flight-authority driver, the setpoint stream and a VLM session on a simulated clock:
the pilot's switch wins at every point of a tick, and a session never outlives authority."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.plugins.telemetry import FlightMode

from cloud_tools.session import VlmSession
from navcore.authority import State
from tests.authority_bench import DriverBench


class WaitingEndpoint:
    """The cloud is slow: every ask waits until cancelled."""

    def __init__(self) -> None:
        self.asked = 0
        self.cancelled = 0

    async def ask(self, build):
        build(False)
        self.asked += 1
        try:
            await asyncio.Event().wait()
        except asyncio.CancelledError:
            self.cancelled += 1
            raise


def session_bench() -> tuple[DriverBench, WaitingEndpoint, list[dict]]:
    endpoint, records = WaitingEndpoint(), []
    bench = DriverBench(vlm=lambda ex: VlmSession(ex, endpoint, sink=records.append))
    return bench, endpoint, records


async def session_waiting_for_the_cloud(bench: DriverBench, endpoint: WaitingEndpoint) -> None:
    await bench.engage()
    for _ in range(40):
        await bench.tick(fresh=True)
        if endpoint.asked:
            break
    assert endpoint.asked == 1 and bench.app.vlm is not None and bench.app.vlm.task is not None
    assert bench.loop.paused and bench.streamer.target is not None
    assert bench.link.targets[-1][:3] == (0.0, 0.0, -2.0)  # the session holds its start


@pytest.mark.parametrize("away", ["pilot", "autopilot link"])
async def test_issue27_defect_1_a_reengage_never_flies_an_old_vlm_target(away):
    bench, endpoint, records = session_bench()
    await session_waiting_for_the_cloud(bench, endpoint)
    if away == "pilot":
        bench.link.pilot(FlightMode.POSCTL)
        await bench.tick()
        assert bench.machine.state is State.HANDED_OVER
    else:
        bench.link.gone = True
        await bench.tick(dt=1.5)
        assert bench.machine.state is State.LINK_LOST
    bench.link.telemetry.position_ned = (40.0, 0.0, -2.0)  # the pilot flies 40 m away
    for _ in range(10):
        await bench.tick(dt=0.1)
    if away != "pilot":
        bench.restore_link(FlightMode.POSCTL)
        for _ in range(5):
            await bench.tick()
        assert bench.machine.state is State.HANDED_OVER
    held = len(bench.link.targets)
    bench.link.pilot(FlightMode.OFFBOARD)  # the pilot re-engages
    for _ in range(30):
        await bench.tick(fresh=True)
    assert bench.machine.state is State.ENGAGED
    assert bench.link.targets[held:] == []  # not one position setpoint to the old target
    assert bench.streamer.streaming.value == "decisions" and bench.streamer.target is None
    assert bench.link.sent[-1][1:] == (1.0, 0.1)  # navigation flies
    assert endpoint.cancelled == 1 and bench.app.vlm.task is None and not bench.loop.paused
    assert records[-1]["event"] == "session_end"


async def hold_decided_then(bench: DriverBench, pilot_mode: FlightMode) -> None:
    """The guard decides its Hold; the pilot's switch shows before the send."""
    await bench.engage()
    assert bench.machine.state is State.ENGAGED
    bench.t += 2.5  # no fresh decision for longer than stale_hold_s
    bench.step()
    assert bench.machine.pending is not None and bench.machine.state is State.GUARD_HOLD
    bench.link.pilot(pilot_mode)
    await bench.settle()


@pytest.mark.parametrize("mode", [FlightMode.POSCTL, FlightMode.RETURN_TO_LAUNCH])
async def test_issue27_defect_2_the_guards_hold_never_undoes_a_pilots_switch(mode):
    bench = DriverBench()
    await hold_decided_then(bench, mode)
    for _ in range(40):
        await bench.tick(fresh=True)
    assert "stop_offboard" not in bench.link.names()
    assert bench.link.telemetry.flight_mode == mode
    assert bench.machine.state is State.HANDED_OVER
    assert "start_offboard" not in bench.link.names()


async def test_issue27_defect_2_the_landing_hold_and_land_never_undo_a_pilots_switch():
    bench = DriverBench()
    await bench.engage()
    bench.driver.request_stop()
    bench.step()  # the landing decides its Hold
    assert bench.machine.pending is not None
    bench.link.pilot(FlightMode.POSCTL)
    await bench.settle()
    for _ in range(20):
        await bench.tick()
    assert bench.link.mode_commands_after(0.0) == []
    assert bench.link.telemetry.flight_mode == FlightMode.POSCTL
    assert bench.machine.state is State.DONE

    bench = DriverBench()
    await bench.engage()
    bench.driver.request_stop()
    await bench.tick()  # our Hold goes out and shows
    assert bench.link.names()[-1] == "stop_offboard"
    bench.step()  # then the Land is decided
    bench.link.pilot(FlightMode.ALTCTL)
    await bench.settle()
    for _ in range(20):
        await bench.tick()
    assert "land" not in bench.link.names()
    assert bench.link.telemetry.flight_mode == FlightMode.ALTCTL


async def test_issue27_a_mode_switch_on_the_ground_between_arm_and_takeoff_stops_the_start():
    bench = DriverBench()
    bench.link.put_on_ground()
    await bench.tick()
    assert bench.driver.request_start()
    await bench.tick()  # arm goes out
    assert bench.link.names()[-1] == "arm"
    bench.step()  # the takeoff is decided
    assert bench.machine.pending is not None and bench.machine.pending.value == "takeoff"
    bench.link.pilot(FlightMode.POSCTL)  # the pilot on the sticks, still on the ground
    await bench.settle()
    for _ in range(10):
        await bench.tick()
    assert "takeoff" not in bench.link.names()
    assert bench.machine.state is State.HANDED_OVER

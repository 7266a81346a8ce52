"""The pilot always wins, under any interleaving: hypothesis drives the real flight-authority
driver and setpoint stream (on a simulated clock, against the stand-in autopilot) with
pilot mode switches — also between the driver's step and its send —, the guard's stale
decisions, VLM sessions starting, moving and ending, and the autopilot link going and
coming back.

After the pilot's last switch away from OFFBOARD, the companion sends no mode command, no
position target and no velocity but zero; after the pilot's last switch to OFFBOARD, no
position target flies unless a VLM session began after it. The pilot's modes leave HOLD
out on purpose: a pilot's Hold while the guard's own Hold is in flight cannot be told
from it by anyone reading telemetry (PX4 reports the same mode). A switch shows in
telemetry for one driver step (50 ms) at least: one undone sooner is seen by nobody.
"""

from __future__ import annotations

import asyncio

from hypothesis import given, settings
from hypothesis import strategies as st
from mavsdk.plugins.telemetry import FlightMode

from navcore.pose import Pose
from tests.authority_bench import DriverBench

PILOT_MODES = [FlightMode.OFFBOARD, FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL,
               FlightMode.RETURN_TO_LAUNCH, FlightMode.LAND]  # fmt: skip
MODE_COMMANDS = {"arm", "takeoff", "start_offboard", "stop_offboard", "land", "disarm"}

actions = st.one_of(
    st.tuples(st.just("pilot"), st.sampled_from(PILOT_MODES)),
    st.tuples(st.just("race"), st.sampled_from(PILOT_MODES)),  # between step and send
    st.tuples(st.just("decide"), st.none()),
    st.tuples(st.just("wait"), st.sampled_from([0.05, 0.4, 2.5])),  # the guard's events
    st.tuples(st.sampled_from(["vlm_start", "vlm_move", "vlm_end"]), st.none()),
    st.tuples(st.sampled_from(["link_lost", "link_back"]), st.none()),
)


class Run:
    def __init__(self) -> None:
        self.b = DriverBench()
        self.mode = FlightMode.POSCTL  # what the pilot (or the companion) set last
        self.took_over_at: tuple[int, int, int] | None = None  # (calls, sent, targets)
        self.engaged_targets: int | None = None  # targets when the pilot last engaged
        self.moves = 0

    def mark(self) -> tuple[int, int, int]:
        link = self.b.link
        return len(link.calls), len(link.sent), len(link.targets)

    def pilot(self, mode: FlightMode) -> None:
        link = self.b.link
        if link.telemetry.flight_mode is not None:
            self.mode = link.telemetry.flight_mode
        if mode == self.mode:
            return
        self.mode = mode
        if not link.gone:
            link.pilot(mode)
        if mode == FlightMode.OFFBOARD:
            self.took_over_at = None
            self.engaged_targets = len(link.targets)
        else:
            self.took_over_at = self.mark()

    async def act(self, kind: str, arg: object) -> None:
        b = self.b
        if kind == "pilot":
            self.pilot(arg)  # type: ignore[arg-type]
            await b.tick(fresh=True)
        elif kind == "race":
            b.t += 0.05
            b.step()  # the driver decides a command ...
            self.pilot(arg)  # type: ignore[arg-type]  # ... the pilot switches ...
            await b.settle()  # ... and only then would it be sent
            await b.streamer._tick()
            await b.tick()  # the switch shows for one driver step at least (20 Hz)
        elif kind == "decide":
            await b.tick(fresh=True)
        elif kind == "wait":
            await b.tick(dt=arg)  # type: ignore[arg-type]
        elif kind == "vlm_start":  # what the supervisor and the executor's hold do
            if b.machine.begin_vlm_session(b.t):
                b.streamer.hold_target(b.pose())
                self.engaged_targets = None
            await b.tick()
        elif kind == "vlm_move":  # the executor checks authority before each target
            if b.machine.vlm_session:
                self.moves += 1
                b.streamer.hold_target(Pose(self.moves, 0.0, -2.0, 0.0))
            await b.tick()
        elif kind == "vlm_end":  # the supervisor's finish
            b.streamer.release_target()
            b.machine.end_vlm_session()
            await b.tick()
        elif kind == "link_lost":
            b.link.gone = True
            await b.tick()
        elif kind == "link_back" and b.link.gone:
            b.restore_link(self.mode)
            await b.tick()

    def check(self) -> None:
        link = self.b.link
        if self.took_over_at is not None:
            calls, sent, targets = self.took_over_at
            assert [n for _, n in link.calls[calls:] if n in MODE_COMMANDS] == []
            assert all(fwd == 0.0 and yaw == 0.0 for _, fwd, yaw in link.sent[sent:])
            assert link.targets[targets:] == []
        if self.engaged_targets is not None:
            assert link.targets[self.engaged_targets :] == []


async def scenario(steps: list[tuple[str, object]]) -> None:
    run = Run()
    await run.b.engage()
    run.pilot(FlightMode.OFFBOARD)
    for kind, arg in steps:
        await run.act(kind, arg)
    for k in range(30):  # then time passes: fresh decisions, stale ones, the guard's turn
        await run.b.tick(dt=0.05 if k % 10 else 2.5, fresh=k % 3 != 0)
    run.check()


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(st.lists(actions, min_size=1, max_size=40))
def test_after_the_pilots_last_switch_the_companion_sends_nothing_it_did_not_ask_for(steps):
    asyncio.run(scenario(steps))

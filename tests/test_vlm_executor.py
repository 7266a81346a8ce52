"""The companion's VLM executor: targets to the setpoint stream, done in tolerance or on
a timeout, position from telemetry."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from companion.vlm_executor import CompanionVlmExecutor, ExecutorError, ExecutorParams
from navcore.degage import DegageParams, risk_floor
from navcore.frame import CameraFrame
from navcore.pose import Pose


class Vehicle:
    """Sink and pose source: each telemetry read moves ``step_m`` towards the target."""

    def __init__(self, pose: Pose | None, step_m: float = 0.2) -> None:
        self.now, self.step_m = pose, step_m
        self.targets: list[Pose] = []
        self.released = 0

    def hold_target(self, target: Pose) -> None:
        self.targets.append(target)

    def release_target(self) -> None:
        self.released += 1

    def pose(self) -> Pose | None:
        if self.now is not None and self.targets and self.step_m:
            t, p = self.targets[-1], self.now
            d = math.dist((t.north_m, t.east_m), (p.north_m, p.east_m))
            k = min(1.0, self.step_m / d) if d else 1.0
            self.now = Pose(p.north_m + k * (t.north_m - p.north_m),
                            p.east_m + k * (t.east_m - p.east_m), t.down_m, t.yaw_deg)  # fmt: skip
        return self.now


@dataclass
class Cmd:
    name: str
    value: float | None
    target: Pose | None


class Camera:
    def __init__(self, frame):
        self.frame = frame

    def latest(self):
        return self.frame


FAST = ExecutorParams(poll_s=0.001, timeout_margin_s=0.05, speed_m_s=50.0, frame_wait_s=0.02)
START = Pose(0.0, 0.0, -2.0, 0.0)


async def test_a_move_streams_its_target_and_ends_within_tolerance():
    v = Vehicle(START)
    ex = CompanionVlmExecutor(v, v, Camera(None), ExecutorParams(poll_s=0.001))
    await ex.hold()
    target = replace(START, east_m=2.0)
    result = json.loads(await ex.execute(Cmd("move_right", 2.0, target)))
    assert result["status"] == "done" and result["off_target_m"] <= 0.35
    assert v.targets == [START, target]
    ex.finish()
    assert v.released == 1


async def test_a_move_that_never_arrives_times_out():
    v = Vehicle(START, step_m=0.0)
    ex = CompanionVlmExecutor(v, v, Camera(None), FAST)
    result = json.loads(await ex.execute(Cmd("move_forward", 3.0, replace(START, north_m=3.0))))
    assert result["status"] == "timeout" and result["off_target_m"] == pytest.approx(3.0)


async def test_hover_keeps_the_held_target():
    v = Vehicle(START)
    ex = CompanionVlmExecutor(v, v, Camera(None), FAST)
    result = json.loads(await ex.execute(Cmd("hover", 0.01, None)))
    assert result["status"] == "done" and v.targets == [START]


async def test_no_telemetry_or_no_frame_is_an_executor_error():
    ex = CompanionVlmExecutor(Vehicle(None), Vehicle(None), Camera(None), FAST)
    with pytest.raises(ExecutorError):
        await ex.position()
    with pytest.raises(ExecutorError):
        await ex.capture()


async def test_capture_is_a_jpeg_of_the_newest_frame():
    frame = CameraFrame(1, 0.0, np.full((20, 20, 3), 128, np.uint8))
    ex = CompanionVlmExecutor(Vehicle(START), Vehicle(START), Camera(frame), FAST)
    assert (await ex.capture())[:2] == b"\xff\xd8"


class Depth:
    """A fake edge depth source: a wall across the middle columns once the drone is
    ``appears_at_m`` north (DEGAGE's reading of a wall 2 m away), ``age_s`` old."""

    def __init__(self, vehicle: Vehicle, appears_at_m: float = 1.0, age_s: float = 0.1) -> None:
        self.vehicle, self.appears_at_m, self.age_s = vehicle, appears_at_m, age_s
        self.reads = 0

    def latest_occupancy(self):
        self.reads += 1
        occ = np.zeros(200, np.float32)
        if self.vehicle.now.north_m >= self.appears_at_m:
            occ[80:120] = risk_floor(np.array([2.0]), DegageParams())[0]
        return occ, self.age_s


async def test_a_move_toward_an_obstacle_is_stopped_and_the_drone_holds_there():
    v = Vehicle(START)
    ex = CompanionVlmExecutor(v, v, Camera(None), FAST, depth=Depth(v))
    target = replace(START, north_m=3.0)
    result = json.loads(await ex.execute(Cmd("move_forward", 3.0, target)))
    assert result["status"] == "stopped" and result["obstacle_m"] == pytest.approx(2.0, abs=0.1)
    assert "stopped by an obstacle at 2.0 m" in result["reason"]
    held = v.targets[-1]
    assert held != target and 1.0 <= held.north_m < 1.5  # where the drone was, not 3 m on
    assert ex.stops == 1


async def test_turns_are_not_stopped_and_sideways_moves_say_they_were_not_checked():
    v = Vehicle(replace(START, north_m=2.0))  # the wall is in view all along
    ex = CompanionVlmExecutor(v, v, Camera(None), ExecutorParams(poll_s=0.001),
                              depth=Depth(v))  # fmt: skip
    turn = json.loads(await ex.execute(Cmd("turn_right", 30.0, replace(v.now, yaw_deg=30.0))))
    assert turn["status"] == "done" and "obstacle_check" not in turn
    # Sideways of a 30° heading: 1 m along (cos 120°, sin 120°) north/east.
    right = replace(v.now, north_m=v.now.north_m - 0.5, east_m=v.now.east_m + 0.866)
    side = json.loads(await ex.execute(Cmd("move_right", 1.0, right)))
    assert side["status"] == "done" and "outside the front camera" in side["obstacle_check"]


async def test_stale_depth_is_no_stop_and_is_logged_once(caplog):
    v = Vehicle(START)
    ex = CompanionVlmExecutor(v, v, Camera(None), ExecutorParams(poll_s=0.001),
                              depth=Depth(v, age_s=0.6))  # fmt: skip
    with caplog.at_level("WARNING", logger="companion.vlm_executor"):
        first = json.loads(await ex.execute(Cmd("move_forward", 2.0, replace(START, north_m=2.0))))
        again = json.loads(await ex.execute(Cmd("move_forward", 1.0, replace(START, north_m=3.0))))
    assert first["status"] == again["status"] == "done"
    assert first["obstacle_check"] == "not checked for obstacles: no fresh depth from the edge"
    assert len(caplog.records) == 1 and "without the obstacle stop" in caplog.records[0].message


@dataclass
class TimedCmd:
    name: str
    value: float | None
    target: Pose | None
    deadline_s: float


class SimClock:
    """Advances ``poll_s`` at each read: the executor's waits pass in simulated time."""

    def __init__(self, step_s: float = 0.01) -> None:
        self.t, self.step_s = 0.0, step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t


@pytest.mark.parametrize("bad", [replace(START, yaw_deg=math.nan),
                                 replace(START, north_m=math.nan)])  # fmt: skip
async def test_issue27_defect_3_a_nan_pose_refuses_the_move_and_never_hangs(bad):
    import asyncio

    v = Vehicle(bad, step_m=0.0)
    ex = CompanionVlmExecutor(v, v, Camera(None), ExecutorParams(poll_s=0.001), clock=SimClock())
    target = replace(START, north_m=2.0)
    async with asyncio.timeout(5.0):  # the old executor waited for a NaN timeout forever
        with pytest.raises(ExecutorError, match="not finite"):
            await ex.execute(Cmd("move_forward", 2.0, target))
        with pytest.raises(ExecutorError, match="not finite"):
            await ex.hold()
    assert v.targets == []  # nothing was streamed from a NaN pose
    assert (await ex.position()) is bad  # the session's governor sees it and ends


async def test_issue27_a_move_never_runs_past_the_sessions_budget():
    v = Vehicle(START, step_m=0.0)  # the drone never gets there
    clock = SimClock()
    ex = CompanionVlmExecutor(v, v, Camera(None), ExecutorParams(poll_s=0.001), clock=clock)
    target = replace(START, north_m=3.0)  # its own timeout: 3 / 0.8 + 4 = 7.75 s
    result = json.loads(await ex.execute(TimedCmd("move_forward", 3.0, target, deadline_s=0.5)))
    assert result["status"] == "session_budget"
    assert 0.5 <= clock.t <= 0.6
    clock.t = 0.0
    result = json.loads(await ex.execute(TimedCmd("hover", 5.0, None, deadline_s=1.0)))
    assert result["status"] == "done" and 1.0 <= clock.t <= 1.1

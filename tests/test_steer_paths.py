"""The real-time path (the companion's decision loop) and the simulated-time path
(codrone.sim.flight) send the same grids through the same core function,
navcore.steer.adjust, and get the same result."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

import codrone.sim.flight as sim_flight
import companion.decision_loop as decision_loop
from companion.decision_log import DecisionLog
from companion.setpoints import SetpointStreamer
from navcore import steer
from navcore.caa import ControlParams
from navcore.decision import NavDecision
from navcore.degage import DegageParams, risk_floor
from navcore.frame import CameraFrame
from runtime_kit.notify import ServiceNotifier
from sitl_bridge.world import straight_world
from tests.test_setpoints import RecordingSink, fly_while_fresh

CONTROL = ControlParams(v_max_m_s=2.0)


def _grid(distance_m: float, lo: int, hi: int) -> np.ndarray:
    o = np.zeros(200, np.float32)
    o[lo:hi] = float(risk_floor(np.array([distance_m]), DegageParams())[0])
    return o


# A wall ahead (gap steering), then a walker coming head-on (nearer by more than the drone
# flies: closing), then clear.
SCRIPT = ([_grid(3.0, 60, 140)] * 4 + [_grid(4.0 - 0.35 * k, 92, 108) for k in range(4)]
          + [np.zeros(200, np.float32)] * 4)  # fmt: skip


class ScriptedGrids:
    name = "scripted-grids"

    def __init__(self) -> None:
        self.k = 0

    def decide(self, frame: CameraFrame) -> NavDecision:
        occ = SCRIPT[min(self.k, len(SCRIPT) - 1)]
        self.k += 1
        return NavDecision(0.05, 0.1, occupancy=occ)


def _spy(calls: list):
    def spy(*args, **kwargs):
        out = steer.adjust(*args, **kwargs)
        calls.append((args, out))
        return out

    return spy


def _sim_calls(monkeypatch) -> list:
    calls: list = []
    monkeypatch.setattr(sim_flight, "caa_adjust", _spy(calls))
    sim_flight.fly(straight_world(), ScriptedGrids(), CONTROL, time_limit_s=len(SCRIPT) / 10.0,
                   caa_mode="steer")  # fmt: skip
    return calls


class FutureCamera:
    """Frames stamped at the sim's capture times (moved to the future: never stale)."""

    def __init__(self, times: list[float]) -> None:
        self.base, self.times, self.seq = float(int(time.time()) + 1000), times, 0

    def latest(self) -> CameraFrame:
        t = self.times[min(self.seq, len(self.times) - 1)]
        self.seq += 1
        return CameraFrame(self.seq, self.base + t, np.zeros((8, 8, 3), np.uint8))


async def _realtime_calls(monkeypatch, times: list[float], tmp_path) -> list:
    calls: list = []
    monkeypatch.setattr(decision_loop, "adjust", _spy(calls))
    streamer = SetpointStreamer(RecordingSink(), 50.0, fly_while_fresh(0.3))
    loop = decision_loop.DecisionLoop(
        FutureCamera(times), ScriptedGrids(), streamer, CONTROL, 10.0, 0.5,
        DecisionLog(tmp_path / "d.jsonl"), ServiceNotifier(), caa_mode="steer")  # fmt: skip
    loop.start_navigation()
    running = asyncio.get_running_loop()
    for _ in times:
        await loop._tick(running)
    return calls


async def test_same_grids_same_core_function_same_result(monkeypatch, tmp_path):
    sim = _sim_calls(monkeypatch)
    assert len(sim) >= 8
    times = [args[5] for args, _ in sim]
    real = await _realtime_calls(monkeypatch, times, tmp_path)
    assert len(real) == len(sim)
    branches = [out.branch for _, out in sim]
    assert {"gap", "closing"} <= set(branches)
    for (a_sim, o_sim), (a_real, o_real) in zip(sim, real, strict=True):
        assert a_sim[0] == a_real[0] == "steer"
        np.testing.assert_array_equal(a_sim[4], a_real[4])  # the same grid
        assert o_real.branch == o_sim.branch
        # The wall clock stamps carry the sim's capture times to ~1e-7 s.
        assert o_real.s_flown == pytest.approx(o_sim.s_flown, abs=1e-6)
        assert o_real.state.control.v_m_s == pytest.approx(o_sim.state.control.v_m_s, abs=1e-6)
        assert o_real.state.control.theta_rad == pytest.approx(o_sim.state.control.theta_rad,
                                                               abs=1e-6)  # fmt: skip

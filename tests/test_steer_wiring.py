"""One ``caa`` setting, both runtimes: the decision loop and the edge call
navcore.steer.adjust, record the branch, and the executor's stop uses the same rule."""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import replace

import numpy as np
import pytest
import torch

from companion.decision_log import DecisionLog, read_decision_log
from companion.decision_loop import DecisionLoop
from companion.setpoints import SetpointStreamer
from companion.settings import CompanionSettings
from companion.vlm_executor import CompanionVlmExecutor
from edge.config import EdgeSettings
from edge.navigator import EdgeNavigator, NavJob
from navcore.caa import CaaParams, ControlParams
from navcore.decision import NavDecision
from navcore.degage import DegageParams, risk_floor
from navcore.frame import CameraFrame
from navcore.jpeg import check_jpeg, encode_jpeg
from navcore.motion_stop import check_motion
from navcore.navnet import NavNet
from navcore.steer import remember
from runtime_kit.notify import ServiceNotifier
from runtime_kit.settings import SettingsError
from tests.test_setpoints import RecordingSink, fly_while_fresh
from tests.test_vlm_executor import FAST, START, Camera, Cmd, Vehicle


def wall(distance_m: float, cols: slice, w: int = 200) -> np.ndarray:
    o = np.zeros(w, np.float32)
    o[cols] = float(risk_floor(np.array([distance_m]), DegageParams())[0])
    return o


def test_caa_setting_is_checked_in_both_runtimes():
    assert CompanionSettings().caa == EdgeSettings().caa == "paper"
    assert CompanionSettings(caa="steer").caa == "steer"
    with pytest.raises(SettingsError, match="caa"):
        CompanionSettings(caa="fast")
    with pytest.raises(SettingsError, match="caa"):
        EdgeSettings(caa="fast")


class GridPolicy:
    """Test double: s = 0, p = 0 with a wall at 2 m in the middle columns."""

    name = "grid-test-policy"

    def decide(self, frame: CameraFrame) -> NavDecision:
        return NavDecision(0.0, 0.0, occupancy=wall(2.0, slice(70, 130)))


class Camera2:
    def __init__(self) -> None:
        self.seq = 0

    def latest(self) -> CameraFrame:
        self.seq += 1
        return CameraFrame(self.seq, time.time(), np.zeros((8, 8, 3), np.uint8))


async def navigate_for(loop: DecisionLoop, streamer: SetpointStreamer, seconds: float) -> None:
    """Run the loop and the stream for ``seconds``, then stop them and settle the log."""
    loop.start_navigation()
    tasks = [asyncio.create_task(loop.run()), asyncio.create_task(streamer.run())]
    await asyncio.sleep(seconds)
    for t in tasks:
        t.cancel()
    await asyncio.sleep(0.05)
    await loop.flush_log()


@pytest.mark.parametrize(("mode", "branch"), [("paper", "stop"), ("steer", "gap")])
async def test_decision_log_records_the_branch_that_acted(tmp_path, mode, branch):
    streamer = SetpointStreamer(RecordingSink(), 50.0, fly_while_fresh(0.3))
    log = DecisionLog(tmp_path / "d.jsonl")
    loop = DecisionLoop(Camera2(), GridPolicy(), streamer, ControlParams(), 20.0, 0.5, log,
                        ServiceNotifier(), caa_mode=mode, poses=Vehicle(START))  # fmt: skip
    await navigate_for(loop, streamer, 0.4)
    log.close()
    rows = read_decision_log(tmp_path / "d.jsonl")
    assert rows and rows[0]["caa_branch"] == branch
    # The double's wall does not move in the image while the drone turns toward the gap:
    # read against the turn, it seems to close in.
    assert {r["caa_branch"] for r in rows} <= {branch, "closing"}
    grids, _ = loop.latest_grids()
    assert grids[-1].heading_rad == 0.0 and (grids[-1].x_m, grids[-1].y_m) == (0.0, 0.0)


async def test_the_loop_keeps_no_grids_for_the_executor_without_a_pose(tmp_path):
    streamer = SetpointStreamer(RecordingSink(), 50.0, fly_while_fresh(0.3))
    loop = DecisionLoop(Camera2(), GridPolicy(), streamer, ControlParams(), 20.0, 0.5,
                        DecisionLog(tmp_path / "d.jsonl"), ServiceNotifier(), caa_mode="steer",
                        poses=Vehicle(None))  # fmt: skip
    await navigate_for(loop, streamer, 0.3)
    assert loop.latest_occupancy() is not None  # the paper's stop still has its grid
    assert loop.latest_grids() is None


@pytest.mark.parametrize(("mode", "branch"), [("paper", "stop"), ("steer", "gap")])
def test_edge_command_carries_the_branch(mode, branch):
    class WallAhead:
        name, description, kind, needs_truth = "wall", "test double", "metric", False

        def estimate(self, images, truth=None):
            from navcore.degage import DepthMap

            out = []
            for img in images:
                d = np.full(img.shape[:2], 50.0, np.float32)
                d[:, 70:130] = 2.0
                out.append(DepthMap(d, "metric"))
            return out

    torch.manual_seed(0)
    nav = EdgeNavigator(NavNet(1).eval(), WallAhead(), ControlParams(), CaaParams(),
                        DegageParams(), caa_mode=mode)  # fmt: skip
    jpeg = encode_jpeg(np.full((200, 200, 3), 90, np.uint8), 90)
    job = NavJob("d1", 1.0, jpeg, check_jpeg(jpeg, 640, 480, 16), True)
    (result,) = nav.run_batch([job])
    assert result.command["caa_branch"] == branch


def test_motion_stop_reads_what_closes_in_with_steer_only():
    grids = ()
    for k, d in enumerate([4.0, 3.85, 3.7, 3.55]):  # a cart coming head-on at 1.5 m/s
        occ = wall(d, slice(90, 110))
        grids = remember(grids, occ, 0.1 * k)  # START: heading 0 at the origin
    target = replace(START, north_m=3.0)
    paper = check_motion(START, target, occ)
    steer = check_motion(START, target, occ, grids=grids, speed_m_s=0.8)
    assert paper.status == "clear"
    assert steer.status == "stop" and steer.ttc_s is not None


class ClosingDepth:
    """A fake decision loop: its last grids show a cart coming head-on at 3 m/s."""

    def latest_occupancy(self):
        return wall(4.0, slice(90, 110)), 0.05

    def latest_grids(self):
        now = 10.0
        grids = ()
        for k, d in enumerate([4.9, 4.6, 4.3, 4.0]):
            grids = remember(grids, wall(d, slice(90, 110)), now - 0.3 + 0.1 * k)
        return grids, now


@pytest.mark.parametrize(("mode", "status"), [("paper", "done"), ("steer", "stopped")])
async def test_executor_stop_uses_the_caa_setting(mode, status):
    v = Vehicle(START)
    params = replace(FAST, caa=mode, speed_m_s=0.8, timeout_margin_s=5.0)
    ex = CompanionVlmExecutor(v, v, Camera(None), params, depth=ClosingDepth())
    result = json.loads(await ex.execute(Cmd("move_forward", 2.0, replace(START, north_m=2.0))))
    assert result["status"] == status


def test_demo_timeline_reads_the_branch_and_the_demo_passes_the_setting_on(tmp_path):
    import argparse

    from codrone.demo.run import add_demo_arguments, plan_demo
    from codrone.demo.timeline import _series

    rows = [{"t_s": 1.0, "p": 0.1, "caa_branch": "gap"}, {"t_s": 1.1, "p": 0.1}]
    assert _series(rows, 1.0)["a"][0] == 1.0 and np.isnan(_series(rows, 1.0)["a"][1])
    parser = argparse.ArgumentParser()
    add_demo_arguments(parser)
    plan = plan_demo(parser.parse_args(["--caa", "steer", "--out", str(tmp_path)]))
    assert 'caa = "steer"' in (tmp_path / "companion.toml").read_text()
    assert plan.edge is not None and plan.edge.args[-2:] == ["--caa", "steer"]

"""The real-time companion's recording (``--record``): every logged decision reaches the
.rrd, the decision loop only queues (a full queue drops, never blocks), and without the
viewer extra the flag is refused in one line."""

from __future__ import annotations

import asyncio
import sys
import threading
import time

import numpy as np
import pytest

from companion.decision_log import read_decision_log
from companion.recording import BackgroundRecorder, CompanionRecorder
from navcore.frame import CameraFrame
from tests.sitl_harness import ScriptedPolicy
from tests.test_decision_loop import make_loop


class SitlLikeCamera:
    def __init__(self):
        self.seq = 0
        rng = np.random.default_rng(0)
        self.rgb = rng.integers(0, 255, (200, 200, 3), dtype=np.uint8)
        self.depth = np.full((200, 200), 12.5, np.float32)

    async def start(self):
        pass

    def latest(self):
        self.seq += 1
        return CameraFrame(self.seq, time.time(), self.rgb, self.depth)

    async def close(self):
        pass


async def test_every_logged_decision_is_recorded_and_queuing_is_cheap(tmp_path):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    loop, streamer, _, log = make_loop(tmp_path, ScriptedPolicy(s=0.3, p=0.1), SitlLikeCamera())
    recorder = CompanionRecorder(tmp_path / "flight.rrd")
    loop.recorder = recorder
    loop.start_navigation()
    tasks = [asyncio.create_task(loop.run()), asyncio.create_task(streamer.run())]
    await asyncio.sleep(0.8)
    for t in tasks:
        t.cancel()
    await asyncio.sleep(0.05)
    await loop.flush_log()
    log.close()
    recorder.close()
    rows = read_decision_log(tmp_path / "decisions.jsonl")
    bg = recorder.background
    assert len(rows) >= 8 and bg.submitted == len(rows) and bg.dropped == bg.failed == 0
    counts: dict[str, int] = {}
    for chunk in RrdReader(tmp_path / "flight.rrd").stream().collect().stream():
        name = str(chunk.entity_path).lstrip("/")
        counts[name] = counts.get(name, 0) + chunk.num_rows
    assert counts["camera/gray"] == counts["edge/depth"] == counts["nav/s"] == len(rows)
    # What recording costs the decision loop: the queueing, per decision (the issue's
    # bound is 1 ms; a put on a queue is microseconds).
    assert bg.submit_s / bg.submitted < 1e-3


class BlockedWriter:
    """A writer stuck on its first call (a slow disk): the queue fills up."""

    def __init__(self):
        self.release, self.calls = threading.Event(), 0
        self.path = "blocked.rrd"

    def decision(self, *args, **kwargs):
        self.calls += 1
        self.release.wait(10.0)

    def close(self):
        pass


def test_a_full_queue_drops_and_never_blocks_the_caller():
    writer = BlockedWriter()
    bg = BackgroundRecorder(writer, maxsize=4)  # type: ignore[arg-type]
    accepted = [bg.submit("decision") for _ in range(20)]
    # The thread took at most one off the queue before blocking: 4 or 5 accepted.
    assert 4 <= sum(accepted) <= 5 and bg.dropped == 20 - sum(accepted)
    writer.release.set()
    bg.close(timeout_s=5.0)
    assert writer.calls == sum(accepted)


def test_companion_record_is_refused_in_one_line_without_the_extra(tmp_path, monkeypatch,
                                                                     capsys):  # fmt: skip
    from codrone.cli import main

    monkeypatch.setitem(sys.modules, "rerun", None)
    code = main(["companion", "--record", str(tmp_path / "f.rrd"), "--connection",
                 "udpin://127.0.0.1:1", "--camera", "sitl://127.0.0.1:1"])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "viewer extra" in err[0] and err[0].startswith("codrone companion")
    assert not (tmp_path / "f.rrd").exists()

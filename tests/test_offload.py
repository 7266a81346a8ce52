"""The companion's offload path: edge replies, deadlines, fallback reasons, link shaping,
and the decision loop flying the onboard result when the edge fails."""

import asyncio
import time

import numpy as np
import pytest
from aiohttp import web

from companion.decision_log import DecisionLog, read_decision_log
from companion.decision_loop import DecisionLoop
from companion.link_shaper import BandwidthTrace, LinkShaper
from companion.offload import EdgeClient, OffloadAction, OffloadError, OffloadRule
from companion.setpoints import SetpointStreamer
from edge.config import EdgeSettings
from edge.service import create_app
from navcore.caa import CaaParams, ControlParams
from navcore.frame import CameraFrame
from runtime_kit.notify import ServiceNotifier
from tests.sitl_harness import ScriptedPolicy, free_port, wait_for
from tests.test_edge_service import TOKEN, navigator
from tests.test_setpoints import RecordingSink, fly_while_fresh

DEPTH = OffloadAction("edge", depth=True, quality=80)
GRAY = OffloadAction("edge", depth=False, quality=95)


def frame(seq: int = 1) -> CameraFrame:
    rgb = np.random.default_rng(seq).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    return CameraFrame(seq, time.time(), rgb)


@pytest.fixture
async def edge_url(aiohttp_server):
    server = await aiohttp_server(create_app(EdgeSettings(token=TOKEN), navigator=navigator()))
    return str(server.make_url("/"))


async def started(client: EdgeClient) -> EdgeClient:
    await client.start()
    return client


async def test_edge_answers_with_depth_and_feeds_the_bandwidth_estimate(edge_url):
    client = await started(EdgeClient(edge_url, TOKEN))
    try:
        reply = await client.navigate(frame(), DEPTH, deadline_s=2.0)
        assert reply.occupancy is not None and reply.occupancy.shape == (64,)
        assert np.all(reply.occupancy[:25] > 0.7)  # the test double's wall on the left
        gray = await client.navigate(frame(), OffloadAction("edge", False, 80), deadline_s=2.0)
        assert gray.occupancy is None and gray.bytes_up < reply.bytes_up  # gray is smaller
        assert client.estimator.estimate_mbit_s is not None and client.stats.answered == 2
    finally:
        await client.close()


async def test_link_shaping_delays_each_exchange(edge_url):
    shaper = LinkShaper(BandwidthTrace(np.array([0.0]), np.array([0.5])), rtt_s=0.1)
    client = await started(EdgeClient(edge_url, TOKEN, shaper=shaper))
    try:
        reply = await client.navigate(frame(), DEPTH, deadline_s=3.0)
        expected = 8 * (reply.bytes_up + 2200) / 0.5e6 + 0.1
        assert reply.elapsed_s >= expected
        # The deadline covers the shaped delay: a 10 kB frame at 0.5 Mbit/s misses 50 ms.
        with pytest.raises(OffloadError) as err:
            await client.navigate(frame(), DEPTH, deadline_s=0.05)
        assert err.value.reason == "timeout"
    finally:
        await client.close()


async def test_slow_edge_times_out_at_the_deadline(aiohttp_server):
    async def slow(request):
        await asyncio.sleep(1.0)
        return web.json_response({"s": 0.0, "p": 0.0})

    app = web.Application()
    app.router.add_post("/v1/navigate", slow)
    server = await aiohttp_server(app)
    client = await started(EdgeClient(str(server.make_url("/"))))
    try:
        t0 = time.monotonic()
        with pytest.raises(OffloadError) as err:
            await client.navigate(frame(), GRAY, deadline_s=0.1)
        # Well under the edge's 1 s: the deadline cut it (with room for a loaded CI box).
        assert err.value.reason == "timeout" and time.monotonic() - t0 < 0.6
    finally:
        await client.close()


async def test_the_request_carries_what_is_left_of_the_deadline(aiohttp_server):
    seen = []

    async def edge(request):
        seen.append(request.headers.getall("Codrone-Deadline-Ms"))
        return web.json_response({"s": 0.0, "p": 0.5})

    app = web.Application()
    app.router.add_post("/v1/navigate", edge)
    server = await aiohttp_server(app)
    client = await started(EdgeClient(str(server.make_url("/"))))
    try:
        await client.navigate(frame(), GRAY, deadline_s=0.25)
        # One value, in ms, no more than the deadline: the edge drops the request past it.
        assert len(seen) == 1 and len(seen[0]) == 1 and 0 < int(seen[0][0]) <= 250
    finally:
        await client.close()


@pytest.mark.parametrize(
    ("payload", "status", "reason"),
    [({"s": 3.0, "p": 0.1}, 200, "bad_reply"), ({"p": 0.1}, 200, "bad_reply"),
     ({"s": 0.0, "p": 0.1, "occupancy": [0.5] * 10}, 200, "bad_reply"),
     ({"error": "boom"}, 500, "http_500"),
     # Garbled optional fields: a bad reply, not an exception out of the client.
     ({"s": 0.0, "p": 0.1, "occupancy": [0.5] * 64, "timings_ms": {"total": "x"}}, 200,
      "bad_reply"),
     ({"s": 0.0, "p": 0.1, "occupancy": [0.5] * 64, "batch_size": "two"}, 200, "bad_reply"),
     ({"s": 0.0, "p": 0.1, "occupancy": [0.5] * 64, "timings_ms": {"total": -1}}, 200,
      "bad_reply")],
)  # fmt: skip
async def test_bad_replies_are_refused(aiohttp_server, payload, status, reason):
    async def handler(request):
        return web.json_response(payload, status=status)

    app = web.Application()
    app.router.add_post("/v1/navigate", handler)
    server = await aiohttp_server(app)
    client = await started(EdgeClient(str(server.make_url("/"))))
    try:
        with pytest.raises(OffloadError) as err:
            await client.navigate(frame(), DEPTH, deadline_s=1.0)
        assert err.value.reason == reason
    finally:
        await client.close()


async def test_wrong_token_and_dead_edge(edge_url):
    client = await started(EdgeClient(edge_url, "wrong"))
    with pytest.raises(OffloadError) as err:
        await client.navigate(frame(), GRAY, deadline_s=1.0)
    assert err.value.reason == "http_401"
    await client.close()
    import socket

    dead = await started(EdgeClient(f"http://127.0.0.1:{free_port(socket.SOCK_STREAM)}"))
    with pytest.raises(OffloadError) as err:
        await dead.navigate(frame(), GRAY, deadline_s=1.0)
    assert err.value.reason == "connection"
    await dead.close()


class Camera:
    def __init__(self):
        self.seq = 0

    async def start(self):
        pass

    def latest(self):
        self.seq += 1
        return frame(self.seq)

    async def close(self):
        pass


async def fly_loop(tmp_path, url: str, until, warm: bool = True):
    sink = RecordingSink()
    streamer = SetpointStreamer(sink, 50.0, fly_while_fresh(0.3))
    log = DecisionLog(tmp_path / "d.jsonl")
    client = await started(EdgeClient(url, TOKEN))
    loop = DecisionLoop(Camera(), ScriptedPolicy(s=-0.8, p=0.0), streamer,
                        ControlParams(v_max_m_s=2.0), 10.0, 0.5, log, ServiceNotifier(),
                        offload=(OffloadRule("edge+depth", 80), client),
                        deadline_s=1.0, caa_params=CaaParams(drone_width_cols=6))  # fmt: skip
    # Warm the edge's NavNet first: a cold first call can miss a tight deadline on 2 cores.
    if warm:
        await client.navigate(frame(), DEPTH, deadline_s=5.0)
    loop.start_navigation()
    tasks = [asyncio.create_task(loop.run()), asyncio.create_task(streamer.run())]
    # Count-based, not time-based: a loaded CI machine is slower, not wrong.
    await wait_for(lambda: until(loop), timeout_s=20.0, what="decisions")
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    await client.close()
    log.close()
    return loop, client, read_decision_log(tmp_path / "d.jsonl")


async def test_loop_flies_the_edge_answer_with_caa(tmp_path, edge_url):
    loop, client, rows = await fly_loop(tmp_path, edge_url, lambda lp: lp.stats.decisions >= 3)
    assert loop.stats.edge_decisions >= 3 and client.stats.fallbacks == {}
    assert all(r["source"] == "edge" for r in rows)
    assert all(r["window_risk"] is not None for r in rows)
    # The VLM executor's obstacle stop reads the newest grid and its age from the loop.
    occupancy, age_s = loop.latest_occupancy()
    assert occupancy.shape == (64,) and np.all(occupancy[:25] > 0.7) and 0.0 <= age_s < 5.0


async def test_loop_falls_back_to_onboard_when_the_edge_is_dead(tmp_path):
    import socket

    url = f"http://127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    loop, client, rows = await fly_loop(
        tmp_path, url, lambda lp: lp.stats.decisions >= 4, warm=False
    )
    assert loop.stats.decisions >= 4 and loop.stats.edge_decisions == 0
    assert client.stats.fallbacks.get("connection", 0) >= 4
    assert all(r["source"] == "onboard" and r["offload_reason"] == "connection" for r in rows)
    assert rows[-1]["s"] == -0.8  # the onboard policy's answer was flown
    assert loop.latest_occupancy() is None  # no depth ever came: no obstacle stop


async def test_a_late_edge_reply_is_flown_and_the_scheduler_logs_its_action(aiohttp_server,
                                                                            tmp_path):  # fmt: skip
    """An edge answering in 150 ms (more than the 100 ms decision period) is still flown —
    it is the newest — the next decision waits for a frame captured after it, and each
    log line carries the scheduler's action and bandwidth reading."""
    from companion.offload import SchedulerRule
    from navcore.scheduler import make_scheduler

    async def slowish(request):
        await request.read()
        await asyncio.sleep(0.15)
        return web.json_response({"s": 0.3, "p": 0.1, "timings_ms": {"total": 150.0}})

    app = web.Application()
    app.router.add_post("/v1/navigate", slowish)
    server = await aiohttp_server(app)
    sink = RecordingSink()
    streamer = SetpointStreamer(sink, 50.0, fly_while_fresh(0.3))
    log = DecisionLog(tmp_path / "d.jsonl")
    client = await started(EdgeClient(str(server.make_url("/"))))
    rule = SchedulerRule(make_scheduler("offload-nodepth"))
    loop = DecisionLoop(Camera(), ScriptedPolicy(s=-0.8, p=0.0), streamer,
                        ControlParams(v_max_m_s=2.0), 10.0, 0.5, log, ServiceNotifier(),
                        offload=(rule, client))  # fmt: skip
    assert loop.deadline_s == 0.25  # the default safety bound
    loop.start_navigation()
    tasks = [asyncio.create_task(loop.run()), asyncio.create_task(streamer.run())]
    await wait_for(lambda: loop.stats.decisions >= 4, timeout_s=20.0, what="decisions")
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    await client.close()
    log.close()
    rows = read_decision_log(tmp_path / "d.jsonl")
    assert loop.stats.edge_decisions >= 3 and all(r["source"] == "edge" for r in rows)
    assert all(r["action"] == "edge@q95" for r in rows)
    assert rows[-1]["bandwidth_mbit_s"] is not None and rows[-1]["s"] == 0.3
    gaps = [b["frame_t_s"] - a["frame_t_s"] for a, b in zip(rows, rows[1:], strict=False)]
    assert min(gaps) >= 0.15  # one inference in flight: no frame captured meanwhile


@pytest.mark.parametrize(
    "payload",
    [{"s": 10**400, "p": 0.1}, {"s": 0.0, "p": -(10**400)},
     {"s": 0.0, "p": 0.1, "occupancy": [10**400] * 64}],
)  # fmt: skip
async def test_issue27_a_huge_integer_in_the_edges_reply_is_a_bad_reply(aiohttp_server, payload):
    async def handler(request):
        return web.json_response(payload)

    app = web.Application()
    app.router.add_post("/v1/navigate", handler)
    server = await aiohttp_server(app)
    client = await started(EdgeClient(str(server.make_url("/"))))
    try:
        with pytest.raises(OffloadError) as err:  # not an OverflowError out of the client
            await client.navigate(frame(), DEPTH, deadline_s=1.0)
        assert err.value.reason == "bad_reply"
    finally:
        await client.close()


async def test_the_loop_gives_the_rule_the_extended_state_and_starts_the_trace_with_the_flight(
    edge_url, tmp_path
):
    """After each flown decision the rule hears the speed command, the depth reply's window
    risk and the policy's novelty score; the link's trace starts again at navigation."""

    class DepthRule:
        name = "always-depth"

        def __init__(self):
            self.flown = []
            self.t = []

        def choose(self, theta_rad, p, bandwidth_mbit_s, t_s=None):
            self.t.append(t_s)
            return DEPTH

        def observe(self, flown):
            self.flown.append(flown)

    policy = ScriptedPolicy(s=0.0, p=0.1)
    policy.last_novelty = 1.7  # what NoveltyScoring leaves for the loop
    rule = DepthRule()
    shaper = LinkShaper(BandwidthTrace(np.array([0.0]), np.array([50.0])), rtt_s=0.0)
    client = await started(EdgeClient(edge_url, TOKEN, shaper=shaper))
    client._t0 -= 100.0  # as if the client had started long before the flight
    sink = RecordingSink()
    streamer = SetpointStreamer(sink, 50.0, fly_while_fresh(0.3))
    log = DecisionLog(tmp_path / "d.jsonl")
    loop = DecisionLoop(Camera(), policy, streamer, ControlParams(v_max_m_s=2.0), 10.0, 0.5,
                        log, ServiceNotifier(), offload=(rule, client))  # fmt: skip
    loop.start_navigation()
    assert time.monotonic() - client._t0 < 1.0  # the trace's time 0 is the flight's start
    tasks = [asyncio.create_task(loop.run()), asyncio.create_task(streamer.run())]
    await wait_for(lambda: len(rule.flown) >= 3, timeout_s=20.0, what="flown decisions")
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    await client.close()
    log.close()
    assert all(f.novelty == 1.7 and f.window_risk is not None for f in rule.flown)
    assert all(0.0 <= f.window_risk <= 1.0 and f.speed_m_s >= 0.0 for f in rule.flown)
    assert [f.t_s for f in rule.flown] == sorted(f.t_s for f in rule.flown)
    assert all(t is not None for t in rule.t)

"""The micro-batcher survives every per-batch failure, and reports its own death: a dead
collector fails ``submit`` at once and turns ``/readyz`` to 503. Its queue is bounded, and
an item whose caller has gone or whose deadline has passed never runs."""

import asyncio
import threading
import time

import pytest

from edge.batcher import BatcherDead, DeadlinePassed, MicroBatcher, QueueFull


class Fatal(BaseException):
    """Not an Exception: escapes the per-batch handler, as a bug in the collector would."""


async def _submit(batcher, item, timeout_s=2.0, deadline=None):
    async with asyncio.timeout(timeout_s):
        return await batcher.submit(item, deadline)


async def test_a_result_list_of_the_wrong_length_fails_that_batch_only():
    calls = []

    def run(items):
        calls.append(list(items))
        return [] if len(calls) == 1 else [x * 2 for x in items]  # first batch: wrong length

    batcher = MicroBatcher(run, max_batch=4, wait_s=0.0)
    await batcher.start()
    try:
        with pytest.raises(RuntimeError, match="0 results for 1"):
            await _submit(batcher, 1)
        assert await _submit(batcher, 3) == 6  # the collector is still there
        assert batcher.healthy
    finally:
        await batcher.close()


async def test_a_failing_on_batch_callback_does_not_cost_the_answers():
    def on_batch(size, seconds):
        raise ValueError("metrics broke")

    batcher = MicroBatcher(lambda xs: [x + 1 for x in xs], wait_s=0.0, on_batch=on_batch)
    await batcher.start()
    try:
        assert await _submit(batcher, 1) == 2
        assert await _submit(batcher, 2) == 3
        assert batcher.healthy
    finally:
        await batcher.close()


async def test_a_dead_collector_is_reported_and_submit_fails_fast(caplog):
    def run(items):
        if items[0] == "die":
            raise Fatal("collector bug")
        return items

    batcher = MicroBatcher(run, wait_s=0.0)
    await batcher.start()
    try:
        with pytest.raises(BatcherDead):
            await _submit(batcher, "die")
        await asyncio.sleep(0)  # let the done-callback run
        assert not batcher.healthy and isinstance(batcher.death, Fatal)
        assert "collector died" in caplog.text
        t0 = time.perf_counter()
        with pytest.raises(BatcherDead):
            await _submit(batcher, "after")
        assert time.perf_counter() - t0 < 0.1  # not the caller's timeout
    finally:
        await batcher.close()


async def test_close_is_not_a_death():
    batcher = MicroBatcher(lambda xs: xs, wait_s=0.0)
    await batcher.start()
    await batcher.close()
    assert batcher.death is None


async def test_readyz_and_navigate_after_the_collector_dies(aiohttp_client):
    from edge.config import EdgeSettings
    from edge.service import STATE, create_app
    from navcore.jpeg import encode_jpeg
    from tests.test_edge_service import AUTH, JPEG, navigator, rgb_frame

    app = create_app(EdgeSettings(batch_wait_ms=0.0), navigator=navigator())
    client = await aiohttp_client(app)
    assert (await client.get("/readyz")).status == 200
    batcher = app[STATE].batcher

    def dies(jobs):
        raise Fatal("collector bug")

    batcher.run_batch = dies
    params = {"drone": "d1", "t": "1.0"}
    body = encode_jpeg(rgb_frame(), 80)
    first = await client.post("/v1/navigate", data=body, params=params, headers={**AUTH, **JPEG})
    assert first.status == 503
    await asyncio.sleep(0)
    ready = await client.get("/readyz")
    assert ready.status == 503 and (await ready.json())["reason"] == "micro-batcher died"
    assert (await client.get("/healthz")).status == 503
    t0 = time.perf_counter()
    later = await client.post("/v1/navigate", data=body, params=params, headers={**AUTH, **JPEG})
    assert later.status == 503 and (await later.json())["error"] == "not_ready"
    assert time.perf_counter() - t0 < 1.0  # at once, not after request_timeout_s (5 s)


# Nothing runs for a caller that has gone; the queue is bounded.


async def test_a_full_queue_refuses_at_once_and_a_cancelled_waiter_frees_its_place():
    gate, ran = threading.Event(), []

    def run(items):
        gate.wait(5.0)  # the model is busy until the test lets it go
        ran.extend(items)
        return items

    batcher = MicroBatcher(run, max_batch=1, wait_s=0.0, max_queue=2)
    await batcher.start()
    try:
        a = asyncio.create_task(batcher.submit("a"))
        b = asyncio.create_task(batcher.submit("b"))
        for _ in range(5):
            await asyncio.sleep(0)
        assert batcher.pending == 2 and batcher.full
        with pytest.raises(QueueFull):
            await batcher.submit("c")
        b.cancel()  # its client went away
        await asyncio.sleep(0)
        assert batcher.pending == 1
        d = asyncio.create_task(batcher.submit("d"))
        await asyncio.sleep(0)
        gate.set()
        assert (await a, await d) == ("a", "d")
        assert await _submit(batcher, "e") == "e"
        assert ran == ["a", "d", "e"] and batcher.dropped == 1  # "b" never reached it
    finally:
        gate.set()
        await batcher.close()


async def test_an_item_past_its_deadline_is_dropped_unrun():
    ran = []
    batcher = MicroBatcher(lambda xs: ran.extend(xs) or xs, wait_s=0.0)
    await batcher.start()
    try:
        past = asyncio.get_running_loop().time() - 1e-3
        with pytest.raises(DeadlinePassed):
            await _submit(batcher, "late", deadline=past)
        future = asyncio.get_running_loop().time() + 5.0
        assert await _submit(batcher, "in time", deadline=future) == "in time"
        assert ran == ["in time"] and batcher.dropped == 1 and batcher.pending == 0
    finally:
        await batcher.close()

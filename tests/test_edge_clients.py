"""The edge under clients that misbehave or go away, served as ``codrone edge`` serves it
(:func:`edge.server.serve`) on loopback: half-open and slow connections are cut and
cannot lock a drone out; a request whose client has gone, or whose deadline has passed,
never reaches a model; a full queue answers 503 at once; a non-UTF-8 token is a 401; a
dropped upload is counted as ``client_disconnected`` without a traceback."""

import asyncio
import contextlib
import logging
import os
import socket
import sys
import textwrap
import time
from pathlib import Path

import aiohttp
import pytest

from edge.config import EdgeSettings
from edge.server import serve
from navcore.jpeg import encode_jpeg
from tests.test_edge_service import AUTH, JPEG, TOKEN, navigator, rgb_frame

REPO = Path(__file__).resolve().parents[1]
FRAME = encode_jpeg(rgb_frame(0, (120, 160)), 80)
QUERY = "drone=d1&t=1.0"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class CountingNavigator:
    """The test navigator, its batches slowed by ``delay_s`` and the frames it ran counted."""

    def __init__(self, delay_s: float) -> None:
        self.nav, self.delay_s, self.ran = navigator(), delay_s, 0
        self.nav.run_batch = self.run_batch  # type: ignore[method-assign]

    def run_batch(self, jobs):
        time.sleep(self.delay_s)  # the batch thread, as a slow model would
        self.ran += len(jobs)
        return type(self.nav).run_batch(self.nav, jobs)


@contextlib.asynccontextmanager
async def running_edge(nav, **settings):
    """``serve()`` on a free loopback port; yields its base URL once /readyz is 200."""
    port = free_port()
    stop = asyncio.Event()
    full = {"token": TOKEN, "port": port, "max_width_px": 640, "max_height_px": 480, **settings}
    task = asyncio.create_task(serve(EdgeSettings(**full), stop, nav))
    url = f"http://127.0.0.1:{port}"
    try:
        async with aiohttp.ClientSession() as session:
            for _ in range(250):
                with contextlib.suppress(aiohttp.ClientConnectionError):
                    async with session.get(f"{url}/readyz") as r:
                        if r.status == 200:
                            break
                assert not task.done(), task
                await asyncio.sleep(0.02)
            else:
                raise AssertionError("edge did not become ready")
        yield url
    finally:
        stop.set()
        await asyncio.wait_for(task, 15.0)


async def navigate(session, url, headers=None, timeout_s=5.0):
    async with session.post(f"{url}/v1/navigate?{QUERY}", data=FRAME,
                            headers={**AUTH, **JPEG, **(headers or {})},
                            timeout=aiohttp.ClientTimeout(total=timeout_s)) as r:  # fmt: skip
        return r.status, await r.json(), r.headers


async def metrics_text(url) -> str:
    async with aiohttp.ClientSession() as s, s.get(f"{url}/metrics") as r:
        return await r.text()


async def raw_exchange(url, data: bytes, close_after_send=False, timeout_s=3.0) -> bytes:
    """Send ``data`` on a fresh connection; what came back until the server closed."""
    host, port = url.removeprefix("http://").split(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    try:
        writer.write(data)
        await writer.drain()
        if close_after_send:
            return b""
        async with asyncio.timeout(timeout_s):
            return await reader.read()  # b"" once the server closes
    finally:
        writer.close()


# Half-open and slow connections (a connection cap below the fd limit; header, body timeouts)


HALF_OPEN_EDGE = textwrap.dedent("""
    import asyncio, resource, sys
    resource.setrlimit(resource.RLIMIT_NOFILE, (128, 128))
    from edge.config import EdgeSettings
    from edge.server import serve
    from tests.test_edge_service import TOKEN, navigator
    settings = EdgeSettings(token=TOKEN, port=int(sys.argv[1]), max_width_px=640,
                            max_height_px=480)
    asyncio.run(serve(settings, asyncio.Event(), navigator()))
""")


async def test_half_open_connections_past_the_fd_limit_do_not_lock_a_drone_out(tmp_path):
    # The edge in a process of its own with 128 file descriptors; 200 strangers each send
    # half a request head and hold on. A drone must still be answered.
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    stderr = tmp_path / "edge.stderr"
    with stderr.open("wb") as err:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-c", HALF_OPEN_EDGE, str(port), env=env, cwd=REPO, stderr=err
        )
    url, strangers = f"http://127.0.0.1:{port}", []
    try:
        async with aiohttp.ClientSession() as session:
            for _ in range(1500):
                with contextlib.suppress(aiohttp.ClientConnectionError):
                    async with session.get(f"{url}/readyz") as r:
                        if r.status == 200:
                            break
                assert proc.returncode is None, stderr.read_text()[-2000:]
                await asyncio.sleep(0.02)
            for _ in range(200):
                with contextlib.suppress(OSError):
                    _, w = await asyncio.open_connection("127.0.0.1", port)
                    w.write(b"POST /v1/navigate HTTP/1.1\r\nHost: edge\r\n")
                    strangers.append(w)
            assert len(strangers) >= 150
            await asyncio.sleep(0.5)  # the edge has accepted what it will
        async with aiohttp.ClientSession() as drone:
            status, body, _ = await navigate(drone, url, timeout_s=5.0)
            assert status == 200, body
            status, body, _ = await navigate(drone, url, timeout_s=5.0)  # and stays in
            assert status == 200, body
    finally:
        for w in strangers:
            w.close()
        proc.terminate()
        await asyncio.wait_for(proc.wait(), 10.0)


def test_the_connection_limit_stays_below_the_fd_limit():
    from edge.listener import connection_limit

    assert connection_limit(1024, 4096) == 1024
    assert connection_limit(1024, 1024) == 1024 - 128
    assert connection_limit(1024, 128) == 96
    with pytest.raises(ValueError, match="LimitNOFILE"):
        connection_limit(1024, 36)
    unit = (REPO / "systemd" / "codrone-edge.service").read_text()
    assert "\nLimitNOFILE=4096\n" in unit


async def test_at_the_cap_a_stranger_is_pushed_out_a_drone_is_not():
    async with (
        running_edge(navigator(), max_connections=8, header_timeout_s=30.0) as url,
        aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=1)) as drone,
    ):
        assert (await navigate(drone, url))[0] == 200  # its connection is now trusted
        await asyncio.sleep(0.1)  # running_edge's readiness probe has hung up
        host, port = url.removeprefix("http://").split(":")
        strangers = []
        for _ in range(12):  # more than the cap: each newcomer pushes the oldest out
            reader, w = await asyncio.open_connection(host, int(port))
            w.write(b"GET /healthz HTTP/1.1\r\nHost: edge\r\n")
            strangers.append((reader, w))
        for _ in range(100):  # at most the cap less the drone's are left
            closed = sum(r.at_eof() or r.exception() is not None for r, _ in strangers)
            if closed >= 12 - 7:
                break
            await asyncio.sleep(0.02)
        assert closed >= 12 - 7, closed
        assert (await navigate(drone, url))[0] == 200  # same connection, kept
        for _, w in strangers:
            w.close()


async def test_when_every_slot_is_a_drones_a_newcomer_gets_503_and_the_drones_stay():
    async with running_edge(navigator(), max_connections=2) as url:
        await asyncio.sleep(0.1)  # running_edge's readiness probe has hung up
        one = aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=1))
        two = aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=1))
        async with one, two:
            assert (await navigate(one, url))[0] == 200
            assert (await navigate(two, url))[0] == 200
            got = await raw_exchange(url, b"GET /healthz HTTP/1.1\r\nHost: edge\r\n\r\n")
            assert got.startswith(b"HTTP/1.1 503") and b"Retry-After: 1" in got, got
            assert b'"error":"overloaded"' in got
            assert (await navigate(one, url))[0] == (await navigate(two, url))[0] == 200


async def test_a_half_sent_request_head_is_cut_after_the_header_timeout():
    async with running_edge(navigator(), header_timeout_s=0.3) as url:
        got = await raw_exchange(url, b"POST /v1/navigate HTTP/1.1\r\nHost: edge\r\n")
        assert got == b""  # closed by the edge (our own 3 s timeout would raise)


async def test_a_body_that_stalls_gets_408():
    async with running_edge(navigator(), body_timeout_s=0.3) as url:
        head = (f"POST /v1/navigate?{QUERY} HTTP/1.1\r\nHost: edge\r\n"
                f"Authorization: Bearer {TOKEN}\r\nContent-Type: image/jpeg\r\n"
                "Content-Length: 5000\r\n\r\n").encode()  # fmt: skip
        got = await raw_exchange(url, head + FRAME[:100])
        assert got.startswith(b"HTTP/1.1 408"), got[:200]
        assert b'"body_timeout"' in got


# Requests whose client has gone (cancelled handlers, the companion's deadline, a bounded queue)


async def test_abandoned_requests_are_not_computed():
    nav = CountingNavigator(delay_s=0.3)
    async with (
        running_edge(nav.nav, max_batch=4, batch_wait_ms=5.0) as url,
        aiohttp.ClientSession() as session,
    ):
        tries = [navigate(session, url, timeout_s=0.1) for _ in range(16)]
        results = await asyncio.gather(*tries, return_exceptions=True)
        assert all(isinstance(r, TimeoutError) for r in results), results
        await asyncio.sleep(1.5)  # what is still queued would have run by now
        assert nav.ran <= 4  # the first batch was already in the model
        ran = nav.ran
        status, body, _ = await navigate(session, url)
        assert status == 200 and body["batch_size"] == 1
        assert nav.ran == ran + 1


async def test_a_request_past_the_companions_deadline_is_dropped_unrun():
    nav = CountingNavigator(delay_s=0.4)
    async with running_edge(nav.nav, max_batch=1) as url, aiohttp.ClientSession() as session:
        busy = asyncio.create_task(navigate(session, url))  # holds the model 0.4 s
        await asyncio.sleep(0.1)
        status, body, _ = await navigate(session, url, {"Codrone-Deadline-Ms": "100"})
        assert (status, body["error"]) == (503, "deadline_passed")
        assert (await busy)[0] == 200
        await asyncio.sleep(0.5)
        assert nav.ran == 1  # the late one never reached the model
        status, body, _ = await navigate(session, url, {"Codrone-Deadline-Ms": "nan"})
        assert (status, body["error"]) == (400, "bad_header")
        assert (await navigate(session, url, {"Codrone-Deadline-Ms": "2000"}))[0] == 200


async def test_a_full_queue_answers_503_with_retry_after_at_once():
    nav = CountingNavigator(delay_s=0.5)
    async with (
        running_edge(nav.nav, max_batch=1, max_queue=2) as url,
        aiohttp.ClientSession() as session,
    ):
        first = [asyncio.create_task(navigate(session, url)) for _ in range(2)]
        await asyncio.sleep(0.1)
        status, body, headers = await navigate(session, url)
        assert (status, body["error"], headers.get("Retry-After")) == (503, "overloaded", "1")
        assert not any(f.done() for f in first)  # at once, not after the queue's wait
        assert [(await f)[0] for f in first] == [200, 200]


# Bad clients: a non-UTF-8 token, a dropped upload


async def test_a_non_utf8_bearer_token_is_401_without_a_traceback(caplog):
    async with running_edge(navigator()) as url:
        head = (f"POST /v1/navigate?{QUERY} HTTP/1.1\r\nHost: edge\r\nConnection: close\r\n"
                "Content-Type: image/jpeg\r\nContent-Length: 0\r\n").encode()  # fmt: skip
        got = await raw_exchange(url, head + b"Authorization: Bearer \xff\xfe\xc3(\r\n\r\n")
        assert got.startswith(b"HTTP/1.1 401"), got[:200]
        assert 'outcome="internal_error"' not in await metrics_text(url)
    assert not [r for r in caplog.records if r.exc_info], caplog.text


async def test_a_dropped_upload_is_client_disconnected_in_one_line(caplog):
    caplog.set_level(logging.INFO)
    async with running_edge(navigator()) as url:
        head = (f"POST /v1/navigate?{QUERY} HTTP/1.1\r\nHost: edge\r\n"
                f"Authorization: Bearer {TOKEN}\r\nContent-Type: image/jpeg\r\n"
                "Content-Length: 50000\r\n\r\n").encode()  # fmt: skip
        caplog.clear()
        await raw_exchange(url, head + FRAME[:500], close_after_send=True)
        for _ in range(100):
            text = await metrics_text(url)
            if "client_disconnected" in text:
                break
            await asyncio.sleep(0.03)
        assert '{outcome="client_disconnected",route="/v1/navigate"} 1.0' in text, text
        assert 'outcome="internal_error"' not in text
        # Its lines: every record but the access log's of the /metrics polls above.
        records = [r for r in caplog.records
                   if r.name != "aiohttp.access" or "/v1/navigate" in r.getMessage()]  # fmt: skip
    assert not [r for r in records if r.exc_info], caplog.text
    assert len(records) <= 1, caplog.text

"""The edge's listening socket: aiohttp's ``web.Server`` behind a connection cap.

aiohttp accepts every connection (capping them is left to the application), so a crowd
of clients that connect and never finish a request would take every file descriptor,
and a drone could then not connect at all. Here:

- at most ``limit`` connections are open at once, ``limit`` below the process's fd limit
  (:func:`connection_limit` keeps room for the models, logs and threads);
- a connection that has passed the bearer check (``edge.service.TRUSTED``, its transport
  marked by the service)
  is never pushed out by a newcomer; at the cap, a new connection closes the oldest
  connection that has not, so a drone can always get in while strangers hold slots;
- when every slot is trusted, the newcomer gets ``503`` with ``Retry-After`` and is closed.

The header and body timeouts that cut slow clients are aiohttp's own
(``keepalive_timeout`` bounds a connection that has not sent a whole request head) and
the service's body-read bound; see :func:`edge.server.runner_options`.
"""

from __future__ import annotations

import asyncio
import logging
import resource
import weakref
from typing import Any

from aiohttp import web

log = logging.getLogger(__name__)

# File descriptors kept for everything but client sockets (model files, ONNX / CUDA
# handles, the journal, the thread pool, the listening socket): an eighth of the limit,
# at least this many. The edge with its models open holds about 20 (docs/edge.md).
FD_RESERVE_MIN = 32
_BUSY_BODY = b'{"error":"overloaded","detail":"connection limit reached; retry"}'
_BUSY_REPLY = (
    b"HTTP/1.1 503 Service Unavailable\r\nRetry-After: 1\r\nContent-Type: application/json"
    b"\r\nContent-Length: %d\r\nConnection: close\r\n\r\n%s" % (len(_BUSY_BODY), _BUSY_BODY)
)


def connection_limit(max_connections: int, nofile: int | None = None) -> int:
    """``max_connections``, lowered to leave an eighth of ``nofile`` (at least
    :data:`FD_RESERVE_MIN`) free; ``nofile`` defaults to this process's soft
    ``RLIMIT_NOFILE``. Raises ValueError when that leaves no room for clients."""
    if nofile is None:
        nofile = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
    if nofile == resource.RLIM_INFINITY:
        return max_connections
    room = nofile - max(FD_RESERVE_MIN, nofile // 8)
    if room < 8:
        raise ValueError(f"the fd limit {nofile} leaves no room for clients; raise LimitNOFILE")
    return min(max_connections, room)


class _Connection(asyncio.Protocol):
    """One client connection: forwards to aiohttp's handler and keeps the cap's count."""

    def __init__(self, cap: ConnectionCap, handler: Any) -> None:
        self.cap, self.handler = cap, handler
        self.transport: asyncio.BaseTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport
        self.handler.connection_made(transport)

    def connection_lost(self, exc: Exception | None) -> None:
        self.cap.open.pop(self, None)
        self.handler.connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self.handler.data_received(data)

    def eof_received(self) -> bool | None:
        return self.handler.eof_received()

    def pause_writing(self) -> None:
        self.handler.pause_writing()

    def resume_writing(self) -> None:
        self.handler.resume_writing()


class _Busy(asyncio.Protocol):
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        transport.write(_BUSY_REPLY)
        transport.close()


class ConnectionCap:
    """The protocol factory for ``loop.create_server``: aiohttp's server, capped."""

    def __init__(
        self, server: web.Server, limit: int, trusted: weakref.WeakSet[asyncio.BaseTransport]
    ) -> None:
        self.server, self.limit, self.trusted = server, limit, trusted
        # Counted from the factory call, not from connection_made: a burst of accepts
        # creates every protocol before any of them is connected. Insertion order is age.
        self.open: dict[_Connection, None] = {}
        self.evicted = 0
        self.refused = 0

    def __call__(self) -> asyncio.BaseProtocol:
        if len(self.open) >= self.limit and not self._evict_one():
            self.refused += 1
            return _Busy()
        conn = _Connection(self, self.server())
        self.open[conn] = None
        return conn

    def _evict_one(self) -> bool:
        for conn in self.open:  # oldest first; one not yet connected has nothing to close
            if conn.transport is not None and conn.transport not in self.trusted:
                del self.open[conn]
                conn.handler.force_close()  # aiohttp's own close: handler cancelled too
                self.evicted += 1
                return True
        return False


async def start_listener(
    runner: web.AppRunner, host: str, port: int, limit: int,
    trusted: weakref.WeakSet[asyncio.BaseTransport],
) -> tuple[asyncio.Server, ConnectionCap]:  # fmt: skip
    """Listen on ``host:port`` for ``runner`` (set up) with at most ``limit`` connections.
    Close the server (``close()``, ``wait_closed()``) before ``runner.cleanup()``."""
    assert runner.server is not None, "runner.setup() first"
    cap = ConnectionCap(runner.server, limit, trusted)
    loop = asyncio.get_running_loop()
    server = await loop.create_server(cap, host, port, reuse_address=True, backlog=128)
    return server, cap

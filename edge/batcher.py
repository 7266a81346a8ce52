"""Micro-batching: concurrent requests from several drones run through the models as one.

``submit(item)`` queues an item and waits for its result. One collector task takes the
first queued item, then keeps gathering for up to ``wait_s`` or until ``max_batch`` items,
and runs ``run_batch(items)`` in a single worker thread (the event loop never blocks on a
model, and the models see one batch at a time). ``max_batch = 1`` or ``wait_s = 0`` with
one request at a time is the unbatched baseline.

The collector must not die: an error anywhere in one batch (the model, a result list of
the wrong length, the metrics callback) fails that batch's futures and the collector goes
on. Should it end anyway, a done-callback logs it and marks the batcher dead: ``submit``
then fails at once (``BatcherDead``) instead of waiting for a timeout, and ``healthy``
is false, which the service's ``/readyz`` reports as 503.

Nothing runs for a caller that has gone: an item whose waiter was cancelled (the client
disconnected, the handler was cancelled) or whose ``deadline`` has passed is dropped
when its batch is formed. At most ``max_queue`` items are admitted and unanswered at
once; ``submit`` raises ``QueueFull`` at once past that (the service answers 503).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import time
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

from runtime_kit.tasks import cancel_and_wait

log = logging.getLogger(__name__)

In = TypeVar("In")
Out = TypeVar("Out")


class BatcherClosed(RuntimeError):
    """The batcher was stopped before this item ran."""


class BatcherDead(BatcherClosed):
    """The collector task ended on its own (a bug): nothing queued will ever run."""


class QueueFull(RuntimeError):
    """``max_queue`` items are already waiting or running: come back later."""


class DeadlinePassed(TimeoutError):
    """The item's deadline passed before its batch ran; the model never saw it."""


_Entry = tuple[In, asyncio.Future[Out], float | None]  # item, its waiter, its deadline


class MicroBatcher(Generic[In, Out]):
    def __init__(
        self,
        run_batch: Callable[[list[In]], Sequence[Out]],
        max_batch: int = 16,
        wait_s: float = 0.005,
        on_batch: Callable[[int, float], None] | None = None,
        max_queue: int = 64,
    ) -> None:
        """``on_batch(size, seconds)`` is called after each batch (metrics)."""
        if max_batch < 1 or wait_s < 0 or max_queue < 1:
            raise ValueError("max_batch and max_queue must be >= 1 and wait_s >= 0")
        self.run_batch, self.max_batch, self.wait_s = run_batch, max_batch, wait_s
        self.on_batch, self.max_queue = on_batch, max_queue
        # Admitted and not yet answered (queued or running), counted by the futures
        # themselves: a cancelled waiter frees its place at once, not when collected.
        self.pending = 0
        self.dropped = 0  # items never run: caller gone or deadline passed
        self._queue: asyncio.Queue[_Entry[In, Out]] = asyncio.Queue()
        self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="batch")
        self._task: asyncio.Task[None] | None = None
        self._closing = False
        self.death: BaseException | str | None = None  # why the collector ended, if it did

    @property
    def healthy(self) -> bool:
        """Running and its collector alive."""
        return self._task is not None and not self._task.done() and self.death is None

    async def start(self) -> None:
        if self._task is None:
            self._closing = False
            self._task = asyncio.create_task(self._collect(), name="micro-batcher")
            self._task.add_done_callback(self._on_collector_done)

    def _on_collector_done(self, task: asyncio.Task[None]) -> None:
        exc = None if task.cancelled() else task.exception()  # retrieved: no stray warning
        if self._closing:
            return
        self.death = exc if exc is not None else "collector task ended"
        log.critical("micro-batcher collector died: %r; the edge is not ready", self.death,
                     exc_info=exc)  # fmt: skip
        self._fail_queued(BatcherDead(f"micro-batcher died: {self.death!r}"))

    @property
    def full(self) -> bool:
        return self.pending >= self.max_queue

    def _fail_queued(self, exc: BatcherClosed) -> None:
        while not self._queue.empty():
            _, fut, _ = self._queue.get_nowait()
            if not fut.done():
                fut.set_exception(exc)

    async def close(self) -> None:
        self._closing = True
        if self._task is not None:
            await cancel_and_wait([self._task])
            self._task = None
        self._fail_queued(BatcherClosed("edge shutting down"))
        self._executor.shutdown(wait=False, cancel_futures=True)

    async def submit(self, item: In, deadline: float | None = None) -> Out:
        """Queue ``item``; its result, or the batch's exception. Callers bound the wait.

        ``deadline`` (the loop's clock, ``loop.time()``): past it the item is dropped
        unrun (``DeadlinePassed``). Raises ``QueueFull`` at once when ``max_queue`` items
        are pending, ``BatcherClosed`` when not running, ``BatcherDead`` at once when the
        collector has died (rather than leaving the caller to its timeout)."""
        if self._task is None:
            raise BatcherClosed("batcher not running")
        if not self.healthy:
            raise BatcherDead(f"micro-batcher died: {self.death!r}")
        if self.full:
            raise QueueFull(f"{self.pending} requests pending (max_queue {self.max_queue})")
        fut: asyncio.Future[Out] = asyncio.get_running_loop().create_future()
        self.pending += 1
        fut.add_done_callback(self._answered)
        self._queue.put_nowait((item, fut, deadline))  # bounded by ``pending`` above
        return await fut

    def _answered(self, fut: asyncio.Future[Out]) -> None:
        self.pending -= 1

    def _live(self, batch: list[_Entry[In, Out]], now: float) -> list[_Entry[In, Out]]:
        """The entries still worth running: waiter there, deadline not passed."""
        live = []
        for entry in batch:
            _, fut, deadline = entry
            if fut.done():  # caller gave up (cancelled): never reaches the model
                self.dropped += 1
                continue
            if deadline is not None and now >= deadline:
                fut.set_exception(DeadlinePassed("deadline passed in the queue"))
                self.dropped += 1
                continue
            live.append(entry)
        return live

    async def _collect(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            batch = [await self._queue.get()]
            deadline = loop.time() + self.wait_s
            while len(batch) < self.max_batch:
                left = deadline - loop.time()
                if left <= 0:
                    # Take what is already queued without waiting any longer.
                    while len(batch) < self.max_batch and not self._queue.empty():
                        batch.append(self._queue.get_nowait())
                    break
                try:
                    # asyncio.timeout, not wait_for: 3.11's wait_for can swallow a cancel
                    # that lands as the get completes, and then close() would hang.
                    async with asyncio.timeout(left):
                        batch.append(await self._queue.get())
                except TimeoutError:
                    break
            live = self._live(batch, loop.time())
            if not live:
                continue
            try:
                await self._run_one(loop, live)
            except Exception as exc:  # any failure fails this batch, never the collector
                log.exception("batch of %d failed", len(live))
                self._fail(live, exc)
            except asyncio.CancelledError:  # close(): nobody will answer these
                self._fail(live, BatcherClosed("edge shutting down"))
                raise
            except BaseException as exc:  # not an Exception: the collector ends (bug)
                self._fail(live, BatcherDead(f"micro-batcher died: {exc!r}"))
                raise

    @staticmethod
    def _fail(live: list[_Entry[In, Out]], exc: BaseException) -> None:
        for _, fut, _ in live:
            if not fut.done():
                fut.set_exception(exc)

    async def _run_one(self, loop: asyncio.AbstractEventLoop, live: list[_Entry[In, Out]]) -> None:
        t0 = time.perf_counter()
        outs = await loop.run_in_executor(self._executor, self.run_batch, [e[0] for e in live])
        if len(outs) != len(live):
            raise RuntimeError(f"run_batch returned {len(outs)} results for {len(live)} items")
        for (_, fut, _), out in zip(live, outs, strict=True):
            if not fut.done():
                fut.set_result(out)
        if self.on_batch is not None:
            try:
                self.on_batch(len(live), time.perf_counter() - t0)
            except Exception:  # metrics must not fail answers already given
                log.exception("on_batch callback failed")

"""When to ask the cloud VLM, on the drone: the invocation strategy on every flown decision,
and one session at a time under flight authority.

Each flown decision becomes a :class:`navcore.invocation.Observation` (the position from
telemetry). On a trigger, the session starts only if flight authority allows it
(``begin_vlm_session``: the companion is flying): the decision loop pauses (decisions are
computed, not flown), the executor holds the current position through the setpoint
stream, and the session (given by the command line, which owns the cloud module: the
companion never imports it) runs. However it ends — no call, a budget, endpoint trouble,
or authority lost to the pilot or a failsafe (the driver's ``on_authority_lost`` cancels
the session at once, also while it waits for the cloud) — the target is released, the
decision loop flies again from rest, and the strategy's cooldown starts.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from typing import Any, Protocol

from companion.vlm_executor import CompanionVlmExecutor, PoseSource
from navcore.decision import NavDecision
from navcore.invocation import InvocationStrategy, Observation, risk_ahead

log = logging.getLogger(__name__)


class SessionRunner(Protocol):
    async def run(self, trigger: str) -> Any: ...


class SessionAuthority(Protocol):
    vlm_session: bool

    def begin_vlm_session(self, now_s: float) -> bool: ...
    def end_vlm_session(self) -> None: ...


class PausableLoop(Protocol):
    paused: bool

    def resume_after_session(self) -> None: ...


class VlmSupervisor:
    def __init__(
        self,
        strategy: InvocationStrategy,
        runner: SessionRunner,
        executor: CompanionVlmExecutor,
        loop: PausableLoop,
        authority: SessionAuthority,
        poses: PoseSource,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.strategy, self.runner, self.executor = strategy, runner, executor
        self.loop, self.authority, self.poses, self.clock = loop, authority, poses, clock
        self.task: asyncio.Task[None] | None = None
        self.sessions = 0
        self.last_report: Any = None
        self._ending = False  # authority_lost cancelled the session

    def on_flown(self, decision: NavDecision) -> None:
        """The decision loop's hook: observe, and start a session on a trigger."""
        if self.task is not None:
            return
        pose = self.poses.pose()
        occ = decision.occupancy
        try:
            risk = risk_ahead(occ) if occ is not None and len(occ) else None
        except ValueError:
            risk = None
        trigger = self.strategy.observe(
            Observation(self.clock(), decision.s, decision.p, occ is not None, risk,
                        pose.north_m if pose else None, pose.east_m if pose else None)
        )  # fmt: skip
        if trigger is None or pose is None:
            return
        if not self.authority.begin_vlm_session(self.clock()):
            return
        log.info("VLM session on trigger %s", trigger)
        self.loop.paused = True
        self.task = asyncio.create_task(self._session(trigger), name="vlm-session")

    def authority_lost(self, why: str) -> None:
        """The driver's hook: the companion stopped flying. The session ends now, whatever
        it waits for (the cloud's answer too); its target is already dropped."""
        if self.task is not None and not self.task.done():
            log.warning("VLM session ended: %s", why)
            self._ending = True
            self.task.cancel()

    async def _session(self, trigger: str) -> None:
        try:
            self.last_report = await self.runner.run(trigger)
        except asyncio.CancelledError:
            if not self._ending:  # the app is closing: let the cancel through
                raise
        except Exception:  # the session must never take the companion down
            log.exception("VLM session failed")
        finally:
            self._ending = False
            self.executor.finish()
            self.authority.end_vlm_session()
            self.loop.resume_after_session()
            self.strategy.session_ended(self.clock())
            self.sessions += 1
            self.task = None

    async def close(self) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self.task

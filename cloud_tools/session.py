"""A VLM session (paper IV-C2): hold, look, ask, fly the call, look again, ask again with
the history, until the model calls no tool or a budget runs out; then navigation resumes.

Runtime-agnostic: the session talks to the drone only through an :class:`Executor` (the
companion's flies MAVSDK setpoints; the simulated-time evaluator's steps the simulator)
and to the model through an :class:`Endpoint` (:class:`cloud_tools.client.VlmClient`, or
the stand-in pilot with a modelled latency in simulated time). Its clock is the
executor's.

Every call goes through the :class:`~cloud_tools.governor.Governor`; a rejected call's
reason is the tool's result the model sees next. Every proposed, applied and rejected call
is written to the call log as one JSON object.

A reply is read at most ``max_calls_per_reply`` calls deep, and not past the session's
call budget: the rest are counted (``skipped``), not reviewed, so no reply of any size
holds up the event loop (the setpoint stream runs on it); the loop yields after every
call. A pose that is not finite (no position estimate) ends the session as ``bad_pose``
before any move: the governor cannot keep a geofence around NaN.

When the endpoint is down, too slow, or answers garbage (no parseable reply, or only
rejected calls round after round), the session does what the paper's ablation does: it
hovers until ``fallback_hover_s`` have passed since the session began — waiting for the
endpoint counts — and ends; never longer than the governor's session budget.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

from cloud_tools.client import Usage, VlmError, VlmReply
from cloud_tools.governor import Command, Governor, GovernorLimits, Verdict
from cloud_tools.prompt import PromptBudget, Step, build_messages
from cloud_tools.tools import GET_POSITION, HOVER, ToolCall
from navcore.pose import Pose

log = logging.getLogger(__name__)


class SessionAborted(Exception):
    """An executor raises it when the session cannot go on for a reason that is no
    error of its own (the simulated flight ended); the outcome is ``aborted``. Executors
    that cannot import this module raise any exception with ``session_abort = True``
    (the companion's ``AuthorityLost``)."""


class Executor(Protocol):
    """What a session needs of the drone. ``now()`` is the runtime's clock (s)."""

    def now(self) -> float: ...
    async def hold(self) -> None: ...  # stop and hold the current position
    async def execute(self, command: Command) -> str: ...  # fly it; a short result text
    async def capture(self) -> bytes: ...  # the newest front-camera image, JPEG
    async def position(self) -> Pose: ...


class Endpoint(Protocol):
    async def ask(self, build: Callable[[bool], list[dict[str, Any]]]) -> VlmReply: ...


CallSink = Callable[[dict[str, Any]], None]


def log_sink(record: dict[str, Any]) -> None:
    """The default call log: one JSON line per record on this module's logger."""
    log.info("vlm %s", json.dumps(record))


class JsonlCallLog:
    """A call log written to a JSON-lines file (line-buffered: nothing waits in memory)."""

    def __init__(self, path: str | Path) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(path, "a", buffering=1)  # noqa: SIM115 - closed in close()

    def __call__(self, record: dict[str, Any]) -> None:
        self._fh.write(json.dumps(record) + "\n")

    def close(self) -> None:
        self._fh.close()


@dataclass(frozen=True)
class SessionParams:
    """Governor limits, model rounds per session, the ablation's hover time (s), how many
    failed asks in a row and how many all-rejected rounds in a row end a session."""

    limits: GovernorLimits = field(default_factory=GovernorLimits)
    max_rounds: int = 16
    fallback_hover_s: float = 5.0
    max_failures: int = 2
    max_rejected_rounds: int = 3
    max_calls_per_reply: int = 8  # calls read from one reply; the rest are skipped
    prompt: PromptBudget = field(default_factory=PromptBudget)

    def __post_init__(self) -> None:
        counts = ("max_rounds", "max_failures", "max_rejected_rounds", "max_calls_per_reply")
        for name in counts:
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1")
        if not (math.isfinite(self.fallback_hover_s) and self.fallback_hover_s >= 0.0):
            raise ValueError("fallback_hover_s must be a finite number >= 0")


@dataclass
class SessionReport:
    """How a session went. ``outcome``: done (the model called no tool), budget_calls,
    budget_seconds, budget_rounds, fallback_<reason> (endpoint trouble: hovered and
    resumed), fallback_rejected (only rejected calls), executor_error (the drone side
    failed: no telemetry or camera), aborted (the executor ended it: the flight is over),
    bad_pose (the pose is not finite: nothing was flown from it). ``skipped``: calls not
    read (past the per-reply bound or the call budget)."""

    session: int
    trigger: str
    outcome: str = ""
    rounds: int = 0
    proposed: int = 0
    applied: int = 0
    rejected: int = 0
    skipped: int = 0
    started_s: float = 0.0
    duration_s: float = 0.0
    fallback_hover_s: float = 0.0
    usage: Usage = field(default_factory=Usage)
    steps: list[dict[str, Any]] = field(default_factory=list)  # calls and results, in order

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class VlmSession:
    """Runs sessions, one at a time, for one drone. ``endpoint`` None is the paper's
    ablation (no VLM): every session is the fallback hover."""

    def __init__(
        self,
        executor: Executor,
        endpoint: Endpoint | None,
        params: SessionParams | None = None,
        sink: CallSink = log_sink,
        text_mode: Callable[[], bool] | None = None,
    ) -> None:
        self.executor, self.endpoint = executor, endpoint
        self.params = params or SessionParams()
        self.sink = sink
        self._text_mode = text_mode or (lambda: bool(getattr(endpoint, "text_mode", False)))
        self.count = 0

    def _emit(self, report: SessionReport, event: str, **fields: Any) -> None:
        record = {"t_s": round(self.executor.now(), 3), "session": report.session,
                  "event": event, **fields}  # fmt: skip
        try:
            self.sink(record)
        except Exception:  # the log must never stop a session in the air
            log.exception("call log write failed")

    async def run(self, trigger: str) -> SessionReport:
        self.count += 1
        ex, p = self.executor, self.params
        t0 = ex.now()
        report = SessionReport(self.count, trigger, started_s=t0)
        try:
            await ex.hold()
            start = await ex.position()
        except Exception as exc:  # no telemetry: nothing to govern, navigation goes on
            log.error("VLM session %d cannot start: %s", report.session, exc)
            report.outcome = "executor_error"
            self._emit(report, "session_end", outcome=report.outcome, detail=str(exc)[:300])
            return report
        governor = Governor(p.limits, start, t0)
        self._emit(report, "session_start", trigger=trigger, pose=asdict(start))
        if not governor.pose_ok(start):
            log.error("VLM session %d: the start pose is not finite: ended", report.session)
            report.outcome = "bad_pose"
            self._emit(report, "session_end", outcome=report.outcome, duration_s=0.0)
            return report
        try:
            report.outcome = await self._loop(report, governor)
        except Exception as exc:
            if isinstance(exc, SessionAborted) or getattr(exc, "session_abort", False):
                report.outcome = "aborted"  # the flight ended, or the pilot took over
                self._emit(report, "aborted", detail=str(exc)[:300])
            else:  # the drone side failed mid-session: end it, navigation goes on
                log.exception("VLM session %d: executor failed", report.session)
                report.outcome = "executor_error"
                self._emit(report, "executor_error", detail=str(exc)[:300])
        finally:
            report.duration_s = ex.now() - t0
            self._emit(report, "session_end", outcome=report.outcome or "cancelled",
                       duration_s=round(report.duration_s, 3), rounds=report.rounds,
                       applied=report.applied, rejected=report.rejected,
                       skipped=report.skipped, prompt_tokens=report.usage.prompt_tokens,
                       completion_tokens=report.usage.completion_tokens)  # fmt: skip
        return report

    async def _loop(self, report: SessionReport, governor: Governor) -> str:
        ex, p = self.executor, self.params
        if self.endpoint is None:
            return await self._fallback(report, governor, "no_vlm")
        history: list[Step] = []
        failures = rejected_rounds = 0
        while True:
            spent = governor.budget_spent(ex.now())
            if spent is not None:
                return f"budget_{spent}"
            if report.rounds >= p.max_rounds:
                return "budget_rounds"
            jpeg = await ex.capture()
            try:
                reply = await self._ask(history, jpeg, governor)
            except VlmError as exc:
                failures += 1
                self._emit(report, "ask_failed", reason=exc.reason, detail=str(exc)[:300])
                if failures >= p.max_failures:
                    return await self._fallback(report, governor, exc.reason)
                continue
            failures = 0
            report.rounds += 1
            u = report.usage
            report.usage = Usage(u.prompt_tokens + reply.usage.prompt_tokens,
                                 u.completion_tokens + reply.usage.completion_tokens)  # fmt: skip
            self._emit(report, "reply", text=reply.text[:500], calls=len(reply.calls),
                       mode=reply.mode, latency_s=round(reply.latency_s, 3),
                       prompt_tokens=reply.usage.prompt_tokens,
                       completion_tokens=reply.usage.completion_tokens)  # fmt: skip
            if not reply.calls:
                report.steps.append({"round": report.rounds, "text": reply.text[:500]})
                return "done"
            step = Step(jpeg, reply.text)
            any_applied = False
            calls = reply.calls[: p.max_calls_per_reply]
            for k, call in enumerate(calls):
                if governor.budget_spent(ex.now()) is not None:
                    calls = calls[:k]
                    break
                pose = await ex.position()
                if not governor.pose_ok(pose):
                    log.error("VLM session %d: the pose is not finite: ended", report.session)
                    self._emit(report, "bad_pose", pose=[str(x) for x in asdict(pose).values()])
                    self._skip(report, len(reply.calls) - k)
                    return "bad_pose"
                verdict, result = await self._one(report, governor, call, pose)
                any_applied |= verdict.applied
                step.calls.append((call, result))
                await asyncio.sleep(0)  # the setpoint stream's turn, whatever the reply
            self._skip(report, len(reply.calls) - len(calls))
            history.append(step)
            rejected_rounds = 0 if any_applied else rejected_rounds + 1
            if rejected_rounds >= p.max_rejected_rounds:
                return await self._fallback(report, governor, "rejected")

    def _skip(self, report: SessionReport, count: int) -> None:
        if count > 0:
            report.skipped += count
            self._emit(report, "skipped", calls=count)

    async def _ask(self, history: list[Step], jpeg: bytes, governor: Governor) -> VlmReply:
        assert self.endpoint is not None
        left = governor.time_left_s(self.executor.now())
        budget = self.params.prompt

        def build(text_mode: bool) -> list[dict[str, Any]]:
            return build_messages(history, jpeg, text_mode, budget)

        try:
            async with asyncio.timeout(max(left, 0.0)):
                return await self.endpoint.ask(build)
        except TimeoutError:
            raise VlmError("timeout", "the session's time budget ran out waiting") from None

    async def _one(
        self, report: SessionReport, governor: Governor, call: ToolCall, pose: Pose
    ) -> tuple[Verdict, str]:
        ex = self.executor
        verdict = governor.review(call, pose, ex.now())
        record = verdict.record()
        report.proposed += 1
        self._emit(report, "proposed", name=record["name"], arguments=record["arguments"],
                   call_id=record["call_id"])  # fmt: skip
        if verdict.command is None:
            report.rejected += 1
            self._emit(report, "rejected", **record)
            result = json.dumps({"status": "rejected", "reason": verdict.reason})
        else:
            report.applied += 1
            self._emit(report, "applied", **record)
            if verdict.command.name == GET_POSITION:
                now = await ex.position()
                outcome = json.dumps({"north_m": round(now.north_m, 2),
                                      "east_m": round(now.east_m, 2),
                                      "altitude_m": round(now.altitude_m, 2),
                                      "yaw_deg": round(now.yaw_deg, 1)})  # fmt: skip
            else:
                outcome = await ex.execute(verdict.command)
            result = outcome if not verdict.reason else json.dumps(
                {"note": verdict.reason, "result": outcome})  # fmt: skip
            self._emit(report, "result", call_id=record["call_id"], result=result[:300])
        report.steps.append({"round": report.rounds, "call": record["name"],
                             "arguments": record["arguments"], "result": result})  # fmt: skip
        return verdict, result

    async def _fallback(self, report: SessionReport, governor: Governor, why: str) -> str:
        """The ablation: hover until ``fallback_hover_s`` after the start, within budget."""
        ex, p = self.executor, self.params
        elapsed = ex.now() - report.started_s
        hover = max(0.0, min(p.fallback_hover_s - elapsed, governor.time_left_s(ex.now())))
        self._emit(report, "fallback", reason=why, hover_s=round(hover, 3))
        if hover > 0.0:
            await ex.execute(Command(HOVER, hover, None, "fallback", governor.deadline_s))
        report.fallback_hover_s = hover
        return f"fallback_{why}"

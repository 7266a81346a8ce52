"""The VLM stand-in: an endpoint that speaks the OpenAI chat-completions protocol, for SITL
and CI. It is not a vision-language model and says so in every answer's ``model`` field.

Its pilot is given by the caller: the perception pilot
(:mod:`cloud_tools.standin_perception`) reads only the request — the images and the tool
results — and decides with classical vision; the lab's map pilot knows the world's road
and obstacles (privileged: the upper bound). Neither knows the drone's state: they read
the conversation like a model would. Around the pilot:

- a modelled latency per call (:class:`StandinLatency`, default 2.5 s);
- an error mode (:class:`StandinErrors`) that, at a set rate and seeded, sends wrong
  directions, malformed arguments or made-up tool names instead of the pilot's call;
- two wire modes: ``tools`` (native ``tool_calls``) and ``text`` (rejects requests with
  ``tools`` like an endpoint without function calling, and answers JSON in text).

:class:`StandinEndpoint` is the same without HTTP, for the simulated-time evaluator: it
waits the modelled latency through a callable the runtime gives (which steps the
simulator while the drone hovers).
"""

from __future__ import annotations

import asyncio
import json
import random
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any, Protocol

from aiohttp import web

from cloud_tools.client import Usage, VlmReply, parse_text_reply
from cloud_tools.tools import MOVES, ToolCall

STANDIN_MODEL = "codrone-vlm-standin"
DONE_TEXT = "The drone is over the road, facing along it, nothing in its way close ahead."
_OPPOSITE = {
    "move_left": "move_right", "move_right": "move_left", "move_forward": "move_backward",
    "move_backward": "move_forward", "move_up": "move_down", "move_down": "move_up",
    "turn_left": "turn_right", "turn_right": "turn_left",
}  # fmt: skip
_MADE_UP = ("fly_to_road", "teleport", "move_diagonal", "land_now", "set_speed")


@dataclass(frozen=True)
class PastCall:
    """A call earlier in the conversation: its name, arguments and the result text."""

    name: str
    arguments: Any
    result: str


@dataclass(frozen=True)
class PilotMove:
    """What the pilot wants next: a tool and its arguments, or ``name`` None for none."""

    name: str | None
    arguments: dict[str, Any]
    text: str = ""


class StandinPilot(Protocol):
    """A pilot reads the calls so far and their results. One that also has
    ``decide_request(messages)`` is given the whole request instead (images included)."""

    def decide(self, history: list[PastCall]) -> PilotMove: ...


@dataclass(frozen=True)
class StandinLatency:
    """Seconds per call: ``mean_s`` ± uniform ``jitter_s`` (never below 0)."""

    mean_s: float = 2.5
    jitter_s: float = 0.5

    def sample(self, rng: random.Random) -> float:
        return max(0.0, self.mean_s + rng.uniform(-self.jitter_s, self.jitter_s))


@dataclass(frozen=True)
class StandinErrors:
    """Share of replies replaced by a wrong direction, malformed arguments or a made-up
    tool (equally likely), ∈ [0, 1]."""

    rate: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"error rate must be in [0, 1], got {self.rate}")

    def corrupt(self, move: PilotMove, rng: random.Random) -> tuple[PilotMove, str | None]:
        """The move to send and the kind of error injected (None: the pilot's own)."""
        if self.rate <= 0.0 or rng.random() >= self.rate:
            return move, None
        kind = rng.choice(("wrong_direction", "malformed", "made_up"))
        if kind == "wrong_direction":
            name = rng.choice(tuple(_OPPOSITE))
            arg = "metres" if name in MOVES else "degrees"
            return PilotMove(name, {arg: rng.choice((2.0, 3.0, 8.0, 90.0))}), kind
        if kind == "malformed":
            name = rng.choice(tuple(_OPPOSITE))
            bad = rng.choice(({"metres": "two"}, {"metres": float("nan")}, {"speed": 3},
                              {"degrees": -45}, {"metres": True}, "{metres: 2"))  # fmt: skip
            return PilotMove(name, bad if isinstance(bad, dict) else {"_raw": bad}), kind
        return PilotMove(rng.choice(_MADE_UP), {"metres": 3.0}), kind


def _is_text_result(role: Any, content: Any) -> bool:
    return role == "user" and isinstance(content, str) and content.startswith("Result of ")


def read_history(messages: list[dict[str, Any]]) -> list[PastCall]:
    """The calls and their results in a chat history, in either wire mode (tool messages
    after ``tool_calls``, or text calls answered by "Result of NAME: ..." user turns)."""
    out: list[PastCall] = []
    pending: dict[str, tuple[str, Any]] = {}
    text_calls: list[tuple[str, Any]] = []
    for m in messages:
        role, content = m.get("role"), m.get("content")
        if role == "assistant":
            for tc in m.get("tool_calls") or ():
                fn = tc.get("function", {})
                pending[tc.get("id", "")] = (fn.get("name", ""), fn.get("arguments"))
            if isinstance(content, str) and not m.get("tool_calls"):
                try:
                    calls = parse_text_reply(content) if content.strip() else []
                except ValueError:
                    calls = []
                text_calls = [(c.name, c.arguments) for c in calls]
        elif role == "tool":
            name, args = pending.pop(m.get("tool_call_id", ""), ("", None))
            out.append(PastCall(name, args, str(content)))
        elif _is_text_result(role, content) and text_calls:
            name, args = text_calls.pop(0)
            out.append(PastCall(name, args, str(content).split(": ", 1)[-1]))
    return out


class StandinBrain:
    """Pilot + error mode + token counts: one answer to one request (no waiting)."""

    def __init__(self, pilot: StandinPilot, errors: StandinErrors, seed: int = 0) -> None:
        self.pilot, self.errors = pilot, errors
        self.rng = random.Random(seed)
        self.injected: dict[str, int] = {}

    def answer(self, messages: list[dict[str, Any]]) -> tuple[PilotMove, Usage]:
        whole = getattr(self.pilot, "decide_request", None)
        move = whole(messages) if callable(whole) else self.pilot.decide(read_history(messages))
        if move.name is not None:
            move, kind = self.errors.corrupt(move, self.rng)
            if kind:
                self.injected[kind] = self.injected.get(kind, 0) + 1
        return move, Usage(_prompt_tokens(messages), _completion_tokens(move))


def _prompt_tokens(messages: list[dict[str, Any]]) -> int:
    """Estimated like a Qwen-VL tokenizer would count it: 4 characters a token, 80 tokens
    an image (the stand-in has no tokenizer; a real endpoint reports its own)."""
    chars, images = 0, 0
    for m in messages:
        c = m.get("content")
        if isinstance(c, str):
            chars += len(c)
        elif isinstance(c, list):
            for part in c:
                if isinstance(part, dict) and part.get("type") == "image_url":
                    images += 1
                elif isinstance(part, dict):
                    chars += len(str(part.get("text", "")))
        for tc in m.get("tool_calls") or ():
            chars += len(json.dumps(tc))
    return chars // 4 + 80 * images


def _completion_tokens(move: PilotMove) -> int:
    return max(1, (len(move.text) + len(json.dumps(move.arguments)) + 24) // 4)


def _arguments_text(move: PilotMove) -> str:
    raw = move.arguments.get("_raw")
    if isinstance(raw, str):
        return raw  # deliberately not JSON
    return json.dumps(move.arguments, allow_nan=True)


class StandinEndpoint:
    """The stand-in without HTTP (an :class:`~cloud_tools.session.Endpoint`): answers
    after ``wait(latency)``, which the runtime implements (the simulator hovers)."""

    def __init__(
        self,
        brain: StandinBrain,
        latency: StandinLatency,
        wait: Callable[[float], Awaitable[None]],
        text_mode: bool = False,
    ) -> None:
        self.brain, self.latency, self.wait, self.text_mode = brain, latency, wait, text_mode

    async def ask(self, build: Callable[[bool], list[dict[str, Any]]]) -> VlmReply:
        messages = build(self.text_mode)
        delay = self.latency.sample(self.brain.rng)
        move, usage = self.brain.answer(messages)
        await self.wait(delay)
        if move.name is None:
            return VlmReply([], move.text or DONE_TEXT, "text" if self.text_mode else "tools",
                            usage, delay)  # fmt: skip
        call = ToolCall(move.name, _arguments_text(move), "standin_0")
        return VlmReply([call], move.text, "text" if self.text_mode else "tools", usage, delay)


# -- the HTTP endpoint ------------------------------------------------------------------
BRAIN = web.AppKey("brain", StandinBrain)
CONFIG = web.AppKey("config", dict)


def _error(status: int, message: str) -> web.Response:
    body = {"error": {"message": message, "type": "invalid_request_error", "code": status}}
    return web.json_response(body, status=status)


async def _models(request: web.Request) -> web.Response:
    return web.json_response(
        {
            "object": "list",
            "data": [{"id": STANDIN_MODEL, "object": "model", "owned_by": "codrone-standin"}],
        }
    )


async def _completions(request: web.Request) -> web.Response:
    cfg = request.app[CONFIG]
    try:
        body = await request.json()
    except (json.JSONDecodeError, UnicodeDecodeError):
        return _error(400, "request body is not JSON")
    if not isinstance(body, dict) or not isinstance(body.get("messages"), list):
        return _error(400, "'messages' must be a list")
    if not all(isinstance(m, dict) for m in body["messages"]):
        return _error(400, "each message must be an object")
    text_mode = cfg["mode"] == "text"
    if text_mode and body.get("tools"):
        return _error(400, "this endpoint does not support tools (function calling)")
    brain = request.app[BRAIN]
    delay = cfg["latency"].sample(brain.rng)
    move, usage = brain.answer(body["messages"])
    await asyncio.sleep(delay)
    message: dict[str, Any] = {"role": "assistant", "content": move.text or None}
    finish = "stop"
    if move.name is None:
        payload = {"tool": None, "reason": move.text or DONE_TEXT}
        message["content"] = json.dumps(payload) if text_mode else (move.text or DONE_TEXT)
    elif text_mode:
        raw = move.arguments.get("_raw")
        if isinstance(raw, str):
            message["content"] = f'{{"tool": "{move.name}", "arguments": {raw}}}'
        else:
            message["content"] = json.dumps({"tool": move.name, "arguments": move.arguments})
    else:
        finish = "tool_calls"
        message["tool_calls"] = [{"id": f"call_{brain.rng.getrandbits(32):08x}",
                                  "type": "function",
                                  "function": {"name": move.name,
                                               "arguments": _arguments_text(move)}}]  # fmt: skip
    return web.json_response(
        {
            "id": f"chatcmpl-standin-{brain.rng.getrandbits(32):08x}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": STANDIN_MODEL,
            "choices": [{"index": 0, "message": message, "finish_reason": finish}],
            "usage": {
                "prompt_tokens": usage.prompt_tokens,
                "completion_tokens": usage.completion_tokens,
                "total_tokens": usage.total_tokens,
            },
        }  # fmt: skip
    )


def standin_app(
    pilot: StandinPilot,
    mode: str = "tools",
    latency: StandinLatency | None = None,
    errors: StandinErrors | None = None,
    seed: int = 0,
) -> web.Application:
    """The stand-in as an aiohttp application: ``POST /v1/chat/completions``,
    ``GET /v1/models``, ``GET /health``."""
    if mode not in ("tools", "text"):
        raise ValueError(f"mode must be 'tools' or 'text', got {mode!r}")
    app = web.Application(client_max_size=8 * 1024 * 1024)
    app[BRAIN] = StandinBrain(pilot, errors or StandinErrors(), seed)
    app[CONFIG] = {"mode": mode, "latency": latency or StandinLatency()}
    app.router.add_post("/v1/chat/completions", _completions)
    app.router.add_get("/v1/models", _models)

    async def health(request: web.Request) -> web.Response:
        brain = request.app[BRAIN]
        return web.json_response({"status": "ok", "standin": True, "mode": mode,
                                  "pilot": str(getattr(pilot, "name", type(pilot).__name__)),
                                  "injected_errors": brain.injected})  # fmt: skip

    app.router.add_get("/health", health)
    return app


@asynccontextmanager
async def serve(app: web.Application, host: str, port: int) -> AsyncIterator[int]:
    """Run ``app`` on host:port for the ``async with`` body; yields the bound port."""
    runner = web.AppRunner(app, access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    try:
        bound = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
        yield bound
    finally:
        await runner.cleanup()

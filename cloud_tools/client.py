"""The VLM client: the ``openai`` package's async client against any endpoint that speaks
the chat-completions protocol — DashScope's compatible mode (qwen-vl-max), vLLM, Ollama,
or the stand-in (``codrone vlm-standin``).

Two ways to get a call out of a reply:

- ``tools``: native function calling; the calls are the reply's ``tool_calls``;
- ``text``: no ``tools`` in the request; the prompt asks for one JSON object and
  :func:`parse_text_reply` reads it strictly (the whole reply, or one fenced block).

``mode = "auto"`` starts with tools and falls back to text for the rest of the client's
life when the endpoint rejects ``tools`` (HTTP 400 naming them); a tools-mode answer
whose text is a JSON call is read the text way too. Every attempt has a timeout; timeouts,
connection errors, 429 and 5xx are retried a bounded number of times; each answer's
token usage is logged and returned.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import re
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from cloud_tools.tools import ToolCall, tool_schemas

log = logging.getLogger(__name__)

MODES = ("auto", "tools", "text")
_FENCE = re.compile(r"\A```(?:json)?[ \t]*\n(.*)\n```\Z", re.DOTALL)
_TEXT_KEYS = {"tool", "arguments", "reason"}


class VlmError(RuntimeError):
    """No usable answer. ``reason``: timeout, connection, status, unparseable, bad_reply."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class VlmConfig:
    """Where the model is and how to ask it. Times in s; the API key is read from the
    environment variable named ``api_key_env`` (never from a file)."""

    base_url: str = "http://127.0.0.1:8090/v1"
    model: str = "codrone-vlm-standin"
    api_key_env: str = "CODRONE_VLM_API_KEY"
    mode: str = "auto"
    timeout_s: float = 10.0
    retries: int = 1
    retry_backoff_s: float = 0.5
    max_tokens: int = 300
    temperature: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not self.base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must be an http(s) URL, got {self.base_url!r}")
        if not self.timeout_s > 0.0 or self.retries < 0 or self.retry_backoff_s < 0.0:
            raise ValueError("timeout_s must be > 0, retries and retry_backoff_s >= 0")
        if self.max_tokens < 1:
            raise ValueError("max_tokens must be >= 1")


def load_vlm_config(path: str | Path) -> VlmConfig:
    """The ``[vlm]`` table of a TOML file. Raises ValueError on unknown keys or bad
    values, OSError when unreadable."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    table = data.get("vlm", {})
    if not isinstance(table, dict):
        raise ValueError(f"{path}: [vlm] must be a table")
    known = {f.name: f.type for f in fields(VlmConfig)}
    unknown = set(table) - set(known)
    if unknown:
        raise ValueError(f"{path}: unknown [vlm] keys {sorted(unknown)}")
    return VlmConfig(**table)


@dataclass(frozen=True)
class Usage:
    prompt_tokens: int = 0
    completion_tokens: int = 0

    @property
    def total_tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens


@dataclass(frozen=True)
class VlmReply:
    """The calls the model proposed (unchecked: the governor decides), its text, the mode
    that was used, token usage and the wall time of the successful attempt (s)."""

    calls: list[ToolCall]
    text: str
    mode: str
    usage: Usage = field(default_factory=Usage)
    latency_s: float = 0.0


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def parse_text_reply(text: str) -> list[ToolCall]:
    """The call in a text-mode reply: the whole reply (or one ```json fenced block) must
    be one JSON object ``{"tool": name | null, "arguments": {...}, "reason": "..."}``.
    Returns [] for ``"tool": null``. Raises VlmError("unparseable") on anything else."""
    body = text.strip()
    fenced = _FENCE.match(body)
    if fenced:
        body = fenced.group(1).strip()
    try:
        obj = json.loads(body, parse_constant=_reject_constant)
    except (ValueError, RecursionError) as exc:
        raise VlmError("unparseable", f"reply is not one JSON object: {exc}") from None
    if not isinstance(obj, dict) or "tool" not in obj:
        raise VlmError("unparseable", 'reply must be a JSON object with a "tool" key')
    extra = set(obj) - _TEXT_KEYS
    if extra:
        raise VlmError("unparseable", f"unexpected keys {sorted(extra)}")
    name = obj["tool"]
    if name is None:
        return []
    if not isinstance(name, str):
        raise VlmError("unparseable", '"tool" must be a name or null')
    return [ToolCall(name, obj.get("arguments", {}), call_id="text_0")]


def _looks_like_text_call(text: str) -> bool:
    body = text.strip()
    return body.startswith("{") or body.startswith("```")


class VlmClient:
    """Ask the model for the next call. ``ask(build)``: ``build(text_mode)`` makes the
    messages (they differ by mode); raises VlmError when no usable answer came."""

    def __init__(self, config: VlmConfig, client: Any | None = None) -> None:
        self.config = config
        self.text_mode = config.mode == "text"
        if client is None:
            import openai

            key = os.environ.get(config.api_key_env)
            if not key:
                log.warning("no API key in $%s: sending a placeholder", config.api_key_env)
            client = openai.AsyncOpenAI(
                base_url=config.base_url, api_key=key or "not-set", max_retries=0
            )
        self._client = client
        self.usage_total = Usage()
        self.calls = 0

    async def close(self) -> None:
        close = getattr(self._client, "close", None)
        if close is not None:
            await close()

    async def ask(self, build: Callable[[bool], list[dict[str, Any]]]) -> VlmReply:
        import openai

        cfg = self.config
        attempt = 0
        while True:
            started = time.monotonic()
            try:
                async with asyncio.timeout(cfg.timeout_s):
                    response = await self._create(build(self.text_mode))
            except (TimeoutError, openai.APITimeoutError):
                error = VlmError("timeout", f"no answer within {cfg.timeout_s:g} s")
            except openai.BadRequestError as exc:
                if not self.text_mode and cfg.mode == "auto" and "tool" in str(exc).lower():
                    log.warning("endpoint rejects tools (%s): using the text fallback", exc)
                    self.text_mode = True
                    continue  # a change of mode, not a retry
                raise VlmError("status", f"HTTP 400: {exc}") from None
            except openai.APIStatusError as exc:
                if exc.status_code != 429 and exc.status_code < 500:
                    raise VlmError("status", f"HTTP {exc.status_code}: {exc}") from None
                error = VlmError("status", f"HTTP {exc.status_code}")
            except (openai.APIConnectionError, OSError) as exc:
                error = VlmError("connection", str(exc) or type(exc).__name__)
            else:
                return self._read(response, time.monotonic() - started)
            if attempt >= cfg.retries:
                raise error
            attempt += 1
            log.info("VLM attempt %d failed (%s): retrying", attempt, error)
            await asyncio.sleep(cfg.retry_backoff_s * attempt)

    async def _create(self, messages: list[dict[str, Any]]) -> Any:
        cfg = self.config
        kwargs: dict[str, Any] = {
            "model": cfg.model,
            "messages": messages,
            "max_tokens": cfg.max_tokens,
            "temperature": cfg.temperature,
            "timeout": cfg.timeout_s,
        }
        if not self.text_mode:
            kwargs["tools"] = tool_schemas()
            kwargs["tool_choice"] = "auto"
        return await self._client.chat.completions.create(**kwargs)

    def _read(self, response: Any, latency_s: float) -> VlmReply:
        """The reply, checked: anything malformed is a VlmError("bad_reply"), so the
        session takes its normal fallback."""
        try:
            message, text, usage, calls = _unpack(response)
        except VlmError:
            raise
        except Exception as exc:  # noqa: BLE001 - whatever the endpoint sent: a bad reply
            raise VlmError("bad_reply", f"malformed answer ({type(exc).__name__})") from None
        self.calls += 1
        self.usage_total = Usage(
            self.usage_total.prompt_tokens + usage.prompt_tokens,
            self.usage_total.completion_tokens + usage.completion_tokens,
        )
        log.info(
            "VLM usage %s",
            json.dumps(
                {
                    "prompt_tokens": usage.prompt_tokens,
                    "completion_tokens": usage.completion_tokens,
                    "latency_s": round(latency_s, 3),
                    "model": self.config.model,
                    "mode": "text" if self.text_mode else "tools",
                }
            ),  # fmt: skip
        )
        if self.text_mode:
            return VlmReply(parse_text_reply(text), text, "text", usage, latency_s)
        if not calls and _looks_like_text_call(text):
            # Some endpoints accept tools but answer with the call written out as text.
            return VlmReply(parse_text_reply(text), text, "tools", usage, latency_s)
        return VlmReply(calls, text, "tools", usage, latency_s)


_MAX_TOKENS_COUNTED = 10**9  # a usage figure above this is not a count


def _count(usage: Any, name: str) -> int:
    value = getattr(usage, name, None) if usage is not None else None
    if value is None:
        return 0
    counted = isinstance(value, int) and not isinstance(value, bool)
    if not counted or not 0 <= value <= _MAX_TOKENS_COUNTED:
        raise VlmError("bad_reply", f"usage.{name} is not a token count")
    return value


def _text_field(value: Any, what: str, limit: int) -> str:
    if value is None:
        return ""
    if not isinstance(value, str):
        raise VlmError("bad_reply", f"{what} is not text ({type(value).__name__})")
    return value[:limit]


def _unpack(response: Any) -> tuple[Any, str, Usage, list[ToolCall]]:
    try:
        message = response.choices[0].message
    except (AttributeError, IndexError, TypeError, KeyError):
        raise VlmError("bad_reply", "no choices in the answer") from None
    text = _text_field(message.content, "content", 1_000_000)
    raw_calls = getattr(message, "tool_calls", None) or []
    if not isinstance(raw_calls, list | tuple):
        raise VlmError("bad_reply", "tool_calls is not a list")
    usage_obj = getattr(response, "usage", None)
    usage = Usage(_count(usage_obj, "prompt_tokens"), _count(usage_obj, "completion_tokens"))
    calls = []
    for k, tc in enumerate(raw_calls):
        fn = getattr(tc, "function", None)
        calls.append(
            ToolCall(
                _text_field(getattr(fn, "name", None), "a tool call's name", 200),
                getattr(fn, "arguments", None),  # raw: the governor checks it
                _text_field(getattr(tc, "id", None), "a tool call's id", 200) or f"call_{k}",
            )
        )
    return message, text, usage, calls

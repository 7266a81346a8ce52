"""The VLM client (the real ``openai`` async client over HTTP) against replayed answers in
DashScope's, vLLM's and Ollama's OpenAI-compatible wire formats.

The answers in ``tests/data/vlm_vendor_exchanges.json`` were written from the vendors'
documented formats, not captured from a running endpoint (none was reachable): native
``tool_calls``, JSON in text (bare and fenced), ``finish_reason`` ``tool_calls`` / ``stop``
/ ``length``, usage fields with and without details, and error bodies (401, 429, 400
naming tools, 500)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from aiohttp import web

from cloud_tools.client import VlmClient, VlmConfig, VlmError
from cloud_tools.prompt import build_messages
from cloud_tools.standin import serve
from tests.vlm_fakes import JPEG

EXCHANGES = json.loads((Path(__file__).parent / "data/vlm_vendor_exchanges.json").read_text())
CASES = EXCHANGES["exchanges"]


def _replay_app(responses: list[dict[str, Any]], seen: list[dict[str, Any]]) -> web.Application:
    queue = list(responses)

    async def completions(request: web.Request) -> web.Response:
        seen.append(await request.json())
        if not queue:
            return web.json_response({"error": {"message": "no more answers"}}, status=599)
        answer = queue.pop(0)
        return web.json_response(answer["body"], status=answer["status"])

    app = web.Application()
    app.router.add_post("/v1/chat/completions", completions)
    return app


def test_the_recordings_say_they_were_written_not_captured() -> None:
    assert any("NOT CAPTURED" in line for line in EXCHANGES["_header"])
    assert {c["vendor"] for c in CASES} == {"dashscope", "vllm", "ollama"}


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
async def test_a_recorded_exchange_reads_as_the_vendor_meant(case: dict[str, Any]) -> None:
    seen: list[dict[str, Any]] = []
    expect = case["expect"]
    async with serve(_replay_app(case["responses"], seen), "127.0.0.1", 0) as port:
        config = VlmConfig(base_url=f"http://127.0.0.1:{port}/v1", model="m", mode=case["mode"],
                           timeout_s=5.0, retries=1, retry_backoff_s=0.0)  # fmt: skip
        vlm = VlmClient(config)
        try:
            if "error" in expect:
                with pytest.raises(VlmError) as err:
                    await vlm.ask(lambda text_mode: build_messages([], JPEG, text_mode))
                assert err.value.reason == expect["error"]
            else:
                reply = await vlm.ask(lambda text_mode: build_messages([], JPEG, text_mode))
                assert [[c.name, c.arguments] for c in reply.calls] == expect["calls"]
                assert reply.mode == expect["mode"]
                assert [reply.usage.prompt_tokens, reply.usage.completion_tokens] == expect["usage"]
                assert expect.get("text_contains", "") in reply.text
        finally:
            await vlm.close()
    assert len(seen) == expect["requests"]
    if "tools_sent" in expect:
        assert [bool(body.get("tools")) for body in seen] == expect["tools_sent"]
    assert all(body["messages"][-1]["content"][1]["type"] == "image_url" for body in seen)

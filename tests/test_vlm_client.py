"""The real ``openai`` async client against the VLM stand-in over HTTP, in both modes."""

from __future__ import annotations

import socket

import pytest

from cloud_tools.client import VlmClient, VlmConfig, VlmError, load_vlm_config, parse_text_reply
from cloud_tools.session import SessionParams, VlmSession
from cloud_tools.standin import StandinErrors, StandinLatency, serve, standin_app
from codrone.vlm.standin_pilot import MapPilot
from navcore.pose import Pose
from sitl_bridge.world import straight_world
from tests.vlm_fakes import JPEG, FakeDrone

DRIFTED = Pose(30.0, -4.2, -2.0, -110.0)


def app(mode="tools", latency_s=0.0, rate=0.0):
    return standin_app(MapPilot(straight_world()), mode, StandinLatency(latency_s, 0.0),
                       StandinErrors(rate), seed=3)  # fmt: skip


def client(port, **kw):
    return VlmClient(VlmConfig(base_url=f"http://127.0.0.1:{port}/v1", timeout_s=5.0, **kw))


@pytest.mark.parametrize(("server_mode", "client_mode"), [("tools", "tools"), ("text", "auto"),
                                                          ("text", "text")])  # fmt: skip
async def test_a_session_over_http_brings_the_drone_back(server_mode, client_mode):
    async with serve(app(server_mode), "127.0.0.1", 0) as port:
        vlm = client(port, mode=client_mode)
        drone = FakeDrone(DRIFTED)
        try:
            report = await VlmSession(drone, vlm).run("collision_swing")
        finally:
            await vlm.close()
    assert report.outcome == "done" and report.rejected == 0
    assert vlm.text_mode is (server_mode == "text")
    assert abs(drone.pose.east_m) <= 0.6  # back over the road's centre (straight along x)
    assert report.usage.prompt_tokens > 0 and vlm.usage_total.prompt_tokens > 0
    assert [c.name for c in drone.flown][:2] == ["turn_right", "move_right"]


async def test_tool_calls_arrive_raw_for_the_governor():
    async with serve(app("tools", rate=1.0), "127.0.0.1", 0) as port:
        vlm = client(port, mode="tools")
        names = set()
        try:
            for _ in range(12):
                reply = await vlm.ask(lambda text_mode: [{"role": "user", "content": "go"}])
                names |= {c.name for c in reply.calls}
        finally:
            await vlm.close()
    assert names - {
        "move_left",
        "move_right",
        "move_forward",
        "move_backward",
        "move_up",
        "move_down",
        "turn_left",
        "turn_right",
    }  # made-up names came through


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def test_an_unreachable_endpoint_is_a_connection_error_after_bounded_retries():
    vlm = client(closed_port(), retries=2, retry_backoff_s=0.01)
    with pytest.raises(VlmError) as err:
        await vlm.ask(lambda text_mode: [{"role": "user", "content": "hello"}])
    assert err.value.reason == "connection"
    drone = FakeDrone(DRIFTED)
    report = await VlmSession(drone, vlm, SessionParams(fallback_hover_s=3.0)).run("x")
    await vlm.close()
    assert report.outcome == "fallback_connection"
    assert [c.name for c in drone.flown] == ["hover"] and drone.flown[0].value == 3.0


async def test_a_slow_endpoint_times_out():
    async with serve(app("tools", latency_s=2.0), "127.0.0.1", 0) as port:
        vlm = VlmClient(VlmConfig(base_url=f"http://127.0.0.1:{port}/v1", timeout_s=0.3,
                                  retries=1, retry_backoff_s=0.0))  # fmt: skip
        try:
            with pytest.raises(VlmError) as err:
                await vlm.ask(lambda text_mode: [{"role": "user", "content": "hello"}])
        finally:
            await vlm.close()
    assert err.value.reason == "timeout"


async def test_the_standin_rejects_bad_requests(aiohttp_client):
    http = await aiohttp_client(app("text"))
    assert (await http.post("/v1/chat/completions", data=b"{nope")).status == 400
    r = await http.post("/v1/chat/completions", json={"messages": [], "tools": [{}]})
    assert r.status == 400 and "tools" in (await r.json())["error"]["message"]
    health = await (await http.get("/health")).json()
    assert health["standin"] is True


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('{"tool": "move_right", "arguments": {"metres": 2}}', ("move_right", {"metres": 2})),
        ('```json\n{"tool": "turn_left", "arguments": {"degrees": 10}}\n```',
         ("turn_left", {"degrees": 10})),
        ('{"tool": null, "reason": "on the road"}', None),
    ],
)  # fmt: skip
def test_text_replies_parse_strictly(text, expected):
    calls = parse_text_reply(text)
    assert (calls[0].name, calls[0].arguments) == expected if expected else calls == []


@pytest.mark.parametrize(
    "text",
    ["Sure! move_right(2)", '{"tool": "move_right"} and then more', '[{"tool": "hover"}]',
     '{"name": "hover"}', '{"tool": 3}', '{"tool": "hover", "arguments": NaN}',
     '{"tool": "hover", "extra": 1}', ""],
)  # fmt: skip
def test_anything_else_is_unparseable(text):
    with pytest.raises(VlmError) as err:
        parse_text_reply(text)
    assert err.value.reason == "unparseable"


@pytest.mark.parametrize("name", ["dashscope", "vllm", "ollama", "standin"])
def test_the_shipped_config_examples_load(name):
    cfg = load_vlm_config(f"config/vlm.{name}.example.toml")
    assert cfg.base_url.startswith("http") and cfg.model


def test_configs_with_unknown_keys_are_refused(tmp_path):
    bad = tmp_path / "vlm.toml"
    bad.write_text('[vlm]\nbase_url = "http://x/v1"\napi_key = "secret"\n')
    with pytest.raises(ValueError, match="unknown"):
        load_vlm_config(bad)


def test_jpeg_helper_makes_a_jpeg():
    assert JPEG[:2] == b"\xff\xd8"

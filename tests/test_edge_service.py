"""The edge service over HTTP: a good request, micro-batching, metrics, and the bad
input matrix (every bad request a 4xx JSON error, the service healthy after)."""

import asyncio

import numpy as np
import pytest
import torch

from edge.config import EdgeSettings
from edge.navigator import EdgeNavigator
from edge.service import create_app
from navcore.caa import CaaParams, ControlParams
from navcore.degage import DegageParams, DepthMap
from navcore.jpeg import encode_jpeg
from navcore.navnet import NavNet

TOKEN = "test-token-123"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
JPEG = {"Content-Type": "image/jpeg"}


class WallOnTheLeft:
    """Test double: metric depth with an obstacle at 2 m over the left 40 % of columns."""

    name, description, kind, needs_truth = "wall-left", "test double depth", "metric", False

    def estimate(self, images, truth=None):
        out = []
        for img in images:
            d = np.full(img.shape[:2], 50.0, np.float32)
            d[:, : int(0.4 * img.shape[1])] = 2.0
            out.append(DepthMap(d, "metric"))
        return out


def navigator() -> EdgeNavigator:
    torch.manual_seed(0)
    return EdgeNavigator(NavNet(1).eval(), WallOnTheLeft(), ControlParams(), CaaParams(),
                         DegageParams())  # fmt: skip


def rgb_frame(seed: int = 0, size=(200, 200)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (*size, 3), dtype=np.uint8)


@pytest.fixture
async def client(aiohttp_client):
    settings = EdgeSettings(token=TOKEN, max_body_bytes=300_000, max_width_px=640,
                            max_height_px=480, batch_wait_ms=30.0, max_batch=8)  # fmt: skip
    return await aiohttp_client(create_app(settings, navigator=navigator()))


async def post(client, body: bytes, params=None, headers=None):
    params = {"drone": "d1", "t": "1.0", **(params or {})}
    return await client.post("/v1/navigate", data=body, params=params,
                             headers={**AUTH, **JPEG, **(headers or {})})  # fmt: skip


async def test_navigate_with_depth_returns_occupancy_command_and_timings(client):
    resp = await post(
        client, encode_jpeg(rgb_frame(), 80), {"depth": "1", "v": "1.0", "theta": "0"}
    )
    assert resp.status == 200, await resp.text()
    body = await resp.json()
    assert -1.0 <= body["s"] <= 1.0 and 0.0 <= body["p"] <= 1.0
    occ = np.array(body["occupancy"])
    assert occ.shape == (200,)
    assert np.all(occ[:80] > 0.7) and np.all(occ[81:] == 0.0)  # the wall is where it is
    assert set(body["timings_ms"]) == {"decode", "queue", "nav", "depth", "degage", "total"}
    assert set(body["command"]) >= {"forward_m_s", "yaw_rate_rad_s", "v_m_s", "theta_rad"}
    assert body["depth_model"] == "test double depth"


async def test_gray_navigation_only(client):
    gray = rgb_frame()[:, :, 0]
    resp = await post(client, encode_jpeg(gray, 95))
    assert resp.status == 200
    body = await resp.json()
    assert body["occupancy"] is None and body["depth_model"] is None


async def test_concurrent_drones_are_batched(client):
    frames = [encode_jpeg(rgb_frame(i), 80) for i in range(6)]
    resps = await asyncio.gather(*(post(client, f, {"drone": f"d{i}", "depth": "1"})
                                   for i, f in enumerate(frames)))  # fmt: skip
    sizes = [(await r.json())["batch_size"] for r in resps]
    assert all(r.status == 200 for r in resps)
    assert max(sizes) > 1
    metrics = await (await client.get("/metrics")).text()
    assert "codrone_edge_batch_size_count" in metrics


def huge_header_jpeg() -> bytes:
    """A valid small JPEG whose frame header claims 60000 × 60000 pixels."""
    data = bytearray(encode_jpeg(rgb_frame(), 80))
    i = data.index(b"\xff\xc0")
    data[i + 5 : i + 9] = (60000).to_bytes(2, "big") + (60000).to_bytes(2, "big")
    return bytes(data)


BAD = [
    ("truncated", lambda: encode_jpeg(rgb_frame(), 80)[:-500], {}, {}, 400, "bad_image"),
    ("not a jpeg", lambda: b"GIF89a" + b"\x00" * 100, {}, {}, 400, "bad_image"),
    ("wrong content type", lambda: encode_jpeg(rgb_frame(), 80), {},
     {"Content-Type": "image/png"}, 415, "unsupported_media_type"),
    ("oversized body", lambda: b"\xff\xd8" + b"\x00" * 400_000, {}, {}, 413, None),
    ("huge dimensions", huge_header_jpeg, {}, {}, 400, "bad_image"),
    ("over the size limit", lambda: encode_jpeg(rgb_frame(size=(500, 700)), 60), {}, {}, 400,
     "bad_image"),
    ("tiny image", lambda: encode_jpeg(rgb_frame(size=(8, 8)), 80), {}, {}, 400, "bad_image"),
    ("bad token", lambda: encode_jpeg(rgb_frame(), 80), {}, {"Authorization": "Bearer nope"},
     401, "unauthorized"),
    ("no token", lambda: encode_jpeg(rgb_frame(), 80), {}, {"Authorization": ""}, 401,
     "unauthorized"),
    ("unknown field", lambda: encode_jpeg(rgb_frame(), 80), {"speed": "3"}, {}, 400,
     "unknown_field"),
    ("bad drone id", lambda: encode_jpeg(rgb_frame(), 80), {"drone": "../etc"}, {}, 400,
     "bad_field"),
    ("nan time", lambda: encode_jpeg(rgb_frame(), 80), {"t": "nan"}, {}, 400, "bad_field"),
    ("bad depth flag", lambda: encode_jpeg(rgb_frame(), 80), {"depth": "maybe"}, {}, 400,
     "bad_field"),
    ("depth on gray", lambda: encode_jpeg(rgb_frame()[:, :, 0], 80), {"depth": "1"}, {}, 422,
     "depth_needs_rgb"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "body", "params", "headers", "status", "error"), BAD,
                         ids=[b[0] for b in BAD])  # fmt: skip
async def test_bad_requests_get_4xx_json_and_the_service_stays_up(
    client, what, body, params, headers, status, error
):
    resp = await post(client, body(), params, headers)
    assert resp.status == status, await resp.text()
    payload = await resp.json()
    assert payload["detail"] is not None and "error" in payload
    if error:
        assert payload["error"] == error
    assert (await client.get("/healthz")).status == 200
    good = await post(client, encode_jpeg(rgb_frame(), 80), {"depth": "1"})
    assert good.status == 200


async def test_unknown_route_and_method_are_json_errors(client):
    assert (await client.get("/v2/nothing")).status == 404
    resp = await client.get("/v1/navigate")
    assert resp.status == 405
    assert "error" in await resp.json()


async def test_health_ready_and_metrics(client):
    assert (await client.get("/readyz")).status == 200
    await post(client, b"junk")
    text = await (await client.get("/metrics")).text()
    assert 'outcome="bad_image"' in text
    assert "codrone_edge_stage_seconds" in text and "codrone_edge_in_flight" in text


async def test_not_ready_before_models_load(aiohttp_client):
    from edge.service import STATE

    app = create_app(EdgeSettings(), navigator=navigator())
    client = await aiohttp_client(app)
    app[STATE].batcher = None  # as while loading
    assert (await client.get("/readyz")).status == 503
    resp = await post(client, encode_jpeg(rgb_frame(), 80))
    assert resp.status == 503


def no_scan_jpeg() -> bytes:
    """A JPEG whose header, size and EOI pass the checks on the event loop but that has no
    scan: it fails only in the decode, in the batch thread."""
    data = encode_jpeg(rgb_frame(), 80)
    return data[: data.index(b"\xff\xda")] + b"\xff\xd9"


async def test_a_frame_that_fails_to_decode_in_the_batch_fails_alone(client):
    good = [encode_jpeg(rgb_frame(i), 80) for i in range(4)]
    bodies = [*good[:2], no_scan_jpeg(), *good[2:]]
    resps = await asyncio.gather(*(post(client, b, {"drone": f"d{i}", "depth": "1"})
                                   for i, b in enumerate(bodies)))  # fmt: skip
    assert [r.status for r in resps] == [200, 200, 400, 200, 200]
    bad = await resps[2].json()
    assert bad == {"error": "bad_image", "detail": "JPEG could not be decoded"}
    sizes = [(await r.json())["batch_size"] for r in resps if r.status == 200]
    assert max(sizes) > 1  # the good frames were still batched together
    assert (await client.get("/readyz")).status == 200


@pytest.mark.parametrize(
    ("mode", "logged"),
    [("all", [200, 200, 200, 400, 200]), ("sampled", [200, 400, 200]), ("errors", [400]),
     ("off", [])],
)  # fmt: skip
async def test_access_log_modes(aiohttp_client, caplog, mode, logged):
    from edge.access_log import access_logger_class

    settings = EdgeSettings(token=TOKEN, batch_wait_ms=0.0, max_batch=1)
    cls = access_logger_class(mode, sample_every=3)
    from aiohttp.test_utils import TestServer

    server = TestServer(create_app(settings, navigator=navigator()))
    await server.start_server(access_log_class=cls)  # as edge.server.serve passes it
    client = await aiohttp_client(server)
    frame = encode_jpeg(rgb_frame(), 80)
    with caplog.at_level("INFO", logger="aiohttp.access"):
        statuses = [(await post(client, frame)).status for _ in range(3)]
        statuses.append((await post(client, b"junk")).status)
        statuses.append((await client.get("/healthz")).status)
    assert statuses == [200, 200, 200, 400, 200]
    lines = [r.getMessage() for r in caplog.records if r.name == "aiohttp.access"]
    assert [int(line.split('" ')[1].split()[0]) for line in lines] == logged
    if mode == "sampled":  # the first navigate success of three, the error, the probe
        assert "/v1/navigate" in lines[0] and "/healthz" in lines[2]


def test_access_log_settings_are_checked():
    from runtime_kit.settings import SettingsError

    with pytest.raises(SettingsError, match="access_log"):
        EdgeSettings(access_log="verbose")
    with pytest.raises(SettingsError, match="access_log_sample"):
        EdgeSettings(access_log_sample=0)


def test_non_loopback_without_token_is_refused():
    from runtime_kit.settings import SettingsError

    with pytest.raises(SettingsError, match="token"):
        EdgeSettings(host="0.0.0.0")


def test_settings_layers(tmp_path):
    from edge.config import load_edge_settings

    cfg = tmp_path / "edge.toml"
    cfg.write_text("[edge]\nport = 9000\nbatch_wait_ms = 2.0\n")
    s = load_edge_settings(cfg, environ={"CODRONE_EDGE_TOKEN": "abc"}, overrides={"port": 9100})
    assert (s.port, s.batch_wait_ms, s.token) == (9100, 2.0, "abc")


async def test_bench_runs_both_modes_and_stops_by_itself():
    from codrone.bench.edge import _run_mode

    frames = [encode_jpeg(rgb_frame(i), 80) for i in range(3)]
    for mode in ("batched", "unbatched"):
        run = await _run_mode(navigator(), 3, mode, frames, True, seconds=0.5, rate_hz=10.0)
        assert run["replies"] >= 3 and run["errors"] == 0
        assert run["p99_ms"] >= run["p50_ms"] > 0
        if mode == "unbatched":
            assert run["mean_batch"] == 1.0


@pytest.mark.parametrize("threads", [1, 2])
def test_the_edges_onnx_depth_runs_on_its_thread_setting(threads):
    # torch_threads caps ONNX Runtime too: its default pool takes every core and spins.
    from edge.service import load_navigator

    spec = "standin:edge/weights/standin_depth_broad2.onnx"
    before = torch.get_num_threads()
    try:
        nav = load_navigator(EdgeSettings(depth_backend=spec, torch_threads=threads))
    finally:
        torch.set_num_threads(before)  # load_navigator sets it process-wide
    assert nav.depth.session.get_session_options().intra_op_num_threads == threads

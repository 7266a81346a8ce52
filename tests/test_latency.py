"""The latency model of navcore: the link over a trace, compute distributions, strict
profiles — and the same trace giving the same delays through the real-time edge client
and through the simulated-time pipeline."""

import json
import math
import time

import numpy as np
import pytest
from aiohttp import web

from codrone.sim.latency_files import PROFILE_DIR, load_profile, make_latency
from companion.link_shaper import LinkShaper, packaged_trace_dir, read_trace, resolve_trace
from companion.offload import EdgeClient, OffloadAction
from navcore.frame import CameraFrame
from navcore.jpeg import encode_jpeg
from navcore.latency import (
    EDGE_REQUIRED,
    ZERO_PROFILE,
    BandwidthTrace,
    LatencyDist,
    LatencyModel,
    LinkModel,
    ProfileError,
    parse_profile,
    parse_trace,
    reply_bytes,
)

# Real-time vs simulated time: the link delays are the same numbers (1e-9 s); the real
# exchange adds only the runtime's own time — two asyncio sleeps' overshoot and loopback
# HTTP — which stays under 30 ms on the loaded 2-core dev box.
TOLERANCE_S = 0.030


def test_lognormal_has_the_median_and_p90_it_was_given():
    d = LatencyDist(10.0, 20.0)
    rng = np.random.default_rng(0)
    x = np.array([d.sample_s(rng) for _ in range(20_000)]) * 1e3
    assert np.median(x) == pytest.approx(10.0, rel=0.03)
    assert np.percentile(x, 90) == pytest.approx(20.0, rel=0.04)
    assert LatencyDist(0.0, 0.0).sample_s(rng) == 0.0
    with pytest.raises(ProfileError):
        LatencyDist(5.0, 4.0)


def test_shipped_profiles_load_and_unknown_keys_are_refused():
    for name in ("jetson-nano", "gpu-workstation"):
        prof = load_profile(name)
        assert all(d.source for d in prof.models.values()), f"{name}: every number has a source"
    obj = json.loads((PROFILE_DIR / "jetson-nano.json").read_text())
    obj["models"]["navnet_grey"] = obj["models"].pop("navnet_gray")
    with pytest.raises(ProfileError, match="navnet_grey"):
        parse_profile(obj, "typo.json")
    only_nav = {"format": obj["format"], "models": {"navnet_gray": obj["models"]["navnet_rgb"]}}
    with pytest.raises(ProfileError, match="cannot be the edge"):
        parse_profile(only_nav).check(EDGE_REQUIRED, "edge")
    assert make_latency("jetson-nano", "gpu-workstation", "bw4").link is not None


def test_transfers_integrate_the_trace_and_loop():
    link = LinkModel(parse_trace("0 1\n1 4\n2 0\n"), rtt_s=0.0)
    assert link.transfer_s(125_000, 0.0) == pytest.approx(1.0)  # 1 Mbit at 1 Mbit/s
    assert link.transfer_s(250_000, 0.5) == pytest.approx(0.5 + 0.375)
    # An outage (0 Mbit/s) is floored, not infinite; the trace loops after 3 s.
    assert link.transfer_s(1000, 2.0) == pytest.approx(0.8)
    assert link.bandwidth_mbit_s(3.2) == pytest.approx(1.0)


def test_the_four_traces_ship_with_their_manifest():
    manifest = json.loads((packaged_trace_dir() / "manifest.json").read_text())
    assert sorted(manifest["traces"]) == ["bw1", "bw2", "bw3", "bw4"]
    m = {k: v["mean_mbit_s"] for k, v in manifest["traces"].items()}
    cv = {k: v["cv"] for k, v in manifest["traces"].items()}
    assert min(m["bw1"], m["bw2"]) > max(m["bw3"], m["bw4"])
    assert cv["bw2"] > cv["bw1"] and cv["bw4"] > cv["bw3"]
    for key in manifest["traces"]:
        assert resolve_trace(key).mean_mbit_s == pytest.approx(m[key])
    assert (packaged_trace_dir() / "LICENSE-traces").is_file()


def test_zero_model_has_no_latency():
    zero = LatencyModel.zero()
    rng = np.random.default_rng(0)
    assert zero.onboard_s("gray", True, rng) == 0.0
    assert zero.offload_s("gray", "rgb", True, 10_000, 0.0, rng)[0] == 0.0
    assert ZERO_PROFILE.has("depth")


def _frame() -> CameraFrame:
    rgb = np.random.default_rng(3).integers(0, 256, (200, 200, 3), dtype=np.uint8)
    return CameraFrame(1, time.time(), rgb)


class RecordingShaper(LinkShaper):
    """The companion's shaper, noting each delay it charges and at which link time."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.calls: list[tuple[str, int, float, float]] = []

    def up_delay_s(self, nbytes: int, t_s: float) -> float:
        d = super().up_delay_s(nbytes, t_s)
        self.calls.append(("up", nbytes, t_s, d))
        return d

    def down_delay_s(self, nbytes: int, t_s: float) -> float:
        d = super().down_delay_s(nbytes, t_s)
        self.calls.append(("down", nbytes, t_s, d))
        return d


@pytest.mark.parametrize("start_s", [0.0, 0.9, 1.45])
async def test_same_trace_same_delays_real_time_and_simulated(aiohttp_server, start_s):
    """One exchange through the companion's EdgeClient (real sleeps, real HTTP to an
    instant edge) and the simulated-time pipeline's LatencyModel.offload_s, on a trace
    whose steps the transfers cross: the same bytes are charged the same link delays, and
    the real exchange takes the simulated e2e within TOLERANCE_S."""
    trace = BandwidthTrace(np.array([0.0, 0.5, 1.0, 1.5]), np.array([0.6, 2.0, 0.3, 1.2]))

    async def instant(request):
        await request.read()
        return web.json_response({"s": 0.1, "p": 0.2, "timings_ms": {"total": 0.0}})

    app = web.Application()
    app.router.add_post("/v1/navigate", instant)
    server = await aiohttp_server(app)
    shaper = RecordingShaper(trace, 0.04)
    client = EdgeClient(str(server.make_url("/")), shaper=shaper)
    await client.start()
    try:
        frame, action = _frame(), OffloadAction("edge", False, 80)
        client._t0 = time.monotonic() - start_s  # the link's clock reads start_s now
        reply = await client.navigate(frame, action, deadline_s=5.0)
    finally:
        await client.close()
    (_, up_bytes, t_up, up_rt), (_, down_bytes, t_down, down_rt) = shaper.calls
    assert up_bytes == reply.bytes_up == len(encode_jpeg(_gray(frame), 80))
    assert down_bytes == reply_bytes(False)
    # The simulated-time call, given what the real one saw: encode time and edge time.
    encode_s, server_s = t_up - start_s, t_down - (t_up + up_rt)
    ex = LinkModel(trace, 0.04).exchange(up_bytes, down_bytes, t_up, server_s)
    assert ex.up_s == pytest.approx(up_rt, abs=1e-9) and ex.up_s > 0.1
    assert ex.down_s == pytest.approx(down_rt, abs=2e-3)
    # What remains is the runtime's own time: sleep overshoot, the reply's parsing.
    residual = reply.elapsed_s - (encode_s + ex.total_s)
    print(
        f"start {start_s}: real {reply.elapsed_s * 1e3:.1f} ms, model "
        f"{(encode_s + ex.total_s) * 1e3:.1f} ms, residual {residual * 1e3:.1f} ms"
    )
    assert 0.0 <= residual <= TOLERANCE_S
    # And the simulated-time call path (zero compute) charges the same link delays.
    sim = LatencyModel(ZERO_PROFILE, ZERO_PROFILE, LinkModel(trace, 0.04))
    e2e_sim, ex_sim = sim.offload_s("gray", "gray", False, up_bytes, t_up, np.random.default_rng())
    assert ex_sim.up_s == pytest.approx(up_rt, abs=1e-9)


def _gray(frame: CameraFrame) -> np.ndarray:
    import cv2

    return cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)


def test_read_trace_names_the_file(tmp_path):
    bad = tmp_path / "t.txt"
    bad.write_text("0 1\n1 x\n")
    with pytest.raises(ValueError, match=f"{bad}:2"):
        read_trace(bad)
    assert math.isfinite(resolve_trace("synthetic:2").mean_mbit_s)

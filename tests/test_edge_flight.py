"""A SITL flight with the edge in the loop: depth on, through a shaped link; the edge is
killed mid-flight (the drone keeps flying onboard, the setpoint stream never gaps) and
restored (offloading resumes)."""

from __future__ import annotations

import asyncio
import socket

import pytest
from mavsdk.plugins.telemetry import FlightMode

from companion.link_shaper import default_trace_dir
from navcore.navnet import default_weights
from tests.sitl_harness import (
    ScriptedPolicy,
    assert_stream_held,
    companion_for,
    free_port,
    north_m,
    running,
    start_bridge,
    start_edge,
    wait_for,
)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

TOKEN = "flight-test-token"
# A real HSDPA trace (mean 3.4 Mbit/s) when the shared traces are there, else synthetic.
TRACE = "norway_bus_7"


def link_trace() -> str:
    return f"hsdpa:{TRACE}" if (default_trace_dir() / TRACE).is_file() else "synthetic:0"


def navnet_weights(tmp_path) -> str:
    """The shipped NavNet; before it is shipped, a seeded untrained one (it answers
    s ≈ 0, p ≈ 0.5: straight ahead at half speed — enough to test the plumbing)."""
    if default_weights("gray").is_file():
        return str(default_weights("gray"))
    import torch

    from navcore.navnet import NavNet, save_navnet

    torch.manual_seed(0)
    return str(save_navnet(NavNet(1).eval(), tmp_path / "navnet_untrained.pt"))


async def test_edge_in_the_loop_survives_an_edge_crash_and_resumes(tmp_path):
    port = free_port(socket.SOCK_STREAM)
    edge_args = ("--depth", "standin", "--navnet-weights", navnet_weights(tmp_path))
    bridge = start_bridge(tmp_path, "straight")
    edge = start_edge(tmp_path, port, TOKEN, *edge_args)
    try:
        await edge.wait_ready()
        # Onboard fallback: straight ahead at 60 % speed; the edge's NavNet flies otherwise.
        app = companion_for(
            bridge, tmp_path, policy=ScriptedPolicy(s=0.0, p=0.4), v_max_m_s=1.5,
            offload="edge+depth", edge_url=edge.url, edge_token=TOKEN, jpeg_quality=80,
            link_trace=link_trace(), rtt_ms=40.0, edge_deadline_s=0.25,
        )  # fmt: skip
        async with running(app):
            await wait_for(lambda: app.link.telemetry.flight_mode == FlightMode.OFFBOARD,
                           60.0, "offboard after takeoff")  # fmt: skip
            stats = app.loop.stats
            await wait_for(lambda: stats.edge_decisions >= 10, 30.0, "10 edge decisions")
            assert app.edge is not None and app.edge.estimator.estimate_mbit_s is not None

            edge.kill()
            await asyncio.sleep(0.5)  # an answer already on its way may still land
            at_kill = (stats.decisions, stats.edge_decisions, north_m(app))
            await asyncio.sleep(3.0)
            assert stats.decisions >= at_kill[0] + 8, "decisions stopped with the edge"
            assert stats.edge_decisions == at_kill[1]
            assert north_m(app) > at_kill[2] + 1.0, "the drone stopped flying"
            assert app.edge.stats.fallbacks, "no fallback was counted"
            assert app.link.telemetry.flight_mode == FlightMode.OFFBOARD

            edge = start_edge(tmp_path, port, TOKEN, *edge_args)
            await edge.wait_ready()
            resumed_from = stats.edge_decisions
            await wait_for(lambda: stats.edge_decisions >= resumed_from + 5, 30.0,
                           "offloading to resume")  # fmt: skip
        result = bridge.result()
        print("edge flight:", {  # shown with -s: the figures docs/edge.md quotes
            "trace": link_trace(), "decisions": stats.decisions, "edge": stats.edge_decisions,
            "fallbacks": app.edge.stats.fallbacks, "bw_mbit_s": app.edge.estimator.estimate_mbit_s,
            "gap_max_s": result["setpoint_gap_max_s"], "gap_p99_s": result["setpoint_gap_p99_s"],
            "distance_m": result["distance_m"], "end": result["end_reason"],
        })  # fmt: skip
        assert result["collisions"] == 0
        assert_stream_held(result)
    finally:
        edge.kill()
        bridge.kill()


async def test_scheduled_offload_flies_late_replies_and_keeps_the_setpoint_stream(tmp_path):
    """The `offload` scheduler on the shipped bw4 trace (0.69 Mbit/s mean): edge replies
    take longer than the 100 ms decision period and are still flown (the newest); the
    setpoint stream stays >= 20 Hz with p99 gap <= 0.1 s meanwhile."""
    from companion.decision_log import read_decision_log

    port = free_port(socket.SOCK_STREAM)
    bridge = start_bridge(tmp_path, "straight")
    edge = start_edge(tmp_path, port, TOKEN, "--depth", "standin", "--navnet-weights",
                      navnet_weights(tmp_path))  # fmt: skip
    try:
        await edge.wait_ready()
        app = companion_for(
            bridge, tmp_path, policy=ScriptedPolicy(s=0.0, p=0.4), v_max_m_s=1.5,
            scheduler="offload", edge_url=edge.url, edge_token=TOKEN, link_trace="bw4",
            rtt_ms=40.0,
        )  # fmt: skip
        async with running(app):
            await wait_for(lambda: app.link.telemetry.flight_mode == FlightMode.OFFBOARD,
                           60.0, "offboard after takeoff")  # fmt: skip
            await wait_for(lambda: app.loop.stats.edge_decisions >= 20, 60.0, "20 edge decisions")
        result = bridge.result()
        rows = [r for r in read_decision_log(tmp_path / "decisions.jsonl")
                if r["source"] == "edge" and r["latency_ms"] is not None]  # fmt: skip
        late = [r for r in rows if r["latency_ms"] > 100.0]
        print("scheduled edge flight:", {
            "edge": len(rows), "late_flown": len(late),
            "latency_ms_median": sorted(r["latency_ms"] for r in rows)[len(rows) // 2],
            "actions": sorted({r["action"] for r in rows}),
            "rate_hz": result["setpoint_rate_hz"], "gap_p99_s": result["setpoint_gap_p99_s"],
            "gap_max_s": result["setpoint_gap_max_s"],
        })  # fmt: skip
        assert late, "no edge reply later than the decision period was flown"
        assert {r["action"] for r in rows} <= {"edge@q95", "edge+depth@q95"}
        assert_stream_held(result)
        assert result["collisions"] == 0
    finally:
        edge.kill()
        bridge.kill()

"""``codrone eval vlm-case``: one VLM session told step by step, like the paper's VI-D.

The real client (``openai``'s async client, over HTTP) asks the VLM stand-in endpoint
(``codrone vlm-standin``'s server, started here on a free loopback port; a map pilot, not
a VLM), and a simulated drone — put into the verge beside the road, facing away from
it — flies the governed calls. Written to ``--out``: every image the model was sent
(``step_N.jpg``), the call log (``calls.jsonl``) and ``session.json`` (the report,
calls, results and token usage). The simulator does not advance while the client waits
for an answer: the stand-in's latency is spent in wall time only.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
from pathlib import Path
from typing import Any


def add_case_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=7, help="world seed (medium)")
    p.add_argument("--at", type=float, default=40.0, help="road distance of the drift, m")
    p.add_argument("--lateral", type=float, default=-4.6, help="offset, m (< 0: left verge)")
    p.add_argument("--facing", type=float, default=-115.0, help="yaw off the road, deg")
    p.add_argument("--mode", choices=("tools", "text"), default="tools")
    p.add_argument("--latency", type=float, default=2.5, help="stand-in latency, s")
    p.add_argument("--out", default="out/vlm/case")


async def _case(args: argparse.Namespace) -> dict[str, Any]:
    from cloud_tools.client import VlmClient, VlmConfig
    from cloud_tools.session import JsonlCallLog, VlmSession
    from cloud_tools.standin import StandinLatency, serve, standin_app
    from codrone.sim.flight import take_off
    from codrone.sim.vlm import SimExecutor, SimVlmParams
    from codrone.vlm.standin_pilot import MapPilot
    from sitl_bridge.camera import Frame
    from sitl_bridge.road import Road
    from sitl_bridge.sim import SimCore
    from sitl_bridge.world import generate_world

    out = Path(args.out)
    world = generate_world(args.seed, "medium")
    road = Road(world.centreline, world.road_width_m)
    x, y, heading = road.point_at(args.at)
    wx, wy = road.offset_point(args.at, args.lateral)
    yaw_ned = -heading + math.radians(args.facing)
    app = standin_app(MapPilot(world), args.mode, StandinLatency(args.latency, 0.0))
    with SimCore(world) as sim:
        take_off(sim, 2.0)
        sim.vehicle.set_position(wx, -wy, -2.0, yaw_ned)  # world y is west: east = -y
        last: dict[str, Frame | None] = {"frame": None}
        for _ in range(int(15.0 / sim.dt_s)):
            r = sim.step()
            last["frame"] = r.frame or last["frame"]

        def advance() -> None:
            r = sim.step()
            last["frame"] = r.frame or last["frame"]

        executor = SimExecutor(sim, sim.t_s, advance, lambda: last["frame"], SimVlmParams())
        images: list[bytes] = []
        capture = executor.capture

        async def capture_and_keep() -> bytes:
            jpeg = await capture()
            images.append(jpeg)
            (out / f"step_{len(images)}.jpg").write_bytes(jpeg)
            return jpeg

        executor.capture = capture_and_keep  # type: ignore[method-assign]
        log = JsonlCallLog(out / "calls.jsonl")
        async with serve(app, "127.0.0.1", 0) as port:
            client = VlmClient(VlmConfig(base_url=f"http://127.0.0.1:{port}/v1", mode="auto"))
            try:
                report = await VlmSession(executor, client, sink=log).run("collision_swing")
            finally:
                await client.close()
                log.close()
        truth = sim.last_truth
    result = {
        "world_seed": args.seed,
        "start": {"road_m": args.at, "lateral_m": args.lateral, "facing_deg": args.facing},
        "end": {"lateral_m": round(truth.lateral_offset_m, 2),
                "yaw_error_deg": round(math.degrees(
                    (-truth.yaw_rad - road.project(truth.position_ned[0],
                                                  -truth.position_ned[1]).heading_rad
                     + math.pi) % (2 * math.pi) - math.pi), 1)},
        "report": report.to_dict(),
        "images": len(images),
    }  # fmt: skip
    (out / "session.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def run_case_cli(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for old in [*out.glob("step_*.jpg"), out / "calls.jsonl"]:
        old.unlink(missing_ok=True)  # a fresh record of this run only
    result = asyncio.run(_case(args))
    rep = result["report"]
    usage = rep["usage"]
    print(f"session: {rep['outcome']}, {rep['rounds']} rounds, {rep['applied']} applied, "
          f"{rep['rejected']} rejected, {rep['duration_s']:.1f} sim s; tokens "
          f"{usage['prompt_tokens']} in / {usage['completion_tokens']} out")  # fmt: skip
    for step in rep["steps"]:
        if "call" in step:
            print(f"  {step['call']}({step['arguments']}) -> {step['result']}")
        else:
            print(f"  (no call) {step['text']}")
    print(f"end: lateral {result['end']['lateral_m']} m, heading error "
          f"{result['end']['yaw_error_deg']} deg; written to {args.out}")  # fmt: skip
    return 0

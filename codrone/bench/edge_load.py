"""What every edge bench sends: real frames rendered along a generated world, and one
simulated drone's request loop (:mod:`codrone.bench.edge` in-process,
:mod:`codrone.bench.edge_soak` and :mod:`codrone.bench.edge_capacity` against ``codrone edge``
processes)."""

from __future__ import annotations

import asyncio
import time

import aiohttp

REQUEST_TIMEOUT_S = 2.0


def sim_jpegs(count: int = 30, depth: bool = True, seed: int = 0) -> list[bytes]:
    """``count`` real frames from world ``seed`` (medium), every 2 m along the road."""
    import cv2

    from navcore.jpeg import encode_jpeg
    from sitl_bridge.frames import yaw_world_to_ned
    from sitl_bridge.sim import SimConfig, SimCore
    from sitl_bridge.world import generate_world

    out = []
    with SimCore(generate_world(seed, "medium", 300.0), SimConfig()) as sim:
        for i in range(count):
            s = 2.0 * i
            x, y = sim.road.offset_point(s, 0.0)
            st = sim.vehicle.state
            st.position_ned[:] = (x, -y, -2.0)
            st.yaw_rad = yaw_world_to_ned(sim.road.point_at(s)[2])
            sim.scene.update(s)
            rgb = sim.render().rgb
            image = rgb if depth else cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            out.append(encode_jpeg(image, 80 if depth else 95))
    return out


async def _drone(
    session, url, drone, frames, depth, rate_hz, until, lat, errors, phase: float = 0.0
) -> None:
    period = 1.0 / rate_hz
    # Drones are not in lockstep: each starts at its own phase of the period.
    await asyncio.sleep(phase * period)
    next_at = time.monotonic()
    i = 0
    while time.monotonic() < until:
        params = {
            "drone": f"bench-{drone}",
            "t": f"{time.time():.6f}",
            "depth": "1" if depth else "0",
        }
        t0 = time.perf_counter()
        try:
            async with session.post(
                url,
                data=frames[(drone + i) % len(frames)],
                params=params,
                headers={"Content-Type": "image/jpeg"},
                timeout=aiohttp.ClientTimeout(total=REQUEST_TIMEOUT_S),
            ) as r:
                body = await r.json(content_type=None)
                if r.status == 200:
                    ms = (time.perf_counter() - t0) * 1e3
                    lat.append((ms, int(body["batch_size"]), time.monotonic()))
                else:
                    errors.append(f"http_{r.status}")
        except (TimeoutError, aiohttp.ClientError, ValueError) as exc:
            errors.append(type(exc).__name__)
        i += 1
        next_at += period
        delay = next_at - time.monotonic()
        if delay < -period:
            next_at = time.monotonic()
        await asyncio.sleep(max(0.0, delay))

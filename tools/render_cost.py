"""Where a rendered frame's CPU goes, and what PyBullet's other renderer would cost.

Flies the privileged road follower of :mod:`codrone.bench.sim` on each world named (tuning
seed 101 by default) and every ``--every`` simulated seconds renders the camera's 200×200
view three ways, each the median of five, in CPU ms (``time.process_time``, every thread
of the process):

- ``view``: the camera's own view, as the grid's flights render it (TinyRenderer, no
  segmentation mask; the analytic ground is not drawn here either way);
- ``nothing_in_view``: the same eye turned to the sky, so every body of the world is
  still transformed and clipped but none is drawn;
- ``empty_client``: one view of a client that holds no body (the image's fixed cost).

``--egl`` renders the same views with PyBullet's OpenGL renderer through its EGL plugin
(Mesa's llvmpipe, a software rasteriser, where no GPU is present)::

    python tools/render_cost.py --worlds medium mixed
    python tools/render_cost.py --worlds medium mixed --egl

A measurement for the grid's renderer floor (docs/evaluation.md), not part of a flight.
"""

from __future__ import annotations

import argparse
import json
import pkgutil
import statistics
import time
from collections.abc import Callable
from typing import Any

import pybullet as p

SIZE = 200  # the grid camera's frame, px


def cpu_ms(fn: Callable[[], object], repeats: int = 5) -> float:
    """Median CPU ms of ``repeats`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return 1e3 * statistics.median(times)


def _renderer(cid: int, egl: bool) -> int:
    if not egl:
        return p.ER_TINY_RENDERER
    plugin = pkgutil.get_loader("eglRenderer")
    if plugin is None or p.loadPlugin(plugin.get_filename(), "_eglRendererPlugin",
                                      physicsClientId=cid) < 0:  # fmt: skip
        raise SystemExit("--egl: PyBullet's EGL renderer plugin did not load here")
    return p.ER_BULLET_HARDWARE_OPENGL


def _image(cid: int, view: list[float], projection: list[float], renderer: int) -> object:
    return p.getCameraImage(SIZE, SIZE, viewMatrix=view, projectionMatrix=projection,
                            renderer=renderer, flags=p.ER_NO_SEGMENTATION_MASK,
                            physicsClientId=cid)  # fmt: skip


def world_cost(difficulty: str, seed: int, seconds: float, every_s: float,
               egl: bool) -> dict[str, Any]:  # fmt: skip
    """Median CPU ms a frame, ``view`` and ``nothing_in_view``, along one follower flight."""
    from codrone.bench.sim import follower_views
    from sitl_bridge.camera import camera_eye
    from sitl_bridge.frames import yaw_ned_to_world
    from sitl_bridge.sim import SimCore
    from sitl_bridge.world import generate_world

    world = generate_world(seed, difficulty)
    view_ms: list[float] = []
    blind_ms: list[float] = []
    with SimCore(world) as sim:
        cid, cam = sim.client_id, sim.camera
        renderer = _renderer(cid, egl)
        projection = cam._projection
        for _ in follower_views(sim, world, seconds, every_s):
            pos = sim.position_world
            yaw = yaw_ned_to_world(sim.vehicle.state.yaw_rad)
            eye, fwd = camera_eye((float(pos[0]), float(pos[1]), float(pos[2])), yaw,
                                  cam.config.forward_offset_m)  # fmt: skip
            ahead = (eye[0] + fwd[0], eye[1] + fwd[1], eye[2])
            view = p.computeViewMatrix(eye, ahead, (0.0, 0.0, 1.0), physicsClientId=cid)
            up = (eye[0], eye[1], eye[2] + 1.0)
            sky = p.computeViewMatrix(eye, up, (1.0, 0.0, 0.0), physicsClientId=cid)
            view_ms.append(cpu_ms(lambda v=view: _image(cid, v, projection, renderer)))
            blind_ms.append(cpu_ms(lambda v=sky: _image(cid, v, projection, renderer)))
        bodies = p.getNumBodies(physicsClientId=cid)
    return {"bodies": bodies, "views": len(view_ms), "view": statistics.median(view_ms),
            "nothing_in_view": statistics.median(blind_ms)}  # fmt: skip


def empty_client_cost(egl: bool) -> float:
    """Median CPU ms of one frame of a client with no body."""
    cid = p.connect(p.DIRECT)
    try:
        renderer = _renderer(cid, egl)
        view = p.computeViewMatrix((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), (0.0, 0.0, 1.0),
                                   physicsClientId=cid)  # fmt: skip
        proj = p.computeProjectionMatrixFOV(90.0, 1.0, 0.05, 100.0, physicsClientId=cid)
        _image(cid, view, proj, renderer)  # warm
        return cpu_ms(lambda: _image(cid, view, proj, renderer), repeats=20)
    finally:
        p.disconnect(physicsClientId=cid)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", nargs="+", default=["medium", "mixed"])
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--every", type=float, default=2.0, help="simulated s between views")
    ap.add_argument("--egl", action="store_true", help="PyBullet's OpenGL renderer (EGL)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out: dict[str, Any] = {"renderer": "egl" if args.egl else "tinyrenderer", "seed": args.seed,
                           "empty_client": empty_client_cost(args.egl), "worlds": {}}  # fmt: skip
    print(f"{out['renderer']}: empty client {out['empty_client']:.2f} ms a frame")
    for world in args.worlds:
        r = world_cost(world, args.seed, args.seconds, args.every, args.egl)
        out["worlds"][world] = r
        print(
            f"{world} ({r['bodies']} bodies, {r['views']} views): view {r['view']:.2f} ms, "
            f"nothing in view {r['nothing_in_view']:.2f} ms"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

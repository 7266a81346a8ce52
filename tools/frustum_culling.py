"""Would hiding the bodies outside the camera's view make TinyRenderer's frames cheaper?

Flies one grid spec (``config/paper-eval.toml``; default ``codrone`` at bw2, tuning seed
101, 1.5 m/s, 60 s) on each world named. Each frame the flight reads is rendered twice:
as the simulator renders it, then with every body whose bounding sphere (from its links'
AABBs) lies wholly behind the camera or outside its 90° horizontal view made transparent
(alpha 0, which TinyRenderer skips) and restored after. Prints, per world, the mean ms a
frame both ways, the bodies in the client and hidden, and how many frames differ (they
must not: a hidden body has no pixel in view)::

    python tools/frustum_culling.py --worlds medium mixed

A measurement, not a speed-up: 7 % of a frame here, so the simulator does not do it.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np
import pybullet as p

import sitl_bridge.camera as camera_module
from sitl_bridge.camera import camera_eye

_HALF_FOV_TAN = math.tan(math.radians(45.0))  # the camera's 90° horizontal view


def _sphere(cid: int, body: int) -> tuple[np.ndarray, float]:
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for link in range(-1, p.getNumJoints(body, physicsClientId=cid)):
        a, b = p.getAABB(body, link, physicsClientId=cid)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return (lo + hi) / 2.0, float(np.linalg.norm(hi - lo) / 2.0)


def _outside(centre: np.ndarray, radius: float, eye: np.ndarray, fwd: np.ndarray) -> bool:
    left = np.array([-fwd[1], fwd[0], 0.0])
    d = centre - eye
    z, x = float(d @ fwd), float(d @ left)
    margin = 1.5 * radius + 0.5  # generous: a body on the edge stays
    return z < -margin or abs(x) > z * _HALF_FOV_TAN + margin * math.sqrt(2.0)


class Meter:
    """Wraps ForwardCamera.render: every frame twice, as is and culled."""

    def __init__(self) -> None:
        self.ms = {"as is": 0.0, "culled": 0.0}
        self.frames = self.differ = self.bodies = self.hidden = 0
        self._render = camera_module.ForwardCamera.render

    def method(self) -> Any:
        """The meter as a function (only a function binds the camera as ``self``)."""
        return lambda cam, *a, **kw: self(cam, *a, **kw)

    def __call__(self, cam: Any, pos: Any, yaw: float, t_s: float, seq: int | None = None) -> Any:
        cid = cam.client_id
        start = time.perf_counter()
        frame = self._render(cam, pos, yaw, t_s, seq)
        self.ms["as is"] += 1e3 * (time.perf_counter() - start)
        eye, fwd = camera_eye(pos, yaw, cam.config.forward_offset_m)
        f = np.array([fwd[0], fwd[1], 0.0]) / math.hypot(fwd[0], fwd[1])
        bodies = [p.getBodyUniqueId(i, physicsClientId=cid)
                  for i in range(p.getNumBodies(physicsClientId=cid))]  # fmt: skip
        hidden = []
        for body in bodies:
            if _outside(*_sphere(cid, body), np.array(eye), f):
                shapes = p.getVisualShapeData(body, physicsClientId=cid)
                for v in shapes:
                    p.changeVisualShape(body, v[1], rgbaColor=[*v[7][:3], 0.0],
                                        physicsClientId=cid)  # fmt: skip
                hidden.append((body, shapes))
        start = time.perf_counter()
        culled = self._render(cam, pos, yaw, t_s, seq)
        self.ms["culled"] += 1e3 * (time.perf_counter() - start)
        for body, shapes in hidden:
            for v in shapes:
                p.changeVisualShape(body, v[1], rgbaColor=list(v[7]), physicsClientId=cid)
        self.frames += 1
        self.bodies += len(bodies)
        self.hidden += len(hidden)
        same = np.array_equal(frame.rgb, culled.rgb) and np.array_equal(
            frame.depth_m, culled.depth_m
        )
        self.differ += not same
        return frame


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", nargs="+", default=["medium", "mixed"])
    ap.add_argument("--method", default="codrone")
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--speed", type=float, default=1.5)
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    from codrone.paper_eval.config import load_config
    from codrone.paper_eval.flight import fly_spec
    from codrone.paper_eval.grid import method_specs

    cfg = load_config()
    for world in args.worlds:
        meter = Meter()
        camera_module.ForwardCamera.render = meter.method()  # type: ignore[method-assign]
        try:
            (spec, *_) = method_specs(cfg, cfg.methods[args.method], world, args.seed,
                                      args.speed, args.seconds, ("bw2",))  # fmt: skip
            rec = fly_spec(spec.to_dict())
        finally:
            camera_module.ForwardCamera.render = meter._render  # type: ignore[method-assign]
        n = max(meter.frames, 1)
        print(f"{world}: {meter.frames} frames, {rec['distance_m']:.1f} m ({rec['end_reason']}); "
              f"ms a frame as is {meter.ms['as is'] / n:.2f}, culled {meter.ms['culled'] / n:.2f}"
              f"; bodies {meter.bodies / n:.1f}, hidden {meter.hidden / n:.1f}; "
              f"frames that differ {meter.differ}")  # fmt: skip


if __name__ == "__main__":
    main()

"""The edge's compute: a batch of JPEG frames → decode → NavNet (s, p) [+ depth → DEGAGE →
CAA].

Synchronous and thread-confined: the service runs :meth:`EdgeNavigator.run_batch` in one
worker thread, so the models and the per-drone memory are touched by that thread only.
The frames arrive checked (:func:`navcore.jpeg.check_jpeg`, on the event loop) but not
decoded: decoding them here, one pass per batch, saves each request a hand-off to a
decode thread and back (OpenCV releases the GIL meanwhile). A frame that still fails to
decode is answered with :class:`Refused`; the rest of its batch runs.
NavNet runs once over the whole batch; the depth model runs once over the frames that
asked for depth. Per-drone memory (DEGAGE's previous obstacle areas and CAA's filter
state) lives in an LRU table, forgotten after ``ttl_s`` of silence.
"""

from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np

from edge.depth.base import DepthBackend
from navcore.caa import CaaParams, ControlParams, ControlState, velocity_command
from navcore.degage import DegageParams, DegageState, DepthMap, degage
from navcore.jpeg import ImageError, decode_checked
from navcore.steer import CaaState, Mode, adjust

log = logging.getLogger(__name__)


# The models run over sub-batches of at most this many frames. On the 2-core VM (4 MB L2
# per core) CPU time per frame fell from batch 1 to 8 and rose again at 16, where NavNet's
# stem activations alone are 20 MB (docs/reliability.md, "Edge").
MODEL_CHUNK = 8


def _chunks(n: int) -> int:
    """How many near-equal sub-batches ``n`` frames run in (16 → 8 + 8, 10 → 5 + 5)."""
    return max(1, -(-n // MODEL_CHUNK))


@dataclass(frozen=True)
class NavJob:
    """One request: ``jpeg`` a frame that passed :func:`navcore.jpeg.check_jpeg`, with the
    ``(width, height, components)`` it returned; ``t_frame_s`` the drone's capture time;
    ``prev`` the drone's own filter state, if it sent one."""

    drone: str
    t_frame_s: float
    jpeg: bytes
    header: tuple[int, int, int]
    want_depth: bool
    prev: ControlState | None = None


@dataclass(frozen=True)
class Refused:
    """A job whose frame could not be decoded (the service answers 400 ``bad_image``)."""

    detail: str
    decode_ms: float = 0.0


@dataclass
class NavResult:
    s: float
    p: float
    occupancy: np.ndarray | None
    command: dict[str, float | str | None]  # window_risk is None without depth
    timings_ms: dict[str, float] = field(default_factory=dict)
    batch_size: int = 1


@dataclass
class _DroneMemory:
    degage: DegageState | None = None
    control: ControlState = field(default_factory=ControlState)
    caa: CaaState = field(default_factory=CaaState)  # the rest of CAA's memory (steer)
    t_frame_s: float = -math.inf
    seen_s: float = 0.0


class EdgeNavigator:
    """NavNet model (``navcore.navnet.NavNet``, grayscale), optional depth backend."""

    def __init__(
        self,
        navnet,
        depth: DepthBackend | None,
        control: ControlParams,
        caa_params: CaaParams,
        degage_params: DegageParams,
        ttl_s: float = 60.0,
        max_drones: int = 256,
        caa_mode: Mode = "paper",
    ) -> None:
        import torch

        # channels_last: PyTorch's CPU max-pool (NavNet's stem) is about 10x faster in
        # NHWC than in NCHW, and NHWC convolutions gain more from a batch — in NCHW a
        # batch of 16 cost 16 single frames (docs/reliability.md, "Edge"). Same weights,
        # outputs equal to ~1e-6.
        self.navnet = navnet.to(memory_format=torch.channels_last)
        self.depth = depth
        self.control, self.caa_params, self.degage_params = control, caa_params, degage_params
        self.ttl_s, self.max_drones = ttl_s, max_drones
        self.caa_mode = caa_mode
        self._memory: OrderedDict[str, _DroneMemory] = OrderedDict()

    def _memory_for(self, drone: str, now: float) -> _DroneMemory:
        for key in [k for k, m in self._memory.items() if now - m.seen_s > self.ttl_s]:
            del self._memory[key]
        mem = self._memory.pop(drone, None) or _DroneMemory()
        mem.seen_s = now
        self._memory[drone] = mem
        while len(self._memory) > self.max_drones:
            self._memory.popitem(last=False)
        return mem

    def _nav(self, images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        import cv2
        import torch

        from navcore.navnet import INPUT_SIZE

        grays = []
        for image in images:
            g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
            if g.shape != (INPUT_SIZE, INPUT_SIZE):
                g = cv2.resize(g, (INPUT_SIZE, INPUT_SIZE), interpolation=cv2.INTER_AREA)
            grays.append(g)
        x = torch.from_numpy(np.stack(grays)).unsqueeze(1).float().div_(255.0)
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            outs = [self.navnet(part) for part in torch.tensor_split(x, _chunks(len(images)))]
        s, logit = torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])
        return s.numpy().astype(np.float64), torch.sigmoid(logit).numpy().astype(np.float64)

    def run_batch(self, jobs: list[NavJob]) -> list[NavResult | Refused]:
        """Answer every job, in order: a :class:`Refused` for a frame that does not decode.
        Raises only on a model failure (the whole batch)."""
        images: list[np.ndarray | None] = []
        decode_ms: list[float] = []
        for job in jobs:
            t = time.perf_counter()
            try:
                images.append(decode_checked(job.jpeg, *job.header))
            except ImageError:
                images.append(None)
            decode_ms.append((time.perf_counter() - t) * 1e3)
        ok = [i for i, img in enumerate(images) if img is not None]
        answers: list[NavResult | Refused] = [
            Refused("JPEG could not be decoded", decode_ms[i]) for i in range(len(jobs))
        ]
        if ok:
            results = self._run_decoded([jobs[i] for i in ok], [images[i] for i in ok])
            for i, result in zip(ok, results, strict=True):
                result.timings_ms["decode"] = decode_ms[i]
                answers[i] = result
        return answers

    def _run_decoded(self, jobs: list[NavJob], images: list) -> list[NavResult]:
        t0 = time.perf_counter()
        s_all, p_all = self._nav(images)
        t_nav = (time.perf_counter() - t0) * 1e3
        depth_idx = [i for i, j in enumerate(jobs) if j.want_depth]
        depth_maps: dict[int, DepthMap] = {}
        t_depth = 0.0
        if depth_idx and self.depth is not None:
            t1 = time.perf_counter()
            chosen = [images[i] for i in depth_idx]
            maps = [m for part in np.array_split(np.arange(len(chosen)), _chunks(len(chosen)))
                    for m in self.depth.estimate([chosen[k] for k in part])]  # fmt: skip
            depth_maps = dict(zip(depth_idx, maps, strict=True))
            t_depth = (time.perf_counter() - t1) * 1e3
        now = time.monotonic()
        results = []
        for i, job in enumerate(jobs):
            s = float(np.clip(s_all[i], -1.0, 1.0))
            p = float(np.clip(p_all[i], 0.0, 1.0))
            mem = self._memory_for(job.drone, now)
            in_order = job.t_frame_s > mem.t_frame_s  # a late, reordered frame keeps no state
            t2 = time.perf_counter()
            occupancy = None
            if i in depth_maps:
                occupancy, dg_state = degage(depth_maps[i], mem.degage, self.degage_params)
                if in_order:
                    mem.degage = dg_state
            t_degage = (time.perf_counter() - t2) * 1e3
            prev = job.prev if job.prev is not None else mem.control
            # The drone's own filter state wins (it flew it); the edge keeps the rest.
            step = adjust(self.caa_mode, replace(mem.caa, control=prev), s, p, occupancy,
                          job.t_frame_s, self.control, self.caa_params)  # fmt: skip
            state = step.state.control
            if in_order:
                mem.control, mem.caa, mem.t_frame_s = state, step.state, job.t_frame_s
            cmd = velocity_command(state, self.control)
            results.append(NavResult(
                s=s, p=p, occupancy=occupancy,
                command={"v_m_s": state.v_m_s, "theta_rad": state.theta_rad,
                         "forward_m_s": cmd.forward_m_s, "yaw_rate_rad_s": cmd.yaw_rate_rad_s,
                         "window_risk": step.risk, "caa_branch": step.branch},
                timings_ms={"nav": t_nav, "depth": t_depth if i in depth_maps else 0.0,
                            "degage": t_degage},
                batch_size=len(jobs),
            ))  # fmt: skip
        return results

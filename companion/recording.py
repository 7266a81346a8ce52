"""Flight recordings for Rerun's viewer (``.rrd``): what the drone saw and decided, on the
flight's own clock.

Optional: the ``viewer`` extra installs ``rerun-sdk``; without it :func:`require_rerun`
raises :class:`RecordingUnavailable` with a one-line message naming the extra, and nothing
here imports rerun until a recording is opened.

:class:`RecordingWriter` maps one decision to named entities (the lab's simulated-time
recorder uses it too, so both kinds of flight read the same in the viewer):

- ``camera/gray`` (the frame NavNet saw), ``camera/rgb`` (the frame sent for depth);
- ``edge/depth`` (the depth map, metres), ``edge/occupancy`` (DEGAGE's grid) and
  ``edge/occupancy_window`` (CAA's window: one translucent bar over the columns it checks,
  the grid's full height, so the window shows on a clear road too, where the grid is 0);
- ``nav/s``, ``nav/p``, ``nav/v``, ``nav/yaw_rate`` and ``latency/e2e_ms``;
- ``scheduler/action`` (⟨l, o, c⟩ as text), ``scheduler/bandwidth_mbit_s``,
  ``scheduler/quality``; ``caa/window_risk`` and ``caa/branch`` when there are;
- ``vlm/sessions`` and ``vlm/calls`` (text);
- ``world/road``, ``world/obstacles``, ``world/drone`` and ``world/path`` (3-D, world
  frame: x north, y west, z up); ``flight/end``.

:class:`BackgroundRecorder` is the real-time companion's: the decision loop only puts a
decision on a bounded queue (dropping, never blocking, when the queue is full); a thread
of its own encodes and writes.
"""

from __future__ import annotations

import logging
import queue
import re
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

log = logging.getLogger(__name__)

TIMELINE = "flight_time"
EXTRA_MESSAGE = (
    "recording needs the viewer extra: pip install 'codrone[viewer]' (rerun-sdk)"
)
JPEG_QUALITY = 80  # camera frames are stored JPEG-compressed: a flight stays small
DEPTH_SCALE = 1000  # depth stored as uint16 millimetres
WINDOW_COLOUR = (220, 60, 60, 70)  # CAA's window: translucent, the grid's bars show through
ENTITIES = (
    "camera/gray", "camera/rgb", "edge/depth", "edge/occupancy", "edge/occupancy_window",
    "nav/s", "nav/p", "nav/v", "nav/yaw_rate", "latency/e2e_ms", "scheduler/action",
    "scheduler/bandwidth_mbit_s", "scheduler/quality", "caa/window_risk", "caa/branch",
    "vlm/sessions", "vlm/calls", "world/road", "world/obstacles", "world/drone",
    "world/path", "flight/end",
)  # fmt: skip


class RecordingUnavailable(RuntimeError):
    """rerun-sdk is not installed (the ``viewer`` extra)."""


def require_rerun() -> Any:
    """The ``rerun`` module; raises RecordingUnavailable (one line) without the extra."""
    try:
        import rerun
    except ImportError as exc:
        raise RecordingUnavailable(EXTRA_MESSAGE) from exc
    return rerun


def layout(rr: Any) -> Any:
    """The viewer's panels: what the drone saw, what the edge made of it, the numbers on one
    timeline, the flight in 3-D and the text logs."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(rrb.Spatial2DView(origin="camera/gray", name="camera (NavNet)"),
                     rrb.Spatial2DView(origin="edge/depth", name="depth")),
        rrb.Vertical(rrb.BarChartView(origin="edge", name="occupancy (DEGAGE), CAA's window",
                                      contents=["$origin/occupancy", "$origin/occupancy_window"]),
                     rrb.TimeSeriesView(origin="caa", name="CAA window risk"),
                     rrb.Spatial2DView(origin="camera/rgb", name="camera (sent for depth)")),
        rrb.Vertical(rrb.TimeSeriesView(origin="nav", name="s, p, v, yaw rate"),
                     rrb.TimeSeriesView(origin="latency", name="e2e latency, ms"),
                     rrb.TimeSeriesView(origin="scheduler", name="scheduler")),
        rrb.Vertical(rrb.Spatial3DView(origin="world", name="flight"),
                     rrb.TextLogView(origin="/", name="actions, VLM, end")),
    ),
        # Opens on the newest decision (the end of a file's flight, the live one's latest).
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
        collapse_panels=True)  # fmt: skip


class RecordingWriter:
    """One flight's ``.rrd`` file. Times are seconds on the flight's clock (the
    ``flight_time`` timeline). Not thread-safe: one writer thread."""

    def __init__(self, path: str | Path, recording_id: str, application_id: str = "codrone",
                 live_url: str | None = None) -> None:  # fmt: skip
        """``live_url`` (``rerun+http://127.0.0.1:PORT/proxy``): also stream to a viewer's
        server as it is written (``codrone demo --view``)."""
        rr = require_rerun()
        self.rr, self.path = rr, Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        if live_url:
            self.rec.set_sinks(rr.FileSink(str(self.path)), rr.GrpcSink(live_url),
                               default_blueprint=layout(rr))  # fmt: skip
        else:
            self.rec.save(str(self.path), default_blueprint=layout(rr))
        self.frames = 0
        self._path_xyz: list[Sequence[float]] = []

    def _at(self, t_s: float) -> None:
        self.rec.set_time(TIMELINE, duration=float(t_s))

    def _jpeg(self, image: np.ndarray) -> Any:
        # OpenCV's encoder (it lets go of the GIL while it works: the decision loop runs on).
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise ValueError("the frame could not be JPEG-encoded")
        return self.rr.EncodedImage(contents=data.tobytes(), media_type="image/jpeg")

    def world(
        self,
        centreline_xy: Sequence[Sequence[float]],
        road_width_m: float,
        obstacles: Sequence[tuple[Sequence[float], Sequence[float], float, str]] = (),
    ) -> None:
        """The road (centre and both edges) and obstacles ((x, y, z) centre, (sx, sy, sz)
        full size, yaw rad, kind) as static 3-D entities."""
        rr = self.rr
        line = np.asarray(centreline_xy, dtype=np.float64).reshape(-1, 2)
        if len(line) >= 2:
            d = np.asarray(np.gradient(line, axis=0))
            n = np.stack([-d[:, 1], d[:, 0]], axis=1)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
            half = road_width_m / 2.0
            strips = [np.column_stack([xy, np.zeros(len(xy))])
                      for xy in (line, line + half * n, line - half * n)]  # fmt: skip
            self.rec.log("world/road", rr.LineStrips3D(strips, colors=[(90, 90, 90)]),
                         static=True)  # fmt: skip
        if obstacles:
            self.rec.log("world/obstacles", rr.Boxes3D(
                centers=[o[0] for o in obstacles],
                half_sizes=[[v / 2.0 for v in o[1]] for o in obstacles],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=o[2])
                                      for o in obstacles],
                labels=[o[3] for o in obstacles], colors=[(200, 120, 40)]), static=True)

    def decision(
        self,
        t_s: float,
        *,
        s: float,
        p: float,
        v_m_s: float,
        yaw_rate_rad_s: float,
        e2e_ms: float | None,
        action: str = "",
        quality: int = 0,
        bandwidth_mbit_s: float | None = None,
        gray: np.ndarray | None = None,
        rgb: np.ndarray | None = None,
        depth_m: np.ndarray | None = None,
        occupancy: np.ndarray | None = None,
        window: slice | None = None,
        window_risk: float | None = None,
        caa_branch: str | None = None,
        position_xyz: Sequence[float] | None = None,
    ) -> None:
        """One flown decision: ``gray`` is the frame NavNet saw (its row counts the
        recording's frames), ``rgb`` the one sent for depth."""
        rr, rec = self.rr, self.rec
        self._at(t_s)
        if gray is not None:
            rec.log("camera/gray", self._jpeg(gray))
            self.frames += 1
        if rgb is not None:
            rec.log("camera/rgb", self._jpeg(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)))
        if depth_m is not None:
            mm = np.clip(np.nan_to_num(depth_m, nan=0.0, posinf=0.0), 0.0, 65.0) * DEPTH_SCALE
            rec.log("edge/depth", rr.DepthImage(mm.astype(np.uint16), meter=DEPTH_SCALE))
        if occupancy is not None:
            occ = np.asarray(occupancy, dtype=np.float32)
            rec.log("edge/occupancy", rr.BarChart(occ))
            if window is not None:
                cols = range(len(occ))[window]
                rec.log("edge/occupancy_window", rr.BarChart(
                    [1.0], abscissa=[(cols.start + cols.stop - 1) / 2.0], widths=[len(cols)],
                    color=WINDOW_COLOUR))  # fmt: skip
        for name, value in (("nav/s", s), ("nav/p", p), ("nav/v", v_m_s),
                            ("nav/yaw_rate", yaw_rate_rad_s), ("latency/e2e_ms", e2e_ms),
                            ("scheduler/bandwidth_mbit_s", bandwidth_mbit_s),
                            ("scheduler/quality", float(quality)),
                            ("caa/window_risk", window_risk)):  # fmt: skip
            if value is not None and np.isfinite(value):
                rec.log(name, rr.Scalars(float(value)))
        rec.log("scheduler/action", rr.TextLog(action or "onboard"))
        if caa_branch:
            rec.log("caa/branch", rr.TextLog(str(caa_branch)))
        if position_xyz is not None:
            rec.log("world/drone", rr.Points3D([position_xyz], radii=0.3, colors=[(30, 90, 220)]))
            self._path_xyz.append(tuple(float(v) for v in position_xyz))

    def decision_from_frame(
        self, t_s: float, rgb: np.ndarray, depth_m: np.ndarray | None, s: float, p: float,
        occupancy: np.ndarray | None, v_m_s: float, yaw_rate_rad_s: float,
        e2e_ms: float | None, extra: dict[str, Any],
    ) -> None:  # fmt: skip
        """A companion decision (its decision-log fields in ``extra``): the gray frame is
        made here, off the decision loop."""
        window = None
        if occupancy is not None and len(occupancy):
            from navcore.caa import CaaParams, occupancy_window

            window = occupancy_window(s, len(occupancy), CaaParams().drone_width_cols)
        action = extra.get("action") or extra.get("source") or "onboard"
        quality = re.search(r"@q(\d+)", action) if extra.get("source") == "edge" else None
        if extra.get("offload_reason"):
            action += f">{extra['offload_reason']}"
        self.decision(
            t_s, s=s, p=p, v_m_s=v_m_s, yaw_rate_rad_s=yaw_rate_rad_s, e2e_ms=e2e_ms,
            action=f"{action} ({extra.get('source', 'onboard')})",
            quality=int(quality.group(1)) if quality else 0,
            bandwidth_mbit_s=extra.get("bandwidth_mbit_s"),
            gray=cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), rgb=rgb if occupancy is not None else None,
            depth_m=depth_m, occupancy=occupancy, window=window,
            window_risk=extra.get("window_risk"), caa_branch=extra.get("caa_branch"),
        )  # fmt: skip

    def vlm(self, t_s: float, entity: str, text: str, level: str = "INFO") -> None:
        """A VLM line: ``entity`` ``sessions`` (trigger, verdict, outcome) or ``calls``."""
        self._at(t_s)
        self.rec.log(f"vlm/{entity}", self.rr.TextLog(text, level=level))

    def end(self, t_s: float, reason: str, path_xyz: Sequence[Sequence[float]] | None = None):
        """The end reason, and the flown path (the decisions' positions unless given)."""
        self._at(t_s)
        self.rec.log("flight/end", self.rr.TextLog(f"end: {reason}", level="WARN"))
        points = list(path_xyz) if path_xyz is not None else self._path_xyz
        if len(points) >= 2:
            self.rec.log("world/path", self.rr.LineStrips3D([points], colors=[(30, 90, 220)]),
                         static=True)  # fmt: skip

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


class BackgroundRecorder:
    """The decision loop's side: :meth:`submit` puts a call on a bounded queue and
    returns at once; a full queue drops it (counted in ``dropped``), never blocks. One
    thread runs the calls on a :class:`RecordingWriter`. ``submit_s`` totals the time
    spent in :meth:`submit` (what recording costs the decision loop)."""

    def __init__(self, writer: RecordingWriter, maxsize: int = 64) -> None:
        self.writer = writer
        self.queue: queue.Queue[tuple[Callable[..., None], tuple, dict] | None] = queue.Queue(
            maxsize
        )
        self.submitted = self.dropped = self.failed = 0
        self.submit_s = 0.0
        self._thread = threading.Thread(target=self._run, name="recording", daemon=True)
        self._thread.start()

    def submit(self, method: str, *args: Any, **kwargs: Any) -> bool:
        """Queue ``writer.<method>(*args, **kwargs)``; False when dropped."""
        t0 = time.perf_counter()
        try:
            self.queue.put_nowait((getattr(self.writer, method), args, kwargs))
            self.submitted += 1
            return True
        except queue.Full:
            self.dropped += 1
            return False
        finally:
            self.submit_s += time.perf_counter() - t0

    def _run(self) -> None:
        while (item := self.queue.get()) is not None:
            fn, args, kwargs = item
            try:
                fn(*args, **kwargs)
            except Exception as exc:  # a bad frame must not end the recording
                self.failed += 1
                if self.failed == 1:
                    log.warning("recording: %s (further failures counted)", exc)

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued (bounded by ``timeout_s``), then close the file."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                self.queue.put(None, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join(max(0.0, deadline - time.monotonic()))
        self.writer.close()
        if self.dropped or self.failed:
            log.warning("recording %s: %d decisions dropped, %d failed", self.writer.path,
                        self.dropped, self.failed)  # fmt: skip


class CompanionRecorder:
    """The real-time companion's recording (``codrone companion --record FILE``): each
    decision, as the decision log gets it, goes to a :class:`BackgroundRecorder`; the
    frame's gray conversion and the encoding run on the recording thread. The flight
    clock is wall time since the first recorded frame's capture."""

    def __init__(self, path: str | Path, maxsize: int = 64, live_url: str | None = None) -> None:
        writer = RecordingWriter(path, Path(path).stem, live_url=live_url)
        self.background = BackgroundRecorder(writer, maxsize)
        self._t0: float | None = None

    def decision(self, frame: Any, decision: Any, command: Any, latency_ms: float | None,
                 extra: dict[str, Any]) -> None:  # fmt: skip
        """Called on the decision loop: queue the decision (never blocks)."""
        if self._t0 is None:
            self._t0 = frame.t_capture_s
        self.background.submit("decision_from_frame", frame.t_capture_s - self._t0,
                               frame.rgb, getattr(frame, "depth_m", None), decision.s,
                               decision.p, decision.occupancy, command.forward_m_s,
                               command.yaw_rate_rad_s, latency_ms, extra)  # fmt: skip

    def close(self, timeout_s: float = 10.0) -> None:
        self.background.close(timeout_s)

"""The drone side of a VLM session: flight primitives become offboard position targets.

A session (``cloud_tools.session.VlmSession``, wired in by the command line) hands over
commands the safety governor has already checked: a move or turn carries its ``target``
pose — local NED position and yaw, computed from the pose at the time of the call as a
body-frame offset — and a hover its duration. This executor gives the target to the
setpoint stream and waits until the drone is within tolerance or a timeout passes. It
never sends setpoints itself: the streamer task keeps streaming the held target at its
own rate, so the stream never stalls while a session waits for the cloud.
``get_current_position`` is answered from telemetry (:meth:`position`).

The executor needs three small things, named here as Protocols so that it does not
depend on how the app is put together: a :class:`TargetSink` (hold a position target /
release it back to velocity decisions), a :class:`PoseSource` (telemetry) and a camera
(``latest()`` frames); a fourth, optional, :class:`DepthSource`, keeps CAA's depth stop
on while a primitive moves the drone.

**The obstacle stop** (:mod:`navcore.motion_stop`): at every poll of a move, the newest
occupancy grid the decision loop received from the edge — if it is fresh, younger than
``depth_max_age_s`` (0.5 s) — is checked along the direction of the remaining motion. An
obstacle inside CAA's stop distance there ends the move: the drone holds where it is and
the result says the move was stopped by an obstacle at X m, so the model can choose
another. With ``caa = "steer"`` the decision loop's last grids (each with the pose it was
seen from) are read too, and the move also stops when something would enter the drone's
box swept along it (:func:`navcore.motion_stop.swept_hit`). Turns are never stopped;
sideways, backward and vertical moves are outside the front camera's view and are not
checked (the result says so). Without fresh depth (no edge, or the edge not asked for
depth) there is no stop: logged once a session, and said in the result.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from navcore.frame import CameraFrame
from navcore.motion_stop import UNSEEN_NOTE, MotionCheck, check_motion, stop_result
from navcore.pose import Pose, is_finite, off_target, primitive_timeout_s
from navcore.steer import Grid

log = logging.getLogger(__name__)
NO_DEPTH_NOTE = "not checked for obstacles: no fresh depth from the edge"


class ExecutorError(RuntimeError):
    """The executor cannot do its part (no telemetry, no camera frame)."""


class AuthorityLost(ExecutorError):
    """Flight authority ended the session (the pilot or a failsafe took over). The
    session reads ``session_abort`` and ends as ``aborted``, quietly."""

    session_abort = True


class TargetSink(Protocol):
    def hold_target(self, target: Pose) -> None: ...  # stream this position target
    def release_target(self) -> None: ...  # back to the decision loop's velocities


class PoseSource(Protocol):
    def pose(self) -> Pose | None: ...  # newest telemetry, None when unknown


class FrameSource(Protocol):
    def latest(self) -> CameraFrame | None: ...


class DepthSource(Protocol):
    # The newest occupancy grid (DEGAGE's, from the edge) and its age in s, None if none.
    def latest_occupancy(self) -> tuple[np.ndarray, float] | None: ...


class Primitive(Protocol):
    """A governed command (``cloud_tools.governor.Command``), as far as flying it goes:
    ``deadline_s`` (this executor's clock) is when the session's budget ends."""

    name: str
    value: float | None
    target: Pose | None
    deadline_s: float


@dataclass(frozen=True)
class ExecutorParams:
    """Tolerances (m, deg), the speeds a timeout is sized from (m/s, deg/s), margin (s)."""

    position_tolerance_m: float = 0.35
    yaw_tolerance_deg: float = 2.0
    speed_m_s: float = 0.8
    yaw_rate_deg_s: float = 30.0
    timeout_margin_s: float = 4.0
    poll_s: float = 0.05
    frame_wait_s: float = 1.0
    jpeg_quality: int = 80
    depth_max_age_s: float = 0.5  # older occupancy is not used for the obstacle stop
    caa: str = "paper"  # steer: the stop also reads what closes in (navcore.steer)


class CompanionVlmExecutor:
    """Implements the session's Executor protocol on the real vehicle."""

    def __init__(
        self,
        sink: TargetSink,
        poses: PoseSource,
        camera: FrameSource,
        params: ExecutorParams | None = None,
        clock: Callable[[], float] = time.monotonic,
        allowed: Callable[[], bool] = lambda: True,
        depth: DepthSource | None = None,
    ) -> None:
        """``allowed``: whether flight authority still lets the session fly (checked at
        every poll; False raises AuthorityLost). ``depth``: the occupancy the decision loop
        last received, for the obstacle stop (None: no stop)."""
        self.sink, self.poses, self.camera = sink, poses, camera
        self.params = params or ExecutorParams()
        self.clock = clock
        self.allowed = allowed
        self.depth = depth
        self._target: Pose | None = None
        self._said_no_depth = False
        self.stops = 0  # moves cut short by an obstacle

    def _fresh_occupancy(self) -> np.ndarray | None:
        latest = self.depth.latest_occupancy() if self.depth is not None else None
        if latest is None or not latest[1] < self.params.depth_max_age_s:
            return None
        return latest[0]

    def _fresh_grids(self) -> tuple[Grid, ...] | None:
        """steer CAA: the decision loop's last grids, if the newest is fresh."""
        latest_grids = getattr(self.depth, "latest_grids", None)
        latest = latest_grids() if self.params.caa == "steer" and latest_grids else None
        if not latest or not latest[1] - latest[0][-1].t_s < self.params.depth_max_age_s:
            return None
        return latest[0]

    def _check(self, pose: Pose, target: Pose) -> MotionCheck:
        try:
            check = check_motion(pose, target, self._fresh_occupancy(),
                                 grids=self._fresh_grids(), speed_m_s=self.params.speed_m_s)
        except ValueError:  # an unusable grid is no grid
            check = check_motion(pose, target, None)
        if check.status == "no_depth" and not self._said_no_depth:
            self._said_no_depth = True
            log.warning("VLM moves fly without the obstacle stop: no depth from the edge "
                        "in the last %.1f s", self.params.depth_max_age_s)  # fmt: skip
        return check

    def _check_authority(self) -> None:
        if not self.allowed():
            raise AuthorityLost("flight authority ended the session")

    def now(self) -> float:
        return self.clock()

    def _pose(self) -> Pose:
        pose = self.poses.pose()
        if pose is None:
            raise ExecutorError("no position or heading from telemetry")
        if not is_finite(pose):  # no estimate: NaN never reaches a target or a timeout
            raise ExecutorError(f"position or heading not finite: {pose}")
        return pose

    async def hold(self) -> None:
        """Hold where the drone is now."""
        self._check_authority()
        self._target = self._pose()
        self.sink.hold_target(self._target)

    async def position(self) -> Pose:
        """The pose as telemetry has it, NaN included: the session's governor refuses to
        move from a pose that is not finite, and ends the session."""
        pose = self.poses.pose()
        if pose is None:
            raise ExecutorError("no position or heading from telemetry")
        return pose

    async def execute(self, command: Primitive) -> str:
        q = self.params
        started = self.clock()
        # Never past the session's budget, whatever the primitive's own timeout says.
        budget = getattr(command, "deadline_s", math.inf) - started
        if command.target is None:  # hover: keep holding the last target
            if self._target is None:
                await self.hold()
            seconds = min(command.value or 0.0, budget)
            if not math.isfinite(seconds):
                raise ExecutorError(f"hover of {command.value!r} s cannot end")
            while self.clock() - started < seconds:
                self._check_authority()
                await asyncio.sleep(min(q.poll_s, max(0.0, seconds - (self.clock() - started))))
            return json.dumps({"status": "done", "seconds": round(self.clock() - started, 2)})
        self._check_authority()
        start = self._pose()
        target = command.target
        if not is_finite(target):
            raise ExecutorError(f"target not finite: {target}")
        timeout = min(primitive_timeout_s(start, target, q.speed_m_s, q.yaw_rate_deg_s,
                                          q.timeout_margin_s), budget)  # fmt: skip
        if not math.isfinite(timeout):  # a timeout that never fires is no timeout
            raise ExecutorError(f"no finite timeout for {command.name}")
        self._target = target
        self.sink.hold_target(target)
        note: str | None = None
        stopped: dict[str, Any] | None = None
        status = "stopped"
        while True:
            self._check_authority()
            pose = self._pose()
            off_m, off_deg = off_target(pose, target)
            if off_m <= q.position_tolerance_m and off_deg <= q.yaw_tolerance_deg:
                status = "done"
                break
            if self.clock() - started >= timeout:
                status = "timeout"
                break
            check = self._check(pose, target)
            if check.status == "stop":
                self._target = pose  # CAA's stop: hold where the drone is
                self.sink.hold_target(pose)
                self.stops += 1
                stopped = stop_result(check)
                log.info("VLM %s stopped: obstacle at %.1f m", command.name, check.obstacle_m)
                break
            if note is None and check.status in ("unseen", "no_depth"):
                note = UNSEEN_NOTE if check.status == "unseen" else NO_DEPTH_NOTE
            await asyncio.sleep(q.poll_s)
        if stopped is None and status == "timeout" and self.clock() - started >= budget:
            status = "session_budget"  # the session's time ran out first
        result: dict[str, Any] = stopped or {"status": status}
        result.update(off_target_m=round(off_m, 2), off_heading_deg=round(off_deg, 1),
                      seconds=round(self.clock() - started, 2))  # fmt: skip
        if note is not None and stopped is None:
            result["obstacle_check"] = note
        return json.dumps(result)

    async def capture(self) -> bytes:
        """The newest frame as JPEG; waits up to ``frame_wait_s`` for a first one."""
        import cv2

        deadline = self.clock() + self.params.frame_wait_s
        frame = self.camera.latest()
        while frame is None and self.clock() < deadline:
            await asyncio.sleep(self.params.poll_s)
            frame = self.camera.latest()
        if frame is None:
            raise ExecutorError("no camera frame to send")
        bgr = frame.rgb[:, :, ::-1]
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.params.jpeg_quality])
        if not ok:
            raise ExecutorError("JPEG encoding failed")
        return buf.tobytes()

    def finish(self) -> None:
        """The session is over: the decision loop flies again."""
        self._target = None
        self._said_no_depth = False  # said once a session
        self.sink.release_target()

"""Recordings of simulated-time flights: :class:`RecordedFlight` is a
:class:`~codrone.sim.flight.SimFlight` that writes every flown decision to a ``.rrd``
file on the flight's own clock (see :mod:`companion.recording` for the entities).

The depth map recorded is the simulator's true depth of the frame (the stand-in depth
network's map is used inside the pipeline and not kept); the occupancy grid is the one
DEGAGE made for the flown decision, with CAA's window.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2

from codrone.sim.flight import FlightRecord, SimFlight
from companion.recording import RecordingWriter
from navcore import caa
from navcore.scheduler import Scheduler


def flight_name(record_key: str) -> str:
    """A file-name-safe name for one flight."""
    return "".join(c if c.isalnum() or c in "-_.+@" else "_" for c in record_key)


class _Tap:
    """Wraps the flight's pipeline: keeps each run's frame and outcome for the recorder."""

    def __init__(self, pipeline: Any) -> None:
        self.inner = pipeline
        self.last: tuple[Any, Any] | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def run(self, frame, action, t_link_s, rng):
        out = self.inner.run(frame, action, t_link_s, rng)
        self.last = (frame, out)
        return out


class RecordedFlight(SimFlight):
    """A SimFlight with a recording: ``path`` (``.rrd``), the rest as SimFlight."""

    def __init__(self, path: str | Path, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.pipeline = _Tap(self.pipeline)
        self.writer = RecordingWriter(path, recording_id=Path(path).stem)
        w = self.world
        self.writer.world(w.centreline, w.road_width_m, [
            ((o.x, o.y, o.size[2] / 2.0), o.size, o.yaw, o.kind) for o in w.obstacles])
        self._sessions = 0
        mode = self.vlm.mode if self.vlm is not None else "off"
        self.writer.vlm(0.0, "sessions", f"VLM module: {mode}")

    def _xyz(self) -> tuple[float, float, float]:
        n, e, d = self.sim.vehicle.state.position_ned.tolist()
        return (n, -e, -d)

    def decide(self, action):
        self.pipeline.last = None
        info = super().decide(action)
        self._log_vlm()
        if info is None or info.action == "vlm-session" or self.pipeline.last is None:
            return info
        frame, out = self.pipeline.last
        d = out.decision
        cmd = caa.velocity_command(self.state, self.control)
        window = risk = None
        if d.occupancy is not None and len(d.occupancy):
            prm = self.caa_params or caa.CaaParams()
            window = caa.occupancy_window(d.s, len(d.occupancy), prm.drone_width_cols)
            risk = caa.window_risk(d.s, d.occupancy, prm)
        self.writer.decision(
            info.t_flown_s, s=d.s, p=d.p, v_m_s=cmd.forward_m_s,
            yaw_rate_rad_s=cmd.yaw_rate_rad_s, e2e_ms=info.e2e_s * 1e3,
            action=info.action + (f">{info.reason}" if info.reason else "") + f" ({info.where})",
            quality=info.quality, bandwidth_mbit_s=info.bandwidth_mbit_s,
            gray=cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY),
            rgb=frame.rgb if info.depth_used else None, depth_m=frame.depth_m,
            occupancy=d.occupancy, window=window, window_risk=risk,
            caa_branch=getattr(d, "caa_branch", None) or getattr(self.state, "caa_branch", None),
            position_xyz=self._xyz(),
        )  # fmt: skip
        return info

    def _log_vlm(self) -> None:
        reports = self.vlm.stats.reports if self.vlm is not None else []
        for report in reports[self._sessions:]:
            t = report.started_s  # the executor's clock is the flight's
            self.writer.vlm(t, "sessions", f"session {report.session}: {report.trigger} -> "
                            f"{report.outcome} ({report.proposed} calls, {report.rejected} "
                            f"rejected, {report.duration_s:.1f} s)")  # fmt: skip
            for step in report.steps:
                verdict = step.get("verdict") or step.get("result") or ""
                level = "WARN" if "reject" in str(verdict).lower() else "INFO"
                self.writer.vlm(t, "calls", str(step)[:2000], level)
        self._sessions = len(reports)

    def record(self, policy: str, scheduler: str = "", trace: str = "") -> FlightRecord:
        rec = super().record(policy, scheduler, trace)
        self._log_vlm()
        self.writer.end(self.t, rec.end_reason)
        return rec

    def close(self) -> None:
        try:
            self.writer.close()
        finally:
            super().close()


def fly_recorded(path: str | Path, world, scheduler: Scheduler | None, pipeline, control,
                 time_limit_s: float = 300.0, seed: int = 0, trace: str = "",
                 timeline: list | None = None, policy_name: str = "", **kwargs: Any
                 ) -> FlightRecord:  # fmt: skip
    """:func:`codrone.sim.flight.fly_scheduled` (``scheduler`` given) or ``fly`` (a
    :class:`~codrone.sim.pipeline.PolicyPipeline`, ``scheduler`` None) with a recording
    at ``path``; ``timeline`` collects every flown decision."""
    with RecordedFlight(path, world, pipeline, control, time_limit_s, seed=seed,
                        **kwargs) as flight:  # fmt: skip
        while not flight.done:
            action = scheduler.choose(flight.features(), flight.rng) if scheduler else None
            info = flight.decide(action)
            if info is None:
                break
            if timeline is not None:
                timeline.append(info)
        if scheduler is not None:
            policy_name = "navnet" if pipeline.nav_colour == "gray" else "navnet-rgb"
        return flight.record(policy_name, scheduler.name if scheduler else "", trace)


def fly_policy_recorded(path: str | Path, world, policy, control, time_limit_s: float = 300.0,
                        decision_hz: float = 10.0, decision_latency_s: float = 0.0,
                        vlm: Any = None, **kwargs: Any) -> FlightRecord:  # fmt: skip
    """:func:`codrone.sim.flight.fly` (same arguments after ``path``) with a recording at
    ``path``: a plain ``policy`` onboard, ``vlm`` a module or its mode by name."""
    from codrone.sim.pipeline import PolicyPipeline
    from codrone.sim.vlm import sim_vlm_named

    if decision_latency_s < 0.0:
        raise ValueError("decision_latency_s must be >= 0")
    owned = sim_vlm_named(vlm, world) if isinstance(vlm, str) else None
    try:
        return fly_recorded(path, world, None, PolicyPipeline(policy, decision_latency_s),
                            control, time_limit_s, policy_name=policy.name,
                            decision_hz=decision_hz, observe=getattr(policy, "observe", None),
                            vlm=owned if isinstance(vlm, str) else vlm, **kwargs)  # fmt: skip
    finally:
        if owned is not None:
            owned.close()

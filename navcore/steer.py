"""CoDrone's CAA, ``steer``, beside the paper's (:mod:`navcore.caa`, ``paper``).

The paper's Algorithm 2 can only slow down or stop. ``steer`` reads the same occupancy
grid (DEGAGE's, column 0 = left) and adds two things:

- **Free-gap steering.** When the window at the commanded steering is blocked (risk ≥
  T_low), it looks for the free run of columns (all < T_low) nearest the commanded window
  that is wide enough for the drone plus ``margin_cols``, no farther than
  ``max_offset_cols`` away, and flies into it at ``gap_speed`` of the filtered speed: the
  gap's steering value replaces the network's in the low-pass filter, so the turn is as
  smooth as the network's. The gap is remembered as a bearing (the heading is integrated
  from the commanded yaw rate), and on the next grid the gap that still holds it wins unless
  another is nearer by more than ``hysteresis_cols``: no flipping between two gaps. When the
  commanded window is clear again the network's steering wins (``follow``). With no gap it
  is the paper's rule: > T_high stops (``stop``), else the speed halves (``slow``).
- **What closes in.** The last ``history`` grids are kept with their capture times (passed
  in: the core has no clock) and the pose integrated from the commanded speed and yaw rate.
  :func:`navcore.closing.react` lays the oldest grid's surface points over the newest's,
  reads each point's motion, and sweeps the drone's box along its arc for the asked speed,
  half of it, a stop and a back-off; the first that nothing enters is flown (``closing``).
  The VLM primitives' obstacle stop (:mod:`navcore.motion_stop`) sweeps the same box
  along the move (:func:`grid_points`).

:func:`adjust` is the one entry point: the companion's decision loop, the edge and the
simulated-time flights call it, for either mode, and record the branch that acted.
Without occupancy it is the low-pass filter alone, whatever the mode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

# Through the module: the paper's functions stay the one place Algorithm 2 lives.
from navcore import caa as paper
from navcore.caa import CaaParams, ControlParams, ControlState, window_risk
from navcore.closing import ClosingParams, Pose, advance, body_points, react, to_world
from navcore.degage import DegageParams, focal_px

Mode = Literal["paper", "steer"]
MODES: tuple[str, ...] = ("paper", "steer")
Branch = Literal["follow", "gap", "slow", "closing", "stop"]
BRANCHES: tuple[str, ...] = ("follow", "gap", "slow", "closing", "stop")


def check_mode(mode: str) -> Mode:
    if mode not in MODES:
        raise ValueError(f"caa must be one of {MODES}, got {mode!r}")
    return mode  # type: ignore[return-value]


@dataclass(frozen=True)
class SteerParams:
    """Columns of the occupancy grid, s, m/s²; ``gap_speed`` a factor in (0, 1]."""

    margin_cols: float = 6.0  # a gap is ŵ + this wide (≈ 0.15 m each side at 2.5 m)
    max_offset_cols: float = 60.0  # ≈ 27° of a 90° view: farther gaps are not steered to
    hysteresis_cols: float = 10.0
    gap_speed: float = 0.5
    history: int = 4  # grids kept (0.3 s at 10 Hz)
    history_max_age_s: float = 1.0
    brake_m_s2: float = 3.0  # under the vehicle's 4 m/s² (MPC_ACC_HOR)
    reaction_s: float = 0.3  # a decision period plus the frame-to-setpoint latency
    degage: DegageParams = field(default_factory=DegageParams)
    closing: ClosingParams = field(default_factory=ClosingParams)

    def __post_init__(self) -> None:
        for name in ("margin_cols", "max_offset_cols", "hysteresis_cols", "reaction_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if not 0.0 < self.gap_speed <= 1.0:
            raise ValueError(f"gap_speed must be in (0, 1], got {self.gap_speed}")
        if self.history < 2:
            raise ValueError("history must be >= 2")
        if not (math.isfinite(self.brake_m_s2) and self.brake_m_s2 > 0.0):
            raise ValueError(f"brake_m_s2 must be positive, got {self.brake_m_s2}")
        if not (math.isfinite(self.history_max_age_s) and self.history_max_age_s > 0.0):
            raise ValueError("history_max_age_s must be positive")


@dataclass(frozen=True)
class Grid:
    """One occupancy grid read back as clearance (m, per column), its capture time (s),
    the integrated heading then (rad) and position (m, :class:`navcore.closing.Pose`);
    ``settled_m``: the clearance with the columns that were drivable in the grid before
    set to NaN (DEGAGE's growth term reads them as touching), None when not known."""

    t_s: float
    heading_rad: float
    clearance_m: np.ndarray = field(compare=False)
    x_m: float = 0.0
    y_m: float = 0.0
    settled_m: np.ndarray | None = field(default=None, compare=False)


@dataclass(frozen=True)
class CaaState:
    """Memory between decisions: the filter; the gap steered into, as a bearing (rad, same
    frame as ``heading_rad``); the heading integrated from the commanded yaw rate; the
    time of the last decision; the last grids; the position integrated from the
    commanded speed (m, :class:`navcore.closing.Pose`)."""

    control: ControlState = ControlState()
    gap_bearing_rad: float | None = None
    heading_rad: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    t_s: float | None = None
    grids: tuple[Grid, ...] = ()


@dataclass(frozen=True)
class CaaStep:
    """One decision: the next state, the branch that acted, the window risk at the
    commanded steering (None without occupancy), the steering the filter flew, and the
    smallest time-to-contact seen (s, None when nothing closes in)."""

    state: CaaState
    branch: Branch
    risk: float | None
    s_flown: float
    ttc_s: float | None = None


def clearance_of(occupancy: np.ndarray, params: DegageParams) -> np.ndarray:
    """:func:`navcore.degage.occupancy_clearance_m` over a whole grid (vectorised)."""
    o = np.asarray(occupancy, dtype=np.float64)
    lo, hi, d_low, d_high = params.low_level, params.high_level, params.d_low_m, params.d_high_m
    low = d_low - (o - lo) / (hi - lo) * (d_low - d_high)
    near = np.clip((o - hi - 0.02) / (0.98 - hi - 0.02), 0.0, 1.0)
    return np.where(o < lo, d_low, np.where(o <= hi, low, d_high * (1.0 - near)))


def stopping_time_s(v_m_s: float, params: SteerParams) -> float:
    """How long the drone needs to stop from ``v_m_s``: reaction, then braking."""
    return params.reaction_s + max(v_m_s, 0.0) / params.brake_m_s2


def _col_angle(col: np.ndarray | float, width: int, f: float) -> np.ndarray:
    return np.arctan((np.asarray(col, dtype=np.float64) - width / 2.0) / f)


def _angle_col(angle: float, width: int, f: float) -> float:
    return width / 2.0 + f * math.tan(angle)


def remember(
    grids: Sequence[Grid],
    occupancy: Sequence[float] | np.ndarray,
    t_s: float,
    heading_rad: float = 0.0,
    params: SteerParams | None = None,
    position_m: tuple[float, float] = (0.0, 0.0),
) -> tuple[Grid, ...]:
    """``grids`` with this one added: the last ``history`` of them, none older than
    ``history_max_age_s`` and none from a later time (a clock step back forgets them)."""
    prm = params or SteerParams()
    clearance = clearance_of(np.asarray(occupancy), prm.degage)
    kept = [g for g in grids if 0.0 < t_s - g.t_s <= prm.history_max_age_s]
    settled = None
    if kept and len(kept[-1].clearance_m) == len(clearance):
        # A column's first occupied frame, and a reading nearer than anything could have
        # come since the last grid, are DEGAGE's growth term, not range.
        last = kept[-1]
        before = _turned(last, heading_rad, prm)
        moved = math.hypot(position_m[0] - last.x_m, position_m[1] - last.y_m)
        reach = moved + prm.closing.max_mover_m_s * (t_s - last.t_s)
        settled = np.where(before < prm.degage.d_low_m, np.maximum(clearance, before - reach),
                           np.nan)  # fmt: skip
    grid = Grid(t_s, heading_rad, clearance, position_m[0], position_m[1], settled)
    return (*kept[-(prm.history - 1) :], grid)


def _turned(old: Grid, heading_rad: float, params: SteerParams) -> np.ndarray:
    """``old``'s clearance at the current columns (the heading changed since; inf where
    a column looked outside the old view)."""
    width = len(old.clearance_m)
    f = focal_px(width, params.degage.hfov_deg)
    half = math.radians(params.degage.hfov_deg) / 2.0
    then = _col_angle(np.arange(width) + 0.5, width, f) + (heading_rad - old.heading_rad)
    idx = np.floor(width / 2.0 + f * np.tan(np.clip(then, -half, half))).astype(int)
    return np.where(np.abs(then) < half, old.clearance_m[np.clip(idx, 0, width - 1)], np.inf)


def find_gap(
    occupancy: np.ndarray,
    s: float,
    prev_col: float | None,
    caa_params: CaaParams,
    params: SteerParams,
) -> float | None:
    """The centre column of the gap to fly into, or None: free runs (< T_low) at least
    ŵ + margin wide, whose nearest fitting centre is within ``max_offset_cols`` of the
    commanded window's; the run holding ``prev_col`` gets ``hysteresis_cols`` of credit."""
    width = len(occupancy)
    need = caa_params.drone_width_cols + params.margin_cols
    want = (s + 1.0) / 2.0 * width
    free = np.concatenate(([False], np.asarray(occupancy) < caa_params.t_low, [False]))
    edges = np.flatnonzero(np.diff(free.astype(np.int8)))
    best: tuple[float, float] | None = None
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a < need:
            continue
        lo, hi = a + need / 2.0, b - need / 2.0
        held = prev_col is not None and a <= prev_col < b
        anchor = prev_col if held and prev_col is not None else want
        centre = min(max(anchor, lo), hi)
        offset = abs(centre - want)
        if offset > params.max_offset_cols:
            continue
        score = offset - (params.hysteresis_cols if held else 0.0)
        if best is None or score < best[0]:
            best = (score, centre)
    return None if best is None else best[1]


def adjust(
    mode: Mode,
    prev: CaaState,
    s: float,
    p: float,
    occupancy: Sequence[float] | np.ndarray | None,
    t_s: float,
    control: ControlParams,
    caa_params: CaaParams | None = None,
    params: SteerParams | None = None,
) -> CaaStep:
    """One decision of CAA in ``mode`` ("paper": Algorithm 2 exactly, :func:`navcore.caa.
    caa`; "steer": the module doc). ``t_s``: the capture time of the frame (s, any clock
    that does not jump; a step back forgets the grids). Raises ValueError on bad input."""
    if not math.isfinite(t_s):
        raise ValueError(f"t_s must be finite, got {t_s}")
    prm = params or SteerParams()
    cp = caa_params or CaaParams()
    dt = 0.0 if prev.t_s is None else t_s - prev.t_s
    grids = prev.grids if dt >= 0.0 else ()
    yaw_rate = paper.velocity_command(prev.control, control).yaw_rate_rad_s
    pose = advance(Pose(prev.x_m, prev.y_m, prev.heading_rad), prev.control.v_m_s, yaw_rate,
                   max(dt, 0.0))  # fmt: skip
    heading = pose.heading_rad
    base = replace(prev, heading_rad=heading, x_m=pose.x_m, y_m=pose.y_m, t_s=t_s, grids=grids)
    if occupancy is None or len(occupancy) == 0:
        return CaaStep(replace(base, control=paper.low_pass(prev.control, s, p, control),
                               gap_bearing_rad=None), "follow", None, s)  # fmt: skip
    occ = np.asarray(occupancy, dtype=np.float64)
    if mode == "paper":
        state = paper.caa(prev.control, s, p, occ, control, cp)
        risk = window_risk(s, occ, cp)
        branch: Branch = "follow" if risk < cp.t_low else "stop" if risk > cp.t_high else "slow"
        return CaaStep(replace(base, control=state), branch, risk, s)
    check_mode(mode)
    paper.low_pass(prev.control, s, p, control)  # the network's outputs are checked first
    risk = window_risk(s, occ, cp)
    width = len(occ)
    f = focal_px(width, prm.degage.hfov_deg)
    grids = remember(grids, occ, t_s, heading, prm, (pose.x_m, pose.y_m))
    s_fly, factor, gap_bearing, branch = s, 1.0, None, "follow"
    if risk >= cp.t_low:
        prev_col = None
        if prev.gap_bearing_rad is not None:
            rel = prev.gap_bearing_rad - heading
            if abs(rel) < math.radians(prm.degage.hfov_deg) / 2.0:
                prev_col = _angle_col(rel, width, f)
        centre = find_gap(occ, s, prev_col, cp, prm)
        if centre is not None:
            s_fly, factor, branch = 2.0 * centre / width - 1.0, prm.gap_speed, "gap"
            gap_bearing = heading + float(_col_angle(centre, width, f))
        elif risk > cp.t_high:
            factor, branch = 0.0, "stop"
        else:
            factor, branch = control.alpha, "slow"
    state = paper.low_pass(prev.control, s_fly, p, control)
    v = state.v_m_s * factor
    v_fly, ttc = _collision_course(grids, pose, prev.control.v_m_s, v, state, control, prm)
    if v_fly < v - 1e-9:
        v, branch = v_fly, "closing"
    control_state = ControlState(v_m_s=v, theta_rad=state.theta_rad)
    out = replace(base, control=control_state, gap_bearing_rad=gap_bearing, grids=grids)
    return CaaStep(out, branch, risk, s_fly, ttc)


def grid_points(grids: Sequence[Grid], params: SteerParams) -> tuple[np.ndarray, np.ndarray, float]:
    """(newest grid's points, oldest kept grid's points, both world (W, 2), the time
    between them, s): what :func:`navcore.closing.moving_points` reads motion from.
    The oldest grid is all NaN when there is only one grid or their widths differ."""
    new = grids[-1]
    pts = body_points(new.clearance_m if new.settled_m is None else new.settled_m,
                      params.degage)  # fmt: skip
    old = grids[0] if len(grids) > 1 else new
    # The older grid in full (a mover seen for a few frames has no settled reading there
    # yet), less the readings inside the box: growth spikes there match nothing real.
    old_pts = body_points(old.clearance_m, params.degage)
    old_pts[(np.abs(old_pts) <= params.closing.box_half_m).all(axis=1)] = np.nan
    if old is new or len(old.clearance_m) != len(new.clearance_m):
        old_pts = np.full_like(pts, np.nan)
    new_world = to_world(pts, Pose(new.x_m, new.y_m, new.heading_rad))
    old_world = to_world(old_pts, Pose(old.x_m, old.y_m, old.heading_rad))
    return new_world, old_world, new.t_s - old.t_s


def _collision_course(
    grids: Sequence[Grid],
    pose: Pose,
    v0_m_s: float,
    v_m_s: float,
    state: ControlState,
    control: ControlParams,
    params: SteerParams,
) -> tuple[float, float | None]:
    """:func:`navcore.closing.react` on the newest grid against the oldest one kept."""
    new_world, old_world, span_s = grid_points(grids, params)
    yaw_rate = paper.velocity_command(state, control).yaw_rate_rad_s
    return react(new_world, old_world, span_s, pose, v0_m_s, v_m_s, control.alpha,
                 yaw_rate, params.reaction_s, params.brake_m_s2, params.closing)  # fmt: skip

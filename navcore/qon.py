"""Quality of Navigation (paper, Eq. 2), measured against the simulator's true depth.

    QoN = (1 / T) Σ_t 1[ X_t(g(θ_pred)) ≥ ε ]

``X_t`` is the true metric depth at decision time t, ``θ_pred`` the commanded direction
(from an image taken at t - t_delay), ``ε`` a clearance in metres. Sim-only: a real camera
has no true depth.

The direction mapping ``g``: the commanded steering ``s`` ∈ [-1, 1] (θ_pred = (π/2)·s)
maps to the image column ``floor((s+1)/2 · w)`` (clipped to [0, w-1]), the same mapping
as CAA's window (:func:`navcore.caa.occupancy_window`), so a command is judged where
CAA looked. ``X_t(column)`` is the least true depth over that column's rows at flight
altitude (:func:`navcore.degage.column_clearance`, the DEGAGE band). ε defaults to 3 m,
about 1.5 s of flight at 2 m/s.

Pure functions plus a small accumulator; no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from navcore.degage import DegageParams, column_clearance

DEFAULT_EPS_M = 3.0


def direction_column(s: float, width: int) -> int:
    """g: steering ``s`` ∈ [-1, 1] → image column in [0, width - 1]; -1 = left edge."""
    if not math.isfinite(s):
        raise ValueError(f"s must be finite, got {s}")
    s = min(max(s, -1.0), 1.0)
    return min(int(math.floor((s + 1.0) / 2.0 * width)), width - 1)


def direction_depth(
    true_depth_m: np.ndarray, s: float, params: DegageParams | None = None
) -> float:
    """X_t(g(θ_pred)): the true clearance (m) at flight altitude in the commanded column."""
    clearance = column_clearance(np.asarray(true_depth_m, np.float32), params or DegageParams())
    return float(clearance[direction_column(s, len(clearance))])


def qon(direction_depths_m: list[float] | np.ndarray, eps_m: float = DEFAULT_EPS_M) -> float:
    """Eq. 2: the share of decisions whose commanded direction had ≥ ``eps_m`` of true
    depth; in [0, 1]. NaN when there were no decisions."""
    d = np.asarray(direction_depths_m, dtype=np.float64)
    if d.size == 0:
        return math.nan
    return float(np.mean(d >= eps_m))


def clear_at_speed(
    clearance_m: float, forward_m_s: float, eps_m: float = DEFAULT_EPS_M, horizon_s: float = 2.0
) -> bool:
    """Eq. 2's indicator with the clearance scaled to the commanded speed: the commanded
    direction has at least ``max(eps_m, forward_m_s · horizon_s)`` of true depth, so at
    3 m/s the drone must see 6 m clear, not the 3 m that almost every decision has (the
    paper's ε saturates in these worlds, docs/scheduler.md). ``horizon_s``: about the
    stopping time plus the CAA's reaction time."""
    if not (math.isfinite(forward_m_s) and horizon_s >= 0.0):
        raise ValueError(f"forward_m_s must be finite and horizon_s >= 0, got "
                         f"{forward_m_s}, {horizon_s}")  # fmt: skip
    return clearance_m >= max(eps_m, forward_m_s * horizon_s)


@dataclass
class QonMeter:
    """Accumulates X_t(g(θ_pred)) over a flight; ``value`` is the flight's QoN."""

    eps_m: float = DEFAULT_EPS_M
    params: DegageParams = field(default_factory=DegageParams)
    depths_m: list[float] = field(default_factory=list)

    def add(self, true_depth_m: np.ndarray, s: float) -> float:
        """Record one decision; returns its X_t (m)."""
        return self.add_clearance(
            column_clearance(np.asarray(true_depth_m, np.float32), self.params), s
        )

    def add_clearance(self, clearance_m: np.ndarray, s: float) -> float:
        """:meth:`add` on a column clearance already computed (``column_clearance``)."""
        x = float(clearance_m[direction_column(s, len(clearance_m))])
        self.depths_m.append(x)
        return x

    @property
    def value(self) -> float:
        return qon(self.depths_m, self.eps_m)

"""The grid flights that ``codrone bench flight --grid-flights`` and ``--families`` fly, and
how their records are compared: one place, so that the two benches agree on both."""

from __future__ import annotations

from typing import Any

# Tuning worlds (seeds 100-110 only the scheduler's training draws from), never the
# held-out evaluation seeds; fixed before any flight was timed.
GRID_METHODS = ("navnet", "codrone", "codrone-paper", "offload", "oracle-steer")
GRID_WORLDS = ("mixed", "medium")
GRID_CASES = ((101, 1.5), (106, 2.5))  # (world seed, speed m/s)
WALL_FIELDS = ("policy_compute_ms", "wall_s")  # wall-clock fields: differ run to run


def same_record(a: Any, b: Any) -> bool:
    """Equal field for field (NaN equal to NaN: an empty flight's QoN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_record(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same_record(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b or (a != a and b != b))

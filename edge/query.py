"""The query fields of ``POST /v1/navigate`` and what each may hold: the handlers of
:mod:`edge.service` check requests against them and :mod:`edge.openapi` describes them,
so the two read one definition."""

from __future__ import annotations

import math
import re

ALLOWED_FIELDS = {"drone", "t", "depth", "v", "theta"}
DRONE_ID_PATTERN = r"^[A-Za-z0-9_.:-]{1,64}$"
DRONE_ID = re.compile(DRONE_ID_PATTERN)
DEPTH_VALUES = ("0", "1", "true", "false")
# Accepted ranges of the numeric query fields: (low, high, unit). t is the capture time
# (time.time() on the drone: ≥ 0, before the year 2286); v is the drone's filtered speed
# (≥ 0; 30 m/s is beyond any drone this serves, so more is a bug or an attack); θ is its
# filtered steering angle, |θ| ≤ π/2 by construction (CAA) plus rounding slack.
RANGES: dict[str, tuple[float, float, str]] = {
    "t": (0.0, 1e10, "s"),
    "v": (0.0, 30.0, "m/s"),
    "theta": (-math.pi / 2 - 1e-6, math.pi / 2 + 1e-6, "rad"),
}

"""Bandwidth estimate from observed transfers, for the offloading decision.

Each completed exchange gives a throughput sample ``bytes / transfer time`` (Mbit/s),
where the transfer time is the exchange's wall time minus the edge's reported processing
time. The estimate is the harmonic mean of the last ``window`` samples — the robust
estimator of Pensieve's and MPC's throughput predictors (one fast outlier cannot inflate
it). A failed exchange (timeout) adds the bound ``bytes / time waited``, so a dead link
drags the estimate down instead of freezing it at its last good value.
"""

from __future__ import annotations

import math
from collections import deque


class BandwidthEstimator:
    def __init__(self, window: int = 5) -> None:
        if window < 1:
            raise ValueError("window must be >= 1")
        self._samples: deque[float] = deque(maxlen=window)
        self.transfers = 0
        self.failures = 0

    def add(self, nbytes: int, seconds: float) -> None:
        """A completed transfer of ``nbytes`` bytes that took ``seconds`` on the wire."""
        if nbytes <= 0 or not math.isfinite(seconds):
            return
        self._samples.append(8.0 * nbytes / max(seconds, 1e-4) / 1e6)
        self.transfers += 1

    def add_failure(self, nbytes: int, waited_s: float) -> None:
        """A transfer that did not finish within ``waited_s``: at most bytes / waited."""
        self.failures += 1
        if nbytes > 0 and waited_s > 0:
            self._samples.append(8.0 * nbytes / waited_s / 1e6)

    @property
    def estimate_mbit_s(self) -> float | None:
        """Harmonic mean of the recent samples (Mbit/s); None before the first one."""
        if not self._samples:
            return None
        return len(self._samples) / sum(1.0 / max(s, 1e-9) for s in self._samples)

"""Latency, once, for both runtimes: the link (a bandwidth trace + RTT) and the compute
profiles of the two places that can run a decision (the drone, the edge).

The real-time link shaper (``companion/link_shaper.py``) and the simulated-time evaluator
(``codrone/sim/flight.py``) both call :class:`LinkModel`, so one trace gives the same
delays in both. Everything here is pure: text and dicts in, numbers out; the caller
passes its clock readings (seconds since the link's start) and a seeded
``numpy.random.Generator``. Reading files is the runtimes' and the lab's business.

Link: each exchange uploads the request, the edge computes, the reply comes back::

    up   = RTT/2 + bytes_up   over the trace from t
    down = RTT/2 + bytes_down over the trace from the reply's start

"over the trace" integrates the piecewise-constant bandwidth, so a transfer that starts
in a dip speeds up when the dip ends (a start-rate model would charge a whole outage).

Traces: the Pensieve / HSDPA "cooked" format, one sample a line, ``time_s<TAB>Mbit/s``.

Compute: per model a log-normal distribution given by its median and 90th percentile
(ms), sampled per decision; a median of 0 is exactly 0 (the ``zero`` profile).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MIN_MBIT_S = 0.01  # a zero sample is an outage: 20 kB then takes 16 s, i.e. a timeout
# The edge's JSON reply: about 0.4 kB without an occupancy grid, about 2.2 kB with one
# (200 floats as text), measured on /v1/navigate replies.
REPLY_BYTES_NAV = 400
REPLY_BYTES_DEPTH = 2200
_Z90 = 1.2815515655446004  # the standard normal's 90th percentile
PROFILE_FORMAT = "codrone-compute-profile/1"
# What a device profile may list (ms per call). Onboard needs the NavNets and the JPEG
# encoders; the edge needs the NavNets, the decoders, the depth model and DEGAGE.
MODEL_KEYS = (
    "navnet_gray", "navnet_rgb", "depth", "degage", "jpeg_encode_gray", "jpeg_encode_rgb",
    "jpeg_decode_gray", "jpeg_decode_rgb", "service", "scheduler",
)  # fmt: skip
ONBOARD_REQUIRED = ("navnet_gray", "navnet_rgb", "jpeg_encode_gray", "jpeg_encode_rgb")
EDGE_REQUIRED = ("navnet_gray", "navnet_rgb", "depth", "degage", "jpeg_decode_gray",
                 "jpeg_decode_rgb")  # fmt: skip


class TraceError(ValueError):
    """A trace cannot be used; the message names the source and the line."""


class ProfileError(ValueError):
    """A compute profile cannot be used; the message names the source and the key."""


# -- bandwidth traces ---------------------------------------------------------------------
@dataclass(frozen=True)
class BandwidthTrace:
    """Samples ``times_s`` (s, non-decreasing) and ``mbit_s`` (Mbit/s, ≥ 0); the bandwidth
    holds from one sample to the next and the trace loops after ``duration_s``."""

    times_s: np.ndarray
    mbit_s: np.ndarray
    source: str = "memory"

    @functools.cached_property
    def duration_s(self) -> float:
        # Cached: the link model reads it on every transfer chunk, and a median per read
        # was a few % of a linked flight's time.
        if len(self.times_s) > 1:
            step = float(np.median(np.diff(self.times_s)))
            return float(self.times_s[-1] - self.times_s[0]) + max(step, 1e-3)
        return 1.0

    @property
    def mean_mbit_s(self) -> float:
        return float(np.mean(self.mbit_s))

    def _index(self, t_s: float) -> tuple[int, float]:
        """(sample index, seconds until the next sample) at ``t_s`` (looping)."""
        offset = (t_s % self.duration_s) + float(self.times_s[0])
        i = max(int(np.searchsorted(self.times_s, offset, side="right")) - 1, 0)
        end = (float(self.times_s[i + 1]) if i + 1 < len(self.times_s)
               else float(self.times_s[0]) + self.duration_s)  # fmt: skip
        return i, max(end - offset, 1e-9)

    def at(self, t_s: float) -> float:
        """Bandwidth (Mbit/s) at ``t_s`` seconds after the trace's start (looping)."""
        return float(self.mbit_s[self._index(t_s)[0]])


def parse_trace(text: str, source: str = "memory") -> BandwidthTrace:
    """A Pensieve/HSDPA trace from its text; raises TraceError naming ``source`` and line."""
    times: list[float] = []
    rates: list[float] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 2:
            raise TraceError(f"{source}:{n}: expected 'time_s<TAB>Mbit/s', got {line!r}")
        try:
            t, bw = float(parts[0]), float(parts[1])
        except ValueError:
            raise TraceError(f"{source}:{n}: not numbers: {line!r}") from None
        if not (math.isfinite(t) and math.isfinite(bw)) or bw < 0.0 or t < 0.0:
            raise TraceError(f"{source}:{n}: time and bandwidth must be finite and >= 0")
        if times and t < times[-1]:
            raise TraceError(f"{source}:{n}: time {t} goes back (previous {times[-1]})")
        times.append(t)
        rates.append(bw)
    if not times:
        raise TraceError(f"{source}: no samples")
    return BandwidthTrace(np.array(times), np.array(rates), source)


def format_trace(trace: BandwidthTrace) -> str:
    return "".join(f"{t:.3f}\t{b:.6f}\n" for t, b in zip(trace.times_s, trace.mbit_s, strict=True))


def synthetic_trace(
    seed: int = 0, duration_s: float = 300.0, mean_mbit_s: float = 1.5, step_s: float = 0.75
) -> BandwidthTrace:
    """A 3G-like trace: a log-normal random walk around a regime level that switches
    every ~20 s between poor (0.3×), typical (1×) and good (2×) cover, plus 1 % outages."""
    rng = np.random.default_rng(seed)
    n = max(2, int(duration_s / step_s))
    levels = np.array([0.3, 1.0, 2.0])
    regime, log_noise = 1, 0.0
    rates = np.empty(n)
    for i in range(n):
        if rng.random() < step_s / 20.0:
            regime = int(rng.integers(3))
        log_noise = 0.8 * log_noise + rng.normal(0.0, 0.25)
        rates[i] = 0.0 if rng.random() < 0.01 else levels[regime] * math.exp(log_noise)
    rates *= mean_mbit_s / max(float(rates.mean()), 1e-9)
    return BandwidthTrace(np.arange(n) * step_s, rates, f"synthetic:{seed}")


def trace_stats(trace: BandwidthTrace) -> dict[str, float]:
    """Mean, standard deviation, coefficient of variation, min and max (Mbit/s)."""
    m = trace.mbit_s
    mean = float(m.mean())
    return {"mean_mbit_s": mean, "std_mbit_s": float(m.std()),
            "cv": float(m.std() / mean) if mean > 0 else math.inf,
            "min_mbit_s": float(m.min()), "max_mbit_s": float(m.max()),
            "duration_s": trace.duration_s}  # fmt: skip


# -- the link -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Exchange:
    """One request/reply, seconds from its start: ``up_s`` until the request is at the edge,
    ``down_s`` from the reply leaving the edge to its arrival; ``total_s`` adds the edge's
    compute ``server_s``."""

    up_s: float
    server_s: float
    down_s: float

    @property
    def total_s(self) -> float:
        return self.up_s + self.server_s + self.down_s


class LinkModel:
    """Bandwidth over time from a trace, plus an RTT. ``t_s``: seconds since the link's
    start (the trace's time 0); the caller owns the clock."""

    def __init__(self, trace: BandwidthTrace, rtt_s: float = 0.04) -> None:
        if not (math.isfinite(rtt_s) and rtt_s >= 0.0):
            raise ValueError("rtt_s must be >= 0")
        self.trace, self.rtt_s = trace, rtt_s

    def bandwidth_mbit_s(self, t_s: float) -> float:
        return max(self.trace.at(t_s), MIN_MBIT_S)

    def transfer_s(self, nbytes: int, t_s: float) -> float:
        """Seconds to move ``nbytes`` starting at ``t_s`` over the piecewise-constant trace
        (no RTT)."""
        bits, t = 8.0 * max(nbytes, 0), t_s
        for _ in range(100_000):  # bounded: an all-outage trace still ends (MIN_MBIT_S)
            if bits <= 0.0:
                break
            i, left = self.trace._index(t)
            rate = max(float(self.trace.mbit_s[i]), MIN_MBIT_S) * 1e6
            if bits <= rate * left:
                return t + bits / rate - t_s
            bits -= rate * left
            t += left
        return t - t_s

    def up_delay_s(self, nbytes: int, t_s: float) -> float:
        """Half the RTT plus the request's bytes over the trace from ``t_s``."""
        return self.rtt_s / 2.0 + self.transfer_s(nbytes, t_s)

    def down_delay_s(self, nbytes: int, t_s: float) -> float:
        """Half the RTT plus the reply's bytes over the trace from ``t_s`` (when the edge
        sends it)."""
        return self.rtt_s / 2.0 + self.transfer_s(nbytes, t_s)

    def exchange_delays(self, up_bytes: int, down_bytes: int, t_s: float,
                        server_s: float = 0.0) -> tuple[float, float]:  # fmt: skip
        """(before sending, after receiving) delays in s for an exchange starting at
        ``t_s``; the reply leaves the edge ``server_s`` after the request arrived."""
        up = self.up_delay_s(up_bytes, t_s)
        return up, self.down_delay_s(down_bytes, t_s + up + server_s)

    def exchange(self, up_bytes: int, down_bytes: int, t_s: float, server_s: float) -> Exchange:
        up, down = self.exchange_delays(up_bytes, down_bytes, t_s, server_s)
        return Exchange(up, server_s, down)


def reply_bytes(depth: bool) -> int:
    return REPLY_BYTES_DEPTH if depth else REPLY_BYTES_NAV


# -- compute profiles ---------------------------------------------------------------------
@dataclass(frozen=True)
class LatencyDist:
    """Log-normal with this median and 90th percentile (ms); median 0 is exactly 0."""

    median_ms: float
    p90_ms: float
    source: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.median_ms) and math.isfinite(self.p90_ms)):
            raise ProfileError("median_ms and p90_ms must be finite")
        if self.median_ms < 0 or self.p90_ms < self.median_ms:
            raise ProfileError(f"need 0 <= median_ms <= p90_ms, got {self.median_ms}, "
                               f"{self.p90_ms}")  # fmt: skip

    @property
    def sigma(self) -> float:
        if self.median_ms <= 0 or self.p90_ms <= self.median_ms:
            return 0.0
        return math.log(self.p90_ms / self.median_ms) / _Z90

    def sample_s(self, rng: np.random.Generator) -> float:
        """One draw, in seconds."""
        if self.median_ms <= 0.0:
            return 0.0
        sigma = self.sigma
        z = float(rng.standard_normal()) if sigma > 0 else 0.0
        return self.median_ms * math.exp(sigma * z) / 1e3


@dataclass(frozen=True)
class DeviceProfile:
    """How long each model takes on one device (ms distributions), with where each number
    comes from."""

    name: str
    device: str
    models: dict[str, LatencyDist] = field(default_factory=dict)

    def has(self, key: str) -> bool:
        return key in self.models

    def sample_s(self, key: str, rng: np.random.Generator) -> float:
        try:
            return self.models[key].sample_s(rng)
        except KeyError:
            raise ProfileError(f"profile {self.name!r} has no entry {key!r}") from None

    def check(self, required: tuple[str, ...], role: str) -> DeviceProfile:
        missing = [k for k in required if k not in self.models]
        if missing:
            raise ProfileError(f"profile {self.name!r} cannot be the {role}: no {missing}")
        return self


def parse_profile(obj: Any, source: str = "memory") -> DeviceProfile:
    """A profile from its JSON object; strict: unknown keys and bad numbers are errors."""
    if not isinstance(obj, dict):
        raise ProfileError(f"{source}: a profile is a JSON object")
    extra = set(obj) - {"format", "name", "device", "models", "notes"}
    if extra:
        raise ProfileError(f"{source}: unknown keys {sorted(extra)}")
    if obj.get("format") != PROFILE_FORMAT:
        raise ProfileError(f"{source}: format must be {PROFILE_FORMAT!r}")
    models = obj.get("models")
    if not isinstance(models, dict) or not models:
        raise ProfileError(f"{source}: 'models' must be a non-empty object")
    out: dict[str, LatencyDist] = {}
    for key, entry in models.items():
        where = f"{source}: models.{key}"
        if key not in MODEL_KEYS:
            raise ProfileError(f"{where}: unknown model; choose from {MODEL_KEYS}")
        if not isinstance(entry, dict) or set(entry) - {"median_ms", "p90_ms", "source"}:
            raise ProfileError(f"{where}: needs median_ms, p90_ms and an optional source")
        try:
            out[key] = LatencyDist(float(entry["median_ms"]), float(entry["p90_ms"]),
                                   str(entry.get("source", "")))  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            raise ProfileError(f"{where}: {exc}") from None
    return DeviceProfile(str(obj.get("name", source)), str(obj.get("device", "")), out)


def profile_to_dict(profile: DeviceProfile, notes: str = "") -> dict[str, Any]:
    models = {k: {"median_ms": round(d.median_ms, 4), "p90_ms": round(d.p90_ms, 4),
                  "source": d.source} for k, d in profile.models.items()}  # fmt: skip
    out: dict[str, Any] = {"format": PROFILE_FORMAT, "name": profile.name,
                           "device": profile.device, "models": models}  # fmt: skip
    if notes:
        out["notes"] = notes
    return out


ZERO_PROFILE = DeviceProfile(
    "zero", "no compute time (the algorithmic effect alone)",
    {k: LatencyDist(0.0, 0.0, "zero by definition") for k in MODEL_KEYS},
)  # fmt: skip


@dataclass(frozen=True)
class LatencyModel:
    """The onboard device, the edge device and the link between them (None: an ideal
    link of zero delay). The zero model reproduces the zero-latency flights."""

    onboard: DeviceProfile
    edge: DeviceProfile
    link: LinkModel | None = None

    @classmethod
    def zero(cls) -> LatencyModel:
        return cls(ZERO_PROFILE, ZERO_PROFILE, None)

    def onboard_s(self, colour: str, depth: bool, rng: np.random.Generator) -> float:
        """NavNet (gray / rgb) on the drone, plus the depth model and DEGAGE when asked."""
        t = self.onboard.sample_s(f"navnet_{colour}", rng)
        if depth:
            t += self.onboard.sample_s("depth", rng) + self.onboard.sample_s("degage", rng)
        return t

    def edge_server_s(self, nav: str, jpeg: str, depth: bool, rng: np.random.Generator) -> float:
        """The edge's share: decode the ``jpeg`` (gray / rgb) frame, NavNet ``nav``, the depth
        model and DEGAGE when asked, the service's own overhead."""
        t = self.edge.sample_s(f"jpeg_decode_{jpeg}", rng)
        t += self.edge.sample_s(f"navnet_{nav}", rng)
        if depth:
            t += self.edge.sample_s("depth", rng) + self.edge.sample_s("degage", rng)
        if self.edge.has("service"):
            t += self.edge.sample_s("service", rng)
        return t

    def offload_s(
        self, nav: str, jpeg: str, depth: bool, up_bytes: int, t_s: float,
        rng: np.random.Generator,
    ) -> tuple[float, Exchange]:  # fmt: skip
        """(e2e seconds from capture, the link exchange) for an edge decision whose frame is
        captured at ``t_s`` (link time): encode onboard, send, edge compute, reply."""
        encode = self.onboard.sample_s(f"jpeg_encode_{jpeg}", rng)
        server = self.edge_server_s(nav, jpeg, depth, rng)
        if self.link is None:
            ex = Exchange(0.0, server, 0.0)
        else:
            ex = self.link.exchange(up_bytes, reply_bytes(depth), t_s + encode, server)
        return encode + ex.total_s, ex

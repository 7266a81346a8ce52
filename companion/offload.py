"""The companion's offload path: a frame to the edge, its answer back, within a deadline.

Per decision, a rule picks an :class:`OffloadAction` (:class:`navcore.scheduler.Action`)
— where (onboard or edge), whether depth is wanted, and the JPEG quality (95 / 80 / 60):
:class:`OffloadRule` is the fixed one of the ``offload`` setting, :class:`SchedulerRule`
runs a scheduler of :mod:`navcore.scheduler` (``scheduler`` setting: the shipped A2C
policy or a fixed baseline) on the state ⟨θ, p, ap, w⟩. The drone has no depth model, so
onboard + depth collapses to onboard.

:class:`EdgeClient` sends grayscale JPEG for navigation only and RGB JPEG when depth is
wanted. Every exchange is bounded by the deadline; on a timeout, a connection error, an
HTTP error or a malformed reply it raises :class:`OffloadError` with a short ``reason``,
and the decision loop flies its onboard NavNet result instead. With a
:class:`~companion.link_shaper.LinkShaper`, each exchange is delayed by the trace's
``bytes / bandwidth(t) + RTT`` of :class:`navcore.latency.LinkModel` (inside the
deadline, as a slow link would be): the upload's share before sending, the reply's from
the moment it is received — what the simulated-time evaluator charges too.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import aiohttp
import numpy as np

from companion.bandwidth import BandwidthEstimator
from companion.link_shaper import LinkShaper
from navcore.caa import ControlState
from navcore.frame import CameraFrame
from navcore.jpeg import encode_jpeg
from navcore.latency import reply_bytes
from navcore.scheduler import Action, Scheduler, StateTracker, canonical, reads_extended

log = logging.getLogger(__name__)


OffloadAction = Action  # the offload path's name for the scheduler's action


class Rule(Protocol):
    """What the decision loop asks for an action: the fixed rule or a scheduler's."""

    name: str

    def choose(
        self, theta_rad: float | None, p: float | None, bandwidth_mbit_s: float | None,
        t_s: float | None = None,
    ) -> OffloadAction: ...  # fmt: skip

    def observe(self, flown: FlownDecision) -> None: ...


@dataclass(frozen=True)
class FlownDecision:
    """What the extended scheduler state reads of a flown decision: its speed command
    (m/s), the window risk of its occupancy grid when depth assisted it, its frame's
    novelty score when one was computed, and when it was flown (the loop's clock, s)."""

    speed_m_s: float
    t_s: float
    window_risk: float | None = None
    novelty: float | None = None


class OffloadRule:
    """The fixed rule: always the configured action (``onboard``, ``edge``, ``edge+depth``)."""

    name = "fixed"

    def __init__(self, rule: str, quality: int = 95) -> None:
        if rule not in ("onboard", "edge", "edge+depth"):
            raise ValueError(f"unknown offload rule {rule!r}")
        self.action = OffloadAction("onboard" if rule == "onboard" else "edge",
                                    rule == "edge+depth", quality)  # fmt: skip
        self.tracker = StateTracker()

    def choose(
        self, theta_rad: float | None, p: float | None, bandwidth_mbit_s: float | None,
        t_s: float | None = None,
    ) -> OffloadAction:  # fmt: skip
        """The action for this decision from the scheduler's state (unused here)."""
        return self.action

    def observe(self, flown: FlownDecision) -> None:
        """Nothing to remember: the rule is fixed."""


class SchedulerRule:
    """A scheduler of :mod:`navcore.scheduler` on the state it keeps: each call gives the
    last flown decision's θ (rad) and p, and the bandwidth reading (Mbit/s); ``observe``
    gives the rest of the extended state (speed command, depth reply's risk and time,
    novelty), as the simulated-time flight feeds it."""

    def __init__(self, scheduler: Scheduler, seed: int = 0) -> None:
        self.scheduler, self.name = scheduler, scheduler.name
        self.extended = reads_extended(scheduler)
        self.tracker = StateTracker()
        self._rng = np.random.default_rng(seed)

    def choose(
        self, theta_rad: float | None, p: float | None, bandwidth_mbit_s: float | None,
        t_s: float | None = None,
    ) -> OffloadAction:  # fmt: skip
        """``t_s``: now, on :meth:`observe`'s clock (the depth reply's age)."""
        if theta_rad is not None and p is not None:
            self.tracker.update(theta_rad, p)
        self.tracker.observe_bandwidth(bandwidth_mbit_s)
        action = self.scheduler.choose(self.tracker.features(t_s), self._rng)
        return canonical(action, onboard_depth=False)  # no depth model on the drone

    def observe(self, flown: FlownDecision) -> None:
        t = self.tracker
        t.observe_speed(flown.speed_m_s)
        if flown.novelty is not None:
            t.observe_novelty(flown.novelty)
        if flown.window_risk is not None:
            t.observe_depth(flown.window_risk, flown.t_s)


class OffloadError(Exception):
    """The edge gave no usable answer in time; ``reason`` is a short label for logs
    and counters: timeout, connection, http_<status>, bad_reply."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason, self.detail = reason, detail


@dataclass(frozen=True)
class EdgeReply:
    s: float
    p: float
    occupancy: np.ndarray | None
    command: dict
    timings_ms: dict
    batch_size: int
    bytes_up: int
    bytes_down: int
    elapsed_s: float  # request start → reply parsed, shaping included


@dataclass
class OffloadStats:
    sent: int = 0
    answered: int = 0
    fallbacks: dict[str, int] = field(default_factory=dict)

    def fallback(self, reason: str) -> None:
        self.fallbacks[reason] = self.fallbacks.get(reason, 0) + 1


def encode_frame(frame: CameraFrame, action: OffloadAction) -> bytes:
    """RGB JPEG when depth is wanted, else grayscale (a third of the pixels to send)."""
    import cv2

    image = frame.rgb if action.depth else cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
    return encode_jpeg(image, action.quality)


def parse_reply(
    body: object, width: int, want_depth: bool
) -> tuple[float, float, np.ndarray | None]:
    """Validate the edge's JSON: s ∈ [-1, 1], p ∈ [0, 1], occupancy of ``width`` values
    in [0, 1] when depth was asked for. Raises OffloadError("bad_reply")."""
    try:
        if not isinstance(body, dict):
            raise TypeError(f"reply is {type(body).__name__}, not an object")
        s, p = float(body["s"]), float(body["p"])
        occ = body.get("occupancy")
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        # OverflowError: an integer too large for a float (a hostile edge's "s": 10**400).
        raise OffloadError("bad_reply", f"missing s / p: {str(exc)[:80]}") from None
    if not (math.isfinite(s) and -1.0 <= s <= 1.0 and math.isfinite(p) and 0.0 <= p <= 1.0):
        raise OffloadError("bad_reply", f"s={s}, p={p} out of range")
    if not want_depth:
        return s, p, None
    try:
        grid = np.asarray(occ, dtype=np.float32)
    except (TypeError, ValueError, OverflowError):
        raise OffloadError("bad_reply", "occupancy is not a list of numbers") from None
    if grid.shape != (width,) or not np.all(np.isfinite(grid)) or grid.min() < 0 or grid.max() > 1:
        raise OffloadError("bad_reply", f"occupancy must be {width} values in [0, 1]")
    return s, p, grid


def _reply_extras(payload: dict) -> tuple[dict, float, int, dict]:
    """The reply's optional fields (timings, batch size, command), checked: a garbled one
    is a bad reply, never an exception out of the client nor a NaN in the bandwidth
    estimate. Returns (timings_ms, server time s, batch size, command)."""
    try:
        timings = payload.get("timings_ms") or {}
        server_s = float(timings.get("total", 0.0)) / 1e3 if isinstance(timings, dict) else 0.0
        batch = int(payload.get("batch_size") or 1)
        command = payload.get("command") or {}
    except (TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise OffloadError("bad_reply", f"timings_ms / batch_size: {exc}") from None
    if not (math.isfinite(server_s) and server_s >= 0.0) or batch < 1:
        raise OffloadError("bad_reply", f"timings_ms.total={server_s * 1e3}, batch_size={batch}")
    return timings if isinstance(timings, dict) else {}, server_s, batch, command


class EdgeClient:
    """One aiohttp session to the edge; ``navigate`` is the only call."""

    def bandwidth_reading(self) -> float | None:
        """w_t for the scheduler: the link's rate as the modem would report it (under
        emulation, the shaper's trace now), else the transfer-based estimate."""
        if self.shaper is not None:
            return self.shaper.bandwidth_mbit_s(time.monotonic() - self._t0)
        return self.estimator.estimate_mbit_s

    def __init__(
        self,
        url: str,
        token: str = "",
        drone_id: str = "drone-1",
        shaper: LinkShaper | None = None,
        estimator: BandwidthEstimator | None = None,
    ) -> None:
        self.url = url.rstrip("/") + "/v1/navigate"
        self.token, self.drone_id, self.shaper = token, drone_id, shaper
        self.estimator = estimator or BandwidthEstimator()
        self.stats = OffloadStats()
        self._session: aiohttp.ClientSession | None = None
        self._t0 = time.monotonic()

    def restart_link_clock(self) -> None:
        """The shaper's trace starts again from its time 0 (navigation starts: the
        simulated-time flight reads its trace from the flight's start too)."""
        self._t0 = time.monotonic()

    async def start(self) -> None:
        if self._session is None:
            headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
            # A small pool, fresh connections after an edge restart: no stale keep-alives.
            connector = aiohttp.TCPConnector(limit=4, keepalive_timeout=5.0)
            self._session = aiohttp.ClientSession(headers=headers, connector=connector)
            self._t0 = time.monotonic()

    async def close(self) -> None:
        if self._session is not None:
            await self._session.close()
            self._session = None

    async def navigate(
        self, frame: CameraFrame, action: OffloadAction, deadline_s: float,
        prev: ControlState | None = None,
    ) -> EdgeReply:  # fmt: skip
        """Send ``frame`` and wait for the answer, all within ``deadline_s`` seconds."""
        if self._session is None:
            raise OffloadError("connection", "client not started")
        t_start = time.monotonic()
        body = await asyncio.to_thread(encode_frame, frame, action)
        self.stats.sent += 1
        try:
            left = deadline_s - (time.monotonic() - t_start)
            async with asyncio.timeout(left):
                reply = await self._exchange(frame, action, body, prev, t_start, deadline_s)
        except TimeoutError:
            self.estimator.add_failure(len(body), time.monotonic() - t_start)
            raise OffloadError("timeout", f"no answer within {deadline_s * 1e3:.0f} ms") from None
        except aiohttp.ClientResponseError as exc:
            raise OffloadError(f"http_{exc.status}", exc.message) from None
        except (aiohttp.ClientError, OSError) as exc:
            raise OffloadError("connection", str(exc) or type(exc).__name__) from None
        self.stats.answered += 1
        return reply

    async def _exchange(
        self, frame: CameraFrame, action: OffloadAction, body: bytes,
        prev: ControlState | None, t_start: float, deadline_s: float,
    ) -> EdgeReply:  # fmt: skip
        params = {"drone": self.drone_id, "t": f"{frame.t_capture_s:.6f}",
                  "depth": "1" if action.depth else "0"}  # fmt: skip
        if prev is not None:
            params.update(v=f"{prev.v_m_s:.6f}", theta=f"{prev.theta_rad:.6f}")
        # The link model's delays (navcore.latency): the request's share now, the reply's
        # from the moment it is here (the edge's time in between is real).
        if self.shaper is not None:
            await asyncio.sleep(self.shaper.up_delay_s(len(body), time.monotonic() - self._t0))
        assert self._session is not None
        # What is left of the deadline, so the edge drops the request once nobody waits.
        left_ms = max(0.0, deadline_s - (time.monotonic() - t_start)) * 1e3
        headers = {"Content-Type": "image/jpeg", "Codrone-Deadline-Ms": f"{left_ms:.0f}"}
        async with self._session.post(self.url, data=body, params=params, headers=headers) as resp:
            raw = await resp.read()
            if resp.status != 200:
                raise OffloadError(f"http_{resp.status}", raw[:200].decode("utf-8", "replace"))
            try:
                payload = await resp.json(content_type=None)
            except ValueError:
                raise OffloadError("bad_reply", "not JSON") from None
        if self.shaper is not None:
            # Charged at the model's reply size, so both runtimes charge the same bytes.
            down = self.shaper.down_delay_s(reply_bytes(action.depth), time.monotonic() - self._t0)
            await asyncio.sleep(down)
        s, p, occupancy = parse_reply(payload, frame.rgb.shape[1], action.depth)
        elapsed = time.monotonic() - t_start
        timings, server_s, batch, command = _reply_extras(payload)
        self.estimator.add(len(body) + len(raw), max(elapsed - server_s, 1e-4))
        return EdgeReply(s, p, occupancy, command, timings, batch, len(body), len(raw), elapsed)

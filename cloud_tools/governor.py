"""The safety governor: what of a model's reply is allowed to move the drone.

Pure: no I/O, no clock (the time comes in as ``now_s``), no globals, so the real-time
session and the simulated-time evaluator use the very same checks. Every proposed call
goes through :meth:`Governor.review`, which answers a :class:`Verdict`:

- the name must be one of :data:`cloud_tools.tools.TOOL_NAMES` (allow-list);
- the arguments must decode (JSON text or an object) to exactly the tool's one argument,
  a finite number > 0 (``get_current_position`` takes none);
- values beyond the limits are clamped (≤ 3 m a move, ≤ 180° a turn, ≤ 5 s a hover);
- a move whose target leaves the geofence — a horizontal radius around the pose at the
  session's start, and an altitude band around the start altitude within a hard floor
  and ceiling (``min_altitude_m``, ``max_altitude_m``: absolute, so sessions one after
  another cannot climb) — is rejected, not shortened: the model learns why and chooses
  again;
- a pose that is not finite (no position estimate: NaN) fails closed: every move and turn
  is rejected, and ``pose_ok`` tells the session to end;
- per session at most ``max_calls`` proposals and ``max_session_s`` seconds, and at most
  ``rate_calls`` proposals in any ``rate_window_s`` (a reply with fifty calls in it is
  cut short).

A rejected call's ``reason`` goes back to the model as the tool's result.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

from cloud_tools.tools import ARGUMENT, GET_POSITION, HOVER, MOVES, TOOL_NAMES, TURNS, ToolCall
from navcore.pose import Pose

__all__ = ["ArgumentError", "Command", "Governor", "GovernorLimits", "Pose", "Verdict"]


@dataclass(frozen=True)
class GovernorLimits:
    """Clamps (m, deg, s), geofence (m), budgets (calls, s) and rate limit (calls per s)."""

    max_move_m: float = 3.0
    max_turn_deg: float = 180.0
    max_hover_s: float = 5.0
    geofence_radius_m: float = 12.0  # horizontal, from the session's start
    altitude_below_m: float = 1.0  # band below the start altitude
    altitude_above_m: float = 2.0  # band above the start altitude
    min_altitude_m: float = 0.8  # hard floor above home, whatever the start altitude
    max_altitude_m: float = 6.0  # hard ceiling above home, whatever the start altitude
    max_calls: int = 20  # proposals per session, rejected ones included
    max_session_s: float = 60.0
    rate_calls: int = 4
    rate_window_s: float = 2.0  # a model round takes longer: only a burst in one reply hits it

    def __post_init__(self) -> None:
        positive = ("max_move_m", "max_turn_deg", "max_hover_s", "geofence_radius_m",
                    "max_session_s", "rate_window_s")  # fmt: skip
        for name in positive:
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be a finite number > 0")
        if self.max_calls < 1 or self.rate_calls < 1:
            raise ValueError("max_calls and rate_calls must be >= 1")
        band = (self.altitude_below_m, self.altitude_above_m, self.min_altitude_m,
                self.max_altitude_m)  # fmt: skip
        if not all(math.isfinite(x) and x >= 0.0 for x in band):
            raise ValueError("the altitude band and its floor and ceiling must be finite, >= 0")
        if not self.min_altitude_m < self.max_altitude_m:
            raise ValueError("min_altitude_m must be below max_altitude_m")


@dataclass(frozen=True)
class Command:
    """A call the governor let through: ``value`` after the clamps (m, deg or s; None for
    ``get_current_position``), ``target`` the pose a move or turn flies to."""

    name: str
    value: float | None
    target: Pose | None
    call_id: str = ""
    deadline_s: float = math.inf  # the session's clock: the session's budget ends then


@dataclass(frozen=True)
class Verdict:
    """The governor's answer to one proposed call: ``command`` is None when rejected;
    ``reason`` says why it was rejected or clamped ("" when applied as proposed)."""

    call: ToolCall
    command: Command | None
    reason: str

    @property
    def applied(self) -> bool:
        return self.command is not None

    def record(self) -> dict[str, Any]:
        """A JSON-safe summary for the call log (the arguments as text, so anything the
        model sent can be written)."""
        args = self.call.arguments
        try:
            args_text = args if isinstance(args, str) else json.dumps(args, allow_nan=True)
        except (TypeError, ValueError, RecursionError):
            args_text = _text(args, 500)
        out: dict[str, Any] = {
            "name": _text(self.call.name, 80),
            "arguments": args_text[:500],
            "call_id": _text(self.call.call_id, 80),
            "verdict": "applied" if self.command else "rejected",
            "reason": self.reason,
        }
        if self.command is not None:
            out["value"] = self.command.value
            if self.command.target is not None:
                t = self.command.target
                out["target"] = [round(t.north_m, 3), round(t.east_m, 3),
                                 round(t.down_m, 3), round(t.yaw_deg, 2)]  # fmt: skip
        return out


def _text(value: Any, limit: int) -> str:
    """``value`` as text for the log, whatever it is (an int too long to print, too)."""
    try:
        return (value if isinstance(value, str) else repr(value))[:limit]
    except Exception:  # noqa: BLE001 - anything the model sent must be loggable
        return f"<{type(value).__name__} that cannot be printed>"


def pose_finite(pose: Pose) -> bool:
    return all(math.isfinite(x) for x in (pose.north_m, pose.east_m, pose.down_m, pose.yaw_deg))


class ArgumentError(ValueError):
    """The arguments of a call are not what its schema says."""


def _no_constants(name: str) -> float:
    raise ArgumentError(f"{name} is not a number JSON allows")


def decode_arguments(name: str, arguments: Any) -> float | None:
    """The one number a call carries (None for ``get_current_position``).

    ``arguments`` is a JSON object as text or already decoded. Raises ArgumentError on
    anything else: invalid JSON, NaN / Infinity, not an object, missing or extra keys, a
    value that is not a finite number > 0 (booleans are not numbers here).
    """
    if isinstance(arguments, str):
        text = arguments.strip()
        if text == "" and name == GET_POSITION:
            return None
        try:
            arguments = json.loads(text, parse_constant=_no_constants)
        except ArgumentError:
            raise
        except (ValueError, RecursionError) as exc:  # ValueError: a 5,000-digit integer too
            raise ArgumentError(f"arguments are not valid JSON: {str(exc)[:120]}") from None
    if arguments is None and name == GET_POSITION:
        return None
    if not isinstance(arguments, dict):
        raise ArgumentError(f"arguments must be a JSON object, got {type(arguments).__name__}")
    expected = ARGUMENT.get(name)
    keys = set(arguments)
    if expected is None:
        if keys:
            raise ArgumentError(f"{name} takes no arguments, got {sorted(map(str, keys))}")
        return None
    if keys != {expected}:
        raise ArgumentError(f"{name} takes exactly {{{expected!r}: number}}, got keys "
                            f"{sorted(map(str, keys))}")  # fmt: skip
    value = arguments[expected]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ArgumentError(f"{expected} must be a number, got {type(value).__name__}")
    try:
        number = float(value)
    except OverflowError:
        raise ArgumentError(f"{expected} is too large") from None
    if not math.isfinite(number):
        raise ArgumentError(f"{expected} must be finite")
    if number <= 0.0:
        raise ArgumentError(f"{expected} must be > 0 (use the opposite tool to go the other way)")
    return number


def wrap_deg(angle: float) -> float:
    """An angle in degrees, wrapped to (-180, 180]."""
    a = math.fmod(angle, 360.0)
    if a > 180.0:
        a -= 360.0
    elif a <= -180.0:
        a += 360.0
    return a


def move_target(pose: Pose, name: str, metres: float) -> Pose:
    """The pose after a body-frame move of ``metres`` (heading kept)."""
    fwd, right, down = (metres * c for c in MOVES[name])
    yaw = math.radians(pose.yaw_deg)
    return replace(
        pose,
        north_m=pose.north_m + fwd * math.cos(yaw) - right * math.sin(yaw),
        east_m=pose.east_m + fwd * math.sin(yaw) + right * math.cos(yaw),
        down_m=pose.down_m + down,
    )


class Governor:
    """The checks of one session. Start it with the pose at the session's start."""

    def __init__(self, limits: GovernorLimits, start: Pose, started_s: float) -> None:
        self.limits = limits
        self.start = start
        self.started_s = started_s
        self.proposals = 0
        self._recent: deque[float] = deque()

    def time_left_s(self, now_s: float) -> float:
        return self.limits.max_session_s - (now_s - self.started_s)

    def budget_spent(self, now_s: float) -> str | None:
        """Why the session must end now ("calls" or "seconds"), or None."""
        if self.proposals >= self.limits.max_calls:
            return "calls"
        if self.time_left_s(now_s) <= 0.0:
            return "seconds"
        return None

    @property
    def deadline_s(self) -> float:
        """When the session's time budget ends, on the session's clock."""
        return self.started_s + self.limits.max_session_s

    def review(self, call: ToolCall, pose: Pose, now_s: float) -> Verdict:
        """Check one proposed call at pose ``pose`` and time ``now_s`` (s, the session's
        clock). Never raises on any reply content."""
        try:
            verdict = self._review(call, pose, now_s)
        except Exception as exc:  # noqa: BLE001 - the contract: reply content never raises
            return Verdict(call, None, f"rejected: the call cannot be read ({type(exc).__name__})")
        if verdict.command is not None:
            verdict = replace(verdict, command=replace(verdict.command, deadline_s=self.deadline_s))
        return verdict

    def pose_ok(self, pose: Pose) -> bool:
        """Whether moves can be governed from ``pose`` (and the start): both finite."""
        return pose_finite(pose) and pose_finite(self.start)

    def _review(self, call: ToolCall, pose: Pose, now_s: float) -> Verdict:
        lim = self.limits
        spent = self.budget_spent(now_s)
        self.proposals += 1
        if spent is not None:
            return Verdict(call, None, f"rejected: the session's {spent} budget is spent")
        while self._recent and self._recent[0] <= now_s - lim.rate_window_s:
            self._recent.popleft()
        if len(self._recent) >= lim.rate_calls:
            return Verdict(call, None, f"rejected: rate limit, at most {lim.rate_calls} calls "
                                       f"in {lim.rate_window_s:g} s")  # fmt: skip
        self._recent.append(now_s)
        name = call.name
        if not isinstance(name, str) or name not in TOOL_NAMES:
            shown = name[:40] if isinstance(name, str) else type(name).__name__
            return Verdict(call, None, f"rejected: unknown tool {shown!r}; the tools are "
                                       f"{', '.join(TOOL_NAMES)}")  # fmt: skip
        try:
            value = decode_arguments(name, call.arguments)
        except ArgumentError as exc:
            return Verdict(call, None, f"rejected: {exc}")
        if value is None:
            return Verdict(call, Command(name, None, None, call.call_id), "")
        limit = (lim.max_move_m if name in MOVES else lim.max_turn_deg if name in TURNS
                 else lim.max_hover_s)  # fmt: skip
        reason = ""
        if value > limit:
            unit = ARGUMENT[name]
            reason = f"clamped: {value:g} {unit} is more than the {limit:g} {unit} allowed"
            value = limit
        if name == HOVER:
            return Verdict(call, Command(name, value, None, call.call_id), reason)
        if not self.pose_ok(pose):
            return Verdict(call, None, "rejected: the drone's position or heading is unknown "
                                       "(not a finite number)")  # fmt: skip
        if name in TURNS:
            target = replace(pose, yaw_deg=wrap_deg(pose.yaw_deg + TURNS[name] * value))
            return Verdict(call, Command(name, value, target, call.call_id), reason)
        target = move_target(pose, name, value)
        outside = self._outside(target)
        if outside:
            return Verdict(call, None, f"rejected: {outside}")
        return Verdict(call, Command(name, value, target, call.call_id), reason)

    def _outside(self, target: Pose) -> str:
        lim, s = self.limits, self.start
        if not (pose_finite(target) and pose_finite(s)):
            return "the drone's position is unknown (not a finite number)"
        d = math.hypot(target.north_m - s.north_m, target.east_m - s.east_m)
        if not d <= lim.geofence_radius_m:  # written so that NaN is outside
            return (
                f"the move would end {d:.1f} m from where the session started; the "
                f"geofence allows {lim.geofence_radius_m:g} m"
            )
        low = max(lim.min_altitude_m, s.altitude_m - lim.altitude_below_m)
        high = min(lim.max_altitude_m, s.altitude_m + lim.altitude_above_m)
        if not low - 1e-9 <= target.altitude_m <= high + 1e-9:
            return (
                f"the move would end at {target.altitude_m:.1f} m altitude; the allowed "
                f"band is {low:.1f} to {high:.1f} m"
            )
        return ""

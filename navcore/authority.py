"""Flight authority: one state machine decides when the companion may command the vehicle.

The pilot always wins. The companion takes authority only on an explicit operator action
(the operator arms and switches to OFFBOARD, or gives a start command while the vehicle is
disarmed on the ground) and gives it up the moment the autopilot reports a mode the
companion did not ask for. From then on only a new operator action re-engages it.

States (``State``)::

    parked ──start command (disarmed, on the ground)──▶ taking_off ──OFFBOARD seen──▶ engaged
    parked / handed_over ──operator: armed, in the air, switched to OFFBOARD──▶ engaged
    engaged ──decisions older than stale_zero_s──▶ guard_zero ──older than stale_hold_s──▶
        guard_hold (the companion asks for its own Hold) ──fresh decisions, still Hold──▶
        engaged (re-enters OFFBOARD)
    any flown state ──a mode the companion did not ask for──▶ handed_over
    flown state ──stop──▶ landing ──landed and disarmed──▶ done
    any ──no autopilot──▶ link_lost ──back and checked──▶ handed_over (in the air) | parked

The machine is pure: no clock (every call gets ``now_s``), no I/O, no asyncio. It answers
two questions: ``step`` — which mode command to send now, if any (one at a time; the
driver reports the outcome with ``command_done``) — and ``stream`` — what the setpoint
stream sends this tick. The driver re-reads the vehicle and calls ``confirm`` right
before it sends a command, so a command decided a moment ago is dropped if the pilot has
moved since: every mode command goes out only from a mode the companion set, and a mode
it did not set hands over.

A VLM session (the cloud module, later) is a flag on the flown states: ``begin_vlm_session``
while engaged; any loss of authority ends it and records why in ``vlm_ended_because``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

OFFBOARD, HOLD, LAND, TAKEOFF = "OFFBOARD", "HOLD", "LAND", "TAKEOFF"
_NO_INFO = (None, "UNKNOWN")  # a mode reading that tells nothing


class State(Enum):
    PARKED = "parked"  # no authority; waiting for the operator
    TAKING_OFF = "taking_off"  # a start command: arm, take off, enter OFFBOARD
    ENGAGED = "engaged"  # OFFBOARD, decisions flown
    GUARD_ZERO = "guard_zero"  # OFFBOARD, decisions stale: zero velocity
    GUARD_HOLD = "guard_hold"  # decisions staler still: the companion's own Hold
    HANDED_OVER = "handed_over"  # a mode the companion did not ask for: pilot or failsafe
    LANDING = "landing"  # stop while the companion had authority: Hold, land, disarm
    LINK_LOST = "link_lost"  # no autopilot: nothing is sent
    DONE = "done"  # stopped: the process may exit


FLOWN = frozenset({State.ENGAGED, State.GUARD_ZERO, State.GUARD_HOLD})
OWNED = FLOWN | {State.TAKING_OFF, State.LANDING}  # states in which the companion commands


class Stream(Enum):
    NONE = "none"  # send nothing (no autopilot, or stopped)
    ZERO = "zero"  # zero velocity: keeps PX4's offboard precondition, moves nothing
    DECISIONS = "decisions"  # the newest decision's command


class Command(Enum):
    ARM = "arm"
    TAKEOFF = "takeoff"
    START_OFFBOARD = "start_offboard"
    HOLD = "hold"  # leave offboard: PX4 Hold
    LAND = "land"
    DISARM = "disarm"


_EXPECTED_MODE = {Command.START_OFFBOARD: OFFBOARD, Command.HOLD: HOLD, Command.LAND: LAND}
_NEXT_TAKEOFF_STEP = {Command.ARM: Command.TAKEOFF, Command.TAKEOFF: Command.START_OFFBOARD}


@dataclass(frozen=True)
class VehicleView:
    """What the autopilot reported last. ``link_up``: heartbeat fresh and start-up checks
    passed; ``mode``: the flight mode's name (``"OFFBOARD"``, ``"HOLD"``, ...)."""

    link_up: bool
    armed: bool | None
    in_air: bool | None
    mode: str | None


@dataclass(frozen=True)
class AuthorityLimits:
    """Seconds. ``mode_confirm_s``: how long a commanded mode may take to show in
    telemetry; ``retry_s``: wait before a failed guard command is tried again."""

    stale_zero_s: float = 0.3
    stale_hold_s: float = 2.0
    mode_confirm_s: float = 3.0
    retry_s: float = 1.0
    auto_disarm_s: float = 5.0  # on the ground after landing, before disarming ourselves
    landing_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if not 0.0 < self.stale_zero_s < self.stale_hold_s:
            raise ValueError("need 0 < stale_zero_s < stale_hold_s")
        if min(self.mode_confirm_s, self.retry_s, self.auto_disarm_s) <= 0.0:
            raise ValueError("mode_confirm_s, retry_s and auto_disarm_s must be positive")


@dataclass(frozen=True)
class Transition:
    t_s: float
    before: State
    after: State
    why: str


class FlightAuthority:
    """The state machine. Read ``state``, ``pending`` (the command in flight) and
    ``transitions`` (the newest 200, for logs and tests)."""

    def __init__(self, limits: AuthorityLimits | None = None) -> None:
        self.limits = limits or AuthorityLimits()
        self.state = State.PARKED
        self.pending: Command | None = None
        self.transitions: deque[Transition] = deque(maxlen=200)
        self.transition_count = 0  # all transitions so far (the deque keeps the newest)
        self.vlm_session = False
        self.vlm_ended_because: str | None = None
        self._stop = False
        self._flown_since = 0.0  # decisions older than this do not count after engaging
        self._expect: str | None = None  # the mode a command asked for, not yet seen
        self._expect_by = 0.0
        self._hold_seen = False  # guard_hold: our Hold has shown in telemetry
        self._retry_at = 0.0
        self._takeoff_step: Command | None = None  # the next takeoff command
        self._takeoff_seen = False  # the autopilot has shown TAKEOFF
        self._start_mode: str | None = None  # the mode the start command found on the ground
        self._on_ground_since: float | None = None
        self._landing_since = 0.0
        # After a hand-over the operator re-engages by switching to OFFBOARD: that must be
        # a switch seen happening, not an OFFBOARD left over from before.
        self._offboard_is_stale = True

    # -- queries ------------------------------------------------------------------------
    def stream(self, decision_age_s: float, now_s: float, mode: str | None = None) -> Stream:
        """What the setpoint stream sends now. Pure and cheap: called every stream tick.
        ``mode``: the vehicle's mode as reported now, where known; a mode other than
        OFFBOARD streams zero at once, before the next ``step`` hands over."""
        if self.state in (State.LINK_LOST, State.DONE):
            return Stream.NONE
        if mode not in _NO_INFO and mode != OFFBOARD:
            return Stream.ZERO
        if self.state in FLOWN and self._age(decision_age_s, now_s) <= self.limits.stale_zero_s:
            return Stream.DECISIONS
        return Stream.ZERO

    @property
    def owns_vehicle(self) -> bool:
        return self.state in OWNED

    def permits(self, command: Command, v: VehicleView) -> bool:
        """Whether ``command`` (decided by ``step``) may still be sent, given a fresh view.
        Every mode command is checked against the mode the vehicle is in now: it goes out
        only from a mode the companion set (or, before takeoff, the one it started from)."""
        if command is not self.pending or self.state not in OWNED or not v.link_up:
            return False
        if command is Command.START_OFFBOARD:
            # Only from a Hold that is ours (the guard's, or the one takeoff ends in), never
            # from a mode the pilot chose.
            ours = (HOLD,) if self.state is State.GUARD_HOLD else (HOLD, TAKEOFF)
            return v.mode in ours
        if command is Command.HOLD:
            return v.mode == OFFBOARD  # the guard's or the landing's Hold leaves our OFFBOARD
        if command is Command.LAND:
            return v.mode in (OFFBOARD, HOLD)
        if command is Command.ARM:
            return v.armed is False and v.in_air is False and v.mode == self._start_mode
        if command is Command.TAKEOFF:
            # Armed on the ground, still in the mode the start command found: a switch
            # between ARM and TAKEOFF is the pilot's.
            return v.in_air is False and v.mode == self._start_mode  # armed shows late
        if command is Command.DISARM:
            return v.in_air is False
        return True

    def confirm(self, command: Command, v: VehicleView, now_s: float) -> bool:
        """``permits``, right before the send; a mode the companion did not set hands over
        (the command is not sent). Returns whether to send."""
        if self.permits(command, v):
            return True
        if (
            command is self.pending
            and self.state in OWNED
            and v.link_up
            and not (v.mode in _NO_INFO or self._mode_is_ours(v.mode))
        ):
            was_landing = self.state is State.LANDING
            self._give_up(now_s, f"{v.mode} before {command.value} was sent: handing over")
            if was_landing:
                self._go(State.DONE, now_s, "stopped; the pilot has the vehicle")
        return False

    def _mode_is_ours(self, mode: str | None) -> bool:
        if self.state is State.TAKING_OFF:
            return mode in (self._start_mode, TAKEOFF, HOLD, OFFBOARD)
        if self.state is State.LANDING:
            return mode in (OFFBOARD, HOLD, LAND)
        return mode in (OFFBOARD, HOLD)

    # -- operator events ----------------------------------------------------------------
    def request_start(self, v: VehicleView, now_s: float) -> tuple[bool, str]:
        """A start command. Taken only while disarmed on the ground and not already
        flying; never remembered for later. Returns (accepted, why)."""
        if self._stop:
            return False, "stopping"
        if self.state not in (State.PARKED, State.HANDED_OVER):
            return False, f"already {self.state.value}"
        if not v.link_up:
            return False, "no autopilot"
        if v.armed is not False or v.in_air is not False:
            return False, "the vehicle is armed or in the air: engage with OFFBOARD from the GCS"
        self._takeoff_step = Command.ARM
        self._takeoff_seen = False
        self._start_mode = v.mode
        self._go(State.TAKING_OFF, now_s, "start command")
        return True, "arming and taking off"

    def request_stop(self, v: VehicleView, now_s: float) -> None:
        """Stop: land if the companion has the vehicle, else just finish."""
        self._stop = True
        if self.state in OWNED and self.state is not State.LANDING and v.link_up:
            self._landing_since = now_s
            self._on_ground_since = None
            self.pending = None
            self._go(State.LANDING, now_s, "stop requested")
        elif self.state is not State.LANDING:
            self._go(State.DONE, now_s, f"stop requested while {self.state.value}")

    def begin_vlm_session(self, now_s: float) -> bool:
        """Hook for the VLM module: a session may only start while the companion flies."""
        if self.state not in FLOWN:
            return False
        self.vlm_session, self.vlm_ended_because = True, None
        return True

    def end_vlm_session(self) -> None:
        self.vlm_session = False

    # -- the step -----------------------------------------------------------------------
    def step(self, v: VehicleView, now_s: float, decision_age_s: float) -> Command | None:
        """Advance on a fresh view of the vehicle; returns a command to send, or None."""
        if not v.link_up:
            if self.state is not State.LINK_LOST and self.state is not State.DONE:
                self.pending = None
                self._go(State.LINK_LOST, now_s, "no autopilot")
                if self._stop:
                    self._go(State.DONE, now_s, "stopped without an autopilot")
            return None
        if v.mode not in _NO_INFO and v.mode != OFFBOARD:
            self._offboard_is_stale = False
        handler: dict[State, Callable[[VehicleView, float, float], Command | None]] = {
            State.PARKED: self._waiting,
            State.HANDED_OVER: self._waiting,
            State.LINK_LOST: self._link_back,
            State.TAKING_OFF: self._taking_off,
            State.ENGAGED: self._flown,
            State.GUARD_ZERO: self._flown,
            State.GUARD_HOLD: self._guard_hold,
            State.LANDING: self._landing,
            State.DONE: self._done,
        }
        command = handler[self.state](v, now_s, self._age(decision_age_s, now_s))
        if command is not None:
            self.pending = command
        return command

    def command_done(self, command: Command, ok: bool, now_s: float, detail: str = "") -> None:
        """The driver's report on a command ``step`` returned. A late report (the state has
        moved on since) is ignored."""
        if command is not self.pending:
            return
        self.pending = None
        if ok:
            self._expect = _EXPECTED_MODE.get(command)
            self._expect_by = now_s + self.limits.mode_confirm_s
            if self.state is State.TAKING_OFF:
                self._takeoff_step = _NEXT_TAKEOFF_STEP.get(command)
            return
        self._retry_at = now_s + self.limits.retry_s
        if self.state is State.TAKING_OFF:
            self._takeoff_step = None
            self._give_up(now_s, f"{command.value} failed during takeoff: {detail}")

    # -- handlers -----------------------------------------------------------------------
    def _waiting(self, v: VehicleView, now_s: float, age: float) -> Command | None:
        if v.armed and v.in_air and v.mode == OFFBOARD and not self._offboard_is_stale:
            self._engage(now_s, "operator engaged OFFBOARD")
        return None

    def _done(self, v: VehicleView, now_s: float, age: float) -> Command | None:
        return None

    def _link_back(self, v: VehicleView, now_s: float, age: float) -> Command | None:
        self._offboard_is_stale = True  # whatever OFFBOARD it is in, nobody re-engaged it
        if v.in_air or v.armed:
            mode = v.mode or "unknown mode"
            self._go(State.HANDED_OVER, now_s, f"autopilot back, {mode}: waiting for the operator")
        else:
            self._go(State.PARKED, now_s, "autopilot back, on the ground")
        return None

    def _taking_off(self, v: VehicleView, now_s: float, age: float) -> Command | None:
        step = self._takeoff_step
        if v.mode == TAKEOFF:
            self._takeoff_seen = True
        armed_once = step is not Command.ARM and now_s > self._expect_by
        if armed_once and v.armed is False:
            self._give_up(now_s, "disarmed during takeoff")
            return None
        climbing = self._takeoff_seen or step in (Command.START_OFFBOARD, None)
        if climbing and v.mode not in (*_NO_INFO, TAKEOFF, HOLD, OFFBOARD):
            self._give_up(now_s, f"{v.mode} during takeoff: the pilot took over")
            return None
        if not climbing and self._start_mode in _NO_INFO:
            self._start_mode = v.mode  # the first mode known on the ground
        if not climbing and v.mode not in (*_NO_INFO, self._start_mode, TAKEOFF):
            # On the ground, before the climb: a mode switch is the pilot's.
            self._give_up(now_s, f"{v.mode} before takeoff: the pilot took over")
            return None
        if self.pending is not None:
            return None
        if step is None and self._expect == OFFBOARD:
            if v.mode == OFFBOARD:
                self._engage(now_s, "offboard after takeoff")
            elif now_s > self._expect_by:
                self._give_up(now_s, "OFFBOARD did not show after takeoff")
            return None
        return step

    def _flown(self, v: VehicleView, now_s: float, age: float) -> Command | None:
        if v.armed is False:
            self._park(now_s, "vehicle disarmed in flight")
            return None
        if v.mode not in _NO_INFO and v.mode != OFFBOARD:
            self._give_up(now_s, f"vehicle left OFFBOARD ({v.mode}): handing over")
            return None
        lim = self.limits
        if age > lim.stale_hold_s:
            self._hold_seen = False
            self._go(State.GUARD_HOLD, now_s, f"no fresh decision for {lim.stale_hold_s:.1f} s")
            return Command.HOLD
        if self.state is State.ENGAGED and age > lim.stale_zero_s:
            self._go(State.GUARD_ZERO, now_s, f"no fresh decision for {lim.stale_zero_s:.1f} s")
        elif self.state is State.GUARD_ZERO and age <= lim.stale_zero_s:
            self._go(State.ENGAGED, now_s, "decisions resumed")
        return None

    def _guard_hold(self, v: VehicleView, now_s: float, age: float) -> Command | None:
        if v.armed is False:
            self._park(now_s, "vehicle disarmed in flight")
            return None
        mode = v.mode
        if mode == HOLD and self._expect != OFFBOARD:
            self._hold_seen = True
        # Before our Hold shows, OFFBOARD is expected; after, only Hold (or the OFFBOARD a
        # resume asked for). Anything else is the pilot or a failsafe: overruled.
        offboard_ok = not self._hold_seen or self._expect == OFFBOARD
        allowed = (HOLD, OFFBOARD) if offboard_ok else (HOLD,)
        if mode not in _NO_INFO and mode not in allowed:
            self._give_up(now_s, f"{mode} while the guard held: overruled, handing over")
            return None
        if self.pending is not None:
            return None
        fresh = age <= self.limits.stale_zero_s
        if self._expect == OFFBOARD:
            if mode == OFFBOARD:
                self._expect = None
                self._engage(now_s, "decisions resumed: back in OFFBOARD", keep_clock=True)
            elif now_s > self._expect_by:
                self._expect = None
                self._retry_at = now_s + self.limits.retry_s
            return None
        if not self._hold_seen:
            if mode == OFFBOARD and fresh and self._expect is None:
                # Our Hold failed and decisions are back: we never left OFFBOARD.
                self._engage(now_s, "decisions resumed before Hold took", keep_clock=True)
                return None
            if self._expect is None and now_s >= self._retry_at:
                return Command.HOLD  # the Hold command failed: try again
            if self._expect == HOLD and now_s > self._expect_by:
                self._expect = None
            return None
        if fresh and mode == HOLD and now_s >= self._retry_at:
            return Command.START_OFFBOARD
        return None

    def _landing(self, v: VehicleView, now_s: float, age: float) -> Command | None:
        lim = self.limits
        if v.armed is False:
            self._go(State.DONE, now_s, "landed and disarmed")
            return None
        if v.mode not in (*_NO_INFO, OFFBOARD, HOLD, LAND):
            self._give_up(now_s, f"{v.mode} while landing: the pilot took over")
            self._go(State.DONE, now_s, "stopped; the pilot has the vehicle")
            return None
        if now_s - self._landing_since > lim.landing_timeout_s:
            self._go(State.DONE, now_s, "landing not confirmed in time")
            return None
        if self.pending is not None:
            return None
        if v.in_air:
            self._on_ground_since = None
            if v.mode == OFFBOARD and self._expect != HOLD:
                return Command.HOLD
            if v.mode != LAND and self._expect != LAND:
                return Command.LAND if now_s >= self._retry_at else None
            return None
        # On the ground and armed: PX4 disarms by itself after landing; help if it does not.
        if self._on_ground_since is None:
            self._on_ground_since = now_s
        if now_s - self._on_ground_since >= lim.auto_disarm_s and now_s >= self._retry_at:
            return Command.DISARM
        return None

    # -- helpers ------------------------------------------------------------------------
    def _age(self, decision_age_s: float, now_s: float) -> float:
        return min(decision_age_s, now_s - self._flown_since)

    def _engage(self, now_s: float, why: str, keep_clock: bool = False) -> None:
        if not keep_clock:
            self._flown_since = now_s  # older decisions than this moment are not flown
        self._expect = None
        self._go(State.ENGAGED, now_s, why)

    def _give_up(self, now_s: float, why: str) -> None:
        self._go(State.HANDED_OVER, now_s, why)

    def _park(self, now_s: float, why: str) -> None:
        self._go(State.PARKED, now_s, why)

    def _go(self, state: State, now_s: float, why: str) -> None:
        before = self.state
        if state is before:
            return
        self.state = state
        self.transitions.append(Transition(now_s, before, state, why))
        self.transition_count += 1
        if state not in OWNED:
            self.pending = None
            self._expect = None
            self._offboard_is_stale = True
        if before in FLOWN and state not in FLOWN and self.vlm_session:
            self.vlm_session = False
            self.vlm_ended_because = why

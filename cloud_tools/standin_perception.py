"""The VLM stand-in's perception pilot: a stand-in, not a vision-language model. It has
what a VLM is given and nothing else — the request the ``openai`` client sends: the
images of this session (the newest one and those the prompt's history kept), the calls
so far and their results — and decides with classical vision on those pixels
(:mod:`cloud_tools.standin_vision`). It never sees the world, the road or the obstacle
list (an import-linter contract keeps it so).

From the newest image (the drone's altitude from the last ``get_current_position`` result,
else the prompt's "about 2 m"), one call a reply, in order:

1. the lower image is filled by an obstacle within 2.5 m and no road shows: back off
   (``move_backward``) to see more;
2. no road in view: turn towards the side where road pixels show (or, with none, to the
   side where the road was in the last image that showed it; else left), 60° a call;
3. the road runs more than ``heading_tol_deg`` off the nose: turn along it;
4. passing an obstacle (an earlier image showed the centre blocked, the drone has moved
   sideways since): one forward move (``max_passes``, ≤ ``max_step_m``) while the centre
   is free, to bring the drone beside it; then the way ahead is the navigation
   network's. Each round costs a model answer (2.5 s in the demo), so the pilot does
   not fly the whole pass itself;
5. the centre blocked within ``look_ahead_m``: move sideways to the nearest lane seen free
   from where it enters the view to beyond the obstacle (``pass_depth_m``) and inside the
   road; none seen and the obstacle near: back off once; else hand back;
6. near the road's edge or beyond it: move back towards its middle (never back towards an
   obstacle a side step went round: that would undo it, outside the camera's view);
7. a last turn above ``fine_heading_deg`` (by default the same as ``heading_tol_deg``: no
   last turn; within it the navigation network steers the last degrees);
8. otherwise no call (the done text): the drone is over the road, facing along it, with
   the way ahead clear.

Two refused calls in a row, two moves in a row stopped by the obstacle stop, or
``max_calls`` calls in a session: it hands back. Same request, same answer.
"""

from __future__ import annotations

import base64
import binascii
import json
from dataclasses import dataclass
from typing import Any

from cloud_tools.standin import DONE_TEXT, PastCall, PilotMove, read_history
from cloud_tools.standin_vision import Scene, analyse_jpeg

_MOTION = ("move_", "turn_")
_DATA_URL = "data:image/jpeg;base64,"


@dataclass(frozen=True)
class PerceptionParams:
    """Metres and degrees."""

    nominal_altitude_m: float = 2.0  # the prompt's cruise altitude, until a position says
    heading_tol_deg: float = 20.0
    fine_heading_deg: float = 20.0  # = heading_tol_deg: no last turn (NavNet steers it)
    look_ahead_m: float = 6.0  # farther obstacles are the navigation network's to handle
    clearance_m: float = 0.75  # drone half width + margin, each side of a lane
    pass_depth_m: float = 3.0  # a lane must be free this far beyond the blocking obstacle
    pass_margin_m: float = 1.0  # fly this far beyond the obstacle's far side
    max_passes: int = 1  # forward moves past an obstacle after a side step
    edge_margin_m: float = 0.9  # lanes stay this far inside the road's edges
    search_turn_deg: float = 60.0
    back_off_m: float = 2.0
    max_step_m: float = 3.0
    overshoot_m: float = 0.4  # moves end up to the executor's 0.3-0.35 m short
    max_calls: int = 8


@dataclass
class Round:
    """One round of the conversation: the image it showed (None: left out) and the calls
    made after it, with their results."""

    image: bytes | None
    calls: list[PastCall]


def _image(content: Any) -> tuple[bool, bytes | None]:
    """(whether this user turn opens a round, its JPEG bytes if it has one)."""
    if not isinstance(content, list):
        return False, None
    texts = [p.get("text", "") for p in content if isinstance(p, dict) and p.get("type") == "text"]
    if not any(isinstance(t, str) and t.startswith("Step ") for t in texts):
        return False, None
    for part in content:
        url = part.get("image_url", {}).get("url", "") if isinstance(part, dict) else ""
        if isinstance(url, str) and url.startswith(_DATA_URL):
            try:
                return True, base64.b64decode(url[len(_DATA_URL) :], validate=True)
            except (binascii.Error, ValueError):
                return True, None
    return True, None


def read_rounds(messages: list[dict[str, Any]]) -> list[Round]:
    """The rounds of a chat-completions request, oldest first; the last one is the newest
    image (no calls yet). Either wire mode (see :func:`cloud_tools.standin.read_history`)."""
    rounds: list[Round] = []
    segment: list[dict[str, Any]] = []

    def close() -> None:
        if rounds:
            rounds[-1].calls = read_history(segment)

    for m in messages:
        opens, jpeg = _image(m.get("content")) if m.get("role") == "user" else (False, None)
        if opens:
            close()
            rounds.append(Round(jpeg, []))
            segment = []
        elif rounds:
            segment.append(m)
    close()
    return rounds


def _result(call: PastCall) -> dict[str, Any]:
    try:
        d = json.loads(call.result)
    except (ValueError, TypeError):
        return {}
    return d if isinstance(d, dict) else {}


def _value(call: PastCall) -> float:
    """The metres or degrees a call asked for (0 when unreadable)."""
    args = call.arguments
    if isinstance(args, str):
        try:
            args = json.loads(args)
        except ValueError:
            return 0.0
    if not isinstance(args, dict) or len(args) != 1:
        return 0.0
    v = next(iter(args.values()))
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else 0.0


def _applied(call: PastCall) -> bool:
    return str(call.name).startswith(_MOTION) and _result(call).get("status") != "rejected"


class PerceptionPilot:
    """The stand-in pilot that reads only the request (see the module docstring)."""

    name = "perception-pilot (stand-in: classical vision on the prompt's images, not a VLM)"

    def __init__(self, params: PerceptionParams | None = None) -> None:
        self.params = params or PerceptionParams()

    def decide(self, history: list[PastCall]) -> PilotMove:
        """Without images there is nothing to see: hand back."""
        return PilotMove(None, {}, "I cannot see the camera image: handing back to navigation.")

    def decide_request(self, messages: list[dict[str, Any]]) -> PilotMove:
        q = self.params
        rounds = read_rounds(messages)
        calls = [c for r in rounds for c in r.calls]
        refused = 0
        for call in reversed(calls):
            if _result(call).get("status") != "rejected":
                break
            refused += 1
        if refused >= 2:
            return PilotMove(None, {}, "My moves are refused: handing back to navigation.")
        moves = [c for c in calls if str(c.name).startswith(_MOTION)][-2:]
        if len(moves) == 2 and all(_result(c).get("status") == "stopped" for c in moves):
            return PilotMove(None, {}, "Obstacles stop my moves: handing back to navigation.")
        if len(calls) >= q.max_calls:
            return PilotMove(None, {}, "No clear way found in a few steps: handing back.")
        altitude = self._altitude(calls)
        if not rounds or rounds[-1].image is None:
            return self.decide(calls)
        scene = analyse_jpeg(rounds[-1].image, altitude)
        if scene is None:
            return PilotMove(None, {}, "The image does not decode: handing back to navigation.")
        earlier = [(analyse_jpeg(r.image, altitude) if r.image else None, r.calls)
                   for r in rounds[:-1]]  # fmt: skip
        return self._plan(scene, earlier)

    def _altitude(self, calls: list[PastCall]) -> float:
        for call in reversed(calls):
            if call.name == "get_current_position":
                alt = _result(call).get("altitude_m")
                if isinstance(alt, int | float) and 0.3 < float(alt) < 50.0:
                    return float(alt)
        return self.params.nominal_altitude_m

    def _plan(self, scene: Scene, earlier: list[tuple[Scene | None, list[PastCall]]]
              ) -> PilotMove:  # fmt: skip
        q = self.params
        backed = sum(1 for _, cs in earlier for c in cs
                     if c.name == "move_backward" and _applied(c))  # fmt: skip
        if not scene.has_road and scene.near_fill > 0.6 and backed < 2:
            return PilotMove(
                "move_backward",
                {"metres": q.back_off_m},
                "An obstacle fills the view close ahead: backing off to see.",
            )
        if not scene.has_road:
            return self._search(scene, earlier)
        assert scene.road_dir_deg is not None and scene.road_centre_m is not None
        # A road has two directions; the drone was flying along it when it asked for help,
        # so take the one nearer the heading it had then (the turns since are in the calls).
        turned = _turned([c for _, cs in earlier for c in cs])
        err = min((scene.road_dir_deg, scene.road_dir_deg - 180.0, scene.road_dir_deg + 180.0),
                  key=lambda e: abs(turned + e))  # fmt: skip
        if abs(err) > q.heading_tol_deg:
            return _turn(err, "The road runs off to the side: turning along it.")
        passing = self._passing(scene, earlier)
        if passing is not None:
            return passing
        if scene.lane_free(0.0, q.look_ahead_m, q.clearance_m) is False:
            return self._side_step(scene, backed)
        half = (scene.road_width_m or 7.0) / 2.0
        # Never back towards an obstacle a side step went round: that move would undo it,
        # sideways, where the front camera cannot see (the step chose a lane on the road).
        undoes = _sign(scene.road_centre_m) == -self._went_round(earlier)
        if abs(scene.road_centre_m) > half - q.edge_margin_m / 2.0 and not undoes:
            # At the edge or off the road: back onto it, a lane's width in from the edge.
            off = scene.road_centre_m
            step = max(abs(off) - (half - 2.0 * q.edge_margin_m), 1.0)
            return _side(off, step, q.max_step_m, "The drone is at the road's edge: moving "
                         "back onto it.")  # fmt: skip
        if abs(err) > q.fine_heading_deg:
            return _turn(err, "Nearly aligned with the road: a last small turn.")
        return PilotMove(None, {}, DONE_TEXT)

    def _search(self, scene: Scene, earlier: list[tuple[Scene | None, list[PastCall]]]
                ) -> PilotMove:  # fmt: skip
        q = self.params
        side = None if scene.road_left_share is None else scene.road_left_share < 0.5
        turned = _turned([c for _, cs in earlier for c in cs])
        if side is None and abs(turned) > 1.0:
            side = turned < 0  # back towards the heading the session started with
        if side is None:
            seen = [s for s, _ in earlier if s is not None and s.road_dir_deg is not None]
            side = (seen[-1].road_dir_deg or 0.0) > 0 if seen else False
        name = "turn_right" if side else "turn_left"
        return PilotMove(name, {"degrees": q.search_turn_deg},
                         "No road in view: turning to look for it.")  # fmt: skip

    def _went_round(self, earlier: list[tuple[Scene | None, list[PastCall]]]) -> int:
        """+1 / -1: the session's last sideways move went right / left round a blocked
        centre; 0: it had none, or its last sideways move was not round an obstacle."""
        q = self.params
        for seen, own in reversed(earlier):
            sides = [c for c in own if c.name in ("move_left", "move_right") and _applied(c)]
            if not sides:
                continue
            if seen is None or seen.lane_free(0.0, q.look_ahead_m, q.clearance_m) is not False:
                return 0
            return 1 if sides[-1].name == "move_right" else -1
        return 0

    def _passing(self, scene: Scene, earlier: list[tuple[Scene | None, list[PastCall]]]
                 ) -> PilotMove | None:  # fmt: skip
        """Flying past an obstacle a sideways move went round, while the centre is free."""
        q = self.params
        for i in range(len(earlier) - 1, -1, -1):
            seen, own = earlier[i]
            if not any(c.name in ("move_left", "move_right") and _applied(c) for c in own):
                continue
            if seen is None or seen.lane_free(0.0, q.look_ahead_m, q.clearance_m) is not False:
                return None  # the last sideways move was not to go round an obstacle
            after = [c for _, cs in earlier[i:] for c in cs if _applied(c)]
            if sum(c.name == "move_forward" for c in after) >= q.max_passes:
                return None
            flown = sum(_value(c) for c in after if c.name == "move_forward")
            flown -= sum(_value(c) for c in after if c.name == "move_backward")
            need = _centre_block_m(seen, q) + q.pass_depth_m + q.pass_margin_m - flown
            if need < 0.5:
                return None
            step = round(min(need, q.max_step_m), 1)
            if scene.lane_free(0.0, min(step + 1.0, q.look_ahead_m), q.clearance_m) is False:
                return None
            return PilotMove(
                "move_forward",
                {"metres": step},
                "Beside the obstacle, the way ahead clear: flying past it.",
            )
        return None

    def _side_step(self, scene: Scene, backed: int) -> PilotMove:
        q = self.params
        assert scene.road_centre_m is not None
        block = _centre_block_m(scene, q)
        half = (scene.road_width_m or 7.0) / 2.0 - q.edge_margin_m
        lo, hi = scene.road_centre_m - half, scene.road_centre_m + half
        # Lanes half a metre or more away (a smaller step gains nothing), nearest first.
        lanes = sorted((k / 10 for k in range(-60, 61) if lo <= k / 10 <= hi and abs(k) >= 5),
                       key=abs)  # fmt: skip
        reach = block + q.pass_depth_m
        lane = next((y for y in lanes if scene.lane_free(y, reach, q.clearance_m)), None)
        if lane is not None:
            # Moves end up to the executor's tolerance short: aim beyond the lane by more
            # than that when the lane is free there too, so that one step is enough.
            past = lane + q.overshoot_m * (1 if lane > 0 else -1)
            step = abs(past) if scene.lane_free(past, reach, q.clearance_m) else abs(lane)
            return _side(lane, step, q.max_step_m,
                         "The road ahead is blocked: moving to the free side.")  # fmt: skip
        if block < 4.0 and backed < 1:
            return PilotMove(
                "move_backward",
                {"metres": q.back_off_m},
                "Blocked close ahead, no way round in view: backing off to see.",
            )
        return PilotMove(None, {}, "The road ahead is shut across its width: no way round.")


def _centre_block_m(scene: Scene, q: PerceptionParams) -> float:
    """Distance to the nearest obstacle in the drone's own lane (look_ahead if none)."""
    return min(scene.nearest_in_lane(0.0, q.clearance_m), q.look_ahead_m)


def _turned(calls: list[PastCall]) -> float:
    """Degrees turned (clockwise > 0) by the applied turns among ``calls``."""
    sign = {"turn_right": 1.0, "turn_left": -1.0}
    return sum(sign[c.name] * min(_value(c), 180.0) for c in calls
               if c.name in sign and _applied(c))  # fmt: skip


def _sign(x: float) -> int:
    return (x > 0) - (x < 0)


def _turn(err_deg: float, why: str) -> PilotMove:
    name = "turn_right" if err_deg > 0 else "turn_left"
    return PilotMove(name, {"degrees": max(1, round(abs(err_deg)))}, why)


def _side(offset_m: float, step_m: float, max_m: float, why: str) -> PilotMove:
    name = "move_right" if offset_m > 0 else "move_left"
    return PilotMove(name, {"metres": round(min(max(step_m, 0.2), max_m), 1)}, why)

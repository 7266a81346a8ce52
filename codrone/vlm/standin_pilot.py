"""The VLM stand-in's pilot: privileged, it knows the world's road and obstacles.

It stands in for a vision-language model, so it knows nothing of the drone's state: it
reads the conversation (the calls so far and their results), calls
``get_current_position`` whenever the drone may have moved since the last answer, and
decides from that position and the map. It never looks at the images. One call a reply:

1. facing more than ``heading_tol_deg`` off the road's direction: turn towards it (the
   whole error, like the paper's ``turn_right(120)``);
2. more than ``lateral_tol_m`` off its lane: move sideways onto it (``move_right(2)``).
   The lane is the road's centre, unless an obstacle reaching the flight band blocks the
   centre within ``look_ahead_m``: then the free lane nearest the centre. Off a free
   lane (closer than ``clearance_m`` to an obstacle's side) it always moves;
3. on a side lane with the centre blocked ahead: fly forward past the obstacle;
4. a last heading touch-up above ``fine_heading_deg`` (``turn_left(10)``);
5. otherwise no call: the drone is back on its path.

Two refused calls in a row, or its last two moves stopped by the executor's obstacle stop
(CAA's depth check during primitives), and it hands back to navigation.

Positions are PX4 local NED (the bridge's world frame: x north, y west).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from cloud_tools.standin import DONE_TEXT, PastCall, PilotMove
from codrone.sim.expert import reaches_flight_band
from sitl_bridge.road import Road
from sitl_bridge.world import Obstacle, WorldSpec

_MOTION = ("move_", "turn_")
Box = tuple[float, float, float, float]  # s_lo, s_hi, lateral_lo, lateral_hi (m)


@dataclass(frozen=True)
class PilotParams:
    """Metres and degrees."""

    heading_tol_deg: float = 20.0
    fine_heading_deg: float = 6.0
    lateral_tol_m: float = 0.6
    look_ahead_m: float = 6.0  # farther obstacles are the navigation network's to handle
    clearance_m: float = 0.75  # drone half width + margin, each side of an obstacle
    edge_margin_m: float = 0.8  # lanes stay this far inside the road's edge
    pass_margin_m: float = 1.5  # fly this far beyond an obstacle before coming back
    max_step_m: float = 3.0


def _position(result: str) -> tuple[float, float, float, float] | None:
    try:
        d = json.loads(result)
        return (float(d["north_m"]), float(d["east_m"]), float(d["altitude_m"]),
                float(d["yaw_deg"]))  # fmt: skip
    except (ValueError, KeyError, TypeError):
        return None


def _moved(call: PastCall) -> bool:
    """Whether the drone may have moved in this call (a rejected call did not)."""
    if not str(call.name).startswith(_MOTION):
        return False
    return '"rejected"' not in call.result


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


class MapPilot:
    """The stand-in pilot of one world (see the module docstring)."""

    name = "map-pilot (stand-in, privileged)"

    def __init__(self, world: WorldSpec, params: PilotParams | None = None) -> None:
        self.road = Road(world.centreline, world.road_width_m)
        self.world = world
        self.params = params or PilotParams()
        # Obstacles as (s_lo, s_hi, lat_lo, lat_hi, height) in road coordinates.
        self._boxes: list[tuple[float, float, float, float, Obstacle]] = []
        for o in world.obstacles:
            pts = [self.road.project(float(x), float(y)) for x, y in o.corners()]
            self._boxes.append((min(p.s_m for p in pts), max(p.s_m for p in pts),
                                min(p.lateral_m for p in pts), max(p.lateral_m for p in pts),
                                o))  # fmt: skip

    def decide(self, history: list[PastCall]) -> PilotMove:
        refused = 0
        for call in reversed(history):
            if '"rejected"' not in call.result:
                break
            refused += 1
        if refused >= 2:  # the governor will not have it: hand back rather than insist
            return PilotMove(None, {}, "My moves are refused: handing back to navigation.")
        moves = [c for c in history if str(c.name).startswith(_MOTION)][-2:]
        if len(moves) == 2 and all("stopped by an obstacle" in c.result for c in moves):
            return PilotMove(None, {}, "Obstacles stop my moves: handing back to navigation.")
        pose = None
        for call in reversed(history):
            if call.name == "get_current_position":
                pose = _position(call.result)
                break
            if _moved(call):
                break
        if pose is None:
            return PilotMove("get_current_position", {}, "Where is the drone?")
        return self._plan(*pose)

    def _blocks(self, s: float, altitude: float) -> list[Box]:
        """Obstacles reaching the flight band from just behind ``s`` to ``look_ahead_m``."""
        q = self.params
        return [(lo, hi, a, b) for lo, hi, a, b, o in self._boxes
                if hi >= s - 0.5 and lo <= s + q.look_ahead_m
                and reaches_flight_band(o, altitude)]  # fmt: skip

    def _lane_free(self, lateral: float, boxes: list[Box]) -> bool:
        c = self.params.clearance_m
        return all(not (a - c < lateral < b + c) for _, _, a, b in boxes)

    def _lane(self, boxes: list[Box]) -> float | None:
        """The free lateral offset nearest the centre (m), None when the road is shut."""
        q = self.params
        half = self.road.half_width_m - q.edge_margin_m
        lanes = sorted((k / 10 for k in range(-100, 101) if abs(k / 10) <= half), key=abs)
        return next((lat for lat in lanes if self._lane_free(lat, boxes)), None)

    def _plan(self, north: float, east: float, altitude: float, yaw: float) -> PilotMove:
        q = self.params
        rp = self.road.project(north, -east)
        road_yaw = -math.degrees(rp.heading_rad)  # world heading is counter-clockwise
        err = _wrap(road_yaw - yaw)  # > 0: the road runs to the right of the nose
        if abs(err) > q.heading_tol_deg:
            name = "turn_right" if err > 0 else "turn_left"
            return PilotMove(name, {"degrees": round(abs(err))},
                             "The drone faces away from the road: turning along it.")  # fmt: skip
        boxes = self._blocks(rp.s_m, altitude)
        lane = self._lane(boxes)
        if lane is None:
            return PilotMove(None, {}, "The road is shut across its width: no way round on it.")
        off = lane - rp.lateral_m  # > 0: the lane is to the right
        if abs(off) > q.lateral_tol_m or not self._lane_free(rp.lateral_m, boxes):
            name = "move_right" if off > 0 else "move_left"
            why = "The road ahead is blocked: moving to the free side."
            if not lane:
                why = "The drone is off the middle of the road: moving back onto it."
            # At least 0.2 m: a drone just inside an obstacle's clearance is close to its
            # lane, and a 0.0 m move is no move (the governor refuses it, rightly).
            step = round(min(max(abs(off), 0.2), q.max_step_m), 1)
            return PilotMove(name, {"metres": step}, why)
        centre_blocked = [hi for lo, hi, a, b in boxes
                          if not self._lane_free(0.0, [(lo, hi, a, b)])]  # fmt: skip
        if lane != 0.0 and centre_blocked:
            ahead = max(centre_blocked) + q.pass_margin_m - rp.s_m
            step = round(min(max(ahead, 0.5), q.max_step_m), 1)
            return PilotMove("move_forward", {"metres": step},
                             "On the free side of the obstacle: flying past it.")  # fmt: skip
        if abs(err) > q.fine_heading_deg:
            name = "turn_right" if err > 0 else "turn_left"
            return PilotMove(name, {"degrees": round(abs(err))},
                             "Nearly aligned with the road: a last small turn.")  # fmt: skip
        return PilotMove(None, {}, DONE_TEXT)

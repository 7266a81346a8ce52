"""The safety governor on hand-picked and random replies (names, arguments, JSON)."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cloud_tools.governor import (
    ArgumentError,
    Governor,
    GovernorLimits,
    Pose,
    decode_arguments,
    wrap_deg,
)
from cloud_tools.tools import ARGUMENT, MOVES, TOOL_NAMES, TURNS, ToolCall, tool_schemas

START = Pose(10.0, -4.0, -2.0, 90.0)


def governor(**limits) -> Governor:
    return Governor(GovernorLimits(**limits), START, started_s=100.0)


def test_schemas_cover_every_tool_with_its_one_argument():
    schemas = {s["function"]["name"]: s["function"]["parameters"] for s in tool_schemas()}
    assert set(schemas) == set(TOOL_NAMES)
    for name, params in schemas.items():
        assert params.get("required", []) == ([ARGUMENT[name]] if name in ARGUMENT else [])
        assert params["additionalProperties"] is False


@pytest.mark.parametrize(
    ("name", "args", "yaw", "north", "east"),
    [
        ("turn_right", {"degrees": 120}, -150.0, 10.0, -4.0),  # 90 + 120 wraps to -150
        ("move_right", {"metres": 2}, 90.0, 8.0, -4.0),  # facing east: right is south
        ("turn_left", {"degrees": 10}, 80.0, 10.0, -4.0),
        ("move_forward", '{"metres": 1.5}', 90.0, 10.0, -2.5),
    ],
)
def test_the_papers_calls_are_applied_as_they_are(name, args, yaw, north, east):
    v = governor().review(ToolCall(name, args), START, now_s=101.0)
    assert v.applied and v.reason == ""
    t = v.command.target
    assert (t.north_m, t.east_m, t.yaw_deg) == pytest.approx((north, east, yaw))


def test_values_beyond_the_limits_are_clamped_and_say_so():
    g = governor()
    move = g.review(ToolCall("move_forward", {"metres": 9}), START, 101.0)
    turn = g.review(ToolCall("turn_left", {"degrees": 400}), START, 102.0)
    hover = g.review(ToolCall("hover", {"seconds": 60}), START, 103.0)
    assert (move.command.value, turn.command.value, hover.command.value) == (3.0, 180.0, 5.0)
    assert all("clamped" in v.reason for v in (move, turn, hover))


@pytest.mark.parametrize(
    ("call", "why"),
    [
        (ToolCall("fly_to_the_moon", {}), "unknown tool"),
        (ToolCall("move_left", '{"metres": "two"}'), "must be a number"),
        (ToolCall("move_left", '{"metres": NaN}'), "not a number JSON allows"),
        (ToolCall("move_left", "{metres: 2"), "not valid JSON"),
        (ToolCall("move_left", {"metres": 2, "speed": 9}), "exactly"),
        (ToolCall("move_left", {"meters": 2}), "exactly"),
        (ToolCall("move_left", {"metres": -2}), "> 0"),
        (ToolCall("move_left", {"metres": True}), "must be a number"),
        (ToolCall("turn_left", [10]), "JSON object"),
        (ToolCall("get_current_position", {"x": 1}), "no arguments"),
    ],
)
def test_malformed_calls_are_rejected_with_a_reason(call, why):
    v = governor().review(call, START, 101.0)
    assert not v.applied
    assert v.reason.startswith("rejected") and why in v.reason


def test_moves_that_leave_the_geofence_or_the_altitude_band_are_rejected():
    g = governor(geofence_radius_m=5.0, altitude_above_m=1.0)
    far = Pose(10.0, 0.5, -2.0, 90.0)  # 4.5 m east of the start
    assert not g.review(ToolCall("move_forward", {"metres": 1}), far, 101.0).applied
    assert g.review(ToolCall("move_backward", {"metres": 1}), far, 102.0).applied
    v = g.review(ToolCall("move_up", {"metres": 1.5}), START, 106.0)
    assert not v.applied and "altitude" in v.reason
    low = g.review(ToolCall("move_down", {"metres": 1.5}), START, 107.0)
    assert not low.applied and "band" in low.reason


def test_budgets_and_rate_limit_end_a_runaway_reply():
    g = governor(max_calls=5, rate_calls=3, rate_window_s=5.0)
    call = ToolCall("hover", {"seconds": 1})
    burst = [g.review(call, START, 101.0).applied for _ in range(4)]
    assert burst == [True, True, True, False]
    assert g.review(call, START, 106.5).applied  # the window has moved on
    spent = g.review(call, START, 107.0)
    assert not spent.applied and "calls budget" in spent.reason
    assert g.budget_spent(107.0) == "calls"
    late = governor(max_session_s=10.0)
    assert "seconds budget" in late.review(call, START, 111.0).reason


def test_wrap_deg_stays_in_the_half_open_range():
    assert wrap_deg(180.0) == 180.0 and wrap_deg(-180.0) == 180.0 and wrap_deg(540.0) == 180.0
    assert wrap_deg(-190.0) == pytest.approx(170.0)


# -- property tests on random replies ---------------------------------------------------
json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)
names = st.sampled_from(TOOL_NAMES) | st.text(max_size=20) | st.integers() | st.none()
arguments = (
    json_values
    | st.text(max_size=40)
    | st.builds(
        lambda k, v: {k: v}, st.sampled_from(["metres", "degrees", "seconds", "m"]), json_values
    )  # fmt: skip
    | st.builds(lambda s: json.dumps(s, allow_nan=True), json_values)
)
poses = st.builds(
    Pose,
    st.floats(-30, 30),
    st.floats(-30, 30),
    st.floats(-6, 0),
    st.floats(-180, 180),
)


@settings(max_examples=400, deadline=None)
@given(name=names, args=arguments, pose=poses, dt=st.floats(0, 120))
def test_any_reply_is_answered_and_nothing_applied_breaks_a_limit(name, args, pose, dt):
    lim = GovernorLimits()
    g = Governor(lim, START, started_s=100.0)
    v = g.review(ToolCall(name, args), pose, 100.0 + dt)  # never raises
    json.dumps(v.record())  # always loggable
    if not v.applied:
        assert v.reason.startswith("rejected")
        return
    c = v.command
    assert c.name in TOOL_NAMES
    if c.value is not None:
        assert math.isfinite(c.value) and c.value > 0
    if c.name in MOVES:
        t = c.target
        assert c.value <= lim.max_move_m
        assert math.hypot(t.north_m - START.north_m, t.east_m - START.east_m) <= (
            lim.geofence_radius_m + 1e-6
        )
        low = max(lim.min_altitude_m, START.altitude_m - lim.altitude_below_m)
        assert low - 1e-6 <= t.altitude_m <= START.altitude_m + lim.altitude_above_m + 1e-6
        assert (
            math.dist((t.north_m, t.east_m, t.down_m), (pose.north_m, pose.east_m, pose.down_m))
            <= c.value + 1e-6
        )
    if c.name in TURNS:
        assert c.value <= lim.max_turn_deg and -180.0 < c.target.yaw_deg <= 180.0


@settings(max_examples=200, deadline=None)
@given(args=arguments)
def test_decode_arguments_returns_a_positive_finite_number_or_raises(args):
    try:
        value = decode_arguments("move_left", args)
    except ArgumentError:
        return
    assert value is not None and math.isfinite(value) and value > 0


def test_issue27_defect_3_a_nan_start_pose_rejects_every_move_and_turn():
    for start in (Pose(math.nan, 0.0, -2.0, 0.0), Pose(0.0, 0.0, -2.0, math.nan)):
        g = Governor(GovernorLimits(), start, started_s=0.0)
        for name in ("move_forward", "move_up", "turn_left"):
            arg = ARGUMENT[name]
            v = g.review(ToolCall(name, {arg: 3.0}, "c"), start, 0.0)
            assert v.command is None and "not a finite number" in v.reason, name
    g = governor()  # a finite start, a NaN pose now: fail closed too
    v = g.review(ToolCall("move_forward", {"metres": 2.0}, "c"),
                 Pose(10.0, math.nan, -2.0, 90.0), 100.0)  # fmt: skip
    assert v.command is None


def test_issue27_defect_5_an_absolute_ceiling_whatever_the_start_altitude():
    lim = GovernorLimits()  # ceiling 6 m above home by default
    for start_alt, allowed in ((2.0, True), (4.0, True), (5.0, False), (6.0, False)):
        start = Pose(0.0, 0.0, -start_alt, 0.0)
        v = Governor(lim, start, 0.0).review(ToolCall("move_up", {"metres": 2.0}, "c"), start, 0.0)
        assert (v.command is not None) is allowed, start_alt
        if not allowed:
            assert "allowed band" in v.reason and "to 6.0 m" in v.reason
    with pytest.raises(ValueError, match="min_altitude_m must be below"):
        GovernorLimits(min_altitude_m=5.0, max_altitude_m=4.0)


@pytest.mark.parametrize(
    "arguments",
    ['{"metres": ' + "9" * 5000 + "}", {"metres": 10**5000}, {"metres": 1.0, 10**5000: 2}],
)
def test_issue27_defect_10_a_5000_digit_integer_is_rejected_and_logged(arguments):
    v = governor().review(ToolCall("move_forward", arguments, 10**5000), START, 100.0)
    assert v.command is None and v.reason.startswith("rejected")
    record = v.record()
    json.dumps(record)  # the call log can write it
    assert len(record["arguments"]) <= 500 and len(record["call_id"]) <= 80


def test_issue27_an_applied_call_carries_the_sessions_deadline():
    v = governor(max_session_s=30.0).review(ToolCall("move_forward", {"metres": 1.0}, "c"),
                                            START, 110.0)  # fmt: skip
    assert v.command is not None and v.command.deadline_s == 130.0

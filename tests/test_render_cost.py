"""tools/render_cost.py: a frame's CPU split, on a short follower flight."""

from tests.tool_module import load_tool

render_cost = load_tool("render_cost")


def test_a_world_costs_more_than_an_empty_client_and_each_view_is_timed():
    world = render_cost.world_cost("medium", 101, seconds=4.0, every_s=2.0, egl=False)
    empty = render_cost.empty_client_cost(egl=False)
    assert world["views"] >= 2 and world["bodies"] > 10
    # CPU time, not wall: a busy machine slows both sides alike.
    assert 0.0 < empty < world["nothing_in_view"] <= world["view"] * 1.5

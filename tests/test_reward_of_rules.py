"""tools/reward_of_rules.py: every rule meets the same draws, and its rows say what it did."""

from tests.tool_module import load_tool


def _tool():
    return load_tool("reward_of_rules")


def test_rules_fly_the_same_draws_and_local_asks_for_depth_onboard_never():
    tool = _tool()
    env = tool.make_env("medium", 2.0, "progress-rate", 2.0, 50.0)
    try:
        onboard = tool.fly(env, tool._rule("onboard"), 2, seed=3)
        local = tool.fly(env, tool._rule("local"), 2, seed=3)
    finally:
        env.close()
    assert [r["world_seed"] for r in onboard] == [r["world_seed"] for r in local]
    assert [r["trace"] for r in onboard] == [r["trace"] for r in local]
    assert all(r["depth_share"] == 0.0 for r in onboard)
    assert sum(r["depth_share"] for r in local) > 0.0
    # local's 190 ms depth decisions hold the pipeline longer: fewer decisions a flight
    assert sum(r["decisions"] for r in local) < sum(r["decisions"] for r in onboard)
    assert all(r["end"] == "time_limit" and r["distance_m"] > 0 for r in onboard)

"""tools/grid_by_world.py --cost: flight wall against simulated time, and what families
flown as one shared."""

from tests.tool_module import load_tool

grid_by_world = load_tool("grid_by_world")


def _rec(method, wall, prefix=None, trace="bw2"):
    options = {"scheduler": "a2c", "vlm": "hover" if method.endswith("novlm") else "standin"}
    spec = {"method": method, "policy": "navnet", "world": "mixed", "seed": 4100,
            "speed_m_s": 1.0, "time_limit_s": 300.0, "decision_hz": 10.0, "trace": trace,
            "options": options, "timeline": False, "nav_runtime": "onnx"}
    result = {"duration_s": 100.0, "distance_m": 50.0, "end_reason": "time_limit"}
    if prefix is not None:
        result["shared_prefix_wall_s"] = prefix
    return {"spec": spec, "result": result, "wall_s": wall, "finished_at": "2026-12-24T21:00:00"}


def test_cost_counts_what_each_family_shared_once():
    records = [_rec("codrone", 10.0, prefix=4.0), _rec("codrone-novlm", 9.0, prefix=4.0),
               _rec("codrone", 8.0, trace="bw1"), _rec("codrone-novlm", 8.0, trace="bw1")]
    lines = grid_by_world.cost(records, None, workers=1)
    assert any(line.startswith("4 flights: Σ wall 35 s") for line in lines)
    (shared,) = [line for line in lines if line.startswith("Families")]
    assert "1 of them shared 4 s" in shared and "Σ wall as flown 31 s" in shared


def test_cost_prices_the_renderer_alone_at_a_frame_cost():
    records = [_rec("codrone", 10.0, prefix=4.0), _rec("codrone-novlm", 10.0, prefix=4.0)]
    for rec in records:
        rec["result"]["decisions"] = 6000
    lines = grid_by_world.cost(records, None, workers=2, frame_ms=2.0)
    (floor,) = [line for line in lines if line.startswith("The renderer alone")]
    # 12 000 decisions, 16 of the 20 s of wall flown (4 shared): 9 600 frames x 2 ms / 2
    assert "12000 decisions (≈ 9600 frames" in floor and "= 0.2 min on 2 workers" in floor


def test_collisions_counts_per_km_and_the_kinds_hit():
    hit = _rec("codrone", 10.0)
    hit["result"].update(end_reason="collision", end_obstacle_kind="wire", distance_m=150.0,
                         depth_by_near={"novel": [3, 30], "seen": [0, 70]})
    lines = grid_by_world.collisions([hit, _rec("codrone", 10.0)])
    assert "| mixed | 4100 | codrone | 2 | 100.0 | 1 | 5.00 | wire 1 |" in lines
    assert "| mixed | all | codrone | 2 | 100.0 | 1 | 5.00 | wire 1 |" in lines
    assert "| mixed | codrone | novel | 3 | 30 | 10.00 |" in lines

"""tools/compare_stores.py: two result stores compared flight by flight."""

from codrone.paper_eval.store import ResultStore
from tests.tool_module import load_tool

compare_stores = load_tool("compare_stores")


def _rec(key, seed, distance, wall, code="a"):
    spec = {
        "method": "offload",
        "world": "mixed",
        "seed": seed,
        "speed_m_s": 1.0,
        "trace": "bw2",
        "options": {},
    }
    result = {
        "distance_m": distance,
        "qon": float("nan"),
        "wall_s": wall,
        "policy_compute_ms": {"mean": wall},
    }
    return {"key": key, "code_version": code, "spec": spec, "result": result, "wall_s": wall}


def test_same_specs_compare_field_for_field_wall_clock_aside(tmp_path):
    a, b = ResultStore(tmp_path / "a.jsonl"), ResultStore(tmp_path / "b.jsonl")
    for rec in (_rec("k1", 1, 10.0, 3.0), _rec("k2", 2, 20.0, 3.0), _rec("k3", 3, 30.0, 3.0)):
        a.append(rec)
    # Another code version (other keys), other wall times; seed 2 flew elsewhere, 4 is new.
    for rec in (
        _rec("x1", 1, 10.0, 9.0, "b"),
        _rec("x2", 2, 21.0, 9.0, "b"),
        _rec("x4", 4, 40.0, 9.0, "b"),
    ):
        b.append(rec)
    n, differ = compare_stores.compare(a.path, b.path)
    assert n == 2
    assert [(spec["seed"], fields) for spec, fields in differ] == [(2, ["distance_m"])]

"""The report's before / after section (codrone.paper_eval.before_after)."""

import json

import pandas as pd
import pytest

from codrone.paper_eval.before_after import (
    BeforeError,
    claims_side_by_side,
    load_before,
    side_by_side,
)
from codrone.paper_eval.claims import HOLDS, WEAKER, ClaimResult
from codrone.paper_eval.store import ResultStore


def _record(method, world, distance, end, time_limit=300.0, version="old", e2e=None):
    result = {"distance_m": distance, "end_reason": end, "duration_s": 10.0}
    if e2e is not None:
        result.update(scheduler="a2c", e2e_ms={"mean": e2e, "min": e2e, "max": e2e})
    spec = {"method": method, "policy": "navnet", "world": world, "seed": 1, "speed_m_s": 1.0,
            "time_limit_s": time_limit, "trace": None}
    return {"key": f"{method}{world}{distance}{time_limit}{version}", "code_version": version,
            "spec": spec, "result": result}


def _before_folder(tmp_path, claims):
    store = ResultStore(tmp_path / "flights.jsonl")
    for rec in (_record("navnet", "mixed", 100.0, "collision"),
                _record("navnet", "mixed", 300.0, "time_limit"),
                _record("navnet", "mixed", 50.0, "collision", time_limit=60.0),  # a spot twin
                _record("codrone", "mixed", 200.0, "stopped", e2e=60.0),
                _record("navnet", "mixed", 999.0, "time_limit", version="older")):
        store.append(rec)
    (tmp_path / "claims.json").write_text(json.dumps(claims))
    return tmp_path


def test_the_earlier_grid_is_read_at_its_code_version_and_time_limit_and_rejudged(tmp_path):
    gain = {"id": "vs-adadrone-mean", "figure": "f", "text": "t", "paper": 86.0, "unit": "m",
            "ours": 20.0, "verdict": HOLDS, "detail": ""}  # under half the paper's 86 m
    df, claims, version = load_before(_before_folder(tmp_path, [gain]))
    assert version == "old" and len(df) == 3  # not the 60 s twin, not the older version
    assert claims[0]["verdict_now"] == WEAKER

    now = pd.DataFrame([{"world": "mixed", "method": "navnet", "distance_m": 400.0,
                         "end_reason": "time_limit"},
                        {"world": "medium", "method": "oracle", "distance_m": 10.0,
                         "end_reason": "collision"}])  # fmt: skip
    rows = side_by_side(df, now).set_index(["world", "method"])
    navnet = rows.loc[("mixed", "navnet")]
    assert navnet["flights before"] == "2" and navnet["mean_m before"] == 200.0
    assert navnet["collisions before"] == 0.5 and navnet["flights now"] == "1"
    assert navnet["collisions now"] == 0.0
    assert rows.loc[("mixed", "codrone")]["e2e_ms before"] == 60.0
    assert rows.loc[("mixed", "codrone")]["flights now"] == "–"
    assert rows.loc[("medium", "oracle")]["flights before"] == "–"

    mine = [ClaimResult("vs-adadrone-mean", "f", "t", 86.0, "m", 50.0, HOLDS, ""),
            ClaimResult("new-claim", "f", "t", 1.0, "", 1.0, HOLDS, "")]
    verdicts = claims_side_by_side(claims, mine).set_index("claim")
    assert verdicts.loc["vs-adadrone-mean"].tolist() == [WEAKER, HOLDS]
    assert verdicts.loc["new-claim"].tolist() == ["–", HOLDS]


def test_a_folder_without_a_store_or_claims_is_a_clear_error(tmp_path):
    with pytest.raises(BeforeError, match="flights.jsonl and claims.json"):
        load_before(tmp_path)
    (tmp_path / "flights.jsonl").write_text("")
    (tmp_path / "claims.json").write_text("{}")
    with pytest.raises(BeforeError, match="no flights"):
        load_before(tmp_path)
    ResultStore(tmp_path / "flights.jsonl").append(_record("navnet", "mixed", 1.0, "collision"))
    (tmp_path / "claims.json").write_text('[{"no": "id"}]')
    with pytest.raises(BeforeError, match="not a claims table"):
        load_before(tmp_path)

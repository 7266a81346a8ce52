"""tools/compare_schedulers.py: a stored run's tables (no flight flown), the ratio to the best
fixed scheduler per cell, and a partial file that refuses rows of other settings."""

import json
import subprocess
import sys

import pytest

from tests.tool_module import TOOLS, load_tool

TOOL = TOOLS / "compare_schedulers.py"


def _tool():
    return load_tool("compare_schedulers")


def _row(scheduler, seed, distance, trace="bw1", e2e=10.0, **extra):
    return {"scheduler": scheduler, "seed": seed, "difficulty": "mixed", "speed": 2.0,
            "trace": trace, "distance_m": distance, "end": "time_limit", "hit": "",
            "e2e_mean_ms": e2e, "e2e_min_ms": 3.0, "depth_share": 0.0,
            "depth_by_near": {"none": [0, 10]}, "time_limit": 90.0,
            "depth_model": "standin", "caa": "steer", **extra}  # fmt: skip


def test_cell_ratios_divide_by_the_best_fixed_scheduler_in_each_cell():
    rows = [_row("a2c", 1, 50.0), _row("a2c", 2, 70.0), _row("onboard", 1, 80.0),
            _row("onboard", 2, 80.0), _row("local", 1, 100.0), _row("local", 2, 60.0),
            _row("a2c", 1, 40.0, trace="bw4"), _row("onboard", 1, 80.0, trace="bw4")]  # fmt: skip
    ratios = _tool().cell_ratios(rows, ["a2c"])
    # onboard and local both average 80 m there
    assert ratios[("mixed", 2.0, "bw1")]["a2c"] == pytest.approx(60.0 / 80.0)
    assert ratios[("mixed", 2.0, "bw4")]["a2c"] == pytest.approx(0.5)


def test_report_prints_a_stored_run_without_flying(tmp_path):
    f = tmp_path / "run.json"
    f.write_text(json.dumps([_row("a2c", 1, 50.0, e2e=20.0), _row("onboard", 1, 100.0)]))
    out = subprocess.run([sys.executable, str(TOOL), "--report", str(f), "a2c", "onboard"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "| mixed | 2 | bw1 | 0.50 |" in out.stdout  # a2c over the best fixed one
    assert "| a2c | 20 |" in out.stdout and "| onboard | 10 |" in out.stdout  # e2e per trace
    bad = tmp_path / "bad.jsonl"
    bad.write_text("{not json\n")
    out = subprocess.run([sys.executable, str(TOOL), "--report", str(bad), "a2c"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 2 and "cannot read" in out.stderr


def test_a_partial_file_refuses_rows_flown_under_other_settings(tmp_path):
    tool = _tool()
    f = tmp_path / "run.partial.jsonl"
    f.write_text(json.dumps(_row("a2c", 1, 50.0)) + "\n\n")
    assert len(tool.load_partial(f, 90.0, "standin", "steer")) == 1
    with pytest.raises(ValueError, match="flown with"):
        tool.load_partial(f, 90.0, "standin", "paper")
    f.write_text('{"scheduler": "a2c"}\n')
    with pytest.raises(ValueError, match="not a flight row"):
        tool.load_partial(f, 90.0, "standin", "steer")
    assert tool.load_partial(tmp_path / "absent.jsonl", 90.0, "standin", "steer") == []


def test_flights_prints_one_cells_flights_per_scheduler_and_trace(tmp_path):
    rows = [_row("a2c", 7, 47.0, hit="person", end="collision"),
            _row("a2c", 7, 47.0, trace="bw4", hit="person", end="collision"),
            _row("local", 7, 63.0, hit="van", end="collision", depth_share=0.3),
            _row("a2c", 8, 90.0)]  # fmt: skip
    table = _tool().flights_table(rows, ["local", "a2c"], (7, "mixed", 2.0)).splitlines()
    assert len(table) == 2 + 3 and table[2].startswith("| local | bw1 | 63.0 | collision | van")
    assert table[3].startswith("| a2c | bw1 | 47.0") and table[4].startswith("| a2c | bw4")
    f = tmp_path / "run.json"
    f.write_text(json.dumps(rows))
    run = [sys.executable, str(TOOL), "--report", str(f), "a2c", "local"]
    out = subprocess.run([*run, "--flights", "7:mixed:2"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.count("\n| a2c |") == 2
    bad = subprocess.run([*run, "--flights", "7-mixed"], capture_output=True, text=True)
    assert bad.returncode == 2 and "SEED:WORLD:V" in bad.stderr


def test_phases_are_part_of_a_flights_key_and_cells_pool_them(tmp_path):
    tool = _tool()
    old = _row("a2c", 7, 40.0)  # a row from before --phases: phase 0
    later = _row("a2c", 7, 80.0, phase=0.5)
    assert tool._key(old) != tool._key(later)
    assert tool._key(old) == tool._key(_row("a2c", 7, 1.0, phase=0.0))
    rows = [old, later, _row("onboard", 7, 60.0), _row("onboard", 7, 60.0, phase=0.5)]
    assert tool.cell_ratios(rows, ["a2c"])[("mixed", 2.0, "bw1")]["a2c"] == pytest.approx(1.0)
    table = tool.flights_table(rows, ["a2c"], (7, "mixed", 2.0)).splitlines()
    assert table[2].startswith("| a2c | bw1 | 40.0")
    assert table[3].startswith("| a2c | bw1 @0.50 | 80.0")
    bad = subprocess.run([sys.executable, str(TOOL), "--phases", "0", "a2c"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "--phases" in bad.stderr


def test_hits_and_phase_check_count_what_the_rows_hold():
    tool = _tool()
    rows = [_row("a2c", 7, 40.0, hit="wire"), _row("a2c", 7, 40.2, phase=0.5, hit="wire"),
            _row("a2c", 8, 50.0, hit="cart"), _row("a2c", 8, 90.0, phase=0.5),
            _row("onboard", 7, 80.0), _row("onboard", 7, 80.0, phase=0.5),
            _row("onboard", 8, 80.0), _row("onboard", 8, 80.0, phase=0.5)]  # fmt: skip
    hits = tool.hits_table(rows, ["a2c", "onboard"]).splitlines()
    assert hits[2] == "| mixed | 2 | wire 2, cart 1 | – |"
    check = tool.phase_check(rows, ["a2c", "onboard"]).splitlines()
    # first phase: a2c 45 m vs onboard 80 m; all phases: a2c 55.05 m
    first, pooled = 100 * (80 / 45 - 1), 100 * (80 / 55.05 - 1)
    assert check[2] == f"| mixed | 2 | bw1 | {first:.1f} % | {pooled:.1f} % |"
    assert check[-1].endswith("3 of 4 pairs.")  # a2c on seed 8 flew 50 m and 90 m

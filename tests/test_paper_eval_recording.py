"""Recordings of ``eval paper``'s flights: ``--record-flight KEY`` flies one stored flight
again with a recording (the same flight: its decisions and end match the store), a bad
key is a clear error, ``--list-flights`` shows the keys, and a run records its case study
once (``--no-record``: not at all)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from codrone.cli import main
from codrone.paper_eval.grid import FlightSpec
from codrone.paper_eval.runner import run_flights
from codrone.paper_eval.store import ResultStore
from tests.test_paper_eval import LATENCY, tiny_config

SCHEDULED = tuple(sorted({"scheduler": "offload", "rtt_ms": 40.0, **LATENCY}.items()))
SPECS = {
    "plain": FlightSpec("navnet", "navnet", "medium", 4000, 2.0, 3.0, 10.0),
    "scheduled": FlightSpec("offload", "navnet", "medium", 4001, 2.0, 3.0, 10.0, "bw4",
                            SCHEDULED),  # fmt: skip
}


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> ResultStore:
    """A store of two 3 s flights, one plain and one scheduled."""
    out = tmp_path_factory.mktemp("paper")
    store = ResultStore(out / "flights.jsonl")
    assert run_flights(list(SPECS.values()), store, workers=1, progress=False).flown == 2
    return store


def _record_of(store: ResultStore, kind: str) -> dict:
    (rec,) = [r for r in store.records() if r["spec"]["method"] == SPECS[kind].method]
    return rec


def _frames(path: Path) -> int:
    from rerun.chunk import RrdReader

    return sum(c.num_rows for c in RrdReader(path).stream().collect().stream()
               if str(c.entity_path) == "/camera/gray")  # fmt: skip


@pytest.mark.parametrize("kind", ["plain", "scheduled"])
def test_record_flight_flies_the_stored_flight_again_with_a_recording(store, kind, capsys):
    pytest.importorskip("rerun")
    rec = _record_of(store, kind)
    out = store.path.parent
    argv = ["eval", "paper", "--out", str(out), "--record-flight", rec["key"][:8]]
    assert main(argv) == 0  # a unique prefix is enough
    printed = capsys.readouterr().out
    (path,) = out.glob(f"{rec['spec']['method']}-medium-*-s{rec['spec']['seed']}-*.rrd")
    assert rec["key"][:10] in path.name
    assert f"codrone view {path}" in printed
    res = rec["result"]
    assert f"re-flown as stored: {res['end_reason']} after {res['distance_m']:.1f} m" in printed
    assert _frames(path) == res["decisions"] > 10  # one frame per stored decision


def test_an_unknown_or_malformed_key_is_refused_with_how_to_find_keys(store, caplog):
    out = str(store.path.parent)
    for key, says in (("0123456789abcdef0123", "no flight"), ("abc", "6 characters"),
                      ("not-hex", "hexadecimal")):  # fmt: skip
        caplog.clear()
        assert main(["eval", "paper", "--out", out, "--record-flight", key]) == 2
        assert says in caplog.text and "--list-flights" in caplog.text, caplog.text
    caplog.clear()
    empty = str(store.path.parent / "elsewhere")
    assert main(["eval", "paper", "--out", empty, "--record-flight", "abcdef"]) == 2
    assert "no result store" in caplog.text


def test_list_flights_prints_every_key_and_what_it_flew(store, capsys):
    assert main(["eval", "paper", "--out", str(store.path.parent), "--list-flights"]) == 0
    printed = capsys.readouterr().out
    assert "2 flights" in printed
    for kind in SPECS:
        rec = _record_of(store, kind)
        assert f"{rec['key']}  {rec['code_version']}*" in printed
    assert "offload on medium seed 4001 trace bw4 at 2 m/s for 3 s: time_limit" in printed


def test_without_the_viewer_extra_record_flight_is_refused_in_one_line(
    store, monkeypatch, capsys
):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now fails
    key = _record_of(store, "plain")["key"]
    assert main(["eval", "paper", "--out", str(store.path.parent), "--record-flight", key]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "viewer extra" in err[0]


def test_a_run_records_its_case_study_once_and_the_report_names_it(tmp_path, capsys):
    pytest.importorskip("rerun")
    out = tmp_path / "quick"
    argv = ["eval", "paper", "--quick", "--config", str(tiny_config(tmp_path, 3.0, "4000")),
            "--out", str(out), "--methods", "navnet", "--workers", "1", "--nav-runs", "3",
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert "recording the case study" in capsys.readouterr().out
    (path,) = out.glob("*.rrd")
    (case,) = [r for r in ResultStore(out / "flights.jsonl").records() if r["spec"]["timeline"]]
    assert path.name.startswith(f"{case['spec']['method']}-medium-bw4-v1.5-s4000-")
    assert _frames(path) == case["result"]["decisions"]
    assert f"codrone view {path}" in (out / "report.md").read_text()
    assert main(argv) == 0  # flies nothing, records nothing: the file is there
    assert "recording the case study" not in capsys.readouterr().out
    path.unlink()
    assert main([*argv, "--no-record"]) == 0
    assert not list(out.glob("*.rrd"))
    assert "--record-flight" in (out / "report.md").read_text()  # how to make it

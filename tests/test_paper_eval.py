"""`codrone eval paper`: config checks, method availability from the code, the resumable
store, local and Ray execution, claims, and the report (with the checked-in --quick grid)."""

import json
import math
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from codrone.cli import main
from codrone.paper_eval import capabilities
from codrone.paper_eval.capabilities import Capabilities
from codrone.paper_eval.claims import (
    FAILS,
    HOLDS,
    NOT_MEASURED,
    WEAKER,
    evaluate_claims,
    load_claims,
)
from codrone.paper_eval.config import DEFAULT_CONFIG, ConfigError, load_config, parse_config
from codrone.paper_eval.grid import FlightSpec, case_study_spec, expand, flight_key
from codrone.paper_eval.realtime import agree, run_spot_check, spot_check_specs
from codrone.paper_eval.report import ReportInputs, write_report
from codrone.paper_eval.runlog import read_header, read_runs
from codrone.paper_eval.runner import run_flights
from codrone.paper_eval.store import ResultStore, code_version

ALL_KEYWORDS = frozenset({"world", "policy", "control", "time_limit_s", "decision_hz",
                          "scheduler", "vlm", "trace", "rtt_ms", "profile", "edge_profile",
                          "deadline_ms", "vlm_pilot", "vlm_stall", "caa_mode",
                          "depth_model"})  # fmt: skip
BROAD2 = "standin:edge/weights/standin_depth_broad2.onnx"
LATENCY = {"profile": "jetson-nano", "edge_profile": "gpu-workstation", "deadline_ms": 250.0}


def tiny_config(tmp_path: Path, seconds: float = 3.0, seeds: str = "4000-4001") -> Path:
    """The checked-in config with a tinier [quick] grid (short flights, given seeds)."""
    text = DEFAULT_CONFIG.read_text()
    text = text.replace("time_limit_s = 20.0", f"time_limit_s = {seconds}")
    text = text.replace('seeds = "4000"\n', f'seeds = "{seeds}"\n', 1)
    text = text.replace("quick_time_limit_s = 20.0", f"quick_time_limit_s = {seconds}")
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


def test_the_checked_in_config_holds_the_papers_grid():
    cfg = load_config()
    assert cfg.grid.traces == ("bw1", "bw2", "bw3", "bw4")
    assert min(cfg.grid.speeds_m_s) <= 0.5 and max(cfg.grid.speeds_m_s) >= 3.0
    assert len(cfg.grid.seeds) == 5 and min(cfg.grid.seeds) >= 4000
    assert cfg.grid.time_limit_s == 300.0 and set(cfg.grid.worlds) == {"mixed", "medium"}
    labels = {m.label for m in cfg.methods.values()}
    for name in ("AdaDrone", "CoDrone w/o VLM", "Local", "Offload", "Offload w/o depth map",
                 "CoDrone"):  # fmt: skip
        assert name in labels
    assert "upper bound" in cfg.methods["oracle"].label
    assert cfg.nav_runtime == "onnx"  # the shipped export: the grid's cost is mostly NavNet


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda r: r["grid"].update(speeds_m_s=[1.0, -2.0]), "speeds_m_s"),
        (lambda r: r["grid"].update(methods=["navnet", "nope"]), "nope"),
        (lambda r: r["grid"].update(colour="red"), "unknown key"),
        (lambda r: r["methods"]["navnet"].pop("policy"), "policy"),
        (lambda r: r.update(extra={}), "unknown table"),
        (lambda r: r["grid"].update(seeds="x"), "seeds"),
        (lambda r: r["latency"].update(profile=""), "profile"),
        (lambda r: r["latency"].update(gpu="x"), "unknown key"),
        (lambda r: r["network"].update(rtt_ms=-1.0), "rtt_ms"),
        (lambda r: r["flight"].update(nav_runtime="tensorrt"), "nav_runtime"),
        (lambda r: r["spot_check"].update(methods=["navnet", "nope"]), "nope"),
        (lambda r: r["spot_check"].update(method="navnet"), "not both"),
        (lambda r: r["spot_check"].update(worlds=[]), "worlds"),
        (lambda r: r["spot_check"].update(trace=4), "trace"),
        (lambda r: r["spot_check"].update(seed=4000), "unknown key"),
    ],
)
def test_a_bad_config_is_a_clear_error(edit, message):
    import tomllib

    raw = tomllib.loads(DEFAULT_CONFIG.read_text())
    edit(raw)
    with pytest.raises(ConfigError, match=message):
        parse_config(raw)


def test_a_missing_or_broken_config_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("[grid\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(tmp_path / "bad.toml")


def test_every_method_flies_here_and_only_when_the_flight_takes_what_it_names():
    cfg = load_config()
    here = capabilities.detect()
    specs, skipped = expand(cfg, cfg.grid, here)
    assert not skipped  # the scheduler, the latency model, the VLM and `mixed` are all here
    assert {s.method for s in specs} == set(cfg.grid.methods)
    codrone = [s for s in specs if s.method == "codrone"]
    assert {s.trace for s in codrone} == set(cfg.grid.traces)
    assert codrone[0].fly_keywords() == {"scheduler": "a2c", "vlm": "standin", "rtt_ms": 40.0,
                                         "trace": codrone[0].trace, "caa_mode": "steer",
                                         "depth_model": BROAD2, **LATENCY}  # fmt: skip
    faithful = [s for s in specs if s.method == "codrone-paper"][0].fly_keywords()
    assert faithful["scheduler"] == "a2c-paper" and faithful["vlm_stall"] is False
    assert "caa_mode" not in faithful and faithful["depth_model"] == BROAD2
    assert cfg.claim_roles() == {"codrone": "codrone-paper", "codrone-novlm": "codrone-paper-novlm"}
    mappilot = [s for s in specs if s.method == "codrone-mappilot"]  # the upper bound's row
    assert mappilot and mappilot[0].fly_keywords()["vlm_pilot"] == "map"
    assert "vlm_pilot" not in codrone[0].fly_keywords()  # CoDrone: the perception pilot
    local = [s for s in specs if s.method == "local"]  # scheduled, but no link: no trace axis
    assert all(s.trace is None and s.fly_keywords() == {"scheduler": "local",
                                                        "depth_model": BROAD2, **LATENCY}
               for s in local)  # fmt: skip
    navnet = [s for s in specs if s.method == "navnet"]
    assert len(navnet) == 2 * len(cfg.grid.speeds_m_s) * len(cfg.grid.seeds)
    assert all(s.trace is None and s.fly_keywords() == {} for s in navnet)
    # A checkout without the scheduled route flies only the plain references.
    plain = Capabilities(frozenset({"world", "policy", "control", "vlm"}), ("medium",),
                         here.policies)  # fmt: skip
    specs, skipped = expand(cfg, cfg.grid, plain)
    assert {s.method for s in specs} == {"navnet", "oracle"}
    reasons = {s.what: s.reason for s in skipped}
    assert "`scheduler`" in reasons["codrone"] and "world mixed" in reasons
    # ... and one whose scheduler names differ says which it has.
    other = Capabilities(ALL_KEYWORDS, ("medium", "mixed"), here.policies,
                         ("a2c", "a2c-paper", "local"))  # fmt: skip
    _, skipped = expand(cfg, cfg.grid, other)
    assert {s.what for s in skipped} == {"adadrone", "offload", "offload-nodepth"}
    assert "no scheduler 'adadrone'" in {s.what: s.reason for s in skipped}["adadrone"]


def test_a_scheduled_flight_carries_latency_actions_and_its_timeline():
    from codrone.paper_eval.flight import fly_spec
    from codrone.paper_eval.metrics import flight_metrics

    options = tuple(sorted({"scheduler": "offload", "rtt_ms": 40.0, **LATENCY}.items()))
    spec = FlightSpec("offload", "navnet", "medium", 4000, 2.0, 3.0, 10.0, "bw1", options, True)
    res = fly_spec(spec.to_dict())
    assert res["scheduler"] == "offload" and res["trace"] == "bw1"
    assert 0 < res["e2e_ms"]["min"] <= res["e2e_ms"]["mean"] <= res["e2e_ms"]["max"]
    assert set(res["actions"]) <= {"edge@q95", "edge+depth@q95", "edge@q95>fallback",
                                   "edge+depth@q95>fallback"}  # fmt: skip
    rows = res["timeline"]
    assert len(rows) == res["decisions"] and rows[0]["t_s"] < rows[-1]["t_s"]
    assert {r["placement"] for r in rows} <= {0, 1} and all(r["compression"] in (95, None)
                                                            for r in rows)  # fmt: skip
    assert any(r["depth_used"] for r in rows) == ("edge+depth@q95" in res["actions"])
    m = flight_metrics(res)
    assert m["e2e_latency_ms_mean"] == pytest.approx(res["e2e_ms"]["mean"])
    assert m["actions"] == len(res["actions"]) and m["vlm_sessions"] == 0
    assert json.loads(m["action_mix"]) == res["actions"]
    # A plain reference has no latency model: no e2e columns, not zeros.
    plain = fly_spec(FlightSpec("navnet", "navnet", "medium", 4000, 2.0, 3.0, 10.0).to_dict())
    assert "e2e_latency_ms_mean" not in flight_metrics(plain)


def test_a_scheduled_flight_refuses_a_model_its_scheduler_does_not_fly():
    from codrone.paper_eval.flight import fly_spec

    options = (("scheduler", "adadrone"),)
    spec = FlightSpec("adadrone", "navnet", "medium", 4000, 2.0, 3.0, 10.0, "bw1", options)
    with pytest.raises(ValueError, match="flies navnet-rgb"):
        fly_spec(spec.to_dict())


def test_a_flights_key_covers_its_whole_spec_and_the_code_version():
    spec = FlightSpec("navnet", "navnet", "medium", 4000, 2.0, 60.0, 10.0)
    assert flight_key(spec, "v1") == flight_key(FlightSpec.from_dict(spec.to_dict()), "v1")
    assert flight_key(spec, "v1") != flight_key(spec, "v2")
    other = FlightSpec("navnet", "navnet", "medium", 4000, 2.0, 60.0, 10.0, trace="bw1")
    assert flight_key(spec, "v1") != flight_key(other, "v1")
    assert len(code_version()) == 16


def test_the_store_skips_a_torn_line_and_appends_after_it(tmp_path):
    store = ResultStore(tmp_path / "f.jsonl")
    rec = {"key": "a", "spec": {}, "result": {}}
    store.append(rec)
    with store.path.open("a") as fh:
        fh.write('{"key": "b", "spec"')  # a crash mid-write
    store.append({**rec, "key": "c"})
    assert [r["key"] for r in store.records()] == ["a", "c"]
    assert store.bad_lines == 1


def _specs(n_seeds: int, seconds: float = 3.0) -> list[FlightSpec]:
    return [FlightSpec("navnet", "navnet", "medium", 4000 + i, 2.0, seconds, 10.0)
            for i in range(n_seeds)]  # fmt: skip


def test_an_interrupted_run_resumes_and_never_flies_a_flight_twice(tmp_path):
    store = ResultStore(tmp_path / "flights.jsonl")
    specs = _specs(4)
    first = run_flights(specs, store, workers=1, progress=False, limit=2)  # "interrupted"
    assert (first.flown, first.already_stored) == (2, 0)
    second = run_flights(specs, store, workers=1, progress=False)
    assert (second.flown, second.already_stored) == (2, 2)
    third = run_flights(specs, store, workers=1, progress=False)
    assert (third.flown, third.already_stored) == (0, 4)
    records = store.records()
    assert len(records) == 4 == len({r["key"] for r in records})
    assert {r["spec"]["seed"] for r in records} == {4000, 4001, 4002, 4003}
    res = records[0]["result"]
    assert res["end_reason"] == "time_limit" and res["distance_m"] > 1.0
    assert res["policy_compute_ms"]["mean"] > 0.0 and "timeline" not in res


def test_a_failing_flight_is_reported_not_stored(tmp_path):
    store = ResultStore(tmp_path / "flights.jsonl")
    bad = FlightSpec("navnet", "navnet", "no-such-world", 1, 2.0, 3.0, 10.0)
    summary = run_flights([bad], store, workers=1, progress=False)
    assert summary.flown == 0 and len(summary.failed) == 1
    assert "no-such-world" in summary.failed[0]["error"]
    assert store.records() == []
    assert (tmp_path / "errors.jsonl").exists()


def test_quick_runs_every_method_end_to_end_and_a_second_run_flies_nothing(tmp_path, capsys):
    out = tmp_path / "quick"
    argv = ["eval", "paper", "--quick", "--out", str(out), "--workers", "1", "--nav-runs", "3",
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert "11 flown" in capsys.readouterr().out  # the ten methods and the case study
    report = (out / "report.md").read_text()
    assert "not available yet" not in report and "AdaDrone" in report
    for png in ("distance_by_speed", "qon_by_speed", "qon_by_bandwidth", "latency_by_bandwidth",
                "vlm_by_bandwidth", "vlm_by_speed", "nav_models", "case_study"):  # fmt: skip
        assert (out / f"{png}.png").stat().st_size > 10_000, png
    assert "Panels the record does not carry" not in report  # the timeline has every panel
    df = pd.read_csv(out / "flights.csv")
    assert set(df["method"]) == set(load_config().quick.methods)
    linked = df[df["trace"] != "none"]
    assert (linked["trace"] == "bw4").all() and (linked["e2e_latency_ms_min"] > 0).all()
    assert df[df["method"] == "navnet"]["e2e_latency_ms_mean"].isna().all()
    claims = {c["id"]: c for c in json.loads((out / "claims.json").read_text())}
    assert claims["nav-macs"]["verdict"] in (HOLDS, FAILS)
    # Every claim is measured: the methods it compares all flew.
    assert all(c["verdict"] != NOT_MEASURED for c in claims.values()), claims
    assert main(argv) == 0
    assert "0 flown" in capsys.readouterr().out
    # RUN.md's header: the flights stored, the wall time of the run that flew them only.
    runs = read_runs(out / "runs.jsonl")
    assert [r["flown"] for r in runs] == [11, 0]
    head = read_header(out / "RUN.md")
    assert head["flights"] == "11" and head["code_version"] == runs[0]["code_version"]
    assert float(head["wall_min"]) == round(runs[0]["wall_s"] / 60.0, 1)
    assert float(head["reference_cpu"]) == round(runs[0]["reference_cpu"], 4) > 0.0
    assert runs[1]["reference_cpu"] is None  # flew nothing, measured nothing


def test_a_stopped_run_keeps_its_flights_and_writes_its_line_of_the_run_log(tmp_path):
    config = tiny_config(tmp_path, seconds=3.0, seeds="4000-4009")
    out = tmp_path / "stopped"
    run = subprocess.Popen([sys.executable, "-m", "codrone.cli", "eval", "paper", "--quick",
                            "--config", str(config), "--out", str(out), "--workers", "1",
                            "--methods", "navnet", "--no-progress", "--no-record"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    store = out / "flights.jsonl"
    deadline = time.monotonic() + 120.0  # a bound on a hang, not a timing
    while not (store.exists() and store.read_text().count("\n") >= 1):
        assert run.poll() is None and time.monotonic() < deadline, run.stdout.read()
        time.sleep(0.2)
    run.send_signal(signal.SIGTERM)
    text = run.communicate(timeout=120)[0].decode()
    assert run.returncode == 130, text
    (line,) = read_runs(out / "runs.jsonl")
    assert line["interrupted"] is True and line["reference_cpu"] is None
    stored = len(ResultStore(store).records())
    assert 1 <= line["flown"] == stored < 11  # ten navnet flights + the case study
    assert read_header(out / "RUN.md")["flights"] == str(stored)
    assert not (out / "report.md").exists()


def test_ray_flies_the_same_flights_into_the_store(tmp_path, capsys):
    pytest.importorskip("ray")
    config = tiny_config(tmp_path, seconds=3.0, seeds="4000")
    out = tmp_path / "ray"
    argv = ["eval", "paper", "--quick", "--config", str(config), "--out", str(out),
            "--workers", "2", "--ray", "local", "--nav-runs", "3", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert "11 flown" in capsys.readouterr().out
    # Under the keys a local run uses: either way fills one store.
    cfg = load_config(config)
    specs, _ = expand(cfg, cfg.quick, capabilities.detect())
    case, _ = case_study_spec(cfg, capabilities.detect(), quick=True)
    expected = {flight_key(s, code_version()) for s in [*specs, case]}
    assert ResultStore(out / "flights.jsonl").keys() == expected


def _fake_records(cfg) -> list[dict]:
    """Made-up results for every method (test data only), to draw every figure."""
    recs = []
    later = Capabilities(ALL_KEYWORDS, ("medium", "mixed"), capabilities.detect().policies)
    specs, _ = expand(cfg, cfg.quick, later)
    base = {"adadrone": 100, "codrone-paper-novlm": 150, "local": 110, "offload": 130,
            "offload-nodepth": 90, "codrone-paper": 170, "navnet": 120, "oracle": 160,
            "codrone-novlm": 160, "codrone": 180}  # fmt: skip
    for spec in [s for s in specs if s.world == "medium"]:
        d = base[spec.method] + spec.seed % 7
        result = {"distance_m": float(d), "end_reason": "time_limit", "qon": d / 200,
                  "duration_s": 20.0, "decisions": 200, "wall_s": 1.0,
                  "e2e_latency_ms": {"mean": 300 - d, "min": 100 - d / 2, "max": 500 + d},
                  "actions": [1, 2],
                  "vlm_sessions": int(spec.method in ("codrone", "codrone-paper"))}  # fmt: skip
        recs.append({"key": flight_key(spec, code_version()), "code_version": code_version(),
                     "spec": spec.to_dict(), "result": result})  # fmt: skip
    timeline = [{"t_s": t / 10, "bandwidth_mbps": 2 + math.sin(t / 30), "placement": t % 50 > 25,
                 "compression": 0.9, "p": 0.1, "depth_used": t % 7 == 0, "s": 0.0}
                for t in range(200)]  # fmt: skip
    cs = FlightSpec("codrone-paper", "navnet", "medium", 4000, 1.5, 20.0, 10.0, "bw4", (), True)
    recs.append({"key": "cs", "code_version": code_version(), "spec": cs.to_dict(),
                 "result": {**recs[0]["result"], "timeline": timeline}})  # fmt: skip
    return recs


def test_the_report_draws_every_figure_once_every_method_has_flights(tmp_path):
    cfg = load_config(tiny_config(tmp_path, seeds="4000-4002"))
    store = ResultStore(tmp_path / "flights.jsonl")
    for rec in _fake_records(cfg):
        store.append(rec)
    inputs = ReportInputs(cfg, cfg.quick, True, [], "flown: CoDrone", "test", nav_runs=2)
    report = write_report(inputs, store, tmp_path).read_text()
    assert "Not drawn" not in report
    for png in ("distance_by_speed", "qon_by_speed", "qon_by_bandwidth", "latency_by_bandwidth",
                "vlm_by_bandwidth", "vlm_by_speed", "case_study", "nav_models"):  # fmt: skip
        assert (tmp_path / f"{png}.png").stat().st_size > 10_000, png
    claims = {c["id"]: c for c in json.loads((tmp_path / "claims.json").read_text())}
    assert claims["vs-adadrone-mean"]["verdict"] == HOLDS
    assert claims["vs-adadrone-mean"]["ours"] == pytest.approx(50.0)
    assert claims["latency-mean-min"]["verdict"] == HOLDS  # codrone 170 m -> lower latency
    assert claims["vlm-bw-all"]["verdict"] == HOLDS
    assert "Judged on `codrone-paper`" in report
    # The second table puts ours in CoDrone's place: its ablation flies 160 m, AdaDrone 100.
    ours = {c["id"]: c for c in json.loads((tmp_path / "claims_ours.json").read_text())}
    assert ours["vs-adadrone-mean"]["ours"] == pytest.approx(60.0)
    assert "## Where our CoDrone stands against each claim" in report
    # Against itself as the earlier grid: the same verdicts and figures on both sides.
    again = write_report(replace(inputs, before=str(tmp_path)), store, tmp_path / "again")
    section = again.read_text().split("## Before / after")[1].split("## Real-time")[0]
    before, now = (part.split(".")[0] for part in section.split("Claims before: ")[1]
                   .split(" Now: "))  # fmt: skip
    assert before == now
    assert "| medium | adadrone | 3 | 104.0 | 0 | 196.0 | 3 | 104.0 | 0 | 196.0 |" in section


def test_claims_compare_cells_and_say_not_measured_when_a_method_is_missing():
    claims = [c for c in load_claims() if c["id"] in ("offload-depth-all", "offload-depth-gain",
                                                       "vlm-bw-qon")]  # fmt: skip
    rows = [{"world": "medium", "method": m, "speed_m_s": v, "trace": "bw1", "distance_m": d,
             "qon": 0.9, "seed": s}
            for m, base in (("offload", 100.0), ("offload-nodepth", 90.0))
            for v in (1.0, 2.0) for s, d in ((1, base), (2, base + 20 * v))]  # fmt: skip
    rows[-1]["distance_m"] = 200.0  # offload-nodepth wins max and mean at 2 m/s
    df = pd.DataFrame(rows)
    out = {c.id: c for c in evaluate_claims(claims, df, ("bw1",), 1.5, None, {"codrone": "x"})}
    assert out["offload-depth-all"].verdict == FAILS
    assert out["offload-depth-all"].ours == pytest.approx(4 / 6)  # max and mean lost at 2 m/s
    # +10 m where the paper has +80 m: the direction holds, the magnitude does not.
    assert out["offload-depth-gain"].verdict == WEAKER
    assert out["offload-depth-gain"].ours == pytest.approx(10.0)
    assert "0.12× the paper's" in out["offload-depth-gain"].detail
    df.loc[(df["method"] == "offload") & (df["speed_m_s"] == 1.0), "distance_m"] += 40.0
    out = {c.id: c for c in evaluate_claims(claims, df, ("bw1",), 1.5, None, {"codrone": "x"})}
    assert out["offload-depth-gain"].verdict == HOLDS  # +50 m: 0.62× the paper's
    assert out["offload-depth-gain"].ours == pytest.approx(50.0)
    assert out["vlm-bw-qon"].verdict == NOT_MEASURED


def test_the_spot_check_names_methods_and_worlds_and_takes_the_older_single_keys():
    import tomllib

    sc = load_config().spot_check
    assert sc.methods == ("navnet", "codrone") and sc.worlds == ("mixed", "medium")
    assert sc.trace == "bw2" and sc.seeds == (4100, 4101)
    raw = tomllib.loads(DEFAULT_CONFIG.read_text())
    for key in ("methods", "worlds", "trace"):
        raw["spot_check"].pop(key)
    raw["spot_check"].update(method="navnet", world="medium")  # the committed grids' form
    old = parse_config(raw).spot_check
    assert old.methods == ("navnet",) and old.worlds == ("medium",) and old.trace == "bw2"


def test_the_spot_check_flies_each_method_as_the_real_time_stack_can():
    from codrone.paper_eval.realtime import REPO, demo_args

    cfg = load_config()
    flights, note = spot_check_specs(cfg, capabilities.detect())
    by_method: dict[str, list] = {}
    for f in flights:
        by_method.setdefault(f.spec.method, []).append(f)
    # every method on every world and seed
    assert {m: len(fs) for m, fs in by_method.items()} == {"navnet": 4, "codrone": 4}
    assert {(f.spec.world, f.spec.seed) for f in by_method["codrone"]} == {
        (w, s) for w in ("mixed", "medium") for s in (4100, 4101)}  # fmt: skip
    navnet = by_method["navnet"][0]
    assert navnet.spec.trace is None and navnet.demo == {"policy": "navnet", "no_edge": True,
                                                         "no_vlm": True}  # fmt: skip
    codrone = by_method["codrone"][0]
    twin = dict(codrone.spec.options)  # the grid's method, [latency]'s profiles included
    assert codrone.spec.trace == "bw2" and twin["scheduler"] == "a2c" and twin["vlm"] == "standin"
    assert (twin["profile"], twin["edge_profile"]) == ("jetson-nano", "gpu-workstation")
    depth = f"standin:{REPO / 'edge/weights/standin_depth_broad2.onnx'}"
    assert codrone.demo == {"policy": "navnet", "scheduler": "a2c", "caa": "steer",
                            "depth": depth, "rtt_ms": 40.0, "no_edge": False,
                            "no_vlm": False}  # fmt: skip
    assert "compute profiles" in note
    args = demo_args(codrone, Path("out/x"))
    assert (args.scheduler, args.caa, args.depth, args.trace, args.v_max, args.duration,
            args.difficulty, args.no_vlm) == ("a2c", "steer", depth, "bw2", 2.0, 60.0,
                                              codrone.spec.world, False)  # fmt: skip


@pytest.mark.parametrize(
    "method, why",
    [("codrone-novlm", "hover ablation"), ("codrone-mappilot", "perception pilot"),
     ("codrone-paper", "stalled trigger"), ("oracle", "not a companion policy"),
     ("local", "no scheduler 'local'")],
)  # fmt: skip
def test_a_method_the_real_time_stack_cannot_fly_is_named_with_the_reason(method, why):
    cfg = load_config()
    cfg = replace(cfg, spot_check=replace(cfg.spot_check, methods=(method,)))
    flights, note = spot_check_specs(cfg, capabilities.detect())
    assert flights == [] and why in note and cfg.methods[method].label in note


def test_a_spot_row_says_where_the_runtimes_may_part():
    from codrone.paper_eval.realtime import spot_row, twin_start_s

    cfg = load_config()
    flights, _ = spot_check_specs(cfg, capabilities.detect())
    spec = next(f.spec for f in flights if f.spec.method == "codrone")
    start = twin_start_s(spec)
    assert 1.0 < start < 10.0  # the twin's take-off to 2 m, in world time
    sim = {"distance_m": 81.24, "end_reason": "time_limit", "scheduler": "a2c",
           "edge_share": 1.0, "decisions": 599, "e2e_ms": {"mean": 54.71}, "vlm_sessions": 0}
    rt = {"distance_m": 102.93, "end_reason": "time_limit", "decisions": 289,
          "e2e_latency_ms": {"mean": 180.1}, "edge": {"replies_used": 289},
          "vlm": {"sessions": 1}, "bridge": {"sim_time_s": 73.28, "flight_duration_s": 60.0}}
    row = spot_row(spec, sim, rt, False, start)
    assert (row["method"], row["world"], row["seed"]) == ("codrone", spec.world, spec.seed)
    assert row["sim distance m"] == 81.2 and row["real-time distance m"] == 102.9
    assert row["real-time start world s"] == 13.28 and row["sim start world s"] == round(start, 2)
    assert (row["sim e2e ms"], row["real-time e2e ms"]) == (54.7, 180.1)
    assert (row["sim edge share"], row["real-time edge share"]) == (1.0, 1.0)
    assert row["real-time VLM sessions"] == 1 and row["agree"] == "no"
    failed = spot_row(spec, sim, {"distance_m": None, "end_reason": "failed: x"}, False)
    assert failed["real-time distance m"] is None and failed["real-time start world s"] is None


def test_the_aligned_twin_starts_at_the_given_world_time_and_is_the_twin_at_its_own():
    from codrone.paper_eval.flight import fly_spec
    from codrone.paper_eval.realtime import fly_aligned_twin, twin_start_s

    cfg = load_config()
    flights, _ = spot_check_specs(cfg, capabilities.detect())
    spec = replace(next(f.spec for f in flights if f.spec.method == "navnet"), time_limit_s=4.0)
    twin = fly_spec(spec.to_dict())
    same = fly_aligned_twin(spec, twin_start_s(spec))  # no hover: the twin, bit for bit
    assert same["distance_m"] == twin["distance_m"] and same["decisions"] == twin["decisions"]
    later = fly_aligned_twin(spec, twin_start_s(spec) + 5.0)
    assert later["duration_s"] == pytest.approx(4.0, abs=0.02)  # the flight is as long


def test_the_spot_check_compares_within_its_tolerance():
    sim = {"distance_m": 100.0, "end_reason": "time_limit"}
    assert agree(sim, {"distance_m": 85.0, "end_reason": "time_limit"}, 10.0, 0.2)
    assert not agree(sim, {"distance_m": 75.0, "end_reason": "time_limit"}, 10.0, 0.2)
    assert not agree(sim, {"distance_m": 100.0, "end_reason": "collision"}, 10.0, 0.2)
    assert not agree(sim, {"distance_m": None, "end_reason": "failed"}, 10.0, 0.2)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_real_time_flight_agrees_with_its_simulated_time_twin(tmp_path):
    cfg = load_config()
    cfg = replace(cfg, spot_check=replace(cfg.spot_check, methods=("navnet",),
                                          worlds=("medium",), seeds=(4000,),
                                          time_limit_s=20.0))  # fmt: skip
    store = ResultStore(tmp_path / "flights.jsonl")
    result = run_spot_check(cfg, capabilities.detect(), store, tmp_path)
    assert len(result["rows"]) == 1 and len(store.records()) == 1
    row = result["rows"][0]
    assert (row["method"], row["world"], row["seed"]) == ("navnet", "medium", 4000)
    assert row["real-time distance m"] is not None, row
    summary = json.loads((tmp_path / "spot_check" / "navnet-medium-4000" / "summary.json")
                         .read_text())  # fmt: skip
    # The twin is NavNet onboard: no edge link, no VLM stand-in in the real-time flight.
    assert set(summary["exit_codes"]) == {"companion", "bridge"}, summary["exit_codes"]
    # Both flights are 20 s of the bridge's simulated time from the first OFFBOARD.
    assert summary["bridge"]["flight_duration_s"] == pytest.approx(20.0, abs=0.02)
    # Where a shortfall would come from: decision rate, latency, frames, the bridge's lag.
    keys = ("decisions", "decision_latency_ms", "setpoint_gap_max_s", "offboard_loss_events")
    why = {k: summary.get(k) for k in keys}
    why |= {k: summary["bridge"][k] for k in ("frames_dropped", "behind_events")}
    assert result["agreed"] == 1, (row, why)
    assert json.loads((tmp_path / "spot_check.json").read_text()) == result


def test_vlm_stall_false_flies_only_the_papers_two_triggers(monkeypatch):
    import codrone.sim.vlm
    from codrone.paper_eval.flight import fly_spec

    built = []

    def recording(mode, world, seed=None, params=None):
        built.append((mode, params))
        return None  # fly without a module: only what it was built with matters here

    monkeypatch.setattr(codrone.sim.vlm, "sim_vlm_named", recording)
    base = (("scheduler", "a2c"), ("vlm", "standin"))
    for options in (base, (*base, ("vlm_stall", False))):
        spec = FlightSpec("c", "navnet", "medium", 4000, 2.0, 0.5, 10.0, "bw4", options)
        fly_spec(spec.to_dict())
    assert built[0] == ("standin", None)  # the default: SimVlmParams, stalled on
    assert built[1][1].invocation.stalled_enabled is False
    bad = FlightSpec("c", "navnet", "medium", 4000, 2.0, 0.5, 10.0, "bw4",
                     (*base, ("vlm_stall", "no")))  # fmt: skip
    with pytest.raises(ValueError, match="vlm_stall must be true or false"):
        fly_spec(bad.to_dict())


def test_vlm_pilot_picks_the_stand_ins_pilot(monkeypatch):
    import codrone.sim.vlm
    from codrone.paper_eval.flight import fly_spec

    built = []
    monkeypatch.setattr(
        codrone.sim.vlm,
        "sim_vlm_named",
        lambda mode, world, seed=None, params=None: built.append(params),
    )
    base = (("scheduler", "a2c"), ("vlm", "standin"))
    for pilot in ("map", "perception"):
        spec = FlightSpec("c", "navnet", "medium", 4000, 2.0, 0.5, 10.0, "bw4",
                          (*base, ("vlm_pilot", pilot)))  # fmt: skip
        fly_spec(spec.to_dict())
    assert [p.pilot for p in built] == ["map", "perception"]
    assert all(p.invocation.stalled_enabled for p in built)
    assert codrone.sim.vlm.SimVlmParams().pilot == "perception"  # CoDrone's default
    bad = FlightSpec("c", "navnet", "medium", 4000, 2.0, 0.5, 10.0, "bw4",
                     (*base, ("vlm_pilot", "oracle")))  # fmt: skip
    with pytest.raises(ValueError, match="vlm_pilot must be one of"):
        fly_spec(bad.to_dict())


def test_a_stored_claims_table_is_judged_again_by_the_gain_rule(tmp_path, capsys):
    import subprocess
    import sys

    from codrone.paper_eval.claims import rejudge

    stored = [
        {"id": "vlm-bw-qon", "paper": 3.0, "unit": "QoN points (%)", "ours": 0.24,
         "verdict": HOLDS},
        {"id": "vs-adadrone-mean", "paper": 86.0, "unit": "m", "ours": 103.0, "verdict": HOLDS},
        {"id": "offload-depth-gain", "paper": 80.0, "unit": "m", "ours": -5.0, "verdict": FAILS},
        {"id": "nav-macs", "paper": 0.333, "unit": "MACs", "ours": 0.72, "verdict": FAILS},
    ]  # fmt: skip
    now = {r["id"]: r["verdict_now"] for r in rejudge(stored, load_claims())}
    assert now == {"vlm-bw-qon": WEAKER, "vs-adadrone-mean": HOLDS,
                   "offload-depth-gain": FAILS, "nav-macs": FAILS}  # fmt: skip
    path = tmp_path / "claims.json"
    path.write_text(json.dumps(stored))
    tool = [sys.executable, "tools/rejudge_claims.py"]
    done = subprocess.run([*tool, str(path)], capture_output=True, text=True, check=True)
    assert "| vlm-bw-qon | 3 QoN points (%) | 0.24 | holds | **weaker than the paper** |" in (
        done.stdout)
    path.write_text("{not json")
    bad = subprocess.run([*tool, str(path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "not a claims table" in bad.stderr


def test_depth_model_picks_the_depth_network_on_both_routes(monkeypatch):
    import codrone.sim.assisted
    import edge.depth.registry
    from codrone.paper_eval.flight import fly_spec

    real, asked = edge.depth.registry.make_backend, []

    def recording(spec, threads=0):
        asked.append((spec, threads))
        return real(spec, threads=threads)

    monkeypatch.setattr(edge.depth.registry, "make_backend", recording)
    monkeypatch.setattr(codrone.sim.assisted, "make_backend", recording)
    broad2 = "standin:edge/weights/standin_depth_broad2.onnx"
    scheduled = FlightSpec("o", "navnet", "medium", 4000, 2.0, 1.0, 10.0, "bw1",
                           (("depth_model", broad2), ("scheduler", "offload")))  # fmt: skip
    res = fly_spec(scheduled.to_dict())
    assert res["actions"].get("edge+depth@q95", 0) > 0
    plain = FlightSpec("d", "navnet+depth", "medium", 4000, 2.0, 0.5, 10.0, None,
                       (("depth_model", broad2),))  # fmt: skip
    fly_spec(plain.to_dict())
    assert asked == [(broad2, 1), (broad2, 1)]  # one thread each: flights run side by side
    # A method naming it is flown (the evaluator reads the keyword itself), and it is
    # part of the flight's key: another depth network is another flight.
    assert "depth_model" in capabilities.detect().fly_parameters
    assert flight_key(plain, "v") != flight_key(replace(plain, options=()), "v")

"""The grid's run log and RUN.md's machine-readable header."""

from codrone.paper_eval.runlog import append_run, header, read_header, read_runs, write_header


def test_header_sums_the_runs_that_flew_this_code_version(tmp_path):
    log = tmp_path / "runs.jsonl"
    append_run(log, wall_s=600.0, flown=10, code_version="a")
    append_run(log, wall_s=1200.0, flown=20, code_version="a")
    append_run(log, wall_s=30.0, flown=0, code_version="a")  # found everything stored
    append_run(log, wall_s=900.0, flown=5, code_version="old")
    fields = header(read_runs(log), flights=30, git="abc1234", code_version="a")
    assert fields["wall_min"] == 30.0 and fields["flights"] == 30 and fields["git"] == "abc1234"
    assert fields["cores"] >= 1 and "reference_cpu" not in fields  # none measured it


def test_the_header_gives_the_mean_reference_cpu_of_the_runs_that_measured_it(tmp_path):
    log = tmp_path / "runs.jsonl"
    append_run(log, wall_s=60.0, flown=1, code_version="a", reference_cpu=0.1)
    append_run(log, wall_s=60.0, flown=1, code_version="a", reference_cpu=0.2)
    append_run(log, wall_s=60.0, flown=1, code_version="a", reference_cpu=None)
    append_run(log, wall_s=60.0, flown=1, code_version="old", reference_cpu=0.9)
    fields = header(read_runs(log), flights=3, git="g", code_version="a")
    assert fields["reference_cpu"] == 0.15
    write_header(tmp_path / "RUN.md", fields)
    assert read_header(tmp_path / "RUN.md")["reference_cpu"] == "0.15"


def test_the_header_replaces_an_old_one_and_keeps_what_was_written_below(tmp_path):
    run_md = tmp_path / "RUN.md"
    run_md.write_text("# How the grid was run\n\nBy hand.\n")
    write_header(run_md, {"wall_min": 1.5, "flights": 3, "cores": 2, "git": "g1",
                          "code_version": "v1"})  # fmt: skip
    write_header(run_md, {"wall_min": 2.5, "flights": 4, "cores": 2, "git": "g2",
                          "code_version": "v2"})  # fmt: skip
    text = run_md.read_text()
    assert text.startswith("wall_min: 2.5\nflights: 4\ncores: 2\ngit: g2\ncode_version: v2\n\n")
    assert text.endswith("# How the grid was run\n\nBy hand.\n") and "g1" not in text
    assert read_header(run_md) == {"wall_min": "2.5", "flights": "4", "cores": "2",
                                   "git": "g2", "code_version": "v2"}  # fmt: skip


def test_a_torn_run_log_line_is_skipped_and_named(tmp_path, caplog):
    log = tmp_path / "runs.jsonl"
    append_run(log, wall_s=1.0, flown=1, code_version="a")
    with log.open("a") as f:
        f.write('{"wall_s": 2\n[1, 2]\n')
    append_run(log, wall_s=3.0, flown=1, code_version="a")
    assert [r["wall_s"] for r in read_runs(log)] == [1.0, 3.0]
    assert "runs.jsonl:2" in caplog.text and "runs.jsonl:3" in caplog.text
    assert read_runs(tmp_path / "absent.jsonl") == []


def test_platform_info_reads_the_cpu_and_its_vector_extensions(tmp_path):
    from codrone.paper_eval.runlog import platform_info

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Some CPU 9000\n"
                       "flags\t\t: fpu sse4_2 avx avx2 fma avx512f\n"
                       "processor\t: 1\nmodel name\t: Some CPU 9000\nflags\t\t: fpu\n")  # fmt: skip
    info = platform_info(str(cpuinfo))
    assert info["cpu"] == "Some CPU 9000"
    assert info["isa"] == ["avx", "avx2", "fma", "avx512f"]
    assert {"python", "numpy", "onnxruntime", "torch", "pybullet"} <= info.keys()
    assert platform_info(str(tmp_path / "none"))["isa"] == []  # no /proc: no extensions


def test_runs_of_a_code_version_that_flew_on_another_platform_are_named(tmp_path):
    from codrone.paper_eval.runlog import other_platforms, platform_info

    log = tmp_path / "runs.jsonl"
    here = platform_info()
    append_run(log, wall_s=1.0, flown=3, code_version="a")  # this machine
    append_run(log, wall_s=1.0, flown=2, code_version="a", platform={"cpu": "elsewhere"})
    append_run(log, wall_s=1.0, flown=0, code_version="a", platform={"cpu": "found all"})
    append_run(log, wall_s=1.0, flown=5, code_version="old", platform={"cpu": "elsewhere"})
    runs = read_runs(log)
    assert runs[0]["platform"] == here
    assert [r["flown"] for r in other_platforms(runs, "a", here)] == [2]
    del runs[1]["platform"]  # a line from before the log had platforms: unknown
    assert other_platforms(runs, "a", here) == []


def test_a_resumed_grid_warns_when_its_store_flew_elsewhere(tmp_path, caplog):
    from codrone.paper_eval.cli import _warn_other_platforms
    from codrone.paper_eval.store import code_version

    append_run(tmp_path / "runs.jsonl", wall_s=1.0, flown=91, code_version=code_version(),
               started_at="2026-12-24T20:50:00Z", platform={"cpu": "another VM"})  # fmt: skip
    with caplog.at_level("WARNING"):
        _warn_other_platforms(tmp_path)
    assert "2026-12-24T20:50:00Z (91 flights) flew on another platform" in caplog.text

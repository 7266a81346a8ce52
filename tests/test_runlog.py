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

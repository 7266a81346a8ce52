"""The result store's code version: what a flight runs and reads, and nothing else."""

from __future__ import annotations

from codrone.paper_eval.store import ROOT, flight_files, hash_files


def _write(path, text=""):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_flights_files_are_its_import_closure_and_the_data_beside_it():
    files = {str(p.relative_to(ROOT)) for p in flight_files()}
    for needed in ("codrone/paper_eval/flight.py", "codrone/sim/flight.py", "navcore/caa.py",
                   "navcore/scheduler.py", "sitl_bridge/world.py", "edge/depth/standin.py",
                   "navcore/weights/navnet_gray.onnx", "navcore/weights/scheduler_a2c.npz",
                   "navcore/data/profiles/jetson-nano.json", "navcore/data/traces/bw1",
                   "edge/weights/standin_depth.pt"):  # fmt: skip
        assert needed in files, needed
    for not_flown in ("companion/settings.py", "edge/server.py", "codrone/paper_eval/report.py",
                      "codrone/cli.py", "codrone/paper_eval/recording.py",
                      "codrone/record/sim.py", "companion/recording.py"):  # fmt: skip
        assert not_flown not in files, not_flown
    assert not any(f.endswith((".md", ".png")) for f in files)


def test_a_lazy_import_and_data_count_a_module_nobody_imports_does_not(tmp_path):
    init = _write(tmp_path / "navcore/__init__.py")
    entry = _write(tmp_path / "navcore/a.py", "def f():\n    from . import b\n    return b\n")
    b = _write(tmp_path / "navcore/b.py", "from navcore.sub.c import X\n")
    sub_init = _write(tmp_path / "navcore/sub/__init__.py")
    c = _write(tmp_path / "navcore/sub/c.py", "X = 1\n")
    _write(tmp_path / "navcore/unused.py", "import os\n")
    data = _write(tmp_path / "navcore/data/profile.json", "{}")
    _write(tmp_path / "navcore/data/README.md", "docs")
    files = flight_files(tmp_path, "navcore/a.py")
    assert set(files) == {init, entry, b, sub_init, c, data}

    before = hash_files(tmp_path, files)
    _write(tmp_path / "navcore/unused.py", "import sys\n")
    _write(tmp_path / "navcore/data/README.md", "more docs")
    assert hash_files(tmp_path, flight_files(tmp_path, "navcore/a.py")) == before
    data.write_text('{"rtt_ms": 1}')
    assert hash_files(tmp_path, flight_files(tmp_path, "navcore/a.py")) != before

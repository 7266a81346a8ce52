"""The project's import graph has no circle between files, and the lab keeps its rooms.

The graph is grimp's (what import-linter checks the layers on): every import statement
counts, a lazy one inside a function included, since a circle through a lazy import still
ties the two files together.
"""

from __future__ import annotations

import graphlib
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("navcore", "runtime_kit", "camera_wire", "companion", "edge", "cloud_tools",
            "sitl_bridge", "codrone")  # fmt: skip
MAX_LOOSE_LAB_MODULES = 10


def import_cycle(packages: tuple[str, ...]) -> list[str] | None:
    """One circle of imports between the modules of ``packages``, or None."""
    graph = grimp.build_graph(*packages, cache_dir=None)
    deps = {m: graph.find_modules_directly_imported_by(m) for m in graph.modules}
    try:
        graphlib.TopologicalSorter(deps).prepare()
    except graphlib.CycleError as exc:
        return list(exc.args[1])
    return None


def test_no_import_circle_between_the_projects_files():
    cycle = import_cycle(PACKAGES)
    assert cycle is None, "import circle: " + " -> ".join(cycle or ())


def test_the_graph_holds_every_file_of_the_project():
    # A folder without __init__.py is a namespace package that grimp does not walk: its
    # circles would go unseen (and setuptools would not ship it).
    modules = grimp.build_graph(*PACKAGES, cache_dir=None).modules
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            assert name in modules, f"{path.relative_to(ROOT)} is not in the import graph"


def test_a_circle_through_a_lazy_import_is_found(tmp_path, monkeypatch):
    package = tmp_path / "circle_pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from circle_pkg.b import B\nA = 1\n")
    lazy_back = "B = 2\n\n\ndef f():\n    from circle_pkg import a\n    return a\n"
    (package / "b.py").write_text(lazy_back)
    (package / "c.py").write_text("from circle_pkg.a import A\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    cycle = import_cycle(("circle_pkg",))
    assert cycle is not None
    assert set(cycle) == {"circle_pkg.a", "circle_pkg.b"}

    (package / "b.py").write_text("B = 2\n")
    assert import_cycle(("circle_pkg",)) is None


def test_the_lab_keeps_its_modules_in_rooms():
    loose = sorted(p.name for p in (ROOT / "codrone").glob("*.py"))
    assert len(loose) <= MAX_LOOSE_LAB_MODULES, loose

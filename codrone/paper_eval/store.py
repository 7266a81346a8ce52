"""The result store: one JSON line per finished flight, appended as each flight ends.

A record is ``{"key", "code_version", "git", "spec", "result", "wall_s", "finished_at"}``;
``key`` is :func:`codrone.paper_eval.grid.flight_key` (the spec and the code version), so a
run skips every flight whose key is already stored and an interrupted run resumes where it
stopped. Each line is written whole and fsynced under an exclusive lock; a torn last line
(a crash mid-write) is skipped on reading and counted, never fatal.

The code version is a hash of what a flight runs and reads: every module of the project
that ``codrone/paper_eval/flight.py`` imports, directly or not (read from the source, so an
import inside a function counts too), and the data beside them — weights, latency
profiles, bandwidth traces. Not the report code, and not a runtime module no simulated
flight imports (the companion's settings, the edge's server), so editing a plot or a
config loader does not re-fly the grid, while retraining the scheduler or editing a
profile does.
"""

from __future__ import annotations

import ast
import fcntl
import functools
import hashlib
import json
import logging
import os
import subprocess
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
_PROJECT_PACKAGES = ("codrone", "navcore", "sitl_bridge", "companion", "edge", "cloud_tools",
                     "runtime_kit", "camera_wire")  # fmt: skip
_FLIGHT_ENTRY = "codrone/paper_eval/flight.py"  # what a worker runs for each flight
_DATA_FOLDERS = ("data", "weights")  # inside a package: what its modules read at run time
_NOT_READ = (".md", ".png")  # the documents and pictures beside the data


def _module_file(root: Path, module: str) -> Path | None:
    """The file a project module is loaded from, or None (not the project's)."""
    if module.split(".")[0] not in _PROJECT_PACKAGES:
        return None
    base = root.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _imported_modules(path: Path, module: str) -> set[str]:
    """Every module ``path`` names in an import statement, anywhere in it (a lazy import
    inside a function included), as absolute names; ``from a import b`` names both ``a``
    and ``a.b`` (b may be a module)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_bytes(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                stem = f"{base}.{node.module}" if node.module else base
            else:
                stem = node.module or ""
            names.add(stem)
            names.update(f"{stem}.{a.name}" for a in node.names)
    return names


def flight_files(root: Path = ROOT, entry: str = _FLIGHT_ENTRY) -> list[Path]:
    """The project's modules that ``entry`` imports, transitively (with the packages'
    ``__init__`` files, which an import runs), and the data folders of their packages."""
    start = ".".join(Path(entry).with_suffix("").parts)
    seen: dict[str, Path] = {}
    todo = [start]
    while todo:
        module = todo.pop()
        parts = module.split(".")
        for n in range(1, len(parts) + 1):  # importing a.b.c runs a/ and a/b/ first
            name = ".".join(parts[:n])
            path = _module_file(root, name)
            if path is not None and name not in seen:
                seen[name] = path
                todo.extend(_imported_modules(path, name))
    files = set(seen.values())
    for folder in {p.parent for p in files}:
        for name in _DATA_FOLDERS:
            data = folder / name
            if data.is_dir():
                files.update(p for p in data.rglob("*") if _is_read_data(p))
    return sorted(files)


def _is_read_data(path: Path) -> bool:
    return path.is_file() and path.suffix not in _NOT_READ and "__pycache__" not in path.parts


def hash_files(root: Path, files: list[Path]) -> str:
    """sha256 (16 hex) of the paths (relative to ``root``) and bytes of ``files``."""
    h = hashlib.sha256()
    for p in files:
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


@functools.cache
def code_version() -> str:
    """The hash of everything a flight runs and reads (:func:`flight_files`)."""
    return hash_files(ROOT, flight_files())


@functools.cache
def git_describe() -> str:
    """``git describe --always --dirty`` of the checkout, or "unknown" outside git."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT,
                             capture_output=True, text=True, timeout=10, check=True)  # fmt: skip
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class ResultStore:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.bad_lines = 0

    def records(self) -> list[dict[str, Any]]:
        """Every whole record in the file, in the order written (a later duplicate of a
        key, from two runs racing, is dropped)."""
        self.bad_lines = 0
        if not self.path.exists():
            return []
        out, seen = [], set()
        with self.path.open() as fh:
            for n, line in enumerate(fh, 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                    key = rec["key"]
                    rec["spec"], rec["result"]  # noqa: B018 (a record has both)
                except (json.JSONDecodeError, KeyError, TypeError):
                    self.bad_lines += 1
                    log.warning("%s line %d is not a whole record: skipped", self.path, n)
                    continue
                if key not in seen:
                    seen.add(key)
                    out.append(rec)
        return out

    def keys(self) -> set[str]:
        return {r["key"] for r in self.records()}

    def append(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, sort_keys=True, allow_nan=True) + "\n"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                # A torn line left by a crash must not swallow this record.
                if fh.tell() > 0 and not self._ends_with_newline():
                    fh.write("\n")
                fh.write(line)
                fh.flush()
                os.fsync(fh.fileno())
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def _ends_with_newline(self) -> bool:
        with self.path.open("rb") as fh:
            fh.seek(-1, os.SEEK_END)
            return fh.read(1) == b"\n"

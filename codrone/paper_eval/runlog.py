"""The grid's run log and RUN.md's machine-readable header.

Every ``codrone eval paper`` that flies appends one JSON line to ``runs.jsonl`` beside the
store: when it started and ended, its wall time, how many flights it flew and found
stored, the processes and cores, the git commit and the code version. A grid flown in
several runs (the store resumes) has several lines; its wall time is their sum over the
runs that flew this code version. A run stopped by Ctrl-C or SIGTERM writes its line too
(``interrupted``: true; the flights that landed are in the store) and exits 130.

:func:`write_header` puts the figures on RUN.md's first lines, ``key: value`` each, so a
script reads them without parsing prose; what the author wrote below the header is kept:

    wall_min: 117.4
    flights: 2161
    cores: 2
    git: 1a2b3c4
    code_version: 0986aed1c593760b
    reference_cpu: 0.0951

``reference_cpu`` is this machine's speed: CPU s per simulated s of one fixed flight
(:data:`codrone.paper_eval.runner.REFERENCE_SPEC`) flown after each run's flights, the
mean over the runs. Virtual machines of one name differ (the first grid's machine flew
NavNet at about half the CPU a simulated second of a later one's), so a ``wall_min`` is
read beside it.

Each line also holds the run's ``platform`` (:func:`platform_info`: the CPU, its vector
extensions, the numeric libraries' versions). A flight is the same bit for bit only on one
platform: ONNX Runtime's and numpy's kernels differ between CPUs without and with AVX-512,
and a flight amplifies the last bits of a network's output into another trajectory (the 19
flights of the second grid's seed 4100 flown on another VM differ from the same flights
flown again here by up to 109 m, with the same ends; the 414 flown here are identical).
:func:`other_platforms` names the runs of a code version that flew elsewhere, so a
resumed grid says when its store mixes them.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import time
from importlib import metadata
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

HEADER_KEYS = ("wall_min", "flights", "cores", "git", "code_version", "reference_cpu")
# The libraries whose kernels a flight's numbers go through.
_NUMERIC = ("numpy", "onnxruntime", "torch", "pybullet", "opencv-python-headless")
# The CPU extensions those kernels dispatch on.
_ISA = ("avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")


def _cpu(cpuinfo: str) -> tuple[str, list[str]]:
    model, flags = platform.processor() or platform.machine(), set()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and model in ("", platform.machine()):
            model = value.strip()
        elif key.strip() == "flags" and not flags:
            flags = set(value.split())
    return model, [f for f in _ISA if f in flags]


def platform_info(cpuinfo_path: str = "/proc/cpuinfo") -> dict[str, Any]:
    """The CPU (model, vector extensions), Python and the numeric libraries' versions."""
    try:
        cpuinfo = Path(cpuinfo_path).read_text()
    except OSError:
        cpuinfo = ""
    model, isa = _cpu(cpuinfo)
    libs = {}
    for name in _NUMERIC:
        try:
            libs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return {"cpu": model, "isa": isa, "python": platform.python_version(), **libs}


def other_platforms(runs: list[dict[str, Any]], code_version: str,
                    here: dict[str, Any]) -> list[dict[str, Any]]:  # fmt: skip
    """The runs of ``code_version`` that flew flights on a platform other than ``here``
    (a run from before the log had platforms counts as unknown, not as other)."""
    return [r for r in runs if r.get("code_version") == code_version and r.get("flown", 0) > 0
            and r.get("platform") not in (None, here)]  # fmt: skip


def append_run(path: str | Path, **fields: Any) -> dict[str, Any]:
    """Append one run's line (``fields`` plus ``cores``, ``finished_at`` and ``platform``)
    to ``path``."""
    finished = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    row = {"cores": os.cpu_count(), "finished_at": finished, "platform": platform_info(),
           **fields}  # fmt: skip
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("a") as f:
        f.write(json.dumps(row, sort_keys=True) + "\n")
    return row


def read_runs(path: str | Path) -> list[dict[str, Any]]:
    """The run lines of ``path`` ([] when there is none). A line that is not a JSON object
    (torn by a crash, edited by hand) is skipped with a warning naming it: the header then
    leaves that run out rather than a finished grid failing at its last step."""
    p = Path(path)
    if not p.exists():
        return []
    rows = []
    for n, line in enumerate(p.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            log.warning("%s:%d: not JSON (%s), skipped", p, n, exc.msg)
            continue
        if not isinstance(row, dict):
            log.warning("%s:%d: not a JSON object, skipped", p, n)
            continue
        rows.append(row)
    return rows


def header(runs: list[dict[str, Any]], flights: int, git: str, code_version: str) -> dict:
    """RUN.md's header figures for the grid at ``code_version``: the wall time summed over
    the runs that flew flights of it, the flights stored for it, the most cores any of
    those runs had, and their mean ``reference_cpu`` when they measured it."""
    mine = [r for r in runs if r.get("code_version") == code_version and r.get("flown", 0) > 0]
    wall_s = sum(float(r.get("wall_s", 0.0)) for r in mine)
    cores = max((int(r.get("cores") or 0) for r in mine), default=os.cpu_count() or 0)
    fields: dict[str, Any] = {"wall_min": round(wall_s / 60.0, 1), "flights": flights,
                              "cores": cores, "git": git, "code_version": code_version}  # fmt: skip
    refs = [float(r["reference_cpu"]) for r in mine if r.get("reference_cpu") is not None]
    if refs:
        fields["reference_cpu"] = round(sum(refs) / len(refs), 4)
    return fields


def write_header(run_md: str | Path, fields: dict[str, Any]) -> Path:
    """Write ``fields`` as RUN.md's first lines (``key: value``), replacing an earlier
    header and keeping the rest of the file."""
    p = Path(run_md)
    body = p.read_text().splitlines() if p.exists() else []
    while body and body[0].partition(":")[0] in HEADER_KEYS:
        body.pop(0)
    while body and not body[0].strip():
        body.pop(0)
    lines = [f"{k}: {fields[k]}" for k in HEADER_KEYS if k in fields]
    p.write_text("\n".join(lines + [""] + body) + "\n")
    return p


def read_header(run_md: str | Path) -> dict[str, str]:
    """RUN.md's header as strings (keys missing when the file has none)."""
    out = {}
    for line in Path(run_md).read_text().splitlines():
        key, sep, value = line.partition(":")
        if not sep or key not in HEADER_KEYS:
            break
        out[key] = value.strip()
    return out

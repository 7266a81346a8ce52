"""Flake hunt: the slow and real-time tests N times with a CPU hog beside them.

The hog is a seeded busy process pinned to one core, started before the first round and
stopped after the last (also on Ctrl-C). Each round is one pytest run with a JUnit XML
report; the table counts, per test, the rounds it failed or errored in.

    python tools/stress_tests.py --rounds 5                # `make test-stress`
    python tools/stress_tests.py --rounds 2 -- tests/test_mavlink_conformance.py
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

DEFAULT_SELECTION = ["-m", "slow or realtime", "tests"]

# The hog: integer work from a seeded generator, so every run burns the same way.
_HOG = """
import random, sys
rng = random.Random(int(sys.argv[1]))
x = rng.getrandbits(64)
while True:
    for _ in range(100_000):
        x = (x * 6364136223846793005 + 1442695040888963407) & 0xFFFFFFFFFFFFFFFF
"""


def start_hog(seed: int) -> subprocess.Popen[bytes]:
    """One busy process on one core (chosen by the seed among those this process may use)."""
    cores = sorted(os.sched_getaffinity(0))
    core = cores[seed % len(cores)]
    hog = subprocess.Popen([sys.executable, "-c", _HOG, str(seed)])
    os.sched_setaffinity(hog.pid, {core})
    return hog


def stop_hog(hog: subprocess.Popen[bytes]) -> None:
    if hog.poll() is None:
        hog.terminate()
        try:
            hog.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            hog.kill()
            hog.wait()


def failed_tests(junit: Path) -> tuple[list[str], int]:
    """(ids of the tests that failed or errored, tests run) from a JUnit XML report."""
    if not junit.exists():
        return ["<no report: pytest did not finish>"], 0
    failed, total = [], 0
    for case in ET.parse(junit).getroot().iter("testcase"):
        if case.find("skipped") is not None:
            continue
        total += 1
        if case.find("failure") is not None or case.find("error") is not None:
            module, name = case.get("classname", ""), case.get("name", "")
            failed.append(f"{module.replace('.', '/')}.py::{name}")
    return failed, total


def run_round(pytest_args: list[str], junit: Path) -> tuple[int, float]:
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
           f"--junitxml={junit}", *pytest_args]  # fmt: skip
    t0 = time.monotonic()
    rc = subprocess.call(cmd)
    return rc, time.monotonic() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rounds", type=int, default=5, help="pytest runs (default 5)")
    p.add_argument("--seed", type=int, default=29, help="the hog's seed (and its core)")
    p.add_argument("--no-hog", action="store_true", help="run without the hog (a baseline)")
    p.add_argument("pytest_args", nargs="*", help="after --: what pytest runs "
                   f"(default: {' '.join(DEFAULT_SELECTION)})")  # fmt: skip
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error("--rounds must be at least 1")
    selection = args.pytest_args or DEFAULT_SELECTION
    failures: Counter[str] = Counter()
    walls: list[float] = []
    runs = 0
    t0 = time.monotonic()
    hog = None if args.no_hog else start_hog(args.seed)
    try:
        with tempfile.TemporaryDirectory(prefix="codrone-stress-") as tmp:
            for i in range(1, args.rounds + 1):
                print(f"== round {i}/{args.rounds}: pytest {' '.join(selection)}", flush=True)
                junit = Path(tmp) / f"round{i}.xml"
                _, wall = run_round(selection, junit)
                failed, total = failed_tests(junit)
                walls.append(wall)
                runs = max(runs, total)
                failures.update(failed)
    finally:
        if hog is not None:
            stop_hog(hog)
    hog_note = "no hog" if hog is None else f"hog seed {args.seed} on 1 core"
    rounds_s = ", ".join(f"{w:.0f}" for w in walls)
    print(f"\n{args.rounds} rounds, {runs} tests each, {hog_note}; "
          f"wall {time.monotonic() - t0:.0f} s (rounds: {rounds_s} s)")  # fmt: skip
    if not failures:
        print("failures per test: none")
        return 0
    width = max(len(t) for t in failures)
    print(f"{'test'.ljust(width)}  failed")
    for test, n in sorted(failures.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"{test.ljust(width)}  {n}/{args.rounds}")
    return 1


if __name__ == "__main__":
    sys.exit(main())

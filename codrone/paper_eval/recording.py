"""Recordings of the store's flights for Rerun's viewer: ``codrone eval paper
--record-flight KEY`` for any stored flight, and the case study after each run.

A stored flight keeps its numbers, not its frames, so it is flown once more from its
stored spec through :func:`codrone.paper_eval.flight.fly_spec`, with the recording
flyers of :mod:`codrone.record.sim` in place of the plain ones: the same world, seed,
latency draws and scheduler coins, so the same flight when the store's code version is
this checkout's (:func:`compare` says whether the re-flown result matches the stored
one). The file goes next to the report: ``OUT/<method>-<world>[-<trace>]-v<speed>-s<seed>
-<key>.rrd``. Needs the ``viewer`` extra.
"""

from __future__ import annotations

import functools
import shlex
from pathlib import Path
from typing import Any

from codrone.paper_eval.store import ResultStore

MIN_PREFIX = 6  # a key may be given by a unique prefix this long, as git takes a hash
COMPARED = ("end_reason", "decisions", "distance_m")  # what must match for "the same flight"


class FlightNotFound(ValueError):
    """The key names no flight of the store (or more than one, by prefix)."""


def how_to_list(store: ResultStore) -> str:
    return (f"list the keys with `codrone eval paper --list-flights --store "
            f"{shlex.quote(str(store.path))}` (the \"key\" of each line of the store)")  # fmt: skip


def find_flight(store: ResultStore, key: str) -> dict[str, Any]:
    """The stored record whose key is ``key`` or starts with it (at least
    :data:`MIN_PREFIX` characters, matching one flight only); FlightNotFound otherwise."""
    key = key.strip().lower()
    if not store.path.exists():
        raise FlightNotFound(f"no result store at {store.path}: fly the grid first "
                             "(codrone eval paper), or name one with --store")  # fmt: skip
    if not key or any(c not in "0123456789abcdef" for c in key):
        raise FlightNotFound(f"--record-flight {key!r}: a flight key is hexadecimal; "
                             + how_to_list(store))  # fmt: skip
    records = store.records()
    exact = [r for r in records if r["key"] == key]
    if exact:
        return exact[0]
    matches = [r for r in records if r["key"].startswith(key)] if len(key) >= MIN_PREFIX else []
    if len(matches) == 1:
        return matches[0]
    if len(matches) > 1:
        raise FlightNotFound(f"--record-flight {key!r} starts {len(matches)} keys of "
                             f"{store.path}: give more of it; " + how_to_list(store))  # fmt: skip
    short = f" (a prefix needs {MIN_PREFIX} characters or more)" if len(key) < MIN_PREFIX else ""
    raise FlightNotFound(f"no flight {key!r} in {store.path} ({len(records)} flights){short}; "
                         + how_to_list(store))  # fmt: skip


def describe(spec: dict[str, Any]) -> str:
    """A flight's spec in a few words: method, world, trace, speed, seed, time limit."""
    trace = f" trace {spec['trace']}" if spec.get("trace") else ""
    return (f"{spec['method']} on {spec['world']} seed {spec['seed']}{trace} at "
            f"{spec['speed_m_s']:g} m/s for {spec['time_limit_s']:g} s")  # fmt: skip


def list_flights(store: ResultStore, version: str) -> list[str]:
    """One line per stored flight: key, code version (``*`` marks this checkout's), what
    it was, how it ended."""
    lines = []
    for r in store.records():
        res = r["result"]
        mark = "*" if r.get("code_version") == version else " "
        distance = res.get("distance_m")
        ended = f"{res.get('end_reason', '?')} after " + (
            f"{distance:.0f} m" if isinstance(distance, (int, float)) else "? m")
        lines.append(f"{r['key']}  {r.get('code_version', '?')}{mark}  {describe(r['spec'])}: "
                     f"{ended}")  # fmt: skip
    return lines


def recording_path(out: Path, record: dict[str, Any]) -> Path:
    """Where the recording of ``record`` goes: next to the report in ``out``."""
    from codrone.record.sim import flight_name  # no rerun import: the name only

    spec = record["spec"]
    parts = [spec["method"], spec["world"], spec.get("trace") or "", f"v{spec['speed_m_s']:g}",
             f"s{spec['seed']}", record["key"][:10]]  # fmt: skip
    return out / (flight_name("-".join(p for p in parts if p)) + ".rrd")


def record_flight(record: dict[str, Any], path: Path) -> dict[str, Any]:
    """Fly ``record``'s spec again with a recording at ``path``; the re-flown result.
    Raises :class:`companion.recording.RecordingUnavailable` without the viewer extra."""
    from codrone.paper_eval.flight import Flyers, fly_spec
    from codrone.record.sim import fly_policy_recorded, fly_recorded
    from companion.recording import require_rerun

    require_rerun()
    path.parent.mkdir(parents=True, exist_ok=True)
    flyers = Flyers(functools.partial(fly_policy_recorded, path),
                    functools.partial(fly_recorded, path))  # fmt: skip
    return fly_spec(record["spec"], flyers)


def compare(stored: dict[str, Any], flown: dict[str, Any]) -> list[str]:
    """What differs between the stored result and the re-flown one (:data:`COMPARED`;
    distances to the centimetre); empty when they are the same flight."""
    diffs = []
    for name in COMPARED:
        a, b = stored.get(name), flown.get(name)
        if isinstance(a, float) or isinstance(b, float):
            same = a is not None and b is not None and abs(float(a) - float(b)) < 0.01
        else:
            same = a == b
        if not same:
            diffs.append(f"{name} {a} stored, {b} re-flown")
    return diffs

"""Read a `codrone eval paper` result store world by world: for each (world, seed), how
each method's flights ended and how far they flew. A grid's verdicts rest on a handful of
worlds; this shows which obstacle on which world decides each of them.

    python tools/grid_by_world.py docs/results/full-grid/flights.jsonl
    python tools/grid_by_world.py STORE --code-version 0986aed1c593760b --speeds 1.5 2

One markdown table per world: a row per method, a column per speed, each cell
"mean distance m (how the flights ended: t time limit, c collision, s stopped, o other)"
over the traces (or the one traceless flight). Then the VLM sessions by trigger.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any

_END_CODES = {"time_limit": "t", "collision": "c", "stopped": "s"}


def load(path: Path, version: str | None) -> list[dict[str, Any]]:
    """The store's whole records (of one code version, when given); torn lines skipped."""
    out = []
    with path.open() as fh:
        for line in fh:
            try:
                rec = json.loads(line)
                rec["spec"], rec["result"]  # noqa: B018 (a record has both)
            except (json.JSONDecodeError, KeyError, TypeError):
                continue
            if version is None or rec.get("code_version") == version:
                out.append(rec)
    return out


def _cell(results: list[dict[str, Any]]) -> str:
    if not results:
        return "–"
    mean = sum(r["distance_m"] for r in results) / len(results)
    ends = collections.Counter(_END_CODES.get(r["end_reason"], "o") for r in results)
    return f"{mean:.0f} ({''.join(f'{n}{k}' for k, n in sorted(ends.items()))})"


def tables(records: list[dict[str, Any]], speeds: list[float] | None) -> list[str]:
    cells: dict[tuple, list[dict[str, Any]]] = collections.defaultdict(list)
    methods: list[str] = []
    all_speeds: set[float] = set()
    for rec in records:
        spec, res = rec["spec"], rec["result"]
        if spec.get("timeline"):  # the case study flies its world once more
            continue
        m = spec["method"]
        if m not in methods:
            methods.append(m)
        all_speeds.add(spec["speed_m_s"])
        cells[(spec["world"], spec["seed"], m, spec["speed_m_s"])].append(res)
    cols = sorted(all_speeds if speeds is None else set(speeds) & all_speeds)
    out = []
    for world, seed in sorted({(k[0], k[1]) for k in cells}):
        out += [f"### {world} {seed}", "",
                "| method | " + " | ".join(f"{v:g} m/s" for v in cols) + " |",
                "| --- |" + " --- |" * len(cols)]  # fmt: skip
        for m in methods:
            row = [_cell(cells.get((world, seed, m, v), [])) for v in cols]
            if any(c != "–" for c in row):
                out.append(f"| {m} | " + " | ".join(row) + " |")
        out.append("")
    triggers: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for rec in records:
        for trig, n in (rec["result"].get("vlm_triggers") or {}).items():
            triggers[rec["spec"]["method"]][trig] += n
    if triggers:
        out += ["### VLM sessions by trigger", ""]
        out += [f"- {m}: " + ", ".join(f"{t} {n}" for t, n in c.most_common())
                for m, c in triggers.items()]  # fmt: skip
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("store", type=Path, help="a result store (flights.jsonl)")
    ap.add_argument("--code-version", default=None, help="only this code version's flights")
    ap.add_argument("--speeds", nargs="+", type=float, default=None, help="only these speeds")
    args = ap.parse_args()
    if not args.store.is_file():
        print(f"no such store: {args.store}", file=sys.stderr)
        return 2
    records = load(args.store, args.code_version)
    if not records:
        print("no flights in the store (for that code version)", file=sys.stderr)
        return 2
    print("\n".join(tables(records, args.speeds)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

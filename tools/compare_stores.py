"""Compare two `codrone eval paper` result stores flight by flight: the flights both hold
(the same spec, whatever the code version) and whether their records are the same field for
field, wall-clock fields aside. What a change of the flight code that should change no
outcome (a thread count, a faster path) is checked with against a committed grid:

    python tools/compare_stores.py docs/results/full-grid/flights.jsonl out/grid-4100/flights.jsonl

Prints the count of common flights, how many are identical, and for each that is not, its
method, world, seed, speed, trace and the fields that differ (the first ten). Exit status
1 when any common flight differs, 2 when the stores share no flight.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from codrone.bench.grid_cases import WALL_FIELDS, same_record
from codrone.paper_eval.store import ResultStore

# Besides the flight's wall-clock fields: how long a family's shared prefix took.
_IGNORED = (*WALL_FIELDS, "shared_prefix_wall_s")


def _by_spec(path: Path) -> dict[str, dict[str, Any]]:
    return {json.dumps(r["spec"], sort_keys=True): r["result"]
            for r in ResultStore(path).records() if "result" in r}  # fmt: skip


def compare(a: Path, b: Path) -> tuple[int, list[tuple[dict[str, Any], list[str]]]]:
    """(flights in both stores, [(spec, differing fields)] of those whose records differ)."""
    left, right = _by_spec(a), _by_spec(b)
    common = sorted(left.keys() & right.keys())
    differ = []
    for key in common:
        ra, rb = left[key], right[key]
        fields = sorted(k for k in ra.keys() | rb.keys() if k not in _IGNORED
                        and not same_record(ra.get(k), rb.get(k)))  # fmt: skip
        if fields:
            differ.append((json.loads(key), fields))
    return len(common), differ


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path, help="a result store (flights.jsonl)")
    ap.add_argument("b", type=Path, help="another")
    args = ap.parse_args()
    for path in (args.a, args.b):
        if not path.is_file():
            print(f"no such store: {path}", file=sys.stderr)
            return 2
    n, differ = compare(args.a, args.b)
    if n == 0:
        print("the two stores share no flight (no spec in both)", file=sys.stderr)
        return 2
    for spec, fields in differ:
        print(f"{spec['method']} {spec['world']} seed {spec['seed']} {spec['speed_m_s']} m/s "
              f"{spec.get('trace') or '-'}: {', '.join(fields[:10])}")  # fmt: skip
    print(
        f"{n} flights in both stores: {n - len(differ)} identical field for field "
        f"(wall-clock fields aside), {len(differ)} differ"
    )
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())

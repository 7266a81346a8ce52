"""Fly a fixed set of grid flights and write their records, or compare two such files:
the check that a speed-up of the flight code leaves every flight as it was.

    python tools/flight_records.py fly out/records-new.json
    PYTHONPATH=/path/to/old/tree python tools/flight_records.py fly out/records-old.json
    python tools/flight_records.py compare out/records-old.json out/records-new.json

``fly``: each method's grid spec (``config/paper-eval.toml``; bw2 for the linked methods)
on each world, speed and seed of the set, cut to ``--seconds``. The default set is on
tuning seeds (world seeds 100-110, which only the scheduler's training draws from), never
on the held-out evaluation seeds. It uses only ``codrone.paper_eval``'s public functions,
so the same file flies an older tree put first on ``PYTHONPATH``. Wall-clock fields
(``policy_compute_ms``, ``wall_s``) are left out of the records.

``compare``: field by field; exits 1 if any flight differs, printing each difference
(numbers with their absolute difference).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

METHODS = ("navnet", "codrone", "codrone-paper", "offload", "oracle-steer")
WORLDS = ("mixed", "medium")
# (seed, speed m/s): fixed before any flight was compared.
CASES = ((101, 1.5), (106, 2.5))
WALL_FIELDS = ("policy_compute_ms", "wall_s")


def fly_all(
    methods: tuple[str, ...],
    worlds: tuple[str, ...],
    cases: tuple[tuple[int, float], ...],
    seconds: float,
) -> list[dict[str, Any]]:
    from codrone.paper_eval import capabilities
    from codrone.paper_eval.config import load_config
    from codrone.paper_eval.flight import fly_spec
    from codrone.paper_eval.grid import expand

    cfg = load_config()
    specs, _ = expand(cfg, cfg.grid, capabilities.detect())
    out = []
    for method in methods:
        for world in worlds:
            for seed, speed in cases:
                spec = next(s for s in specs if s.method == method and s.world == world
                            and s.speed_m_s == speed and s.trace in (None, "bw2"))  # fmt: skip
                spec = replace(spec, seed=seed, time_limit_s=seconds)
                start = time.perf_counter()
                result = fly_spec(spec.to_dict())
                wall = time.perf_counter() - start
                record = {k: v for k, v in result.items() if k not in WALL_FIELDS}
                print(f"{method} {world} seed {seed} {speed} m/s: {record['distance_m']:.2f} m, "
                      f"{record['end_reason']}, {record['decisions']} decisions, wall {wall:.1f} s",
                      flush=True)  # fmt: skip
                out.append({"method": method, "world": world, "seed": seed, "speed_m_s": speed,
                            "wall_s": wall, "record": record})  # fmt: skip
    return out


def _diffs(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}{k}: only in {'new' if k not in a else 'old'}")
            else:
                out += _diffs(a[k], b[k], f"{path}{k}.")
        return out
    if a == b or (a != a and b != b):  # equal, or both NaN
        return []
    if isinstance(a, int | float) and isinstance(b, int | float):
        return [f"{path[:-1]}: {a!r} vs {b!r} (|diff| {abs(a - b):.3g})"]
    return [f"{path[:-1]}: {a!r} vs {b!r}"]


def compare(old_path: str, new_path: str) -> int:
    old = json.loads(Path(old_path).read_text())
    new = json.loads(Path(new_path).read_text())
    if len(old) != len(new):
        print(f"{len(old)} flights vs {len(new)}")
        return 1
    differing = 0
    for a, b in zip(old, new, strict=True):
        name = f"{a['method']} {a['world']} seed {a['seed']} {a['speed_m_s']} m/s"
        d = _diffs(a["record"], b["record"])
        differing += bool(d)
        r = b["record"]
        print(f"{name}: {'IDENTICAL' if not d else 'DIFFERS'} ({r['distance_m']:.2f} m, "
              f"{r['end_reason']}, {r['decisions']} decisions); wall {a['wall_s']:.1f} -> "
              f"{b['wall_s']:.1f} s")  # fmt: skip
        for line in d:
            print("    " + line)
    wall_old = sum(a["wall_s"] for a in old)
    wall_new = sum(b["wall_s"] for b in new)
    print(f"{len(old) - differing} of {len(old)} flights identical field for field; wall "
          f"{wall_old:.0f} s -> {wall_new:.0f} s (separate runs: not a speed-up figure)")
    return 1 if differing else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    f = sub.add_parser("fly")
    f.add_argument("out")
    f.add_argument("--seconds", type=float, default=90.0)
    f.add_argument("--methods", default=",".join(METHODS))
    f.add_argument("--worlds", default=",".join(WORLDS))
    c = sub.add_parser("compare")
    c.add_argument("old")
    c.add_argument("new")
    args = ap.parse_args()
    if args.what == "compare":
        return compare(args.old, args.new)
    records = fly_all(tuple(args.methods.split(",")), tuple(args.worlds.split(",")), CASES,
                      args.seconds)  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(records, indent=1, allow_nan=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

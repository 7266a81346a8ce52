"""The scheduler table of docs/scheduler.md: every scheduler on the same held-out worlds,
from the paper grid's store and `codrone eval flights --scheduler ... --json` files.

    python tools/scheduler_table.py --store docs/results/speeds123-300s/flights.jsonl \\
        --flights docs/data/scheduler/threshold_*.json docs/data/scheduler/onboard_*.json \\
        --csv docs/data/scheduler/table_300s.csv

Prints one markdown row per (world, speed, scheduler), pooled over the four traces and the
seeds: mean / min / max distance, QoN, e2e latency mean of means / least min / greatest
max, collisions and stops (by kind). The grid's `codrone-novlm` flew the paper-state
actor, named `a2c` then and `a2c-paper` now (its VLM ablation hovers 5 s when a trigger
fires); its `local`, `onboard` here, and `onboard` from eval flights fly without a link,
once per seed.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import Counter, defaultdict
from pathlib import Path

GRID_METHODS = {"adadrone": "adadrone", "codrone-novlm": "a2c-paper", "local": "local",
                "offload": "offload", "offload-nodepth": "offload-nodepth"}  # fmt: skip
ORDER = ["a2c", "a2c-paper", "adadrone", "onboard", "local", "offload", "offload-nodepth",
         "threshold"]


def rows_from_store(path: Path) -> list[dict]:
    from codrone.paper_eval.store import ResultStore  # torn lines and duplicates handled there

    out = []
    for r in ResultStore(path).records():
        spec, res = r["spec"], r["result"]
        if spec.get("timeline") or spec["method"] not in GRID_METHODS:
            continue
        out.append(row(spec["world"], GRID_METHODS[spec["method"]], spec.get("trace") or "none",
                       spec["speed_m_s"], spec["seed"], res))  # fmt: skip
    return out


def rows_from_flights(path: Path) -> list[dict]:
    d = json.loads(path.read_text())
    world = d["config"]["difficulty"]
    return [row(world, run["scheduler"], run["trace"], run["speed_m_s"], rec["seed"], rec)
            for run in d["runs"] for rec in run["records"]]  # fmt: skip


def row(world: str, scheduler: str, trace: str, speed: float, seed: int, res: dict) -> dict:
    e2e = res.get("e2e_ms") or {}
    return {"world": world, "scheduler": scheduler, "trace": trace, "speed_m_s": float(speed),
            "seed": seed, "distance_m": res["distance_m"], "end_reason": res["end_reason"],
            "kind": res.get("end_obstacle_kind") or "", "qon": res["qon"],
            "e2e_mean": e2e.get("mean"), "e2e_min": e2e.get("min"), "e2e_max": e2e.get("max")}


def table(rows: list[dict]) -> str:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["world"], r["speed_m_s"], r["scheduler"])].append(r)
    lines = ["| world | m/s | scheduler | flights | mean m | min m | max m | QoN | "
             "e2e ms mean / min / max | collisions | stops |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key in sorted(groups, key=lambda k: (k[0], k[1], ORDER.index(k[2]))):
        g = groups[key]
        d = [r["distance_m"] for r in g]
        e = [r for r in g if r["e2e_mean"] is not None]
        e2e = (f"{sum(r['e2e_mean'] for r in e) / len(e):.0f} / {min(r['e2e_min'] for r in e):.0f}"
               f" / {max(r['e2e_max'] for r in e):.0f}") if e else "–"
        ends = {k: Counter(r["kind"] for r in g if r["end_reason"] == k)
                for k in ("collision", "stopped")}
        fmt = {k: ", ".join(f"{kind} {n}" for kind, n in c.most_common()) or "0"
               for k, c in ends.items()}
        lines.append(f"| {key[0]} | {key[1]:g} | {key[2]} | {len(g)} | {sum(d) / len(d):.1f} | "
                     f"{min(d):.1f} | {max(d):.1f} | {sum(r['qon'] for r in g) / len(g):.3f} | "
                     f"{e2e} | {fmt['collision']} | {fmt['stopped']} |")  # fmt: skip
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--store", type=Path, required=True, help="eval paper's flights.jsonl")
    ap.add_argument("--flights", type=Path, nargs="*", default=[], help="eval flights JSONs")
    ap.add_argument("--csv", type=Path, default=None, help="write every flight's row here")
    args = ap.parse_args()
    rows = rows_from_store(args.store)
    for p in args.flights:
        rows += rows_from_flights(p)
    print(table(rows))
    if args.csv:
        with args.csv.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

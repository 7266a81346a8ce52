"""Read a `codrone eval paper` result store world by world: for each (world, seed), how
each method's flights ended and how far they flew. A grid's verdicts rest on a handful of
worlds; this shows which obstacle on which world decides each of them.

    python tools/grid_by_world.py docs/results/full-grid/flights.jsonl
    python tools/grid_by_world.py STORE --code-version 0986aed1c593760b --speeds 1.5 2
    python tools/grid_by_world.py STORE --summary     # per world: each method's distances
    python tools/grid_by_world.py STORE --cost --exclude 01:54:00 02:28:30
    python tools/grid_by_world.py STORE --cost --frame-ms 2.5   # the renderer's share alone
    python tools/grid_by_world.py STORE --collisions --worlds mixed   # what each flight hit

Default: one markdown table per world: a row per method, a column per speed, each cell
"mean distance m (how the flights ended: t time limit, c collision, s stopped, o other)"
over the traces (or the one traceless flight); then the VLM sessions by trigger.
`--summary`: per world, each method's flights, mean / min / max distance, ends and VLM
sessions, and its mean distance per trace. `--cost`: per method and world, the summed
per-flight wall time against the simulated time (the case study included); with
`--exclude START END` (UTC times of day a flight finished in, e.g. while something else
shared the cores) it also costs those flights at their method and world's rate outside
the window and prints the grid's wall time on that many workers; with `--frame-ms MS`
the wall the renderer alone costs (every decision reads a frame). `--collisions`: per
(world, seed) and method, and per world and method (seed "all"), the flights, mean
distance, collisions, collisions per km flown and the obstacle kinds hit; then per world
and method the decisions that asked for depth within 10 m of each obstacle class (the
records' `depth_by_near`).
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path
from typing import Any

from codrone.paper_eval.store import ResultStore

_END_CODES = {"time_limit": "t", "collision": "c", "stopped": "s"}


def load(path: Path, version: str | None, time_limit_s: float | None,
         case_study: bool = False) -> list[dict[str, Any]]:
    """The store's grid flights, of one code version when given: those of one time limit
    (default: the longest; the spot check's shorter twins share the store), without the
    case study unless asked (it is a grid flight flown once more, with its timeline)."""
    records = [r for r in ResultStore(path).records()
               if version is None or r.get("code_version") == version]  # fmt: skip
    if not records:
        return []
    limit = time_limit_s or max(r["spec"]["time_limit_s"] for r in records)
    return [r for r in records if r["spec"]["time_limit_s"] == limit
            and (case_study or not r["spec"].get("timeline"))]  # fmt: skip


def _ends(results: list[dict[str, Any]]) -> str:
    ends = collections.Counter(_END_CODES.get(r["end_reason"], "o") for r in results)
    return "".join(f"{n}{k}" for k, n in sorted(ends.items()))


def _method_world(rec: dict[str, Any]) -> tuple[str, str]:
    return rec["spec"]["method"], rec["spec"]["world"]


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def tables(records: list[dict[str, Any]], speeds: list[float] | None) -> list[str]:
    cells: dict[tuple, list[dict[str, Any]]] = collections.defaultdict(list)
    methods = list(dict.fromkeys(r["spec"]["method"] for r in records))
    all_speeds = {r["spec"]["speed_m_s"] for r in records}
    for rec in records:
        s = rec["spec"]
        cells[(s["world"], s["seed"], s["method"], s["speed_m_s"])].append(rec["result"])
    cols = sorted(all_speeds if speeds is None else set(speeds) & all_speeds)
    out = []
    for world, seed in sorted({(k[0], k[1]) for k in cells}):
        out += [f"### {world} {seed}", "",
                "| method | " + " | ".join(f"{v:g} m/s" for v in cols) + " |",
                "| --- |" + " --- |" * len(cols)]  # fmt: skip
        for m in methods:
            got = [cells.get((world, seed, m, v), []) for v in cols]
            if any(got):
                row = [f"{_mean([r['distance_m'] for r in g]):.0f} ({_ends(g)})" if g else "–"
                       for g in got]  # fmt: skip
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


def summary(records: list[dict[str, Any]]) -> list[str]:
    by: dict[tuple, list[dict[str, Any]]] = collections.defaultdict(list)
    for rec in records:
        spec = rec["spec"]
        by[(spec["world"], spec["method"])].append(rec["result"])
        by[(spec["world"], spec["method"], spec.get("trace") or "–")].append(rec["result"])
    traces = sorted({k[2] for k in by if len(k) == 3})
    out = ["| world | method | flights | mean m | min m | max m | ends | VLM sessions | "
           + " | ".join(f"{t} mean m" for t in traces) + " |",
           "| --- |" + " --- |" * (7 + len(traces))]  # fmt: skip
    for key in sorted(k for k in by if len(k) == 2):
        res = by[key]
        dist = [r["distance_m"] for r in res]
        per_trace = [by.get((*key, t)) for t in traces]
        out.append(f"| {key[0]} | {key[1]} | {len(res)} | {_mean(dist):.1f} | {min(dist):.1f} | "
                   f"{max(dist):.1f} | {_ends(res)} | "
                   f"{sum(r.get('vlm_sessions') or 0 for r in res)} | "
                   + " | ".join(f"{_mean([r['distance_m'] for r in g]):.1f}" if g else "–"
                                for g in per_trace) + " |")  # fmt: skip
    return out


def collisions(records: list[dict[str, Any]]) -> list[str]:
    by: dict[tuple, list[dict[str, Any]]] = collections.defaultdict(list)
    for rec in records:
        spec = rec["spec"]
        by[(spec["world"], str(spec["seed"]), spec["method"])].append(rec["result"])
        by[(spec["world"], "all", spec["method"])].append(rec["result"])  # sorts last
    out = ["| world | seed | method | flights | mean m | collisions | per km | kinds hit |",
           "| --- |" + " --- |" * 7]  # fmt: skip
    for (world, seed, method), res in sorted(by.items()):
        hit = [r for r in res if r["end_reason"] == "collision"]
        km = sum(r["distance_m"] for r in res) / 1000.0
        kinds = collections.Counter(r.get("end_obstacle_kind") or "?" for r in hit)
        out.append(f"| {world} | {seed} | {method} | {len(res)} | "
                   f"{_mean([r['distance_m'] for r in res]):.1f} | {len(hit)} | "
                   f"{len(hit) / km if km else 0.0:.2f} | "
                   + ", ".join(f"{k} {n}" for k, n in kinds.most_common()) + " |")  # fmt: skip
    near: dict[tuple, list[int]] = collections.defaultdict(lambda: [0, 0])
    for rec in records:
        for cls, (asked, n) in (rec["result"].get("depth_by_near") or {}).items():
            cell = near[(rec["spec"]["world"], rec["spec"]["method"], cls)]
            cell[0] += asked
            cell[1] += n
    if near:
        out += ["", "| world | method | near | asked for depth | decisions | share % |",
                "| --- |" + " --- |" * 5]  # fmt: skip
        out += [f"| {w} | {m} | {c} | {a} | {n} | {100.0 * a / n if n else 0.0:.2f} |"
                for (w, m, c), (a, n) in sorted(near.items())]  # fmt: skip
    return out


def _shared_prefixes(records: list[dict[str, Any]]) -> tuple[int, float] | None:
    """(families, wall s saved) of the families among ``records``: a family of n flights
    that shared a prefix of p s ran it once instead of n times."""
    from codrone.paper_eval.family import family_key
    from codrone.paper_eval.grid import FlightSpec

    prefixes: dict[str, list[float]] = collections.defaultdict(list)
    for rec in records:
        p = rec["result"].get("shared_prefix_wall_s")
        if p is not None:
            prefixes[str(family_key(FlightSpec.from_dict(rec["spec"])))].append(float(p))
    families = [ps for ps in prefixes.values() if len(ps) > 1]
    if not families:
        return None
    return len(families), sum(ps[0] * (len(ps) - 1) for ps in families)


def cost(records: list[dict[str, Any]], exclude: tuple[str, str] | None, workers: int,
         frame_ms: float | None = None) -> list[str]:  # fmt: skip
    def inside(rec: dict[str, Any]) -> bool:
        return exclude is not None and exclude[0] <= rec["finished_at"][11:19] <= exclude[1]

    rate: dict[tuple, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0.0])
    for rec in records:
        key = (*_method_world(rec), inside(rec))
        rate[key][0] += 1
        rate[key][1] += rec["wall_s"]
        rate[key][2] += rec["result"]["duration_s"]
    out = ["| method | world | in window | flights | Σ wall s | Σ simulated s | wall / sim s |",
           "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for (m, w, ins), (n, wall, sim) in sorted(rate.items()):
        out.append(f"| {m} | {w} | {'yes' if ins else 'no'} | {n:.0f} | {wall:.0f} | {sim:.0f} | "
                   f"{wall / sim:.3f} |")  # fmt: skip
    wall = sum(r["wall_s"] for r in records)
    sim = sum(r["result"]["duration_s"] for r in records)
    out += ["", f"{len(records)} flights: Σ wall {wall:.0f} s, {sim:.0f} simulated s, "
                f"{wall / sim:.4f} s of wall per simulated s, {wall / len(records):.1f} s per "
                f"flight; {wall / workers / 60:.1f} min on {workers} workers."]  # fmt: skip
    shared = _shared_prefixes(records)
    if shared:
        out.append(f"Families flown as one (codrone.paper_eval.family): {shared[0]} of them "
                   f"shared {shared[1]:.0f} s of flight wall: Σ wall as flown "
                   f"{wall - shared[1]:.0f} s, {(wall - shared[1]) / workers / 60:.1f} min on "
                   f"{workers} workers (each flight's wall_s is its cost alone).")  # fmt: skip
    if frame_ms is not None:
        # Every decision reads one rendered frame; a family renders its shared prefix once,
        # so its members' decisions are scaled by the share of wall it flew as one.
        decisions = sum(r["result"].get("decisions", 0) for r in records)
        frames = decisions * ((wall - shared[1]) / wall if shared else 1.0)
        out.append(f"The renderer alone: {decisions} decisions (≈ {frames:.0f} frames rendered "
                   f"after family sharing) × {frame_ms:g} ms a frame = "
                   f"{frames * frame_ms / 1e3 / workers / 60:.1f} min on {workers} workers, "
                   "before any network, physics or control runs.")  # fmt: skip
    if exclude is not None:
        est = 0.0
        for rec in records:
            _, outside_wall, outside_sim = rate[(*_method_world(rec), False)]
            if inside(rec) and outside_sim > 0:
                est += rec["result"]["duration_s"] * outside_wall / outside_sim
            else:
                est += rec["wall_s"]
        out.append(f"Flights in {exclude[0]}–{exclude[1]} costed at their method and world's "
                   f"rate outside it: Σ wall {est:.0f} s, {est / workers / 60:.1f} min on "
                   f"{workers} workers.")  # fmt: skip
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("store", type=Path, help="a result store (flights.jsonl)")
    ap.add_argument("--code-version", default=None, help="only this code version's flights")
    ap.add_argument("--speeds", nargs="+", type=float, default=None, help="only these speeds")
    ap.add_argument("--time-limit", type=float, default=None,
                    help="only flights of this limit, s (default: the store's longest)")
    ap.add_argument("--summary", action="store_true", help="per world and method, per trace")
    ap.add_argument("--cost", action="store_true", help="wall time against simulated time")
    ap.add_argument("--exclude", nargs=2, metavar=("START", "END"), default=None,
                    help="with --cost: UTC times of day (HH:MM:SS) to cost at the outside rate")
    ap.add_argument("--workers", type=int, default=2, help="with --cost: flights in parallel")
    ap.add_argument("--frame-ms", type=float, default=None,
                    help="with --cost: CPU ms a camera frame (codrone bench flight prints it): "
                         "the wall of the renderer alone")  # fmt: skip
    ap.add_argument("--collisions", action="store_true",
                    help="per world, seed and method: collisions, per km, kinds hit; depth near")
    ap.add_argument("--worlds", nargs="+", default=None, help="only these worlds")
    args = ap.parse_args()
    if not args.store.is_file():
        print(f"no such store: {args.store}", file=sys.stderr)
        return 2
    records = load(args.store, args.code_version, args.time_limit, case_study=args.cost)
    if args.speeds:
        records = [r for r in records if r["spec"]["speed_m_s"] in args.speeds]
    if args.worlds:
        records = [r for r in records if r["spec"]["world"] in args.worlds]
    if not records:
        print("no flights in the store (for that code version and those speeds)", file=sys.stderr)
        return 2
    if args.cost:
        lines = cost(records, tuple(args.exclude) if args.exclude else None, args.workers,
                     args.frame_ms)  # fmt: skip
    elif args.collisions:
        lines = collisions(records)
    elif args.summary:
        lines = summary(records)
    else:
        lines = tables(records, args.speeds)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

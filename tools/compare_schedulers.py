"""Fly learned schedulers from weight files (and shipped or fixed ones by name) on the same
held-out worlds, traces and speeds; print one markdown row per scheduler, pooled.

    python tools/compare_schedulers.py --seeds 7200-7201 --difficulty mixed medium \\
        --speed 2 3 --trace bw2 --time-limit 90 \\
        a2c-paper onboard trained-ext=out/sched/a2c_extended_8k.npz \\
        trained-paper=out/sched/a2c_paper_8k.npz

A ``NAME=FILE`` argument loads ``FILE`` (any `codrone train scheduler` export); a bare name
is :func:`navcore.scheduler.make_scheduler`'s. Flights are seeded by the world seed; NavNet
runs on onnxruntime (the novelty input from the same pass), one thread a process;
``--depth-model`` and ``--caa`` as in `codrone eval flights`; ``--workers`` processes.
Besides the pooled row, a per-cell table (world, speed, trace) of mean distance, each
learned scheduler's ratio to the best fixed one there, the mean e2e latency per trace and
what the flights collided with; for a run with ``--phases``, how far apart the named
schedulers' cell means are on the first phase and on all of them.

``--phases K`` flies each world K times, every patrolling walker and vehicle started 0,
1/K, … of its cycle later (the latency draws stay the seed's): a cell's mean then pools
when the drone meets them, which one seed fixes once. Prefer an odd K: a walker crossing
the road half a cycle later is its own mirror image (at 0.3 of its path going one way,
at 0.7 coming back), so phases 1/2 apart mostly fly the same flight.

``--json FILE`` also keeps ``FILE.partial.jsonl``, a row appended as each flight lands: a
run that is cut off loses no flight, and the same command run again flies only the
missing ones (rows from a different ``--time-limit``, ``--caa`` or ``--depth-model`` are
refused, not mixed in).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from codrone.seeds import parse_seeds
from navcore.scheduler import FIXED  # a learned scheduler is judged against the best of these


def fly(spec: str, seed: int, difficulty: str, speed: float, trace: str, time_limit: float,
        depth_model: str = "standin", caa: str = "paper", phase: float = 0.0) -> dict:  # fmt: skip
    from codrone.sim.threads import single_threaded

    single_threaded()
    from codrone.sim.flight import fly_scheduled
    from codrone.sim.latency_files import make_latency
    from codrone.sim.pipeline import Pipeline
    from navcore.caa import ControlParams
    from navcore.scheduler import MlpScheduler, make_scheduler, reads_extended
    from sitl_bridge.world import generate_world, with_patrols_advanced

    name, _, path = spec.partition("=")
    scheduler = MlpScheduler(path, name) if path else make_scheduler(name)
    latency = make_latency("jetson-nano", "gpu-workstation", trace, 40.0)
    pipeline = Pipeline(latency, scheduler.nav_colour, 0.25, depth_spec=depth_model,
                        nav_runtime="onnx", novelty=reads_extended(scheduler))  # fmt: skip
    world = with_patrols_advanced(generate_world(seed, difficulty), phase)
    rec = fly_scheduled(world, scheduler, pipeline,
                        ControlParams(v_max_m_s=speed), time_limit, seed=seed, trace=trace,
                        caa_mode=caa)  # fmt: skip
    depth = sum(v for k, v in rec.actions.items() if "depth" in k)
    return {"scheduler": name, "seed": seed, "difficulty": difficulty, "speed": speed,
            "trace": trace, "distance_m": rec.distance_m, "end": rec.end_reason,
            "hit": rec.end_obstacle_kind, "e2e_mean_ms": rec.e2e_ms.get("mean"),
            "e2e_min_ms": rec.e2e_ms.get("min"), "depth_share": depth,
            "depth_by_near": rec.depth_by_near, "phase": phase}  # fmt: skip


def _near_novel(rows: list[dict]) -> str:
    """Pooled depth share of decisions within 10 m of a novel obstacle / all others, and
    their ratio (codrone.sim.flight.near_class)."""
    near, other = [0, 0], [0, 0]
    for r in rows:
        for cls, (with_depth, n) in r["depth_by_near"].items():
            acc = near if cls == "novel" else other
            acc[0], acc[1] = acc[0] + with_depth, acc[1] + n
    if near[1] == 0:
        return "– (no decision near one)"
    a, b = near[0] / near[1], other[0] / max(other[1], 1)
    ratio = f"{a / b:.1f}×" if b > 0 else ("∞" if a > 0 else "–")
    return f"{a:.2f} / {b:.2f} ({ratio}, {near[1]} near)"


def _fly_row(job: tuple) -> dict:
    row = fly(*job)
    row.update(time_limit=job[5], depth_model=job[6], caa=job[7])
    return row


def _key(row: dict) -> tuple:
    return (row["scheduler"], row["seed"], row["difficulty"], float(row["speed"]), row["trace"],
            float(row.get("phase", 0.0)))  # rows from before --phases flew phase 0


def load_partial(path: Path, time_limit: float, depth_model: str, caa: str) -> list[dict]:
    """Rows already flown into ``path`` (one JSON object a line); raises ValueError when a
    row was flown under other settings, or a line is not a row."""
    rows: list[dict] = []
    if not path.is_file():
        return rows
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            _key(row)
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}:{n}: not a flight row ({exc})") from exc
        theirs = (row.get("time_limit"), row.get("depth_model"), row.get("caa"))
        if theirs != (time_limit, depth_model, caa):
            ours = (time_limit, depth_model, caa)
            raise ValueError(f"{path}:{n}: flown with (time limit, depth model, CAA) "
                             f"{theirs}, not {ours}: use another --json")  # fmt: skip
        rows.append(row)
    return rows


def cell_ratios(rows: list[dict], learned: list[str]) -> dict[tuple, dict[str, float]]:
    """Per (world, speed, trace): each learned scheduler's mean distance over the best
    fixed scheduler's mean there (FIXED names flown in ``rows``)."""
    out: dict[tuple, dict[str, float]] = {}
    for cell in sorted({(r["difficulty"], r["speed"], r["trace"]) for r in rows}):
        here = [r for r in rows if (r["difficulty"], r["speed"], r["trace"]) == cell]
        fixed = [float(np.mean([r["distance_m"] for r in here if r["scheduler"] == f]))
                 for f in FIXED if any(r["scheduler"] == f for r in here)]  # fmt: skip
        if not fixed or max(fixed) <= 0:
            continue
        mean = {n: float(np.mean([r["distance_m"] for r in here if r["scheduler"] == n]))
                for n in learned if any(r["scheduler"] == n for r in here)}  # fmt: skip
        out[cell] = {n: m / max(fixed) for n, m in mean.items()}
    return out


def hits_table(rows: list[dict], names: list[str]) -> str:
    """What each named scheduler's flights collided with, per (world, speed): kinds with
    their counts, commonest first."""
    out = ["| world | V m/s | " + " | ".join(names) + " |", "|" + " --- |" * (2 + len(names))]
    for d, v in sorted({(r["difficulty"], r["speed"]) for r in rows}):
        cells = []
        for n in names:
            kinds = Counter(r["hit"] for r in rows if r["scheduler"] == n and r["hit"]
                            and (r["difficulty"], r["speed"]) == (d, v))  # fmt: skip
            cells.append(", ".join(f"{k} {c}" for k, c in kinds.most_common()) or "–")
        out.append(f"| {d} | {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def phase_check(rows: list[dict], names: list[str]) -> str:
    """For rows flown at several ``--phases``: per cell, how far apart the named
    schedulers' means are (max / min - 1) on the first phase alone and on all phases; and
    how often two of their flights half a cycle apart flew the same distance (within 0.5 m)."""
    phases = sorted({float(r.get("phase", 0.0)) for r in rows})
    mine = [r for r in rows if r["scheduler"] in names]
    out = ["| world | V m/s | trace | spread, first phase | spread, all phases |",
           "| --- | --- | --- | --- | --- |"]  # fmt: skip

    def spread(sel: list[dict]) -> float:
        means = [np.mean([r["distance_m"] for r in sel if r["scheduler"] == n]) for n in names
                 if any(r["scheduler"] == n for r in sel)]  # fmt: skip
        return max(means) / min(means) - 1.0

    for cell in sorted({(r["difficulty"], r["speed"], r["trace"]) for r in mine}):
        here = [r for r in mine if (r["difficulty"], r["speed"], r["trace"]) == cell]
        first = [r for r in here if float(r.get("phase", 0.0)) == phases[0]]
        out.append(f"| {cell[0]} | {cell[1]:g} | {cell[2]} | {100 * spread(first):.1f} % | "
                   f"{100 * spread(here):.1f} % |")  # fmt: skip
    by: dict[tuple, dict[float, float]] = {}
    for r in mine:
        key = (r["scheduler"], r["seed"], r["difficulty"], float(r["speed"]), r["trace"])
        by.setdefault(key, {})[float(r.get("phase", 0.0))] = r["distance_m"]
    pairs = [(a, round(a + 0.5, 9)) for a in phases if round(a + 0.5, 9) in phases]
    same = total = 0
    for flown in by.values():
        for a, b in pairs:
            if a in flown and b in flown:
                total += 1
                same += abs(flown[a] - flown[b]) < 0.5
    out.append("")
    out.append(f"Phases half a cycle apart that flew the same distance: {same} of {total} pairs.")
    return "\n".join(out)


def report(rows: list[dict], specs: list[str]) -> None:
    """Print the pooled table, the per-cell means, the ratios to the best fixed
    scheduler and the e2e latency per trace for ``specs`` (names or NAME=FILE)."""
    names = [s.partition("=")[0] for s in specs]
    print("| scheduler | flights | mean m | min m | max m | e2e mean / min ms | depth share "
          "| depth share near novel / elsewhere | ends |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for s in specs:
        name = s.partition("=")[0]
        mine = [r for r in rows if r["scheduler"] == name]
        ends: dict[str, int] = {}
        for r in mine:
            ends[r["end"]] = ends.get(r["end"], 0) + 1
        dist = [r["distance_m"] for r in mine]
        print(f"| {name} | {len(mine)} | {np.mean(dist):.1f} | {min(dist):.1f} | "
              f"{max(dist):.1f} | {np.mean([r['e2e_mean_ms'] for r in mine]):.0f} / "
              f"{min(r['e2e_min_ms'] for r in mine):.0f} | "
              f"{np.mean([r['depth_share'] for r in mine]):.2f} | {_near_novel(mine)} | "
              f"{', '.join(f'{k} {v}' for k, v in sorted(ends.items()))} |")
    cells = sorted({(r["difficulty"], r["speed"], r["trace"]) for r in rows})
    print()
    print("| world | V m/s | trace | " + " | ".join(names) + " |")
    print("|" + " --- |" * (3 + len(names)))
    for d, v, tr in cells:
        means = [np.mean([r["distance_m"] for r in rows if r["scheduler"] == n
                          and (r["difficulty"], r["speed"], r["trace"]) == (d, v, tr)])
                 for n in names]  # fmt: skip
        print(f"| {d} | {v:g} | {tr} | " + " | ".join(f"{m:.1f}" for m in means) + " |")
    learned = [n for n in names if n not in FIXED]
    ratios = cell_ratios(rows, learned)
    if ratios and learned:
        print()
        print("Mean distance over the best fixed scheduler's in the cell:")
        print("| world | V m/s | trace | " + " | ".join(learned) + " |")
        print("|" + " --- |" * (3 + len(learned)))
        for (d, v, tr), by in ratios.items():
            print(f"| {d} | {v:g} | {tr} | "
                  + " | ".join(f"{by[n]:.2f}" if n in by else "–" for n in learned) + " |")
        print("| least | | | " + " | ".join(
            f"{min(r[n] for r in ratios.values() if n in r):.2f}" for n in learned) + " |")
    print()
    print("Mean e2e latency (ms, mean of the flights' means) per trace:")
    traces = sorted({r["trace"] for r in rows})
    print("| scheduler | " + " | ".join(traces) + " |")
    print("|" + " --- |" * (1 + len(traces)))
    for n in names:
        cells_ms = [[r["e2e_mean_ms"] for r in rows if r["scheduler"] == n and r["trace"] == t
                     and r["e2e_mean_ms"] is not None] for t in traces]  # fmt: skip
        print(f"| {n} | " + " | ".join(f"{np.mean(c):.0f}" if c else "–" for c in cells_ms) + " |")
    print()
    print("What the flights collided with:")
    print(hits_table(rows, names))
    if len({float(r.get("phase", 0.0)) for r in rows}) > 1:
        print()
        print("Per cell, how far apart these schedulers' means are (max / min - 1):")
        print(phase_check(rows, names))


def flights_table(rows: list[dict], specs: list[str], cell: tuple[int, str, float]) -> str:
    """One markdown row per flight of ``cell`` (seed, world, speed), per scheduler named
    and trace: distance, end, what it hit, depth share and mean e2e."""
    names = [s.partition("=")[0] for s in specs]
    out = ["| scheduler | trace | m | end | hit | depth share | e2e mean ms |",
           "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    picked = [r for r in rows if (r["seed"], r["difficulty"], float(r["speed"])) == cell
              and r["scheduler"] in names]  # fmt: skip
    for r in sorted(picked, key=lambda r: (names.index(r["scheduler"]), r["trace"],
                                           r.get("phase", 0.0))):  # fmt: skip
        hit = r["hit"] or "-"
        trace = r["trace"] + (f" @{r['phase']:.2f}" if r.get("phase") else "")
        out.append(f"| {r['scheduler']} | {trace} | {r['distance_m']:.1f} | {r['end']} | "
                   f"{hit} | {r['depth_share']:.2f} | {r['e2e_mean_ms']:.0f} |")  # fmt: skip
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("schedulers", nargs="+")
    ap.add_argument("--seeds", default="7200-7201")
    ap.add_argument("--difficulty", nargs="+", default=["mixed", "medium"])
    ap.add_argument("--speed", nargs="+", type=float, default=[2.0, 3.0])
    ap.add_argument("--trace", nargs="+", default=["bw2"])
    ap.add_argument("--time-limit", type=float, default=90.0)
    ap.add_argument("--depth-model", default="standin")
    ap.add_argument("--caa", choices=("paper", "steer"), default="paper")
    ap.add_argument("--phases", type=int, default=1,
                    help="fly each world K times, its patrolling walkers and vehicles "
                         "started 0, 1/K, … of their cycle later: flights paired over "
                         "when the drone meets them (cells pool seeds and phases; odd K: "
                         "half a cycle apart mostly repeats a flight)")  # fmt: skip
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--report", type=Path, default=None,
                    help="fly nothing: print the tables of a --json file (or its "
                         ".partial.jsonl) for the schedulers named")  # fmt: skip
    ap.add_argument("--flights", default=None, metavar="SEED:WORLD:V",
                    help="with --report: print that cell's flights, one row each, on "
                         "every trace")  # fmt: skip
    args = ap.parse_args(argv)
    if args.flights and not args.report:
        ap.error("--flights needs --report")
    if args.phases < 1:
        ap.error(f"--phases must be >= 1, got {args.phases}")
    if args.report:
        try:
            text = args.report.read_text()
            lines = [line for line in text.splitlines() if line.strip()]
            rows = (json.loads(text) if args.report.suffix == ".json"
                    else [json.loads(line) for line in lines])  # fmt: skip
        except (OSError, json.JSONDecodeError) as exc:
            print(f"compare_schedulers: cannot read {args.report}: {exc}", file=sys.stderr)
            return 2
        have = {r.get("scheduler") for r in rows}
        named = [s for s in args.schedulers if s.partition("=")[0] in have]
        if args.flights:
            try:
                seed, world, speed = args.flights.split(":")
                cell = (int(seed), world, float(speed))
            except ValueError:
                ap.error(f"--flights {args.flights!r}: expected SEED:WORLD:V, e.g. 7802:mixed:1")
            print(flights_table(rows, named, cell))
            return 0
        report(rows, named)
        return 0
    phases = [k / args.phases for k in range(args.phases)]
    jobs = [(s, seed, d, v, tr, args.time_limit, args.depth_model, args.caa, ph)
            for s in args.schedulers for seed in parse_seeds(args.seeds)
            for d in args.difficulty for v in args.speed for tr in args.trace
            for ph in phases]  # fmt: skip
    partial = args.json.with_suffix(".partial.jsonl") if args.json else None
    try:
        rows = load_partial(partial, args.time_limit, args.depth_model, args.caa) if partial else []
    except ValueError as exc:
        print(f"compare_schedulers: {exc}", file=sys.stderr)
        return 2
    job_key = {j: (j[0].partition("=")[0], j[1], j[2], float(j[3]), j[4], j[8]) for j in jobs}
    rows = [r for r in rows if _key(r) in set(job_key.values())]
    done = {_key(r) for r in rows}
    todo = [j for j in jobs if job_key[j] not in done]
    if done:
        print(f"{len(done)} flights already in {partial}; flying {len(todo)}", flush=True)
    from tqdm import tqdm

    def land(row: dict) -> None:
        rows.append(row)
        if partial:
            partial.parent.mkdir(parents=True, exist_ok=True)
            with partial.open("a") as fh:
                fh.write(json.dumps(row) + "\n")

    if args.workers > 1 and todo:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.workers) as pool:
            for row in tqdm(pool.map(_fly_row, todo), total=len(todo), unit="flight"):
                land(row)
    else:
        for job in tqdm(todo, unit="flight"):
            land(_fly_row(job))
    report(rows, args.schedulers)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

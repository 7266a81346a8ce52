"""Figures of docs/scheduler.md from the files ``codrone eval flights`` writes:
the Fig. 15-style timeline (bandwidth, l, c, p, o over a flight) and the result table.

    python -m codrone.scheduler.plots timeline out/scheduler/timeline_bw4.jsonl bw4 OUT.png
    python -m codrone.scheduler.plots curves OUT.png RUN1.json RUN2.json …
    python -m codrone.scheduler.plots merge OUT.json A.json B.json …
    python -m codrone.scheduler.plots table out/scheduler/eval.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from companion.link_shaper import resolve_trace


def plot_timeline(jsonl: str | Path, trace: str, png: str | Path, scheduler: str = "a2c") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in Path(jsonl).read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r["scheduler"] == scheduler and r["trace"] == trace]
    if not rows:
        raise ValueError(f"{jsonl}: no decisions of {scheduler} on {trace}")
    t = np.array([r["t_capture_s"] for r in rows])
    edge = np.array([r["where"] == "edge" for r in rows], float)
    quality = np.array([float(r["action"].split("@q")[1]) if "@q" in r["action"] else np.nan
                        for r in rows])  # fmt: skip
    depth = np.array(["+depth" in r["action"] for r in rows], float)
    p = np.array([r["p"] for r in rows])
    tr = resolve_trace(trace)
    tt = np.linspace(0, t.max(), 2000)
    bw = [tr.at(x) for x in tt]
    fig, ax = plt.subplots(5, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(tt, bw, lw=1)
    ax[0].set_ylabel("Mbit/s")
    ax[0].set_title(f"(a) bandwidth, trace {trace}", fontsize=9)
    ax[1].step(t, edge, where="post", lw=0.8)
    ax[1].set_ylabel("l")
    ax[1].set_yticks([0, 1], ["onboard", "edge"])
    ax[1].set_title("(b) where NavNet ran", fontsize=9)
    ax[2].plot(t, quality, ".", ms=2)
    ax[2].set_ylabel("c")
    ax[2].set_yticks([60, 80, 95])
    ax[2].set_title("(c) JPEG quality of edge decisions", fontsize=9)
    ax[3].plot(t, p, lw=0.8)
    ax[3].set_ylabel("p")
    ax[3].set_title("(d) collision probability", fontsize=9)
    ax[4].step(t, depth, where="post", lw=0.8)
    ax[4].set_ylabel("o")
    ax[4].set_yticks([0, 1], ["none", "depth"])
    ax[4].set_title("(e) depth assistance", fontsize=9)
    ax[4].set_xlabel("flight time, s")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return Path(png)


def plot_curves(summaries: list[str | Path], png: str | Path) -> Path:
    """Learning curves of several ``train scheduler`` runs side by side: return per
    decision and episode length (decisions per 30 s episode) against training steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for path in summaries:
        s = json.loads(Path(path).read_text())
        c = s["curve"]
        if not c:
            continue
        x = np.array([e["step"] for e in c])
        per = np.array([e["return"] / max(e["length"], 1) for e in c])
        n = np.array([e["length"] for e in c], float)
        label = f"{s.get('name', s['action_set'])}, reward {s['reward']}, seed {s.get('seed', 0)}"
        ax[0].plot(x, per, ".-", alpha=0.7, label=label)
        ax[1].plot(x, n, ".-", alpha=0.7, label=label)
    ax[0].set_ylabel("return per decision")
    ax[1].set_ylabel("decisions per episode")
    for a in ax:
        a.set_xlabel("training steps (decisions)")
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return Path(png)


def merge_results(paths: list[str | Path], out: str | Path) -> Path:
    """One result from several ``eval flights`` JSONs (e.g. more seeds run later): records
    joined per (scheduler, trace, speed), aggregates recomputed."""
    from codrone.sim.flight import FlightRecord, aggregate

    runs: dict[tuple, dict] = {}
    seeds: list[int] = []
    config: dict = {}
    for path in paths:
        res = json.loads(Path(path).read_text())
        config = config or res["config"]
        seeds += res["config"]["seeds"]
        for run in res["runs"]:
            key = (run["policy"], run.get("trace", ""), run["speed_m_s"])
            runs.setdefault(key, {**run, "records": []})["records"] += run["records"]
    fields = FlightRecord.__dataclass_fields__
    for run in runs.values():
        run["records"].sort(key=lambda r: r["seed"])
        recs = [FlightRecord(**{k: r[k] for k in fields if k in r}) for r in run["records"]]
        run["aggregate"] = aggregate(recs)
    merged = {"config": {**config, "seeds": sorted(set(seeds))}, "runs": list(runs.values())}
    Path(out).write_text(json.dumps(merged, indent=1) + "\n")
    return Path(out)


def table(result_json: str | Path) -> str:
    """A markdown table, one row per (scheduler, trace, speed)."""
    result = json.loads(Path(result_json).read_text())
    lines = ["| scheduler | trace | V m/s | mean m | min m | max m | QoN | e2e ms mean / min / max "
             "| edge share | collisions (kind) | ends |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for run in result["runs"]:
        a = run["aggregate"]
        if not a.get("flights"):
            continue
        d, q, e = a["distance_m"], a["qon"] or {"mean": float("nan")}, a.get("e2e_ms", {})
        ends = ", ".join(f"{k} {n}" for k, n in a["end_reasons"].items())
        hit = a.get("collisions_by_kind") or {}
        kinds = f"({', '.join(f'{k} {n}' for k, n in hit.items())})" if hit else ""
        lines.append(
            f"| {run['policy']} | {run.get('trace', '')} | {run['speed_m_s']:g} | {d['mean']:.1f} "
            f"| {d['min']:.1f} | {d['max']:.1f} | {q['mean']:.3f} | {e.get('mean', 0):.0f} / "
            f"{e.get('min', 0):.0f} / {e.get('max', 0):.0f} | {a.get('edge_share', 0):.2f} "
            f"| {a['collisions']} {kinds} | {ends} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    if sys.argv[1] == "timeline":
        print(plot_timeline(sys.argv[2], sys.argv[3], sys.argv[4], *sys.argv[5:6]))
    elif sys.argv[1] == "merge":
        print(merge_results(sys.argv[3:], sys.argv[2]))
    elif sys.argv[1] == "curves":
        print(plot_curves(sys.argv[3:], sys.argv[2]))
    else:
        print(table(sys.argv[2]))

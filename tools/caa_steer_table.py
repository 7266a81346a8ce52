"""The tables of docs/caa-steer.md from `codrone eval flights --json` files: per run,
distance (mean / min / max, m), collisions split into moving and still obstacles, stops,
QoN, the minimum clearance (m) and the share of decisions per CAA branch.

    python tools/caa_steer_table.py docs/results/caa-steer/*.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(path: str) -> list[str]:
    res = json.loads(Path(path).read_text())
    caa, world = res["config"].get("caa", "paper"), res["config"]["difficulty"]
    out = []
    for run in res["runs"]:
        recs, agg = run["records"], run["aggregate"]
        d = agg["distance_m"]
        hits = [r for r in recs if r["end_reason"] == "collision"]
        moving = sum(r["end_obstacle_moving"] for r in hits)
        stops = sum(r["end_reason"] == "stopped" for r in recs)
        branches = agg.get("caa_branches", {})
        n = sum(branches.values()) or 1
        shares = " ".join(f"{k} {v / n:.0%}" for k, v in branches.items())
        mode = "–" if run["policy"] in ("expert", "navnet") else caa
        qon, clear = agg["qon"]["mean"], agg["min_clearance_m"]
        out.append(f"| {world} | {run['policy']} | {mode} | {len(recs)} | {d['mean']:.1f} | "
                   f"{d['min']:.1f} | {d['max']:.1f} | {len(hits)} ({moving} moving) | {stops} | "
                   f"{qon:.3f} | {clear:.2f} | {shares} |")  # fmt: skip
        ends = " / ".join(f"{r['seed']}: {r['distance_m']:.0f} {r['end_reason']}"
                          + (f" ({r['end_obstacle_kind']})" if r["end_obstacle_kind"] else "")
                          for r in recs)  # fmt: skip
        out.append(f"|  | per seed: {ends} |" + " |" * 10)
    return out


if __name__ == "__main__":
    print("| world | policy | CAA | flights | mean m | min m | max m | collisions | stops "
          "| QoN | min clearance m | branches |")
    print("|---" * 12 + "|")
    for p in sys.argv[1:]:
        print("\n".join(rows(p)))

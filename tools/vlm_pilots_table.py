"""The VLM pilots side by side from `codrone eval flights --json` files: per world and
trace, the ablation, each pilot and trigger set, the gain over the ablation, sessions and
calls per session.

    python tools/vlm_pilots_table.py docs/data/vlm/pilots-5111/*.json

Each file's runs are labelled by VLM mode (none = the ablation), the stand-in's pilot and
whether `stalled` was on (the config of the file: `vlm_pilot`, `vlm_stall`).
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path


def _arm(config: dict, run: dict) -> str:
    if run["vlm"] == "none":
        return "ablation"
    options = config.get("vlm_options", {})
    pilot = options.get("pilot", "perception")
    stall = options.get("stall", True)
    return f"{pilot}" + ("" if stall else ", two triggers")


def main(paths: list[str]) -> int:
    cells: dict[tuple[str, str], dict[str, list[dict]]] = defaultdict(dict)
    for path in paths:
        data = json.loads(Path(path).read_text())
        for run in data["runs"]:
            recs = run["records"]
            world = recs[0]["difficulty"] if recs else "?"
            cells[(world, run["trace"])][_arm(data["config"], run)] = recs
    arms = ["ablation", "perception", "perception, two triggers", "map"]
    print("| world | trace | " + " | ".join(f"{a} mean m" for a in arms)
          + " | perception gain | map gain | perception / map | two-trigger gain "
          "| perception: sessions, median calls (max), median s |")
    print("|" + "---|" * (len(arms) + 7))
    summary: dict[str, list[float]] = defaultdict(list)
    all_calls: list[int] = []
    for (world, trace), by_arm in sorted(cells.items()):
        mean = {a: statistics.mean(r["distance_m"] for r in by_arm[a]) for a in by_arm}
        base = mean.get("ablation")
        gain = {a: mean[a] - base for a in mean if base is not None and a != "ablation"}
        flown = by_arm.get("perception", [])
        calls = [c for r in flown for c in r.get("vlm_session_calls", [])]
        secs = [s for r in flown for s in r.get("vlm_session_durations_s", [])]
        all_calls += calls
        ratio = (gain["perception"] / gain["map"]
                 if gain.get("map") and "perception" in gain else float("nan"))
        for a, g in gain.items():
            summary[(world, a)].append(g)
        sess = (f"{len(calls)}, {statistics.median(calls):g} ({max(calls)}), "
                f"{statistics.median(secs):.1f}" if calls else "0")
        nan = float("nan")
        g_p, g_m = gain.get("perception", nan), gain.get("map", nan)
        g_two = gain.get("perception, two triggers", nan)
        print(f"| {world} | {trace} | "
              + " | ".join(f"{mean[a]:.1f}" if a in mean else "–" for a in arms)
              + f" | {g_p:+.1f} | {g_m:+.1f} | {ratio:.2f} | {g_two:+.1f} | {sess} |")
    print()
    for (world, arm), gains in sorted(summary.items()):
        print(f"{world}, {arm}: mean gain over the four traces {statistics.mean(gains):+.1f} m "
              f"(min {min(gains):+.1f}, max {max(gains):+.1f})")
    if all_calls:
        print(f"perception pilot, every session: {len(all_calls)} sessions, median "
              f"{statistics.median(all_calls):g} calls, max {max(all_calls)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

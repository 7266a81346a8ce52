"""One line per trained actor from the summaries `codrone train scheduler` writes beside
its weights (FILE.json): episodes, ends, wall time, and the return per decision over the
first and the last fifth of the episodes.

    python tools/actor_curves.py docs/data/scheduler/ablation-7700/*.json
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

from codrone.training.train_scheduler import return_per_decision


def main(argv: list[str] | None = None) -> int:
    paths = [Path(a) for a in (sys.argv[1:] if argv is None else argv)]
    if not paths:
        print(__doc__, file=sys.stderr)
        return 2
    print("| actor | held | episodes | ends | wall s | return per decision, first / last fifth |")
    print("| --- | --- | --- | --- | --- | --- |")
    for path in paths:
        try:
            s = json.loads(path.read_text())
            curve = s["curve"]
        except (OSError, json.JSONDecodeError, KeyError) as exc:
            print(f"actor_curves: {path}: not a training summary ({exc})", file=sys.stderr)
            return 2
        ends = Counter(c["end"] for c in curve)
        first, last = return_per_decision(curve)
        print(f"| {path.stem} | {', '.join(s.get('held', [])) or '–'} | {len(curve)} | "
              f"{', '.join(f'{k} {v}' for k, v in sorted(ends.items()))} | "
              f"{s['wall_s']:.0f} | {first:.3f} → {last:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

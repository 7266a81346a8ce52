"""What flying a family as one saves (codrone.paper_eval.family), measured in one run.

Each family of the grid (``config/paper-eval.toml``: ``codrone`` / ``-novlm`` /
``-mappilot`` and ``codrone-paper`` / ``-novlm``) at bw2, on both worlds and the tuning
cases of ``codrone bench flight --grid-flights``, cut to ``--seconds``: its members flown
alone one after another, then the family as one, back to back in this process. Prints each
family's wall time both ways, where it branched, and whether every member's record is the
same field for field; then the ratio over all of them.

    codrone bench flight --families --seconds 120
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

from codrone.bench.grid_cases import GRID_CASES, GRID_WORLDS, WALL_FIELDS, same_record

FAMILIES = (("codrone", "codrone-novlm", "codrone-mappilot"),
            ("codrone-paper", "codrone-paper-novlm"))  # fmt: skip
_WALL_FIELDS = (*WALL_FIELDS, "shared_prefix_wall_s")


def bench_families(
    seconds: float = 120.0,
    families: tuple[tuple[str, ...], ...] = FAMILIES,
    worlds: tuple[str, ...] = GRID_WORLDS,
    cases: tuple[tuple[int, float], ...] = GRID_CASES,
    config_path: str | None = None,
) -> dict[str, Any]:
    from codrone.paper_eval import capabilities
    from codrone.paper_eval.config import load_config
    from codrone.paper_eval.family import fly_family
    from codrone.paper_eval.flight import fly_spec
    from codrone.paper_eval.grid import expand

    cfg = load_config(config_path)
    specs, _ = expand(cfg, cfg.grid, capabilities.detect())
    rows = []
    for members in families:
        for world in worlds:
            for seed, speed in cases:
                cell = [next(x for x in specs if x.method == m and x.world == world
                             and x.speed_m_s == speed and x.trace == "bw2")
                        for m in members]  # fmt: skip
                dicts = [replace(s, seed=seed, time_limit_s=seconds).to_dict() for s in cell]
                start = time.perf_counter()
                alone = [fly_spec(d) for d in dicts]
                alone_s = time.perf_counter() - start
                start = time.perf_counter()
                outs = fly_family(dicts)
                family_s = time.perf_counter() - start
                results = [o.get("result") for o in outs]
                same = all(r is not None and same_record(_strip(r), _strip(a))
                           for r, a in zip(results, alone, strict=True))  # fmt: skip
                rows.append({"family": members[0], "world": world, "seed": seed,
                             "speed_m_s": speed, "alone_s": alone_s, "family_s": family_s,
                             "prefix_s": (results[0] or {}).get("shared_prefix_wall_s"),
                             "sessions": [a["vlm_sessions"] for a in alone],
                             "ends": [a["end_reason"] for a in alone],
                             "identical": same})  # fmt: skip
    alone_s = sum(r["alone_s"] for r in rows)
    family_s = sum(r["family_s"] for r in rows)
    return {"rows": rows, "seconds": seconds, "alone_s": alone_s, "family_s": family_s,
            "speedup": alone_s / family_s, "identical": all(r["identical"] for r in rows)}


def _strip(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if k not in _WALL_FIELDS}


def format_families(r: dict[str, Any]) -> str:
    lines = []
    for f in r["rows"]:
        prefix = "-" if f["prefix_s"] is None else f"{f['prefix_s']:5.1f} s"
        lines.append(f"{f['family']:14s} {f['world']:6s} seed {f['seed']} {f['speed_m_s']} m/s: "
                     f"alone {f['alone_s']:6.1f} s, family {f['family_s']:6.1f} s (shared "
                     f"{prefix}); sessions {f['sessions']}, ends {f['ends']}; "
                     f"{'identical' if f['identical'] else 'DIFFERENT'}")  # fmt: skip
    lines.append(f"{len(r['rows'])} families of <= {r['seconds']:.0f} s: wall {r['alone_s']:.1f} s "
                 f"alone, {r['family_s']:.1f} s as families, {r['speedup']:.2f}x; records "
                 f"{'all identical' if r['identical'] else 'NOT identical'}")  # fmt: skip
    return "\n".join(lines)

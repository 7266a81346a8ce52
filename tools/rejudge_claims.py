"""A stored grid's claims judged again by today's rule, beside the verdicts it was given.

A grid's report cannot be drawn again once its code version is gone (the store keeps only
that version's flights), but the claims table can be judged again from its ``claims.json``:
the rule for gain claims (``codrone.paper_eval.claims.GAIN_SHARE_OF_PAPER``) needs only our
value and the paper's.

    python tools/rejudge_claims.py docs/results/full-grid/claims.json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

from codrone.paper_eval.claims import load_claims, rejudge


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("claims_json", type=Path, help="a report's claims.json")
    args = ap.parse_args(argv)
    try:
        stored = json.loads(args.claims_json.read_text())
        rows = rejudge(stored, load_claims())
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"{args.claims_json}: not a claims table ({exc})", file=sys.stderr)
        return 2
    print("| claim | paper | ours | verdict then | verdict now |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        ours = "–" if r.get("ours") is None else f"{r['ours']:.3g}"
        print(f"| {r['id']} | {r['paper']:g} {r['unit']} | {ours} | {r['verdict']} "
              f"| **{r['verdict_now']}** |")  # fmt: skip
    tally = Counter(r["verdict_now"] for r in rows)
    print("\nTally now: " + ", ".join(f"{k} {v}" for k, v in tally.most_common()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``timeline.png``: a demo flight's decisions over time, in the layout of the paper's
case study (Fig. 15): (a) bandwidth, (b) where NavNet ran (l: 0 onboard, 1 edge), (c) the
JPEG quality sent (c), (d) the collision probability p, (e) depth asked for (o), then the
CAA branch that acted (follow, gap, slow, closing, stop: :mod:`navcore.steer`), and the
VLM sessions as shaded spans over every panel plus a row of their own."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from codrone.demo.report import parse_action  # noqa: E402
from navcore.steer import BRANCHES  # noqa: E402

GAP_S = 1.0  # decisions further apart than this are not joined by a line


def _series(decisions: Sequence[dict[str, Any]], t0: float) -> dict[str, np.ndarray]:
    t, w, loc, c, p, o, a = [], [], [], [], [], [], []
    for d in decisions:
        if not isinstance(d.get("t_s"), (int, float)):
            continue
        t.append(float(d["t_s"]) - t0)
        bw = d.get("bandwidth_mbit_s")
        w.append(float(bw) if isinstance(bw, (int, float)) else math.nan)
        lo_c = parse_action(d.get("action"))
        if lo_c is None:  # no scheduler: what was flown, and no c / o choice to show
            loc.append(1.0 if d.get("source") == "edge" else 0.0)
            o.append(1.0 if d.get("window_risk") is not None else 0.0)
            c.append(math.nan)
        else:
            loc.append(float(lo_c[0]))
            o.append(float(lo_c[1]))
            c.append(float(lo_c[2]) if lo_c[2] is not None else math.nan)
        p.append(float(d.get("p", math.nan)))
        branch = d.get("caa_branch")
        a.append(float(BRANCHES.index(branch)) if branch in BRANCHES else math.nan)
    series = {k: np.asarray(v, dtype=float) for k, v in
              {"t": t, "w": w, "l": loc, "c": c, "p": p, "o": o, "a": a}.items()}  # fmt: skip
    # No decision is flown during a VLM session: break the lines there, not bridge them.
    gaps = np.flatnonzero(np.diff(series["t"]) > GAP_S) + 1
    if len(gaps):
        for k, v in series.items():
            fill = (series["t"][gaps - 1] + series["t"][gaps]) / 2 if k == "t" else np.nan
            series[k] = np.insert(v, gaps, fill)
    return series


def plot_timeline(
    decisions: Sequence[dict[str, Any]],
    vlm_spans: Sequence[tuple[float, float]],
    path: str | Path,
    title: str = "",
) -> Path:
    """Draw the panels; times in s since the first decision. ``vlm_spans``: wall-clock
    (start, end) of each session (the decisions' ``t_s`` clock)."""
    t0 = float(decisions[0]["t_s"]) if decisions else 0.0
    s = _series(decisions, t0)
    spans = [(a - t0, b - t0) for a, b in vlm_spans]
    rows = [("bandwidth\n(Mbit/s)", "w"), ("l (0 onboard,\n1 edge)", "l"),
            ("c (JPEG\nquality)", "c"), ("p", "p"), ("o (depth)", "o"),
            ("CAA\nbranch", "a")]  # fmt: skip
    fig, axes = plt.subplots(len(rows) + 1, 1, figsize=(9, 10), sharex=True)
    for ax, (label, key) in zip(axes, rows, strict=False):
        y = s[key]
        if len(y) and not np.all(np.isnan(y)):
            if key in ("l", "o"):
                ax.step(s["t"], y, where="post", color="#1565c0", lw=1)
                ax.set_ylim(-0.15, 1.15)
                ax.set_yticks([0, 1])
            elif key == "a":
                ax.step(s["t"], y, where="post", color="#1565c0", lw=1)
                ax.set_yticks(range(len(BRANCHES)), BRANCHES, fontsize=7)
                ax.set_ylim(-0.5, len(BRANCHES) - 0.5)
            elif key == "c":
                ax.plot(s["t"], y, ".", ms=3, color="#1565c0")
                ax.set_yticks([60, 80, 95])
                ax.set_ylim(55, 100)
            else:
                ax.plot(s["t"], y, color="#1565c0", lw=1)
        else:
            ax.text(0.5, 0.5, "not in the decision log", transform=ax.transAxes,
                    ha="center", va="center", color="#757575")  # fmt: skip
        ax.set_ylabel(label, fontsize=8)
    vlm_ax = axes[-1]
    for ax in axes:
        for a, b in spans:
            ax.axvspan(a, max(b, a + 0.3), color="#ff7043", alpha=0.25, lw=0)
    for k, (a, b) in enumerate(spans):
        vlm_ax.plot([a, max(b, a + 0.3)], [1, 1], color="#d84315", lw=6, solid_capstyle="butt")
        vlm_ax.text(a, 1.25, f"session {k + 1}", fontsize=7, color="#d84315")
    vlm_ax.set_ylim(0, 1.6)
    vlm_ax.set_yticks([])
    vlm_ax.set_ylabel("VLM\nsessions", fontsize=8)
    if not spans:
        vlm_ax.text(0.5, 0.5, "none", transform=vlm_ax.transAxes, ha="center", color="#757575")
    vlm_ax.set_xlabel("time since the first decision (s)")
    if title:
        axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out

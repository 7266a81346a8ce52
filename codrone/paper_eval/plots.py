"""The report's figures, shaped like the paper's (matplotlib, Agg, PNG).

Every by-speed / by-bandwidth figure draws, per method, the mean as a marker and the
min–max range as a bar, one panel per world kind: the paper's max / mean / min.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

DPI = 110
# Panels of the case-study timeline, in the paper's order (Fig. res:case_study (a)-(e)),
# then the steering command; each drawn only when the timeline carries it.
TIMELINE_PANELS = (
    ("bandwidth_mbps", "bandwidth, Mbit/s"),
    ("placement", "placement\n0 onboard, 1 edge"),
    ("compression", "JPEG quality sent"),
    ("p", "collision prob. p"),
    ("depth_used", "depth used"),
    ("s", "steering s"),
)


def _positions(n_methods: int, width: float = 0.8) -> list[float]:
    if n_methods == 1:
        return [0.0]
    step = width / n_methods
    return [-width / 2 + step * (i + 0.5) for i in range(n_methods)]


def _panel(ax: Any, agg: pd.DataFrame, x_col: str, x_values: list, methods: list[str],
           labels: dict[str, str], ylabel: str) -> bool:  # fmt: skip
    drawn = False
    for off, method in zip(_positions(len(methods)), methods, strict=True):
        rows = agg[agg["method"] == method].set_index(x_col)
        xs, mean, lo, hi = [], [], [], []
        for i, x in enumerate(x_values):
            if x in rows.index:
                r = rows.loc[x]
                xs.append(i + off)
                mean.append(r["mean"])
                lo.append(r["mean"] - r["min"])
                hi.append(r["max"] - r["mean"])
        if xs:
            ax.errorbar(xs, mean, yerr=[lo, hi], fmt="o", capsize=3, label=labels[method])
            drawn = True
    ax.set_xticks(range(len(x_values)), [f"{x:g}" if isinstance(x, float) else str(x)
                                         for x in x_values])  # fmt: skip
    ax.set_xlim(-0.6, len(x_values) - 0.4)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    return drawn


def plot_grid(
    aggs: list[tuple[pd.DataFrame, str]], x_col: str, x_values: list, x_label: str,
    worlds: list[str], methods: list[str], labels: dict[str, str], title: str, path: Path,
) -> bool:  # fmt: skip
    """Rows: one (aggregate, y label) each; columns: worlds. False (nothing written) when
    no method has data."""
    if not worlds or not aggs:  # a store with none of the grid's flights (--spot-check alone)
        return False
    width = max(8.0, 5.2 * len(worlds))
    fig, axes = plt.subplots(len(aggs), len(worlds), figsize=(width, 3.4 * len(aggs) + 0.6),
                             squeeze=False)  # fmt: skip
    drawn = False
    for r, (agg, ylabel) in enumerate(aggs):
        for c, world in enumerate(worlds):
            ax = axes[r][c]
            sub = agg[agg["world"] == world] if not agg.empty else agg
            drawn |= _panel(ax, sub, x_col, x_values, methods, labels, ylabel)
            ax.set_title(f"{world} worlds" if r == 0 else "")
            ax.set_xlabel(x_label)
    if drawn:
        handles, names = [], []
        for ax in axes.flat:
            for h, n in zip(*ax.get_legend_handles_labels(), strict=True):
                if n not in names:
                    handles.append(h)
                    names.append(n)
        ncol = min(3, len(names))
        rows = -(-len(names) // ncol)
        fig.legend(handles, names, loc="lower center", ncol=ncol, fontsize=8)
        fig.suptitle(title)
        fig.tight_layout(rect=(0, (0.15 + 0.2 * rows) / fig.get_figheight(), 1, 1))
        fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return drawn


def plot_case_study(timeline: list[dict[str, Any]], title: str, path: Path) -> list[str]:
    """The per-decision timeline, one panel per field it carries; returns the fields."""
    df = pd.DataFrame(timeline)
    panels = [(k, lab) for k, lab in TIMELINE_PANELS if k in df.columns]
    if df.empty or not panels:
        return []
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 1.6 * len(panels) + 0.8), sharex=True,
                             squeeze=False)  # fmt: skip
    for ax, (key, label) in zip(axes[:, 0], panels, strict=True):
        y = df[key].astype(float)
        if df[key].dtype == bool or key in ("placement", "depth_used"):
            ax.step(df["t_s"], y, where="post", lw=0.8)
            ax.set_ylim(-0.1, 1.1)
            ax.set_yticks([0, 1])
        else:
            ax.plot(df["t_s"], y, lw=0.8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("flight time, s")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return [k for k, _ in panels]


def plot_nav_models(nav: dict[str, dict[str, float]], path: Path) -> None:
    """Gray vs RGB NavNet: parameters, MACs, batch-1 latency (the paper's nav_compare)."""
    figures = (("parameters", "parameters", 1.0), ("macs", "MACs (×10⁶)", 1e-6),
               ("latency_ms", "latency, ms (1 thread)", 1.0))  # fmt: skip
    fig, axes = plt.subplots(1, 3, figsize=(9, 3))
    for ax, (key, label, scale) in zip(axes, figures, strict=True):
        names = list(nav)
        values = [nav[n][key] * scale for n in names]
        bars = ax.bar(names, values, color=["0.45", "tab:red"][: len(names)])
        ax.bar_label(bars, fmt="{:,.0f}" if key == "parameters" else "{:.3g}", fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.margins(y=0.15)
    fig.suptitle("Navigation models: NavNet gray (CoDrone) vs RGB (AdaDrone's input)")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)

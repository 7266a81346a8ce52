"""The four bandwidth traces of the scheduler's figures, picked the way the paper's Fig. 12
picks its four: high / low mean bandwidth × low / high fluctuation.

Rule (``codrone traces pick``): of the HSDPA traces at least 200 s long, the top quartile
by mean bandwidth gives ``bw1`` (lowest coefficient of variation, std / mean) and ``bw2``
(highest); the bottom quartile gives ``bw3`` (lowest) and ``bw4`` (highest). The picked
files are copied into ``navcore/data/traces/`` with a manifest of their statistics and a
plot, so a machine without ``../shared/traces`` still has them (MIT, LICENSE there).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from companion.link_shaper import packaged_trace_dir, read_trace
from navcore.latency import trace_stats

MIN_DURATION_S = 200.0
ROLES = {
    "bw1": "high mean, low fluctuation",
    "bw2": "high mean, high fluctuation",
    "bw3": "low mean, low fluctuation",
    "bw4": "low mean, high fluctuation",
}


def pick_traces(folder: str | Path) -> dict[str, dict[str, Any]]:
    """``{bw1: {"file", "role", stats…}, …}`` from the traces in ``folder``."""
    stats = {}
    for f in sorted(Path(folder).iterdir()):
        if f.is_file():
            s = trace_stats(read_trace(f))
            if s["duration_s"] >= MIN_DURATION_S:
                stats[f.name] = s
    if len(stats) < 8:
        raise ValueError(f"{folder}: need at least 8 traces of >= {MIN_DURATION_S:.0f} s")
    means = np.array([s["mean_mbit_s"] for s in stats.values()])
    hi, lo = np.quantile(means, 0.75), np.quantile(means, 0.25)
    top = [n for n, s in stats.items() if s["mean_mbit_s"] >= hi]
    bottom = [n for n, s in stats.items() if s["mean_mbit_s"] <= lo]

    def cv(n: str) -> float:
        return stats[n]["cv"]

    picks = {"bw1": min(top, key=cv), "bw2": max(top, key=cv),
             "bw3": min(bottom, key=cv), "bw4": max(bottom, key=cv)}  # fmt: skip
    return {k: {"file": n, "role": ROLES[k], **stats[n]} for k, n in picks.items()}


def package_traces(folder: str | Path, out: str | Path | None = None) -> Path:
    """Copy the picks into ``out`` (default the package's folder) with ``manifest.json``,
    the licence and ``traces.png``; returns the manifest's path."""
    out = Path(out) if out else packaged_trace_dir()
    out.mkdir(parents=True, exist_ok=True)
    picks = pick_traces(folder)
    for key, entry in picks.items():
        shutil.copyfile(Path(folder) / entry["file"], out / key)
    licence = Path(folder).parent / "LICENSE-traces"
    if licence.is_file():
        shutil.copyfile(licence, out / "LICENSE-traces")
    manifest = {
        "source": "HSDPA 3G commute traces (Riiser et al., MMSys 2013), Pensieve cooked "
                  "format, from the MIT-licensed redistribution in LICENSE-traces",
        "rule": __doc__.split("Rule")[1].split("The picked")[0].strip(),
        "traces": picks,
    }  # fmt: skip
    path = out / "manifest.json"
    path.write_text(json.dumps(manifest, indent=2) + "\n")
    plot_traces(out, out / "traces.png")
    return path


def plot_traces(folder: Path, png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    manifest = json.loads((folder / "manifest.json").read_text())["traces"]
    fig, axes = plt.subplots(4, 1, figsize=(8, 7), sharex=True)
    for ax, (key, entry) in zip(axes, manifest.items(), strict=True):
        tr = read_trace(folder / key)
        ax.step(tr.times_s, tr.mbit_s, where="post", lw=1)
        ax.set_ylabel("Mbit/s")
        ax.set_title(f"{key}: {entry['file']} — {entry['role']} (mean "
                     f"{entry['mean_mbit_s']:.2f}, CV {entry['cv']:.2f})", fontsize=9)  # fmt: skip
        ax.set_ylim(bottom=0)
    axes[-1].set_xlabel("time, s")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png


def hsdpa_split(root: str | Path | None = None) -> dict[str, list[str]]:
    """The shared HSDPA traces other than the four ``bw`` ones' sources, split for the
    scheduler: sorted by name, every other one for training (``train``), the rest held out
    (``heldout``) so that a trained actor can be checked on links it never trained on.
    Names as :func:`companion.link_shaper.resolve_trace` reads them (``hsdpa:NAME``).
    Raises FileNotFoundError naming the folder when it holds no trace."""
    from companion.link_shaper import default_trace_dir

    folder = Path(root) if root is not None else default_trace_dir()
    manifest = json.loads((packaged_trace_dir() / "manifest.json").read_text())
    picked = {t["file"] for t in manifest["traces"].values()}
    names = sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
    names = [n for n in names if not n.startswith(("LICENSE", "README")) and n not in picked]
    if not names:
        raise FileNotFoundError(f"no HSDPA trace in {folder} (../shared/traces/hsdpa)")
    return {"train": [f"hsdpa:{n}" for n in names[0::2]],
            "heldout": [f"hsdpa:{n}" for n in names[1::2]]}  # fmt: skip


def expand_trace_names(names: list[str], root: str | Path | None = None) -> list[str]:
    """``hsdpa-train`` / ``hsdpa-heldout`` → that half of :func:`hsdpa_split`; any other
    name as given (``bw1`` … ``bw4``, ``hsdpa:NAME``, a file), duplicates dropped."""
    out: list[str] = []
    split = None
    for name in names:
        if name in ("hsdpa-train", "hsdpa-heldout"):
            split = split or hsdpa_split(root)
            out += split[name.removeprefix("hsdpa-")]
        else:
            out.append(name)
    return list(dict.fromkeys(out))

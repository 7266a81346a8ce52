"""The lab's side of the latency model: reading the shipped compute profiles and traces.

Profiles: ``jetson-nano`` (the drone) and ``gpu-workstation`` (the edge) ship in
``navcore/data/profiles/``; ``zero`` is built in (no compute time); anything else is a
JSON file in the same format (``codrone bench nav --profile FILE`` writes one).
Traces: ``bw1`` … ``bw4`` (shipped), ``hsdpa:NAME``, ``synthetic[:SEED]`` or a file;
``none`` or ``""`` is an ideal link.
"""

from __future__ import annotations

import json
from pathlib import Path

from companion.link_shaper import resolve_trace
from navcore.latency import (
    EDGE_REQUIRED,
    ONBOARD_REQUIRED,
    ZERO_PROFILE,
    DeviceProfile,
    LatencyModel,
    LinkModel,
    ProfileError,
    parse_profile,
)

PROFILE_DIR = Path(__file__).resolve().parents[2] / "navcore" / "data" / "profiles"
DEFAULT_ONBOARD, DEFAULT_EDGE, DEFAULT_TRACE, DEFAULT_RTT_MS = (
    "jetson-nano", "gpu-workstation", "bw1", 40.0,
)  # fmt: skip


def load_profile(spec: str) -> DeviceProfile:
    """A shipped profile by name, ``zero``, or a JSON file; raises ProfileError."""
    if spec == "zero":
        return ZERO_PROFILE
    path = PROFILE_DIR / f"{spec}.json" if (PROFILE_DIR / f"{spec}.json").is_file() else Path(spec)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProfileError(f"cannot read compute profile {spec!r}: {exc}") from None
    return parse_profile(obj, str(path))


def make_latency(
    onboard: str = DEFAULT_ONBOARD, edge: str = DEFAULT_EDGE, trace: str = DEFAULT_TRACE,
    rtt_ms: float = DEFAULT_RTT_MS,
) -> LatencyModel:  # fmt: skip
    """The latency model of named profiles and a trace (``none``: an ideal link)."""
    link = None if trace in ("", "none") else LinkModel(resolve_trace(trace), rtt_ms / 1e3)
    return LatencyModel(load_profile(onboard).check(ONBOARD_REQUIRED, "drone"),
                        load_profile(edge).check(EDGE_REQUIRED, "edge"), link)  # fmt: skip

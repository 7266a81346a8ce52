"""The edge service's settings: one typed object, layered like the companion's.

Layers, later ones win: defaults → a TOML file (flat or ``[edge]``) → ``<file>.d/*.toml``
→ ``CODRONE_EDGE_<NAME>`` environment variables → command-line options (the loader is
:func:`companion.settings.load_layered`). ``CODRONE_EDGE_TOKEN`` is the bearer token; the
companion reads the same variable for its ``edge_token``.
"""

from __future__ import annotations

import ipaddress
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime_kit.settings import SettingsError, load_layered

ENV_PREFIX = "CODRONE_EDGE_"


@dataclass(frozen=True)
class EdgeSettings:
    host: str = "127.0.0.1"
    port: int = 8600
    token: str = ""  # bearer token; empty: no auth, allowed only on a loopback host
    # Models: NavNet weights ("" = the shipped grayscale file), depth backend spec
    # (standin[:FILE], hf:MODEL_OR_FOLDER, onnx:FILE.onnx), its input size (px).
    navnet_weights: str = ""
    depth_backend: str = "standin"
    depth_input_size: int = 518
    torch_threads: int = 1  # 1 on a shared CPU: oversubscribed threads spin (see docs)
    load_timeout_s: float = 300.0
    # Limits: request body (bytes), image sides (px), processing time per request (s).
    max_body_bytes: int = 2_000_000
    max_width_px: int = 2048
    max_height_px: int = 2048
    min_side_px: int = 16
    request_timeout_s: float = 5.0
    # Micro-batching: gather requests for up to batch_wait_ms or max_batch of them.
    batch_wait_ms: float = 5.0
    max_batch: int = 16
    # Per-drone DEGAGE / CAA memory: forgotten after this long (s); at most this many drones.
    drone_state_ttl_s: float = 60.0
    max_drones: int = 256
    # Access log (edge.access_log): all | sampled (errors, other routes, 1 navigate success
    # in access_log_sample) | errors | off.
    access_log: str = "sampled"
    access_log_sample: int = 1000
    # Control (navcore.caa) and DEGAGE (navcore.degage) parameters; m, m/s, columns.
    v_max_m_s: float = 2.0
    alpha: float = 0.5
    beta: float = 0.5
    drone_width_cols: float = 20.0
    t_low: float = 0.3
    t_high: float = 0.7
    caa: str = "paper"  # the paper's CAA, or "steer": ours (navcore.steer)
    d_low_m: float = 8.0
    d_high_m: float = 3.5

    def __post_init__(self) -> None:
        positive = ("max_body_bytes", "max_width_px", "max_height_px", "min_side_px",
                    "request_timeout_s", "max_batch", "drone_state_ttl_s", "max_drones",
                    "v_max_m_s", "load_timeout_s", "torch_threads", "depth_input_size",
                    "access_log_sample")  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SettingsError(f"{name} must be a positive number, got {value!r}")
        if not 0 <= self.port <= 65535:
            raise SettingsError(f"port must be 0..65535, got {self.port}")
        if not 0.0 <= self.batch_wait_ms <= 1000.0:
            raise SettingsError(f"batch_wait_ms must be in [0, 1000], got {self.batch_wait_ms}")
        if self.caa not in ("paper", "steer"):
            raise SettingsError(f"caa must be paper or steer, got {self.caa!r}")
        if self.access_log not in ("all", "sampled", "errors", "off"):
            raise SettingsError(
                f"access_log must be all, sampled, errors or off, got {self.access_log!r}"
            )
        if not self.token and not _is_loopback(self.host):
            raise SettingsError(
                f"host {self.host!r} is not loopback: set a bearer token (CODRONE_EDGE_TOKEN)"
            )


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_edge_settings(
    config_path: str | Path | None = None,
    environ: Mapping[str, str] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> EdgeSettings:
    """Build the settings from every layer. Raises SettingsError naming the bad value."""
    return load_layered(EdgeSettings, "edge", ENV_PREFIX, config_path, environ, overrides)

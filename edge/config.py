"""The edge service's settings: one typed object, layered like the companion's.

Layers, later ones win: defaults → a TOML file (flat or ``[edge]``) → ``<file>.d/*.toml``
→ ``CODRONE_EDGE_<NAME>`` environment variables → command-line options (the loader is
:func:`companion.settings.load_layered`). ``CODRONE_EDGE_TOKEN`` is the bearer token; the
companion reads the same variable for its ``edge_token``.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime_kit.settings import SettingsError, check_numbers, load_layered, setting

ENV_PREFIX = "CODRONE_EDGE_"


@dataclass(frozen=True)
class EdgeSettings:
    host: str = "127.0.0.1"
    port: int = setting(8600, ge=0, le=65535)
    token: str = ""  # bearer token; empty: no auth, allowed only on a loopback host
    # Models: NavNet weights ("" = the shipped grayscale file), depth backend spec
    # (standin[:FILE], hf:MODEL_OR_FOLDER, onnx:FILE.onnx), its input size (px).
    navnet_weights: str = ""
    depth_backend: str = "standin"
    depth_input_size: int = setting(518, ge=1, le=8192)
    # torch's and ONNX Runtime's threads; 1 on a shared CPU: oversubscribed threads spin
    torch_threads: int = setting(1, ge=1, le=1024)
    load_timeout_s: float = setting(300.0, gt=0.0, le=86400.0)
    # Limits: request body (bytes), image sides (px), processing time per request (s).
    max_body_bytes: int = setting(2_000_000, ge=1, le=1_000_000_000)
    max_width_px: int = setting(2048, ge=1, le=65535)
    max_height_px: int = setting(2048, ge=1, le=65535)
    min_side_px: int = setting(16, ge=1, le=65535)
    request_timeout_s: float = setting(5.0, gt=0.0, le=3600.0)
    # Slow or idle clients: a connection must send a whole request head within
    # header_timeout_s (it is also the idle keep-alive limit) and its body within
    # body_timeout_s. At most max_connections at once, fewer if the fd limit is lower
    # (edge.listener). At most max_queue requests admitted and unanswered; more get 503.
    header_timeout_s: float = setting(10.0, gt=0.0, le=3600.0)
    body_timeout_s: float = setting(10.0, gt=0.0, le=3600.0)
    max_connections: int = setting(1024, ge=1, le=1_000_000)
    max_queue: int = setting(64, ge=1, le=1_000_000)
    # Micro-batching: gather requests for up to batch_wait_ms or max_batch of them.
    batch_wait_ms: float = setting(5.0, ge=0.0, le=1000.0)
    max_batch: int = setting(16, ge=1, le=4096)
    # Per-drone DEGAGE / CAA memory: forgotten after this long (s); at most this many drones.
    drone_state_ttl_s: float = setting(60.0, gt=0.0, le=86400.0)
    max_drones: int = setting(256, ge=1, le=1_000_000)
    # Access log (edge.access_log): all | sampled (errors, other routes, 1 navigate success
    # in access_log_sample) | errors | off.
    access_log: str = "sampled"
    access_log_sample: int = setting(1000, ge=1, le=1_000_000_000)
    # Control (navcore.caa) and DEGAGE (navcore.degage) parameters; m, m/s, columns.
    v_max_m_s: float = setting(2.0, gt=0.0, le=50.0)
    alpha: float = setting(0.5, ge=0.0, lt=1.0)
    beta: float = setting(0.5, ge=0.0, lt=1.0)
    drone_width_cols: float = setting(20.0, gt=0.0, le=100_000.0)
    t_low: float = setting(0.3, ge=0.0, le=1.0)
    t_high: float = setting(0.7, ge=0.0, le=1.0)
    caa: str = "paper"  # the paper's CAA, or "steer": ours (navcore.steer)
    d_low_m: float = setting(8.0, gt=0.0, le=10_000.0)
    d_high_m: float = setting(3.5, gt=0.0, le=10_000.0)

    def __post_init__(self) -> None:
        check_numbers(self)  # finite and in its field's range, every number
        if self.caa not in ("paper", "steer"):
            raise SettingsError(f"caa must be paper or steer, got {self.caa!r}")
        if self.access_log not in ("all", "sampled", "errors", "off"):
            raise SettingsError(
                f"access_log must be all, sampled, errors or off, got {self.access_log!r}"
            )
        if not self.t_low <= self.t_high or not self.d_high_m < self.d_low_m:
            raise SettingsError("need t_low <= t_high and d_high_m < d_low_m")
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

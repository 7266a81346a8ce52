"""The companion's settings: one typed object, layered like mavlink-router's configuration.

Layers, later ones win: built-in defaults → a TOML file → ``<file>.d/*.toml`` in name order
→ ``CODRONE_<NAME>`` environment variables → command-line options. Every value has a unit
in its name or its comment. Unknown keys and values of the wrong type are errors that name
the key and the layer they came from: a typo in a config file must not fly silently.

The cloud VLM module's options are :class:`VlmSettings`, the ``[vlm]`` table of the same
file (and its drop-ins), ``CODRONE_VLM_<NAME>`` variables, then a ``--vlm-config`` file's
``[vlm]`` table, then the ``--vlm-*`` options. The companion only holds them: the command
line turns them into the cloud module's objects (the companion never imports it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from navcore.invocation import InvocationParams
from navcore.steer import MODES as CAA_MODES
from runtime_kit.settings import SettingsError, load_layered

_INVOCATION = InvocationParams()  # the strategy's own defaults: named once, in the core

ENV_PREFIX = "CODRONE_"
VLM_ENV_PREFIX = "CODRONE_VLM_"
VLM_MODES = ("auto", "tools", "text")
OFFLOAD_RULES = ("onboard", "edge", "edge+depth")
# The companion flies the gray NavNet and has no depth model: of navcore.scheduler's
# schedulers it runs the shipped A2C policy and the fixed ones that need no onboard depth.
COMPANION_SCHEDULERS = ("a2c", "onboard", "offload", "offload-nodepth", "threshold")
JPEG_QUALITIES = (95, 80, 60)


@dataclass(frozen=True)
class CompanionSettings:
    # Autopilot link (MAVSDK connection URL) and timeouts, seconds.
    connection_url: str = "udpin://0.0.0.0:14540"
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    connect_timeout_s: float = 15.0
    health_timeout_s: float = 20.0
    command_timeout_s: float = 5.0
    link_timeout_s: float = 2.0  # no telemetry this long: the autopilot is lost
    autopilot_wait_s: float = 0.0  # how long to wait for a lost autopilot; 0: forever
    takeoff_timeout_s: float = 30.0  # start command: reach cruise altitude within this
    # Camera: "sitl://HOST:PORT" for the bridge feed, or anything OpenCV opens
    # ("/dev/video0", "rtsp://…", a GStreamer pipeline ending in appsink).
    camera_url: str = "sitl://127.0.0.1:5600"
    frame_max_age_s: float = 0.5  # older frames are not used for a decision
    # Navigation.
    policy: str = "navnet"  # the shipped grayscale NavNet; see companion/policy.py
    navnet_weights: str = ""  # a NavNet weights file for navnet / navnet-rgb; "": shipped
    decision_hz: float = 10.0
    setpoint_hz: float = 30.0  # MAVSDK also re-sends at 20 Hz; this keeps ours fresh
    cruise_altitude_m: float = 2.0
    v_max_m_s: float = 2.0
    alpha: float = 0.5
    beta: float = 0.5
    caa: str = "paper"  # the paper's CAA, or "steer": ours (navcore.steer, docs/caa-steer.md)
    yaw_rate_gain: float = 1.0  # 1/s, yaw rate per radian of steering angle
    max_yaw_rate_deg_s: float = 60.0
    # Staleness guard: no fresh decision for this long → zero velocity, then Hold.
    stale_zero_s: float = 0.3
    stale_hold_s: float = 2.0
    # Operator gate: False on a real vehicle (wait for arm + offboard from GCS/RC or SIGUSR1).
    autostart: bool = False
    flight_duration_s: float = 0.0  # 0: fly until stopped
    decision_log: str = ""  # JSON-lines path; empty: no log
    # Offloading to the edge (docs/edge.md). offload: "onboard" (never), "edge" (grayscale
    # JPEG, navigation only) or "edge+depth" (RGB JPEG, depth + DEGAGE + CAA on the edge).
    offload: str = "onboard"
    edge_url: str = "http://127.0.0.1:8600"
    edge_token: str = ""  # bearer token; CODRONE_EDGE_TOKEN keeps it out of files
    jpeg_quality: int = 95  # 95, 80 or 60 (the paper's compression choices)
    # scheduler: "" = the fixed offload rule above; else picks ⟨l, o, c⟩ per decision:
    # "a2c" (the shipped policy), "onboard", "offload", "offload-nodepth", "threshold".
    scheduler: str = ""
    edge_deadline_s: float = 0.0  # safety bound per request, s; 0: 0.25 s
    # Link shaping (emulation only): a Pensieve/HSDPA trace file, "synthetic[:SEED]", or
    # "" for no shaping; rtt_ms is added to every exchange.
    link_trace: str = ""
    rtt_ms: float = 40.0

    def __post_init__(self) -> None:
        positive = (
            "connect_timeout_s", "health_timeout_s", "command_timeout_s", "frame_max_age_s",
            "link_timeout_s", "takeoff_timeout_s",
            "decision_hz", "setpoint_hz", "cruise_altitude_m", "v_max_m_s", "yaw_rate_gain",
            "max_yaw_rate_deg_s", "stale_zero_s", "stale_hold_s",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SettingsError(f"{name} must be a positive number, got {value!r}")
        if self.setpoint_hz < 20.0:
            raise SettingsError(f"setpoint_hz must be >= 20 (PX4 offboard), got {self.setpoint_hz}")
        if not self.stale_zero_s < self.stale_hold_s:
            raise SettingsError("stale_zero_s must be shorter than stale_hold_s")
        for name in ("alpha", "beta"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise SettingsError(f"{name} must be in [0, 1), got {getattr(self, name)}")
        if not 1 <= self.component_id <= 255:
            raise SettingsError(f"component_id must be 1..255, got {self.component_id}")
        if self.flight_duration_s < 0:
            raise SettingsError("flight_duration_s must be >= 0")
        if not (math.isfinite(self.autopilot_wait_s) and self.autopilot_wait_s >= 0):
            raise SettingsError("autopilot_wait_s must be >= 0 (0: wait forever)")
        if self.caa not in CAA_MODES:
            raise SettingsError(f"caa must be one of {CAA_MODES}, got {self.caa!r}")
        if self.offload not in OFFLOAD_RULES:
            raise SettingsError(f"offload must be one of {OFFLOAD_RULES}, got {self.offload!r}")
        if self.scheduler and self.scheduler not in COMPANION_SCHEDULERS:
            raise SettingsError(
                f"scheduler must be one of {COMPANION_SCHEDULERS} or empty, got {self.scheduler!r}"
            )
        if self.jpeg_quality not in JPEG_QUALITIES:
            raise SettingsError(f"jpeg_quality must be one of {JPEG_QUALITIES}")
        if self.edge_deadline_s < 0 or self.rtt_ms < 0:
            raise SettingsError("edge_deadline_s and rtt_ms must be >= 0")


def load_settings(
    config_path: str | Path | None = None,
    environ: Mapping[str, str] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> CompanionSettings:
    """Build the settings from every layer. Raises SettingsError naming the bad value."""
    return load_layered(CompanionSettings, "companion", ENV_PREFIX, config_path, environ,
                        overrides, other_sections=("vlm",))  # fmt: skip


@dataclass(frozen=True)
class VlmSettings:
    """The cloud VLM module (docs/vlm.md), the ``[vlm]`` table. Defaults are those of
    ``cloud_tools`` (``VlmConfig``, ``SessionParams``) and ``navcore.invocation``."""

    enabled: bool = False  # fly with the module (``--vlm-config`` turns it on too)
    # The endpoint: OpenAI chat-completions. The API key only ever from the environment
    # variable named by api_key_env, never from a file.
    base_url: str = "http://127.0.0.1:8090/v1"
    model: str = "codrone-vlm-standin"
    api_key_env: str = "CODRONE_VLM_API_KEY"
    mode: str = "auto"  # tools (native function calls), text (JSON in text) or auto
    timeout_s: float = 10.0  # per attempt
    retries: int = 1
    retry_backoff_s: float = 0.5
    max_tokens: int = 300
    temperature: float = 0.0
    call_log: str = ""  # JSON-lines path of every call; "": the log only
    # Session budgets: proposed calls (rejected ones count), seconds, model rounds; the
    # hover when the endpoint fails (the paper's ablation), s.
    max_calls: int = 20
    max_session_s: float = 60.0
    max_rounds: int = 16
    fallback_hover_s: float = 5.0
    # The invocation strategy (paper IV-C1): collision_swing, depth_blocked; stalled is
    # our extension, off unless set.
    p_jump: float = _INVOCATION.p_jump
    p_min: float = _INVOCATION.p_min
    steer_swing: float = _INVOCATION.steer_swing
    window: int = _INVOCATION.window  # decisions
    risk_high: float = _INVOCATION.risk_high
    depth_streak: int = _INVOCATION.depth_streak  # decisions
    cooldown_s: float = _INVOCATION.cooldown_s
    stalled: bool = _INVOCATION.stalled_enabled
    stall_window_s: float = _INVOCATION.stall_window_s
    stall_progress_m: float = _INVOCATION.stall_progress_m

    def __post_init__(self) -> None:
        if self.mode not in VLM_MODES:
            raise SettingsError(f"mode must be one of {VLM_MODES}, got {self.mode!r}")
        if not self.base_url.startswith(("http://", "https://")):
            raise SettingsError(f"base_url must be an http(s) URL, got {self.base_url!r}")
        if not self.model:
            raise SettingsError("model must not be empty")
        positive = ("timeout_s", "max_session_s", "stall_window_s")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SettingsError(f"{name} must be a positive number, got {value!r}")
        at_least_0 = ("retry_backoff_s", "temperature", "fallback_hover_s", "p_jump",
                      "steer_swing", "risk_high", "cooldown_s", "stall_progress_m")  # fmt: skip
        for name in at_least_0:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise SettingsError(f"{name} must be a number >= 0, got {value!r}")
        for name in ("max_tokens", "max_calls", "max_rounds", "window", "depth_streak"):
            if getattr(self, name) < 1:
                raise SettingsError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.retries < 0:
            raise SettingsError(f"retries must be >= 0, got {self.retries}")
        for name in ("p_min", "p_jump", "risk_high"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise SettingsError(f"{name} must be in [0, 1], got {getattr(self, name)}")

    def invocation(self) -> InvocationParams:
        """The invocation strategy's thresholds from these settings."""
        return InvocationParams(
            p_jump=self.p_jump, p_min=self.p_min, steer_swing=self.steer_swing,
            window=self.window, risk_high=self.risk_high, depth_streak=self.depth_streak,
            cooldown_s=self.cooldown_s, stalled_enabled=self.stalled,
            stall_window_s=self.stall_window_s, stall_progress_m=self.stall_progress_m,
        )  # fmt: skip


def load_vlm_settings(
    config_path: str | Path | None = None,
    environ: Mapping[str, str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    vlm_file: str | Path | None = None,
) -> VlmSettings:
    """The VLM module's settings: the ``[vlm]`` table of the companion's file and its
    drop-ins → ``CODRONE_VLM_<NAME>`` → ``vlm_file``'s ``[vlm]`` table (``--vlm-config``:
    it turns the module on) → ``overrides``. Raises SettingsError naming the file and key."""
    late = (vlm_file,) if vlm_file else ()
    given = dict(overrides or {})
    if vlm_file and given.get("enabled") is None:
        given["enabled"] = True
    return load_layered(VlmSettings, "vlm", VLM_ENV_PREFIX, config_path, environ, given,
                        section_only=True, late_files=late)  # fmt: skip

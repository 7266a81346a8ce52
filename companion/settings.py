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

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from navcore.invocation import InvocationParams
from navcore.steer import MODES as CAA_MODES
from runtime_kit.settings import SettingsError, check_numbers, load_layered, setting

_INVOCATION = InvocationParams()  # the strategy's own defaults: named once, in the core

ENV_PREFIX = "CODRONE_"
VLM_ENV_PREFIX = "CODRONE_VLM_"
VLM_MODES = ("auto", "tools", "text")
OFFLOAD_RULES = ("onboard", "edge", "edge+depth")
# The companion flies the gray NavNet and has no depth model: of navcore.scheduler's
# schedulers it runs the shipped A2C policy and the fixed ones that need no onboard depth.
COMPANION_SCHEDULERS = ("a2c", "a2c-paper", "onboard", "offload", "offload-nodepth", "threshold")
JPEG_QUALITIES = (95, 80, 60)


@dataclass(frozen=True)
class CompanionSettings:
    # Autopilot link (MAVSDK connection URL) and timeouts, seconds.
    connection_url: str = "udpin://0.0.0.0:14540"
    component_id: int = setting(191, ge=1, le=255)  # MAV_COMP_ID_ONBOARD_COMPUTER
    connect_timeout_s: float = setting(15.0, gt=0.0, le=3600.0)
    health_timeout_s: float = setting(20.0, gt=0.0, le=3600.0)
    command_timeout_s: float = setting(5.0, gt=0.0, le=600.0)
    # No telemetry this long: the autopilot is lost
    link_timeout_s: float = setting(2.0, gt=0.0, le=60.0)
    # How long to wait for a lost autopilot; 0: forever
    autopilot_wait_s: float = setting(0.0, ge=0.0)
    # Start command: reach cruise altitude within this
    takeoff_timeout_s: float = setting(30.0, gt=0.0, le=3600.0)
    # Camera: "sitl://HOST:PORT" for the bridge feed, or anything OpenCV opens
    # ("/dev/video0", "rtsp://…", a GStreamer pipeline ending in appsink).
    camera_url: str = "sitl://127.0.0.1:5600"
    # Older frames are not used for a decision
    frame_max_age_s: float = setting(0.5, gt=0.0, le=60.0)
    # Navigation.
    policy: str = "navnet"  # the shipped grayscale NavNet; see companion/policy.py
    navnet_weights: str = ""  # a NavNet weights file for navnet / navnet-rgb; "": shipped
    decision_hz: float = setting(10.0, gt=0.0, le=1000.0)
    # MAVSDK also re-sends at 20 Hz; this keeps ours fresh
    setpoint_hz: float = setting(30.0, ge=20.0, le=1000.0)
    cruise_altitude_m: float = setting(2.0, gt=0.0, le=1000.0)
    v_max_m_s: float = setting(2.0, gt=0.0, le=50.0)
    alpha: float = setting(0.5, ge=0.0, lt=1.0)
    beta: float = setting(0.5, ge=0.0, lt=1.0)
    caa: str = "paper"  # the paper's CAA, or "steer": ours (navcore.steer, docs/caa-steer.md)
    # 1/s, yaw rate per radian of steering angle
    yaw_rate_gain: float = setting(1.0, gt=0.0, le=100.0)
    max_yaw_rate_deg_s: float = setting(60.0, gt=0.0, le=1000.0)
    # Staleness guard: no fresh decision for this long → zero velocity, then Hold.
    stale_zero_s: float = setting(0.3, gt=0.0, le=60.0)
    stale_hold_s: float = setting(2.0, gt=0.0, le=60.0)
    # Operator gate: False on a real vehicle (wait for arm + offboard from GCS/RC or SIGUSR1).
    autostart: bool = False
    flight_duration_s: float = setting(0.0, ge=0.0)  # 0: fly until stopped
    decision_log: str = ""  # JSON-lines path; empty: no log
    # Offloading to the edge (docs/edge.md). offload: "onboard" (never), "edge" (grayscale
    # JPEG, navigation only) or "edge+depth" (RGB JPEG, depth + DEGAGE + CAA on the edge).
    offload: str = "onboard"
    edge_url: str = "http://127.0.0.1:8600"
    edge_token: str = ""  # bearer token; CODRONE_EDGE_TOKEN keeps it out of files
    jpeg_quality: int = setting(95, ge=1, le=100)  # 95, 80 or 60 (the paper's compression choices)
    # scheduler: "" = the fixed offload rule above; else picks ⟨l, o, c⟩ per decision:
    # "a2c" (extended state: the paper's four inputs, the onboard NavNet pass's novelty,
    # the last depth reply's risk and age, the speed command), "a2c-paper" (the paper's
    # state), "onboard", "offload", "offload-nodepth", "threshold".
    scheduler: str = ""
    edge_deadline_s: float = setting(0.0, ge=0.0, le=10.0)  # safety bound per request, s; 0: 0.25 s
    # Link shaping (emulation only): a Pensieve/HSDPA trace file, "synthetic[:SEED]", or
    # "" for no shaping; rtt_ms is added to every exchange.
    link_trace: str = ""
    rtt_ms: float = setting(40.0, ge=0.0, le=60000.0)

    def __post_init__(self) -> None:
        check_numbers(self)  # finite and in its field's range, every number
        if not self.stale_zero_s < self.stale_hold_s:
            raise SettingsError("stale_zero_s must be shorter than stale_hold_s")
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
    timeout_s: float = setting(10.0, gt=0.0, le=600.0)  # per attempt
    retries: int = setting(1, ge=0, le=100)
    retry_backoff_s: float = setting(0.5, ge=0.0, le=600.0)
    max_tokens: int = setting(300, ge=1, le=1_000_000)
    temperature: float = setting(0.0, ge=0.0, le=2.0)
    call_log: str = ""  # JSON-lines path of every call; "": the log only
    # Session budgets: proposed calls (rejected ones count), seconds, model rounds; the
    # hover when the endpoint fails (the paper's ablation), s.
    max_calls: int = setting(20, ge=1, le=10_000)
    max_session_s: float = setting(60.0, gt=0.0, le=3600.0)
    max_rounds: int = setting(16, ge=1, le=10_000)
    fallback_hover_s: float = setting(5.0, ge=0.0, le=3600.0)
    # The geofence's hard floor and ceiling, m above home: absolute, whatever altitude a
    # session starts at (its band around the start lies within them).
    min_altitude_m: float = setting(0.8, ge=0.0, le=1000.0)
    max_altitude_m: float = setting(6.0, gt=0.0, le=1000.0)
    # The invocation strategy (paper IV-C1): collision_swing, depth_blocked; stalled is
    # our extension, off unless set.
    p_jump: float = setting(_INVOCATION.p_jump, ge=0.0, le=1.0)
    p_min: float = setting(_INVOCATION.p_min, ge=0.0, le=1.0)
    steer_swing: float = setting(_INVOCATION.steer_swing, ge=0.0)
    window: int = setting(_INVOCATION.window, ge=1, le=100_000)  # decisions
    risk_high: float = setting(_INVOCATION.risk_high, ge=0.0, le=1.0)
    depth_streak: int = setting(_INVOCATION.depth_streak, ge=1, le=100_000)  # decisions
    cooldown_s: float = setting(_INVOCATION.cooldown_s, ge=0.0)
    stalled: bool = _INVOCATION.stalled_enabled
    stall_window_s: float = setting(_INVOCATION.stall_window_s, gt=0.0, le=3600.0)
    stall_progress_m: float = setting(_INVOCATION.stall_progress_m, ge=0.0)

    def __post_init__(self) -> None:
        check_numbers(self)  # finite and in its field's range, every number
        if self.mode not in VLM_MODES:
            raise SettingsError(f"mode must be one of {VLM_MODES}, got {self.mode!r}")
        if not self.base_url.startswith(("http://", "https://")):
            raise SettingsError(f"base_url must be an http(s) URL, got {self.base_url!r}")
        if not self.model:
            raise SettingsError("model must not be empty")
        if not self.min_altitude_m < self.max_altitude_m:
            raise SettingsError("min_altitude_m must be below max_altitude_m")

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

"""The VLM module's companion settings: the [vlm] table of the companion's file, the
environment, a --vlm-config file and the --vlm-* options, validated like the rest."""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path

import pytest

from companion.settings import SettingsError, VlmSettings, load_settings, load_vlm_settings

ROOT = Path(__file__).resolve().parents[1]


def test_the_defaults_are_the_cloud_modules_own():
    from cloud_tools.client import VlmConfig
    from cloud_tools.governor import GovernorLimits
    from cloud_tools.session import SessionParams
    from navcore.invocation import InvocationParams

    vs = load_vlm_settings(environ={})
    assert vs == VlmSettings() and vs.enabled is False
    for f in fields(VlmConfig):
        assert getattr(vs, f.name) == getattr(VlmConfig(), f.name), f.name
    sp, lim = SessionParams(), GovernorLimits()
    assert (vs.max_calls, vs.max_session_s) == (lim.max_calls, lim.max_session_s)
    assert (vs.max_rounds, vs.fallback_hover_s) == (sp.max_rounds, sp.fallback_hover_s)
    inv = InvocationParams()
    for name in ("p_jump", "p_min", "steer_swing", "window", "risk_high", "depth_streak",
                 "cooldown_s", "stall_window_s", "stall_progress_m"):  # fmt: skip
        assert getattr(vs, name) == getattr(inv, name), name
    assert vs.stalled == inv.stalled_enabled


def test_a_vlm_table_in_the_companion_file_is_honoured(tmp_path):
    cfg = tmp_path / "companion.toml"
    cfg.write_text('[companion]\nv_max_m_s = 1.5\n\n[vlm]\nenabled = true\n'
                   'base_url = "https://vlm.example/v1"\nmode = "text"\nmax_calls = 8\n'
                   'stalled = true\ncooldown_s = 20\n')  # fmt: skip
    (tmp_path / "companion.toml.d").mkdir()
    (tmp_path / "companion.toml.d" / "50-vlm.toml").write_text("[vlm]\ntimeout_s = 4.0\n")
    env = {"CODRONE_VLM_MODEL": "qwen-vl-max", "CODRONE_VLM_API_KEY": "secret"}
    vs = load_vlm_settings(cfg, environ=env, overrides={"mode": "tools", "stalled": None})
    assert vs.enabled and vs.base_url == "https://vlm.example/v1" and vs.max_calls == 8
    assert vs.stalled and vs.cooldown_s == 20.0 and vs.timeout_s == 4.0
    assert vs.model == "qwen-vl-max"  # the environment; the key itself is never a setting
    assert vs.mode == "tools"  # the command line wins
    assert load_settings(cfg, environ={}).v_max_m_s == 1.5  # the companion's own table
    flat = tmp_path / "flat.toml"  # a flat companion file with a [vlm] table
    flat.write_text("v_max_m_s = 1.2\n[vlm]\nenabled = true\n")
    assert load_settings(flat, environ={}).v_max_m_s == 1.2
    assert load_vlm_settings(flat, environ={}).enabled


def test_a_vlm_config_file_turns_the_module_on_over_the_companion_file(tmp_path):
    cfg = tmp_path / "companion.toml"
    cfg.write_text('[vlm]\nmax_rounds = 5\nmodel = "a"\n')
    vs = load_vlm_settings(cfg, environ={}, vlm_file=ROOT / "config/vlm.dashscope.example.toml")
    assert vs.enabled and vs.model == "qwen-vl-max" and vs.max_rounds == 5
    assert load_vlm_settings(ROOT / "config/companion.example.toml", environ={}) == VlmSettings()


@pytest.mark.parametrize(
    "text,message",
    [
        ("[vlm]\ntimeout = 3\n", "[vlm]: unknown setting 'timeout'"),
        ('[vlm]\ntimeout_s = "soon"\n', "[vlm]: timeout_s expects float"),
        ("[vlm]\ntimeout_s = -1\n", "[vlm]: timeout_s must be a number in (0, 600]"),
        ('[vlm]\nmode = "json"\n', "[vlm]: mode must be one of"),
        ('[vlm]\nbase_url = "ftp://x"\n', "[vlm]: base_url must be an http(s) URL"),
        ("[vlm]\nmax_calls = 0\n", "[vlm]: max_calls must be a number in [1, 10000]"),
        ("[vlm]\np_min = 1.5\n", "[vlm]: p_min must be a number in [0, 1]"),
        ("[vlm]\nstalled = 3\n", "[vlm]: stalled expects bool"),
        ("vlm = 3\n", "[vlm] must be a table"),
    ],
)
def test_bad_vlm_settings_name_the_file_and_the_field(tmp_path, text, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    with pytest.raises(SettingsError) as err:
        load_vlm_settings(cfg, environ={})
    assert message in str(err.value) and str(cfg) in str(err.value)


def test_bad_values_from_the_environment_say_so():
    with pytest.raises(SettingsError, match="environment: cooldown_s must be a number >= 0"):
        load_vlm_settings(environ={"CODRONE_VLM_COOLDOWN_S": "-2"})


def test_the_command_line_builds_the_cloud_module_from_the_settings(tmp_path):
    from codrone.cli import _vlm_for_companion

    cfg = tmp_path / "companion.toml"
    cfg.write_text('[vlm]\nenabled = true\nmax_calls = 7\nwindow = 4\nmode = "text"\n')
    args = argparse.Namespace(config=str(cfg), vlm_config=None, vlm_enabled=None,
                              vlm_base_url=None, vlm_model=None, vlm_mode=None,
                              vlm_timeout_s=2.0, vlm_log=None, vlm_stalled=True)  # fmt: skip
    make_session, invocation = _vlm_for_companion(args)
    assert invocation.window == 4 and invocation.stalled_enabled
    session = make_session(object())
    assert session.params.limits.max_calls == 7
    assert session.endpoint.config.mode == "text" and session.endpoint.config.timeout_s == 2.0
    args.vlm_enabled = False  # --no-vlm
    assert _vlm_for_companion(args) == (None, None)

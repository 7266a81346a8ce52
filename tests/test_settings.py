import pytest

from companion.settings import CompanionSettings, SettingsError, load_settings


def test_defaults_are_safe_for_a_real_vehicle():
    settings = load_settings(environ={})
    assert settings == CompanionSettings()
    assert settings.autostart is False
    assert settings.component_id == 191


def test_layers_apply_in_order_file_dropins_env_cli(tmp_path):
    cfg = tmp_path / "companion.toml"
    cfg.write_text('[companion]\nv_max_m_s = 1.5\ndecision_hz = 5\ncamera_url = "/dev/video0"\n')
    dropins = tmp_path / "companion.toml.d"
    dropins.mkdir()
    (dropins / "10-speed.toml").write_text("v_max_m_s = 1.0\n")
    env = {"CODRONE_DECISION_HZ": "8", "CODRONE_AUTOSTART": "true", "HOME": "/root"}
    settings = load_settings(cfg, environ=env, overrides={"decision_hz": 12.0, "policy": None})
    assert settings.v_max_m_s == 1.0  # drop-in beats the file
    assert settings.autostart is True  # environment
    assert settings.decision_hz == 12.0  # command line beats the environment
    assert settings.camera_url == "/dev/video0"
    assert settings.policy == "navnet"  # None on the command line means "not given"


@pytest.mark.parametrize(
    "text,message",
    [
        ("v_max = 2\n", "unknown setting 'v_max'"),
        ('v_max_m_s = "fast"\n', "v_max_m_s expects float"),
        ("setpoint_hz = 5.0\n", r"setpoint_hz must be a number in \[20, 1000\]"),
        ("stale_zero_s = 3.0\n", "stale_zero_s must be shorter"),
        ("autostart = 2\n", "autostart expects bool"),
        ("this is not toml", "not valid TOML"),
    ],
)
def test_bad_config_files_name_the_problem(tmp_path, text, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    with pytest.raises(SettingsError, match=message):
        load_settings(cfg, environ={})


def test_missing_config_file_is_a_clear_error(tmp_path):
    with pytest.raises(SettingsError, match="cannot read config file"):
        load_settings(tmp_path / "absent.toml", environ={})


def test_bad_environment_value_names_its_layer():
    with pytest.raises(SettingsError, match="environment: v_max_m_s"):
        load_settings(environ={"CODRONE_V_MAX_M_S": "quick"})


def _numeric_fields(cls):
    import dataclasses

    return [f.name for f in dataclasses.fields(cls) if str(f.type) in ("int", "float")]


def _all_settings():
    from companion.settings import VlmSettings, load_vlm_settings
    from edge.config import EdgeSettings, load_edge_settings

    return [
        (CompanionSettings, "CODRONE_", lambda env: load_settings(environ=env)),
        (VlmSettings, "CODRONE_VLM_", lambda env: load_vlm_settings(environ=env)),
        (EdgeSettings, "CODRONE_EDGE_", lambda env: load_edge_settings(environ=env)),
    ]


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "1e400"])
def test_issue27_defect_8_no_numeric_setting_takes_nan_or_inf_from_any_layer(bad, tmp_path):
    for cls, prefix, load in _all_settings():
        for name in _numeric_fields(cls):
            env = {f"{prefix}{name.upper()}": bad}
            with pytest.raises(SettingsError, match=name):
                load(env)


def test_issue27_defect_8_the_three_seen_values_are_refused(tmp_path):
    from edge.config import load_edge_settings

    cfg = tmp_path / "c.toml"
    cfg.write_text("flight_duration_s = nan\n")
    with pytest.raises(SettingsError, match=f"{cfg}: flight_duration_s must be a number"):
        load_settings(cfg, environ={})
    with pytest.raises(SettingsError, match="edge_deadline_s must be a number in \\[0, 10\\]"):
        load_settings(environ={"CODRONE_EDGE_DEADLINE_S": "inf"})
    with pytest.raises(SettingsError, match="drone_width_cols"):
        load_edge_settings(environ={"CODRONE_EDGE_DRONE_WIDTH_COLS": "inf"})
    with pytest.raises(SettingsError, match="flight_duration_s"):
        CompanionSettings(flight_duration_s=float("nan"))  # built directly: the same rule


def test_issue27_defect_8_a_numeric_setting_without_a_range_is_refused():
    import dataclasses

    from runtime_kit.settings import check_numbers, load_layered, setting

    @dataclasses.dataclass(frozen=True)
    class Forgot:
        ok_s: float = setting(1.0, gt=0.0)
        new_s: float = 2.0  # a new setting that names no range

    with pytest.raises(SettingsError, match="Forgot.new_s declares no range"):
        load_layered(Forgot, "x", "X_", environ={})
    with pytest.raises(SettingsError, match="declares no range"):
        check_numbers(Forgot())

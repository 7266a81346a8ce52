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
        ("setpoint_hz = 5.0\n", "setpoint_hz must be >= 20"),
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

"""The command line: each subcommand builds only its own options and imports."""

import socket
import subprocess
import sys

import pytest

from codrone.cli import _selected_command, main


@pytest.mark.parametrize(
    "argv,expected",
    [(["companion", "--autostart"], "companion"), (["--log-level", "debug", "sitl"], "sitl"),
     (["--log-level=debug", "bench", "sim"], "bench"), (["--help"], None)],
)  # fmt: skip
def test_the_selected_subcommand_is_found_past_global_options(argv, expected):
    assert _selected_command(argv) == expected


def test_the_companion_command_line_imports_no_simulator_plots_or_edge():
    code = (
        "import sys; from codrone.cli import build_parser; "
        "build_parser('companion').parse_args(['companion']); "
        "heavy = [m for m in ('pybullet', 'matplotlib', 'edge.server', 'transformers', "
        "'sitl_bridge') "
        "if m in sys.modules]; print(heavy); sys.exit(1 if heavy else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.parametrize("argv", [["--help"], ["edge", "--help"], ["companion", "--help"]])
def test_commands_that_do_not_simulate_neither_import_nor_print_pybullet(argv):
    # PyBullet prints its build-time banner on import: a non-simulating command must not.
    code = (
        "import sys; from codrone.cli import main\n"
        "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('pybullet', 'sitl_bridge', 'matplotlib') if m in sys.modules]\n"
        "print('HEAVY', heavy)"
    )
    done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert "HEAVY []" in done.stdout, done.stdout[-2000:] + done.stderr[-2000:]
    assert "pybullet build time" not in done.stdout + done.stderr
    assert "usage: codrone" in done.stdout


def test_a_missing_world_file_is_a_clear_error_and_exit_code_2(tmp_path, caplog):
    assert main(["sitl", "--world", str(tmp_path / "absent.json")]) == 2
    assert "cannot start the bridge" in caplog.text


def test_ending_on_a_time_limit_that_was_not_given_is_a_clear_error(caplog):
    assert main(["sitl", "--world", "straight", "--end-on", "deviation,time-limit"]) == 2
    assert "needs a time limit" in caplog.text


@pytest.mark.parametrize(
    "extra,expected",
    [(["--policy", "bogus"], "unknown policy 'bogus'"),
     (["--policy", "sim-simple", "--camera", "/dev/video_nonexistent"], "video_nonexistent")],
)  # fmt: skip
def test_companion_start_up_failures_are_one_line_and_exit_code_2(extra, expected):
    # Issue 15, defect 5: these ended in a traceback and exit code 1.
    port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port.bind(("127.0.0.1", 0))
    url = f"udpin://0.0.0.0:{port.getsockname()[1]}"
    port.close()
    done = subprocess.run(
        [sys.executable, "-m", "codrone.cli", "companion", "--connection", url, *extra],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert expected in done.stderr and "cannot start the companion" in done.stderr


def test_a_command_whose_extra_is_missing_names_the_extra_and_exits_2(monkeypatch, capsys):
    # As on a machine with only the base package: the edge's web framework is absent.
    for name in [m for m in sys.modules if m == "edge" or m.startswith("edge.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "aiohttp", None)
    assert main(["edge", "--help"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "codrone edge needs the 'edge' extra (aiohttp is not installed): "
        "pip install 'codrone[edge]'"
    )


def test_a_missing_module_of_the_project_itself_is_not_blamed_on_an_extra():
    from codrone.cli import missing_extra_message

    assert missing_extra_message("edge", ModuleNotFoundError(name="navcore.x")) is None
    assert missing_extra_message("sitl", ModuleNotFoundError(name="pybullet")).endswith(
        "pip install 'codrone[sim]'"
    )


def test_the_stand_in_pilot_is_perception_unless_the_map_is_asked_for():
    from codrone.cli import build_parser

    standin = build_parser("vlm-standin")
    assert standin.parse_args(["vlm-standin"]).pilot == "perception"
    assert standin.parse_args(["vlm-standin", "--pilot", "map"]).pilot == "map"
    with pytest.raises(SystemExit):
        standin.parse_args(["vlm-standin", "--pilot", "oracle"])
    flights = build_parser("eval").parse_args(["eval", "flights", "--vlm", "none", "standin"])
    assert flights.vlm_pilot == "perception"
    flights = build_parser("eval").parse_args(["eval", "flights", "--vlm-pilot", "map"])
    assert flights.vlm_pilot == "map"

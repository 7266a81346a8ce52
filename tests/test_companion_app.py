"""The companion's start-up: a clear error and a non-zero exit when there is no autopilot."""

import socket
import time

from companion.app import EXIT_LINK_FAILED, CompanionApp
from companion.settings import load_settings
from tests.sitl_harness import ScriptedPolicy, free_port


async def test_no_autopilot_is_a_clear_error_and_exit_code_2(caplog):
    port = free_port(socket.SOCK_DGRAM)
    settings = load_settings(
        environ={},
        overrides={
            "connection_url": f"udpin://0.0.0.0:{port}",
            "camera_url": f"sitl://127.0.0.1:{free_port(socket.SOCK_STREAM)}",
            "connect_timeout_s": 1.5,
        },
    )
    started = time.monotonic()
    code = await CompanionApp(settings, policy=ScriptedPolicy()).run()
    assert code == EXIT_LINK_FAILED
    assert time.monotonic() - started < 10.0
    assert "no autopilot heartbeat" in caplog.text

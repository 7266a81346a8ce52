"""Run MAVSDK-Python's official example scripts against ``codrone sitl``; pass/fail per script.

The examples are written for PX4 SITL and the gRPC MAVSDK-Python (``mavsdk<4``, which
ships ``mavsdk_server``), so they run in a virtual environment of their own, never in
the project's (which has the native MAVSDK 4). The scripts are not part of this
repository: point ``--examples-dir`` at the ``examples/`` folder of a MAVSDK-Python
checkout (``git clone https://github.com/mavlink/MAVSDK-Python``). Each script is copied
into a temporary folder with two substitutions only, so that a run does not collide
with anything else on the machine: the MAVLink port in ``udpin://0.0.0.0:14540`` and the
``mavsdk_server`` gRPC port (``System()`` → ``System(port=...)``). Every script gets a
fresh ``codrone sitl --world straight`` (or ``--seed N``) with no other behaviour flag:
only its ports and its result file are chosen here.

Verdicts: ``pass`` (exited 0 and printed no failure, or a script that runs forever
reached its loop without an error), ``unsupported`` (failed at once with UNSUPPORTED
for a feature the stand-in does not emulate: the clean answer), ``fail``, ``timeout``.

    python tools/run_mavsdk_examples.py --examples-dir ~/src/MAVSDK-Python/examples
    python tools/run_mavsdk_examples.py --examples-dir ... --seed 7   # a generated road
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

# The scripts issue 16's table lists, in its order.
SCRIPTS = (
    "firmware_version", "all_params", "takeoff_and_land", "telemetry_takeoff_and_land",
    "offboard_velocity_body", "offboard_velocity_ned", "offboard_position_ned",
    "offboard_position_velocity_ned", "offboard_attitude", "goto", "do_orbit",
    "geofence", "mission",
)  # fmt: skip
# Scripts that never exit by themselves: pass once this line is printed and they are
# still running without an error this many seconds later.
RUN_FOREVER = {"goto": ("Staying connected", 15.0)}
_FAILURE = re.compile(r"failed|Traceback|Error", re.IGNORECASE)


@dataclass
class Outcome:
    script: str
    verdict: str
    seconds: float
    detail: str
    episode_end: str  # how the bridge's episode ended ("stopped": on the road throughout)


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ensure_venv(venv: Path, requirement: str) -> Path:
    """The examples' interpreter: ``venv`` with ``requirement`` installed (once)."""
    python = venv.absolute() / "bin" / "python"  # not resolve(): that leaves the venv
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", requirement], check=True)
    return python


def _prepare(source: Path, workdir: Path, mav_port: int, grpc_port: int) -> Path:
    text = source.read_text(encoding="utf-8")
    text = text.replace("udpin://0.0.0.0:14540", f"udpin://0.0.0.0:{mav_port}")
    text = text.replace("System()", f"System(port={grpc_port})")
    target = workdir / source.name
    target.write_text(text, encoding="utf-8")
    return target


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_one(
    name: str, examples: Path, python: Path, codrone: list[str], out: Path, timeout_s: float,
    world: list[str],
) -> Outcome:  # fmt: skip
    source = examples / f"{name}.py"
    if not source.exists():
        return Outcome(name, "missing", 0.0, f"{source} not found", "")
    result_path = out / f"{name}.result.json"
    result_path.unlink(missing_ok=True)
    mav_port, grpc_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    cam_port = _free_port(socket.SOCK_STREAM)
    with tempfile.TemporaryDirectory(prefix=f"mavsdk-{name}-") as tmp:
        script = _prepare(source, Path(tmp), mav_port, grpc_port)
        bridge_log = (out / f"{name}.bridge.log").open("w")
        bridge = subprocess.Popen(
            [*codrone, "sitl", *world, "--mavlink-port", str(mav_port),
             "--camera-port", str(cam_port), "--result", str(result_path)],
            stdout=bridge_log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        log_path = out / f"{name}.log"
        t0 = time.monotonic()
        try:
            with log_path.open("w") as log:
                proc = subprocess.Popen(
                    [str(python), "-u", str(script)], cwd=tmp, stdout=log,
                    stderr=subprocess.STDOUT,
                    # mavsdk 3.17.4 warns at import that it is the last gRPC "mavsdk".
                    env={**os.environ, "PYTHONWARNINGS": "ignore::FutureWarning"},
                )  # fmt: skip
                verdict, text, at = _watch(name, proc, log_path, timeout_s)
                seconds = at - t0
                _stop(proc)
        finally:
            _stop(bridge)
            bridge_log.close()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    # The exception's own line says most ("...Error: UNSUPPORTED: ..."), then any failure.
    raised = [ln for ln in lines if re.match(r"^[\w.]+(Error|Exception)\b", ln)]
    failed = [ln for ln in lines if _FAILURE.search(ln) and "Traceback" not in ln]
    said = [ln for ln in lines if not ln.startswith(("INFO:", "DEBUG:"))] or [""]
    detail = raised[-1] if raised else failed[0] if failed else said[-1]
    try:
        end = str(json.loads(result_path.read_text())["end_reason"])
    except (OSError, ValueError, KeyError):
        end = "no result"
    return Outcome(name, verdict, round(seconds, 1), detail.strip()[:160], end)


def _watch(
    name: str, proc: subprocess.Popen, log_path: Path, timeout_s: float
) -> tuple[str, str, float]:
    """(verdict, the script's output then, the monotonic time the verdict was settled:
    its exit, its exception, or the end of a run-forever script's hold)."""
    marker, hold_s = RUN_FOREVER.get(name, (None, 0.0))
    deadline = time.monotonic() + timeout_s
    seen_at: float | None = None
    raised_at: float | None = None
    text = ""
    while time.monotonic() < deadline:
        rc = proc.poll()
        text = log_path.read_text(errors="replace")
        if "Traceback" in text and raised_at is None:
            raised_at = time.monotonic()
        # A script that raised can hang on mavsdk_server's threads: judge it anyway.
        if rc is not None or (raised_at is not None and time.monotonic() - raised_at > 5.0):
            at = raised_at if raised_at is not None else time.monotonic()
            if "UNSUPPORTED" in text:
                return "unsupported", text, at
            return ("pass" if rc == 0 and not _FAILURE.search(text) else "fail"), text, at
        if marker is not None:
            if _FAILURE.search(text):
                return "fail", text, time.monotonic()
            if seen_at is None and marker in text:
                seen_at = time.monotonic()
            if seen_at is not None and time.monotonic() - seen_at >= hold_s:
                return "pass", text, time.monotonic()
        time.sleep(0.5)
    return "timeout", text, time.monotonic()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples-dir", type=Path, default=os.environ.get("EXAMPLES_DIR"))
    parser.add_argument("--venv", type=Path, default=Path("out/mavsdk3-venv"))
    parser.add_argument("--requirement", default="mavsdk<4")
    parser.add_argument("--out", type=Path, default=Path("out/px4-examples"))
    parser.add_argument("--timeout", type=float, default=150.0, help="wall s per script")
    parser.add_argument("--only", nargs="*", default=None, help="a subset of the scripts")
    parser.add_argument("--world", default="straight", help="codrone sitl --world")
    parser.add_argument("--seed", type=int, default=None, help="a generated world instead")
    args = parser.parse_args(argv)
    if args.examples_dir is None or not Path(args.examples_dir).is_dir():
        print("give --examples-dir (or EXAMPLES_DIR=): MAVSDK-Python's examples/ folder")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    python = ensure_venv(args.venv, args.requirement)
    codrone = [shutil.which("codrone") or sys.executable]
    if codrone[0] == sys.executable:
        codrone += ["-m", "codrone.cli"]
    world = ["--world", args.world] if args.seed is None else ["--seed", str(args.seed)]
    outcomes = [
        run_one(name, Path(args.examples_dir), python, codrone, args.out, args.timeout, world)
        for name in (args.only or SCRIPTS)
    ]
    print(f"codrone sitl {' '.join(world)}")
    print(f"{'example':34s} {'result':12s} {'s':>6s}  {'episode':10s} detail")
    for o in outcomes:
        print(f"{o.script:34s} {o.verdict:12s} {o.seconds:6.1f}  {o.episode_end:10s} {o.detail}")
    (args.out / "summary.json").write_text(json.dumps([asdict(o) for o in outcomes], indent=2))
    return 0 if all(o.verdict in ("pass", "unsupported") for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())

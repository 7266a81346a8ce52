"""``codrone demo``: fly the whole stack in SITL, every part its own process on loopback.

Parts, in start order (each a ``codrone`` subcommand with its log in the output folder):

1. the SITL bridge (``codrone sitl``): world, vehicle, camera, the PX4 stand-in;
2. the edge (``codrone edge --depth standin``): NavNet + the stand-in depth network (a
   stand-in for Depth Anything V2; ``--depth`` names another) + DEGAGE + CAA — unless
   ``--no-edge``;
3. the VLM stand-in endpoint (``codrone vlm-standin --pilot perception``: classical vision on
   the images it is sent, not a VLM) — unless
   ``--no-vlm``;
4. the companion (``codrone companion --autostart``), once the others are ready: onboard
   NavNet, the scheduler choosing ⟨l, o, c⟩ per decision, its edge link shaped by a
   bandwidth trace, the invocation strategy and VLM sessions.

The bridge's episode (collision, course deviation, no progress or the time limit) ends the
flight. Then, as on any stop — a part that fails to start or exits mid-flight, Ctrl-C,
SIGTERM — the parts stop in order: the companion first (it lands and disarms while the
simulator still runs), then the VLM stand-in, the edge, the bridge. A failure is one line
naming the part and its log, and a non-zero exit code. Each part runs in a process group
of its own, and the whole group is stopped (``codrone.demo.parts``).
"""

from __future__ import annotations

import argparse
import json
import logging
import secrets
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from codrone.demo.parts import Part, PartFailed, http_ok
from codrone.demo.report import (
    format_summary,
    read_jsonl,
    summarise,
    vlm_positions,
    vlm_spans,
)
from companion.settings import COMPANION_SCHEDULERS
from sitl_bridge.world import WORLD_DIFFICULTIES

log = logging.getLogger(__name__)

AUTOPILOT_WAIT_S = 10.0  # the companion exits when the bridge has been gone this long
# A `mixed` world where every part has something to do in the first minute (picked by
# reading the generator's output, not by flying it): a dead-end cluster at 33 m, a
# road-coloured block (a kind NavNet never saw) at 61 m, a verge belt on the outside of
# the curve at 84-103 m with a van walking along it at 91 m.
DEFAULT_SEED, DEFAULT_DIFFICULTY = 18, "mixed"
START_TIMEOUT_S = 120.0  # model loading on a loaded 2-core box
LAND_TIMEOUT_S = 60.0
STANDIN_DEPTH = "standin"  # stand-in for Depth Anything V2 (docs/edge.md)
# norway_bus_11 (HSDPA, shipped in navcore/data/traces): high mean, high fluctuation, so
# the scheduler has swings of bandwidth to answer (docs/scheduler.md).
DEFAULT_TRACE = "bw2"
# The VLM stand-in's modelled answer time (s) and its jitter, a share of it (± uniform).
DEFAULT_VLM_LATENCY_S, VLM_JITTER_SHARE = 2.5, 0.2


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def add_demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="world seed")
    p.add_argument(
        "--difficulty", default=DEFAULT_DIFFICULTY, choices=WORLD_DIFFICULTIES,
        help="a level (easy, medium, hard) or a mix (novel, dynamic, verge, mixed)",
    )  # fmt: skip
    p.add_argument(
        "--world", default=None,
        help="'straight', 'wall' or a world JSON file instead of the seeded world",
    )  # fmt: skip
    p.add_argument("--duration", type=float, default=60.0, help="flight time limit, sim s")
    p.add_argument("--speed", type=float, default=1.0, help="sim seconds per wall second")
    p.add_argument("--v-max", type=float, default=2.0, help="V_max, m/s")
    p.add_argument(
        "--policy", default="navnet", help="companion navigation policy (navnet, sim-simple, ...)"
    )
    p.add_argument("--caa", choices=("paper", "steer"), default="paper",
                   help="CAA: the paper's or ours (docs/caa-steer.md)")  # fmt: skip
    p.add_argument("--no-edge", action="store_true", help="leave the edge out: onboard only")
    p.add_argument(
        "--depth", default=STANDIN_DEPTH,
        help="the edge's depth model: standin[:FILE] (a stand-in for Depth Anything V2), "
        "hf:MODEL, onnx:FILE (edge.depth.registry)",
    )  # fmt: skip
    p.add_argument("--no-vlm", action="store_true", help="leave the VLM stand-in out")
    p.add_argument(
        "--scheduler", default="a2c", choices=COMPANION_SCHEDULERS,
        help="the companion's offload scheduler (default a2c, the shipped policy)",
    )  # fmt: skip
    p.add_argument(
        "--trace", default=None,
        help="edge link bandwidth trace: bw1..bw4, hsdpa:NAME, synthetic[:SEED] or a file "
        f"(default {DEFAULT_TRACE})",
    )  # fmt: skip
    p.add_argument("--rtt-ms", type=float, default=40.0, help="edge link round trip, ms")
    p.add_argument("--vlm-latency", type=float, default=DEFAULT_VLM_LATENCY_S,
                   help="VLM stand-in answer time, s")  # fmt: skip
    p.add_argument(
        "--companion-duration",
        type=float,
        default=0.0,
        help="companion's own flight duration, s (0: until the bridge's episode ends)",
    )
    p.add_argument("--out", default="out/demo", help="output folder")
    p.add_argument(
        "--record", nargs="?", const="", default=None, metavar="FILE",
        help="record the flight for Rerun's viewer (default OUT/flight.rrd; the viewer extra)",
    )  # fmt: skip
    p.add_argument("--view", action="store_true",
                   help="stream the flight live to Rerun's web viewer on 127.0.0.1 (implies "
                        "--record)")  # fmt: skip
    p.add_argument("--view-port", type=int, default=9090, help="the live viewer's web port")


def record_path(args: argparse.Namespace) -> Path | None:
    """Where the demo's recording goes (None: not recorded)."""
    record = getattr(args, "record", None)
    if record is None and getattr(args, "view", False):
        record = ""
    if record is None:
        return None
    return Path(record) if record else Path(args.out) / "flight.rrd"


@dataclass
class DemoPlan:
    """What one demo run starts, with which files; built from the options."""

    out: Path
    bridge: Part
    companion: Part
    edge: Part | None
    vlm: Part | None
    trace: str | None
    scheduler: str | None
    live_grpc_port: int | None = None  # --view: the live viewer's recording server

    @property
    def start_order(self) -> list[Part]:
        return [p for p in (self.bridge, self.edge, self.vlm) if p is not None]

    @property
    def stop_order(self) -> list[Part]:
        # The companion first: it lands while the simulator (last) still runs.
        return [p for p in (self.companion, self.vlm, self.edge, self.bridge) if p is not None]


def _toml(values: dict[str, Any]) -> str:
    # json.dumps of a str / number is a valid TOML basic string / number.
    return "".join(f"{k} = {json.dumps(v)}\n" for k, v in values.items())


def plan_demo(args: argparse.Namespace) -> DemoPlan:
    """The parts and their command lines; writes the companion's settings files. Raises
    ValueError for an option that cannot work (an unreadable trace)."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("bridge.json", "decisions.jsonl", "vlm_calls.jsonl", "summary.json",
                  "timeline.png", "flight.png", "flight.rrd", "companion.rrd"):  # fmt: skip
        (out / stale).unlink(missing_ok=True)
    use_edge = not getattr(args, "no_edge", False)
    use_vlm = not getattr(args, "no_vlm", False)
    scheduler = getattr(args, "scheduler", None) if use_edge else None
    trace = (getattr(args, "trace", None) or DEFAULT_TRACE) if use_edge else None
    world = ["--world", args.world] if getattr(args, "world", None) else []
    mav_port, cam_port = free_port(), free_port(socket.SOCK_STREAM)
    bridge = Part("bridge", [
        "sitl", "--seed", str(args.seed), "--difficulty", args.difficulty,
        "--speed", str(args.speed), "--time-limit", str(args.duration),
        "--mavlink-port", str(mav_port), "--camera-port", str(cam_port),
        "--result", str(out / "bridge.json"), "--grace", "120",
        "--end-on", "collision,deviation,time-limit", *world], out / "bridge.log",
    )  # fmt: skip
    settings: dict[str, Any] = {"caa": getattr(args, "caa", "paper")}
    token = secrets.token_hex(16)  # loopback only, but the edge is asked as on a network
    edge = None
    if use_edge:
        from companion.link_shaper import open_link_shaper

        open_link_shaper(trace or "", 0.0)  # a bad trace fails here, before anything starts
        depth = getattr(args, "depth", None) or STANDIN_DEPTH
        kind, _, model_file = depth.partition(":")
        if kind in ("standin", "onnx") and model_file and not Path(model_file).is_file():
            raise ValueError(f"--depth {depth}: no file {model_file}")
        edge_port = free_port(socket.SOCK_STREAM)
        edge = Part("edge", ["edge", "--port", str(edge_port), "--depth", depth,
                             "--caa", settings["caa"]],
                    out / "edge.log", env={"CODRONE_EDGE_TOKEN": token},
                    ready=http_ok(f"http://127.0.0.1:{edge_port}/readyz"))  # fmt: skip
        rtt_ms = float(getattr(args, "rtt_ms", 40.0))
        settings.update(edge_url=f"http://127.0.0.1:{edge_port}", link_trace=trace,
                        rtt_ms=rtt_ms, edge_deadline_s=0.25)  # fmt: skip
        if scheduler:
            settings["scheduler"] = scheduler
        else:  # the fixed rule: every decision to the edge, with depth
            settings.update(offload="edge+depth", jpeg_quality=80)
    companion_args = [
        "companion", "--config", str(out / "companion.toml"),
        "--connection", f"udpin://0.0.0.0:{mav_port}",
        "--camera", f"sitl://127.0.0.1:{cam_port}", "--autostart",
        "--policy", args.policy, "--v-max", str(args.v_max),
        "--decision-log", str(out / "decisions.jsonl"),
        "--duration", str(getattr(args, "companion_duration", 0.0)),
        "--autopilot-wait", str(AUTOPILOT_WAIT_S)]  # fmt: skip
    if record_path(args) is not None:
        from codrone.record.demo import COMPANION_PART
        from companion.recording import require_rerun

        require_rerun()  # refused before anything starts, in one line
        companion_args += ["--record", str(out / COMPANION_PART)]
    live_grpc_port = free_port(socket.SOCK_STREAM) if getattr(args, "view", False) else None
    if live_grpc_port is not None:
        companion_args += ["--record-live", live_url(live_grpc_port)]
    vlm = None
    if use_vlm:
        vlm_port = free_port(socket.SOCK_STREAM)
        latency = float(getattr(args, "vlm_latency", DEFAULT_VLM_LATENCY_S))
        vlm = Part("VLM stand-in", [
            "vlm-standin", "--pilot", "perception", "--seed", str(args.seed),
            "--difficulty", args.difficulty,
            "--port", str(vlm_port), "--latency", str(latency),
            "--jitter", str(VLM_JITTER_SHARE * latency), *world],
            out / "vlm.log", ready=http_ok(f"http://127.0.0.1:{vlm_port}/health"))  # fmt: skip
        (out / "vlm.toml").write_text("[vlm]\n" + _toml({
            "base_url": f"http://127.0.0.1:{vlm_port}/v1", "model": "codrone-vlm-standin",
            "timeout_s": 15.0, "retries": 1}))  # fmt: skip
        companion_args += ["--vlm-config", str(out / "vlm.toml"),
                           "--vlm-log", str(out / "vlm_calls.jsonl"), "--vlm-stall"]  # fmt: skip
    (out / "companion.toml").write_text(
        "# Written by codrone demo for this run.\n" + _toml(settings)
    )
    # The stand-in checks no key; a set one keeps the client from warning about it.
    env = {"CODRONE_EDGE_TOKEN": token, "CODRONE_VLM_API_KEY": "standin"}
    companion = Part("companion", companion_args, out / "companion.log", env=env)
    return DemoPlan(out, bridge, companion, edge, vlm, trace, scheduler, live_grpc_port)


def live_url(grpc_port: int) -> str:
    return f"rerun+http://127.0.0.1:{grpc_port}/proxy"


def _start_live_view(plan: DemoPlan, args: argparse.Namespace):
    """--view: Rerun's web viewer with an empty recording server the companion streams
    to; stopped with the demo (the file stays: ``codrone view`` opens it after)."""
    from codrone.record.view import serve, viewer_url

    assert plan.live_grpc_port is not None
    proc = serve(None, args.view_port, plan.live_grpc_port, plan.out / "viewer.log")
    print(f"live view: {viewer_url(args.view_port, plan.live_grpc_port)}", flush=True)
    return proc


class DemoInterrupted(Exception):
    """Ctrl-C or SIGTERM reached the demo."""


def _raise_interrupted(signum: int, _frame: object) -> None:
    raise DemoInterrupted(signal.Signals(signum).name)


def _fly(plan: DemoPlan, args: argparse.Namespace) -> None:
    """Start every part and wait for the flight to end; raises PartFailed."""
    for part in plan.start_order:
        part.start()
    for part in plan.start_order:
        part.wait_ready(START_TIMEOUT_S)
    plan.companion.start()
    # Connection, health and takeoff take ~15 s of wall time (more under load); then the
    # flight itself, its wall time stretched by --speed.
    deadline = time.monotonic() + START_TIMEOUT_S + args.duration / args.speed
    result_path = plan.out / "bridge.json"
    while not result_path.exists():
        for part in plan.stop_order:
            code = part.exit_code()
            if code is not None:
                raise PartFailed(part, f"stopped mid-flight (exit code {code})")
        if time.monotonic() > deadline:
            raise PartFailed(plan.bridge, "did not end the flight within its wall-clock budget")
        time.sleep(0.2)


def stop_all(plan: DemoPlan) -> dict[str, int | None]:
    """Stop every part in order; the exit code of each."""
    codes: dict[str, int | None] = {}
    for part in plan.stop_order:
        if part is plan.companion:  # lands and disarms on SIGINT
            codes[part.name] = part.stop((signal.SIGINT, LAND_TIMEOUT_S))
        elif part is plan.bridge:
            # After the episode's end one SIGINT ends it; before, the first ends the
            # episode and starts the grace it serves the companion, the second ends that.
            codes[part.name] = part.stop((signal.SIGINT, 3.0), (signal.SIGINT, 20.0))
        else:
            codes[part.name] = part.stop((signal.SIGINT, 15.0))
    return codes


def run_demo(args: argparse.Namespace) -> dict[str, Any]:
    """Fly one demo; the summary (also in ``summary.json``). Raises PartFailed (after the
    ordered stop) when a part failed, DemoInterrupted on Ctrl-C / SIGTERM, RuntimeError
    when the bridge wrote no result."""
    plan = plan_demo(args)
    viewer = None
    if plan.live_grpc_port is not None:
        try:
            viewer = _start_live_view(plan, args)
        except (RuntimeError, TimeoutError) as exc:
            raise RuntimeError(f"the live viewer did not start: {exc} (--view-port?)") from exc
    # Both installed explicitly: a demo started with SIGINT ignored (a non-interactive
    # shell's `cmd &` does that) gets no KeyboardInterrupt from Python, and its Ctrl-C
    # would be swallowed while the flight went on.
    old_int = signal.signal(signal.SIGINT, _raise_interrupted)
    old_term = signal.signal(signal.SIGTERM, _raise_interrupted)
    failure: BaseException | None = None
    try:
        _fly(plan, args)
    except PartFailed as exc:
        log.error("demo: %s", exc)
        failure = exc
    except (KeyboardInterrupt, DemoInterrupted) as exc:
        log.warning("demo interrupted: landing and stopping every part")
        failure = DemoInterrupted(str(exc) or "SIGINT")
    finally:
        # The ordered stop must finish (every wait in it is bounded): a second Ctrl-C
        # would leave the drone in the air.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            codes = stop_all(plan)
        finally:
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
    try:
        summary = _report(plan, args, codes, failure)
    finally:
        if viewer is not None:
            from codrone.record.view import stop

            stop(viewer)
    if failure is not None:
        raise failure
    return summary


def _report(
    plan: DemoPlan, args: argparse.Namespace, codes: dict[str, int | None],
    failure: BaseException | None,
) -> dict[str, Any]:  # fmt: skip
    out = plan.out
    result_path = out / "bridge.json"
    if not result_path.exists():
        if failure is not None:
            return {}
        raise RuntimeError(f"the bridge wrote no result; its log: {out / 'bridge.log'}")
    result = json.loads(result_path.read_text())
    decisions = read_jsonl(out / "decisions.jsonl")
    calls = read_jsonl(out / "vlm_calls.jsonl") if plan.vlm is not None else None
    summary = summarise(
        result, decisions, args.policy, calls=calls, edge=plan.edge is not None,
        scheduler=plan.scheduler, trace=plan.trace,
    )  # fmt: skip
    summary["companion_exit_code"] = codes.get("companion")
    summary["exit_codes"] = codes
    summary["parts"] = {p.name: str(p.log_path) for p in plan.stop_order}
    if isinstance(failure, PartFailed):
        summary["failed_part"] = failure.part.name
    elif failure is not None:
        summary["interrupted"] = True
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _plots(plan, args, result, decisions, calls or [], summary)
    rrd = record_path(args)
    if rrd is not None:
        from codrone.record.demo import finish
        from sitl_bridge.bridge import BridgeConfig, load_world

        world = load_world(BridgeConfig(seed=args.seed, difficulty=args.difficulty,
                                        world=getattr(args, "world", None)))  # fmt: skip
        try:
            live = live_url(plan.live_grpc_port) if plan.live_grpc_port else None
            summary["recording"] = str(finish(out, world, result, decisions, calls or [], rrd,
                                              live))  # fmt: skip
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
            log.error("demo: the recording could not be completed: %s", exc)
    return summary


def _plots(
    plan: DemoPlan, args: argparse.Namespace, result: dict[str, Any],
    decisions: list[dict[str, Any]], calls: list[dict[str, Any]], summary: dict[str, Any],
) -> None:  # fmt: skip
    from codrone.demo.timeline import plot_timeline
    from codrone.flight_plot import plot_flight
    from sitl_bridge.bridge import BridgeConfig, load_world

    world = load_world(BridgeConfig(seed=args.seed, difficulty=args.difficulty,
                                    world=getattr(args, "world", None)))  # fmt: skip
    parts = "NavNet onboard" + (" + edge" if plan.edge else "") + (" + VLM" if plan.vlm else "")
    distance = summary.get("distance_m") or 0.0
    plot_flight(
        world,
        result.get("trajectory_t_north_east", []),
        plan.out / "flight.png",
        title=f"{_world_name(args)}, {parts}: {summary['end_reason']} after {distance:.0f} m",
        vlm_takeovers_north_east=vlm_positions(calls),
    )
    mono_to_wall = time.time() - time.monotonic()
    plot_timeline(
        decisions, vlm_spans(calls, mono_to_wall), plan.out / "timeline.png",
        title=f"{_world_name(args)}, scheduler {plan.scheduler or 'fixed'}, "
        f"trace {plan.trace or 'none'}",
    )  # fmt: skip


def _world_name(args: argparse.Namespace) -> str:
    world = getattr(args, "world", None)
    return f"world {world}" if world else f"seed {args.seed} ({args.difficulty})"


def run_demo_cli(args: argparse.Namespace) -> int:
    try:
        summary = run_demo(args)
    except PartFailed:
        return 1  # its line is logged already
    except DemoInterrupted:
        return 130
    except (RuntimeError, ValueError) as exc:
        log.error("demo: %s", exc)
        return 1
    print(format_summary(summary))
    out = Path(args.out)
    print(f"written to {out}/: summary.json, flight.png, timeline.png, decisions.jsonl and "
          "each part's log")  # fmt: skip
    if summary.get("recording"):
        print(f"recording: {summary['recording']}; open it: codrone view {summary['recording']}")
    return 0

"""``codrone eval flights``: closed-loop flights in simulated time, many seeds, one JSON.

Each flight is :func:`codrone.sim.flight.fly` — the same SimCore physics and camera,
the same :mod:`navcore.caa` control law as the real-time stack — for one (policy,
speed, seed). Policies: ``expert`` (privileged, reads the world), ``simple`` (the spine's
``sim-simple`` stand-in on ground-truth depth), ``navnet`` and ``navnet-rgb`` (the
shipped weights), ``navnet+depth`` (NavNet + the stand-in depth network, a stand-in for
Depth Anything V2, + DEGAGE + CAA) and ``navnet+gtdepth`` (the same on the simulator's
true depth: the oracle). The JSON holds one record per flight and an aggregate per
(policy, speed)::

    codrone eval flights --policy navnet --difficulty medium --seeds 1000-1009 \\
        --speed 1 --time-limit 300 --json out/nav/flights.json

With ``--scheduler`` the flights are scheduled instead (docs/scheduler.md): each
decision's ⟨l, o, c⟩ comes from the named scheduler(s), and runs through the latency
model — the drone's and the edge's compute profiles (``--profile``, ``--edge-profile``)
and the link (``--trace`` NAME|FILE, ``--rtt-ms``); one run per (scheduler, trace,
VLM mode, speed): ``--vlm`` flies the VLM module on scheduled flights too. Plain policies
fly onboard with ``--latency-ms`` (0: the zero-latency figures).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from dataclasses import asdict
from pathlib import Path
from typing import Any

from tqdm import tqdm

from sitl_bridge.world import WORLD_DIFFICULTIES

SCHEDULER_CHOICES = ("a2c", "a2c-paper", "adadrone", "onboard", "local", "offload",
                     "offload-nodepth", "threshold")  # fmt: skip
POLICY_CHOICES = ("expert", "simple", "navnet", "navnet-rgb", "navnet+depth", "navnet+gtdepth")
_REGISTRY_NAME = {"simple": "sim-simple", "navnet": "navnet", "navnet-rgb": "navnet-rgb",
                  "navnet+depth": "navnet+depth", "navnet+gtdepth": "navnet+gtdepth"}  # fmt: skip


def add_eval_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", nargs="+", choices=POLICY_CHOICES, default=["navnet"])
    p.add_argument(
        "--difficulty",
        default="medium",
        choices=WORLD_DIFFICULTIES,
        help="a level (easy, medium, hard) or a mix (novel, dynamic, verge, mixed)",
    )
    p.add_argument("--seeds", default="1000-1009", help="world seeds: 1000-1009 or 1,2,3")
    p.add_argument("--speed", nargs="+", type=float, default=[1.0], help="V_max, m/s")
    p.add_argument("--time-limit", type=float, default=300.0, help="flight time, sim s")
    p.add_argument("--latency-ms", type=float, default=0.0, help="per-decision latency, ms")
    p.add_argument("--vlm", nargs="+", choices=("off", "none", "standin"), default=["off"],
                   help="VLM module: off; none (the ablation: trigger, hover, resume); "
                        "standin (the VLM stand-in, its pilot from --vlm-pilot)")  # fmt: skip
    p.add_argument(
        "--vlm-pilot",
        choices=("perception", "map"),
        default="perception",
        help="the stand-in's pilot: perception (the images and tool results only) or map "
        "(privileged: a pilot with a perfect map, the upper bound)",
    )
    p.add_argument("--vlm-latency", type=float, default=2.5, help="stand-in latency, s/call")
    p.add_argument(
        "--vlm-error-rate",
        type=float,
        default=0.0,
        help="share of stand-in answers replaced by wrong/malformed calls",
    )
    p.add_argument("--vlm-hover", type=float, default=5.0, help="ablation hover time, s")
    p.add_argument(
        "--no-vlm-stall",
        action="store_true",
        help="only the paper's two triggers (no 'stalled' extension)",
    )
    p.add_argument("--scheduler", nargs="+", default=None, choices=SCHEDULER_CHOICES,
                   help="fly scheduled: a2c, adadrone, or a fixed scheduler")  # fmt: skip
    p.add_argument(
        "--trace",
        nargs="+",
        default=["bw1"],
        help="link traces for scheduled flights: bw1..bw4, hsdpa:NAME, FILE, none",
    )
    p.add_argument("--rtt-ms", type=float, default=40.0, help="link round-trip time, ms")
    p.add_argument("--profile", default="jetson-nano", help="drone compute profile: NAME|FILE")
    p.add_argument("--edge-profile", default="gpu-workstation", help="edge compute profile")
    p.add_argument("--deadline-ms", type=float, default=250.0, help="edge safety bound, ms")
    p.add_argument(
        "--timeline",
        default=None,
        help="write every decision of the flights to this JSON-lines file",
    )
    p.add_argument("--nav-runtime", choices=("torch", "onnx"), default="torch",
                   help="what NavNet runs on (onnx: the shipped export, ~4x cheaper)")  # fmt: skip
    p.add_argument("--depth-model", default="standin",
                   help="the depth network of navnet+depth and of scheduled flights' "
                   "depth-assisted decisions: standin (the default weights) or "
                   "standin:FILE (.pt or .onnx)")  # fmt: skip
    p.add_argument("--caa", choices=("paper", "steer"), default="paper",
                   help="CAA: the paper's (slow, stop) or ours (free-gap steering, closing "
                        "rate; docs/caa-steer.md)")  # fmt: skip
    p.add_argument("--workers", type=int, default=2, help="flight processes")
    p.add_argument("--json", default=None, help="write records and aggregates here")
    p.add_argument("--record", default=None, metavar="DIR",
                   help="one Rerun recording (.rrd) per flight in DIR (the viewer extra)")


def _sim_vlm(mode: str, world, seed: int, options: dict[str, Any]):
    """The flight's VLM module through :func:`codrone.sim.vlm.sim_vlm_named` (the one
    ``eval paper`` flies with), with this command's options; None for ``off``."""
    from cloud_tools.session import SessionParams
    from cloud_tools.standin import StandinLatency
    from codrone.sim.vlm import SimVlmParams, sim_vlm_named
    from navcore.invocation import InvocationParams

    params = SimVlmParams(
        invocation=InvocationParams(stalled_enabled=options.get("stall", True)),
        session=SessionParams(fallback_hover_s=options.get("hover_s", 5.0)),
        latency=StandinLatency(options.get("latency_s", 2.5), 0.2 * options.get("latency_s", 2.5)),
        error_rate=options.get("error_rate", 0.0),
        pilot=options.get("pilot", "perception"),
    )
    return sim_vlm_named(mode, world, seed, params)


def _sessions(vlm: Any) -> dict[str, Any]:
    """Each VLM session's calls (proposed, the rejected included) and simulated seconds:
    the distribution behind the aggregate's calls per session."""
    if vlm is None:
        return {}
    reports = vlm.stats.reports
    return {"vlm_session_calls": [r.proposed for r in reports],
            "vlm_session_durations_s": [round(r.duration_s, 2) for r in reports]}  # fmt: skip


def _record_path(job: dict[str, Any]) -> Path:
    """The flight's recording: DIR/<policy or scheduler>[-<trace>]-<vlm>-v<speed>-s<seed>.rrd"""
    from codrone.record.sim import flight_name

    parts = [job.get("scheduler") or job["policy"], job.get("trace", ""), job.get("vlm", "off"),
             f"v{job['speed']:g}", f"s{job['seed']}"]  # fmt: skip
    return Path(job["record"]) / (flight_name("-".join(p for p in parts if p)) + ".rrd")


def _fly_one(job: dict[str, Any]) -> dict[str, Any]:
    from codrone.sim.threads import single_threaded

    single_threaded()  # one flight per core: no thread oversubscription
    from codrone.sim.expert import ExpertPolicy
    from codrone.sim.flight import fly, fly_scheduled
    from codrone.sim.policies import make_sim_policy
    from navcore.caa import ControlParams
    from sitl_bridge.world import generate_world

    world = generate_world(job["seed"], job["difficulty"])
    control = ControlParams(v_max_m_s=job["speed"])
    if job.get("scheduler"):
        from codrone.sim.latency_files import make_latency
        from codrone.sim.pipeline import Pipeline
        from navcore.scheduler import make_scheduler, reads_extended

        scheduler = make_scheduler(job["scheduler"])
        latency = make_latency(job["profile"], job["edge_profile"], job["trace"], job["rtt_ms"])
        pipeline = Pipeline(latency, scheduler.nav_colour, job["deadline_ms"] / 1e3,
                            depth_spec=job.get("depth_model", "standin"),
                            nav_runtime=job["nav_runtime"],
                            novelty=reads_extended(scheduler))  # fmt: skip
        timeline: list | None = [] if job.get("timeline") else None
        vlm = _sim_vlm(job.get("vlm", "off"), world, job["seed"], job["vlm_options"])
        try:
            if job.get("record"):
                from codrone.record.sim import fly_recorded

                record = fly_recorded(_record_path(job), world, scheduler, pipeline, control,
                                      job["time_limit"], seed=job["seed"], trace=job["trace"],
                                      timeline=timeline, vlm=vlm,
                                      caa_mode=job.get("caa", "paper"))  # fmt: skip
            else:
                record = fly_scheduled(world, scheduler, pipeline, control, job["time_limit"],
                                       seed=job["seed"], trace=job["trace"], timeline=timeline,
                                       vlm=vlm, caa_mode=job.get("caa", "paper"))  # fmt: skip
        finally:
            if vlm is not None:
                vlm.close()
        out = {"policy_arg": job["scheduler"], **record.to_dict(), **_sessions(vlm)}
        if timeline is not None:
            out["timeline"] = [asdict(d) for d in timeline]
        return out
    name = job["policy"]
    if name == "expert":
        policy = ExpertPolicy(world, v_max_m_s=job["speed"])
    else:
        policy = make_sim_policy(
            _REGISTRY_NAME[name], job["nav_runtime"], job.get("depth_model", "standin")
        )
    vlm = _sim_vlm(job["vlm"], world, job["seed"], job["vlm_options"])
    timeline: list | None = [] if job.get("timeline") else None
    try:
        if job.get("record"):
            from codrone.record.sim import fly_policy_recorded

            record = fly_policy_recorded(_record_path(job), world, policy, control,
                                         time_limit_s=job["time_limit"],
                                         decision_latency_s=job["latency_ms"] / 1e3, vlm=vlm,
                                         caa_mode=job.get("caa", "paper"))  # fmt: skip
        else:
            record = fly(world, policy, control, time_limit_s=job["time_limit"],
                         decision_latency_s=job["latency_ms"] / 1e3, vlm=vlm,
                         caa_mode=job.get("caa", "paper"), timeline=timeline)  # fmt: skip
    finally:
        if vlm is not None:
            vlm.close()
    out = {"policy_arg": name, **record.to_dict(), **_sessions(vlm)}
    if timeline is not None:
        out["timeline"] = [asdict(d) for d in timeline]
    return out


def run_flights(
    policies: list[str],
    seeds: list[int],
    speeds: list[float],
    difficulty: str = "medium",
    time_limit_s: float = 300.0,
    latency_ms: float = 0.0,
    workers: int = 2,
    progress: bool = True,
    schedulers: list[str] | None = None,
    traces: list[str] | None = None,
    rtt_ms: float = 40.0,
    profile: str = "jetson-nano",
    edge_profile: str = "gpu-workstation",
    deadline_ms: float = 250.0,
    timeline: bool = False,
    vlm_modes: tuple[str, ...] | list[str] = ("off",),
    vlm_options: dict[str, Any] | None = None,
    nav_runtime: str = "torch",
    depth_model: str = "standin",
    caa: str = "paper",
    record_dir: str | None = None,
) -> dict[str, Any]:
    """Fly every (policy, VLM mode, speed, seed) — or, with ``schedulers``, every
    (scheduler, trace, speed, seed); return ``{"config", "runs": [...]}`` where each run has its
    ``records`` (seed order) and ``aggregate``."""
    from codrone.sim.flight import FlightRecord, aggregate

    base = {"difficulty": difficulty, "time_limit": time_limit_s, "latency_ms": latency_ms,
            "rtt_ms": rtt_ms, "profile": profile, "edge_profile": edge_profile,
            "deadline_ms": deadline_ms, "timeline": timeline,
            "vlm_options": dict(vlm_options or {}), "nav_runtime": nav_runtime,
            "depth_model": depth_model, "caa": caa, "record": record_dir}  # fmt: skip
    if record_dir:
        from companion.recording import require_rerun

        require_rerun()  # before any flight: one line naming the extra
    if schedulers:
        groups = [(sch, tr, m) for sch in schedulers for tr in (traces or ["bw1"])
                  for m in vlm_modes]  # fmt: skip
        jobs = [{**base, "scheduler": sch, "trace": tr, "vlm": m, "speed": v, "seed": s}
                for sch, tr, m in groups for v in speeds for s in seeds]  # fmt: skip
    else:
        groups = [(pol, "", m) for pol in policies for m in vlm_modes]
        jobs = [{**base, "policy": pol, "vlm": m, "speed": v, "seed": s}
                for pol, _, m in groups for v in speeds for s in seeds]  # fmt: skip
    results: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc="flights", unit="flight", disable=not progress)
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            for rec in pool.imap_unordered(_fly_one, jobs):
                results.append(rec)
                bar.update()
    else:
        for job in jobs:
            results.append(_fly_one(job))
            bar.update()
    bar.close()
    runs = []
    for name, trace, m in groups:
        for v in speeds:
            recs = sorted((r for r in results if r["policy_arg"] == name and r["vlm"] == m
                           and r["trace"] == trace and r["v_max_m_s"] == v),
                          key=lambda r: r["seed"])  # fmt: skip
            fields = FlightRecord.__dataclass_fields__
            flight_records = [FlightRecord(**{k: r[k] for k in fields}) for r in recs]
            run = {"policy": name, "vlm": m, "speed_m_s": v, "records": recs,
                   "aggregate": aggregate(flight_records)}  # fmt: skip
            if schedulers:
                run.update(scheduler=name, trace=trace)
            runs.append(run)
    config = {"difficulty": difficulty, "seeds": seeds, "time_limit_s": time_limit_s,
              "decision_latency_ms": latency_ms, "decision_hz": 10.0, "nav_runtime": nav_runtime,
              "vlm_options": dict(vlm_options or {}), "depth_model": depth_model,
              "caa": caa}  # fmt: skip
    if schedulers:
        config.update(traces=traces, rtt_ms=rtt_ms, profile=profile, edge_profile=edge_profile,
                      deadline_ms=deadline_ms)  # fmt: skip
    return {"config": config, "runs": runs}


def format_runs(result: dict[str, Any]) -> str:
    """One line per run: distance, QoN, e2e latency (scheduled runs), mean time off the
    road, VLM sessions per km, calls per session, seconds in sessions, rescued stops, end
    reasons, and the obstacle kinds hit and stopped at."""
    lines = [
        f"{'policy':16s} {'vlm':7s} {'trace':6s} {'V m/s':>5s} {'mean m':>7s} {'min m':>7s} "
        f"{'max m':>7s} {'QoN':>5s} {'e2e ms mean/min/max':>20s} {'edge':>5s} {'off s':>6s} "
        f"{'ses/km':>6s} {'calls/s':>7s} {'s in':>6s} {'resc':>4s}  "
        "ends; hit by kind; stopped by kind"
    ]
    for run in result["runs"]:
        agg = run["aggregate"]
        if not agg.get("flights"):
            continue
        d = agg["distance_m"]
        ends = ", ".join(f"{k} {n}" for k, n in agg["end_reasons"].items())
        hits = ", ".join(f"{k} {n}" for k, n in agg.get("collisions_by_kind", {}).items()) or "-"
        stops = ", ".join(f"{k} {n}" for k, n in agg.get("stops_by_kind", {}).items()) or "-"
        qon = agg.get("qon") or {"mean": float("nan")}
        e = agg.get("e2e_ms") or {"mean": 0.0, "min": 0.0, "max": 0.0}
        vlm = agg.get("vlm") or {}
        lines.append(f"{run['policy']:16s} {run.get('vlm', 'off'):7s} {run.get('trace', ''):6s} "
                     f"{run['speed_m_s']:5.1f} "
                     f"{d['mean']:7.1f} {d['min']:7.1f} {d['max']:7.1f} {qon['mean']:5.3f} "
                     f"{e['mean']:6.0f}/{e['min']:5.0f}/{e['max']:6.0f} "
                     f"{agg.get('edge_share', 0.0):5.2f} {agg.get('mean_off_road_s', 0.0):6.1f} "
                     f"{vlm.get('sessions_per_km', 0.0):6.2f} "
                     f"{vlm.get('calls_per_session', 0.0):7.1f} {vlm.get('session_s', 0.0):6.1f} "
                     f"{vlm.get('rescued', 0):4d}  {ends}; {hits}; {stops}")  # fmt: skip
    return "\n".join(lines)


def run_eval_cli(args: argparse.Namespace) -> int:
    from codrone.seeds import parse_seeds

    timeline_path = getattr(args, "timeline", None)
    options = {"latency_s": args.vlm_latency, "error_rate": args.vlm_error_rate,
               "hover_s": args.vlm_hover, "stall": not args.no_vlm_stall,
               "pilot": args.vlm_pilot}  # fmt: skip
    if "standin" in args.vlm:
        print(f"VLM stand-in pilot: {args.vlm_pilot}"
              + (" (privileged: a pilot with a perfect map)" if args.vlm_pilot == "map" else
                 " (the images and tool results only)"))  # fmt: skip
    result = run_flights(
        args.policy, parse_seeds(args.seeds), args.speed, args.difficulty, args.time_limit,
        args.latency_ms, args.workers, schedulers=args.scheduler, traces=args.trace,
        rtt_ms=args.rtt_ms, profile=args.profile, edge_profile=args.edge_profile,
        deadline_ms=args.deadline_ms, timeline=bool(timeline_path), vlm_modes=args.vlm,
        vlm_options=options, nav_runtime=args.nav_runtime, depth_model=args.depth_model,
        caa=args.caa, record_dir=args.record,
    )  # fmt: skip
    print(format_runs(result))
    if args.record:
        print(f"recordings written to {args.record}/ (open one: codrone view FILE.rrd)")
    if timeline_path:
        Path(timeline_path).parent.mkdir(parents=True, exist_ok=True)
        with open(timeline_path, "w") as fh:
            for run in result["runs"]:
                for rec in run["records"]:
                    for d in rec.pop("timeline", []):
                        fh.write(json.dumps({"policy": rec["policy"], "scheduler": rec["scheduler"],
                                             "trace": rec["trace"], "seed": rec["seed"], **d})
                                 + "\n")  # fmt: skip
        print(f"timeline written to {timeline_path}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"flights written to {args.json}")
    return 0

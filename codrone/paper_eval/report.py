"""``report.md`` + PNGs + CSVs from the result store: the paper's figures and the claims.

Only flights of the current code version are read (older ones are counted, not mixed in).
A figure whose methods have no flights is not drawn; the report says why instead.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from codrone.paper_eval import plots
from codrone.paper_eval.claims import evaluate_claims, load_claims, with_roles
from codrone.paper_eval.config import GridConfig, PaperConfig
from codrone.paper_eval.grid import Skipped
from codrone.paper_eval.metrics import aggregate, by_trace, flights_frame
from codrone.paper_eval.store import ResultStore, code_version, git_describe


@dataclass
class ReportInputs:
    cfg: PaperConfig
    grid: GridConfig
    quick: bool
    skipped: list[Skipped]
    case_note: str
    command: str
    run: dict[str, Any] = field(default_factory=dict)
    nav_runs: int = 50
    before: str | None = None  # an earlier grid's folder, for the before / after section


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:,.3g}" if abs(v) < 10 else f"{v:,.1f}"
    return str(v)


def md_table(df: pd.DataFrame) -> str:
    if df.empty:
        return "(no rows)\n"
    head = "| " + " | ".join(map(str, df.columns)) + " |"
    rule = "| " + " | ".join("---" for _ in df.columns) + " |"
    rows = ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, rule, *rows]) + "\n"


def nav_models(runs: int) -> dict[str, dict[str, float]]:
    """Parameters, MACs and batch-1 median latency (1 torch thread) of gray vs RGB NavNet,
    measured now by :func:`codrone.bench.nav.bench_nav`."""
    from codrone.bench.nav import bench_nav

    r = bench_nav(runs=runs, warmup=5, threads=(1,), onnx=False)
    return {c: {"parameters": m["parameters"], "macs": m["macs"],
                "latency_ms": m["torch_1t"]["median_ms"]}
            for c, m in r["models"].items()}  # fmt: skip


class _Writer:
    def __init__(self, out: Path) -> None:
        self.out = out
        self.lines: list[str] = []

    def h(self, text: str) -> None:
        self.lines += ["", text, ""]

    def p(self, text: str) -> None:
        self.lines.append(text)

    def fig(self, name: str, drawn: bool, why_not: str) -> None:
        self.lines.append(f"![{name}]({name})" if drawn else f"*Not drawn: {why_not}.*")
        self.lines.append("")


def _grid_flights(cfg: PaperConfig, grid: GridConfig) -> int:
    """How many flights ``grid`` is (the case study not counted)."""
    from codrone.paper_eval import capabilities
    from codrone.paper_eval.grid import expand

    return len(expand(cfg, grid, capabilities.detect())[0])


def _full_grid_flights() -> int | None:
    from codrone.paper_eval.config import ConfigError, load_config

    try:
        full = load_config()
    except ConfigError:
        return None
    return _grid_flights(full, full.grid)


def in_grid(df: pd.DataFrame, grid: GridConfig) -> pd.DataFrame:
    """The stored flights that belong to ``grid`` (a store may hold others: a sample, an
    earlier run with other overrides)."""
    if df.empty:
        return df
    keep = (df["world"].isin(grid.worlds) & df["method"].isin(grid.methods)
            & df["seed"].isin(grid.seeds)
            & df["speed_m_s"].apply(lambda v: any(abs(v - s) < 1e-9 for s in grid.speeds_m_s))
            & ((df["time_limit_s"] - grid.time_limit_s).abs() < 1e-9)
            & df["trace"].isin([*grid.traces, "none"]))  # fmt: skip
    return df[keep].reset_index(drop=True)


def _action_mix(g: pd.DataFrame, top: int = 3) -> str:
    """The mean share of decisions per action over ``g``'s flights, the largest first."""
    if "action_mix" not in g.columns:
        return "–"
    total: dict[str, float] = {}
    mixes = [json.loads(m) for m in g["action_mix"].dropna()]
    for mix in mixes:
        for k, v in mix.items():
            total[k] = total.get(k, 0.0) + v / len(mixes)
    best = sorted(total.items(), key=lambda kv: -kv[1])[:top]
    return ", ".join(f"{k} {v:.2f}" for k, v in best) or "–"


def _method_order(cfg: PaperConfig, grid: GridConfig) -> list[str]:
    return list(grid.methods)


def _case_recording(out: Path, rec: dict[str, Any]) -> str:
    """The report's line on the case study's Rerun recording (codrone.paper_eval.recording)."""
    from codrone.paper_eval.recording import recording_path

    path = recording_path(out, rec)
    if path.exists():
        return (f"Recording of this flight (camera, depth, occupancy, decisions): `{path.name}`; "
                f"open it with `codrone view {path}`.")  # fmt: skip
    return (f"Not recorded yet: `codrone eval paper --out {out} --record-flight {rec['key']}` "
            "flies it again with a recording (the viewer extra).")  # fmt: skip


def _claims_table(claims: list[Any]) -> pd.DataFrame:
    return pd.DataFrame([{"claim": c.text, "figure": c.figure, "paper": f"{c.paper:g} {c.unit}",
                          "ours": "–" if c.ours is None else f"{c.ours:.3g}",
                          "verdict": f"**{c.verdict}**", "detail": c.detail}
                         for c in claims])  # fmt: skip


def _tally(verdicts: list[str]) -> str:
    """``holds 7, fails 5, …``: each verdict with its count, the commonest first."""
    return ", ".join(f"{k} {v}" for k, v in pd.Series(verdicts).value_counts().items())


def _before_after(w: _Writer, folder: str, df: pd.DataFrame, claims: list[Any]) -> None:
    from codrone.paper_eval.before_after import (
        BeforeError,
        claims_side_by_side,
        load_before,
        side_by_side,
    )

    w.h(f"## Before / after: against the grid in `{folder}`")
    try:
        before_df, before_claims, version = load_before(folder)
    except BeforeError as exc:
        w.p(f"*Not drawn: {exc}.*")
        return
    w.p(f"The earlier grid's flights of its code version `{version}` ({len(before_df)} "
        "flights), its claims judged again by today's rule; methods are matched by name, "
        "and a name may have meant another method then (its `paper-eval.toml` says). The "
        "two grids may fly other seeds: other worlds of the same kinds.")  # fmt: skip
    w.p("")
    w.p(f"Claims before: {_tally([c['verdict_now'] for c in before_claims])}. "
        f"Now: {_tally([c.verdict for c in claims])}.")  # fmt: skip
    w.p("")
    w.p(md_table(claims_side_by_side(before_claims, claims)))
    w.p("Per world and method: flights, mean distance (m), the share of flights that ended "
        "in a collision, and the mean of the flights' mean e2e latency (ms; scheduled "
        "methods).")  # fmt: skip
    w.p("")
    w.p(md_table(side_by_side(before_df, df)))


def write_report(inputs: ReportInputs, store: ResultStore, out: Path) -> Path:
    """Write ``report.md`` and its figures into ``out``; return the report's path."""
    cfg, grid = inputs.cfg, inputs.grid
    out.mkdir(parents=True, exist_ok=True)
    version = code_version()
    records = store.records()
    current = [r for r in records if r.get("code_version") == version]
    stale = len(records) - len(current)
    df = in_grid(flights_frame(current), grid)
    elsewhere = len(flights_frame(current)) - len(df)
    case_df_records = [r for r in current if r["spec"].get("timeline")]
    labels = {n: m.label for n, m in cfg.methods.items()}
    unavailable = {s.what: s.reason for s in inputs.skipped if not s.what.startswith("world ")}
    methods = [m for m in _method_order(cfg, grid) if m not in unavailable]
    worlds = sorted(df["world"].unique()) if not df.empty else []
    worlds = [w for w in grid.worlds if w in worlds]
    speeds = list(grid.speeds_m_s)
    traces = tuple(grid.traces)
    if not df.empty:
        df.to_csv(out / "flights.csv", index=False)

    w = _Writer(out)
    w.p("# CoDrone: the paper's evaluation (Section VI), reproduced")
    w.p("")
    w.p(f"Command: `{inputs.command}`  ")
    w.p(f"Config: `{Path(cfg.path).name}` ({'[quick] grid' if inputs.quick else '[grid]'}); "
        f"code version `{version}` (git `{git_describe()}`); written "
        f"{time.strftime('%Y-%m-%d %H:%M')}.  ")  # fmt: skip
    w.p(
        f"Grid: worlds {', '.join(grid.worlds)}; traces {', '.join(grid.traces)}; speeds "
        f"{', '.join(f'{v:g}' for v in speeds)} m/s; seeds {grid.seeds[0]}–{grid.seeds[-1]} "
        f"({len(grid.seeds)} repeat(s)); {grid.time_limit_s:g} s flights (simulated time).  "
    )
    full = _full_grid_flights()
    size = _grid_flights(cfg, grid)
    if not inputs.quick and full is not None and size < full:
        w.p(f"**A reduced grid**: {size} flights of the full grid's {full} "
            "(`config/paper-eval.toml`); its verdicts are this sample's.  ")  # fmt: skip
    if (out / "RUN.md").exists():
        w.p("How this report's flights were run (commands, wall time): [RUN.md](RUN.md).  ")
    w.p(f"Flights in the store for this code version: {len(df)} (+ {len(case_df_records)} "
        f"case study); of other grids (not reported): {elsewhere}; older code versions "
        f"ignored: {stale}; unreadable lines: {store.bad_lines}.")  # fmt: skip
    if inputs.run:
        r = inputs.run
        per = (f", {r['flight_wall_mean_s']:.1f} s of wall time per flight on average"
               if r.get("flight_wall_mean_s") else "")  # fmt: skip
        w.p(
            f"This run: {r['flown']} flown, {r['already_stored']} already stored, "
            f"{r['failed']} failed, {r['wall_s']:.0f} s wall{per} ({r['where']})."
        )
    w.p("")
    w.p(
        "Aggregates are the paper's: max / mean / min over the repeats (seeds) — and, in the "
        "by-speed figures, over the four traces too. A method that does not use the link "
        "(no trace) is flown once per (world, speed, seed) and drawn on every trace as a "
        "flat reference."
    )

    w.h("## Methods")
    rows = []
    for name in grid.methods:
        m = cfg.methods[name]
        mapping = ", ".join([f"policy={m.policy}", *(f"{k}={v}" for k, v in m.options),
                             *(["trace per flight"] if m.network else [])])  # fmt: skip
        n = int((df["method"] == name).sum()) if not df.empty else 0
        status = (
            f"not available yet: {unavailable[name]}" if name in unavailable else (f"{n} flights")
        )
        rows.append({"method": name, "as the paper names it": m.label, "mapping": mapping,
                     "status": status})  # fmt: skip
    w.p(md_table(pd.DataFrame(rows)))
    for s in inputs.skipped:
        if s.what.startswith("world "):
            w.p(f"- {s.what}: not available yet — {s.reason}.")

    w.h("## Navigation models (paper: fig:res:nav_compare)")
    nav = nav_models(inputs.nav_runs)
    (out / "nav_models.json").write_text(json.dumps(nav, indent=2) + "\n")
    nav_df = pd.DataFrame([{"model": f"NavNet {c}", **v} for c, v in nav.items()])
    w.p(md_table(nav_df))
    w.p(
        f"Latency: median of {inputs.nav_runs} batch-1 torch runs on one thread of this "
        "machine's CPU (not a Jetson), measured while writing this report."
    )
    w.p("")
    plots.plot_nav_models(nav, out / "nav_models.png")
    w.fig("nav_models.png", True, "")

    def speed_fig(metric: str, ylabel: str, title: str, name: str, ms: list[str]) -> None:
        agg = aggregate(df, metric, ("world", "method", "speed_m_s"))
        agg = agg[agg["method"].isin(ms)] if not agg.empty else agg
        drawn = plots.plot_grid([(agg, ylabel)], "speed_m_s", speeds, "V_max, m/s", worlds, ms,
                                labels, title, out / name)  # fmt: skip
        w.fig(name, drawn, "no flights of these methods")
        if not agg.empty:
            w.p("<details><summary>table</summary>\n")
            w.p(md_table(agg.round(3)))
            w.p("</details>")
            agg.to_csv(out / name.replace(".png", ".csv"), index=False)

    def trace_fig(aggs: list[tuple[str, str]], title: str, name: str, ms: list[str]) -> None:
        at = df[(df["speed_m_s"] - cfg.bandwidth_speed_m_s).abs() < 1e-9] if not df.empty else df
        tables = [(by_trace(at, metric, traces) if not at.empty else pd.DataFrame(), ylabel)
                  for metric, ylabel in aggs]  # fmt: skip
        tables = [(t[t["method"].isin(ms)] if not t.empty else t, y) for t, y in tables]
        if not any(not t.empty for t, _ in tables):
            why = (f"no flights at {cfg.bandwidth_speed_m_s:g} m/s carry "
                   f"{' or '.join(m for m, _ in aggs)}")  # fmt: skip
            w.fig(name, False, why)
            return
        tables = [(t if not t.empty else pd.DataFrame(columns=["world", "method", "trace"]), y)
                  for t, y in tables]  # fmt: skip
        drawn = plots.plot_grid(tables, "trace", list(traces), "bandwidth trace", worlds, ms,
                                labels, title, out / name)  # fmt: skip
        w.fig(name, drawn, "no flights of these methods")

    def latency_fig(ms: list[str]) -> None:
        """Mean of the flights' mean latency; the bar from the least minimum to the
        greatest maximum of any flight (the paper's max / mean / min of latency)."""
        name = "latency_by_bandwidth.png"
        at = df[(df["speed_m_s"] - cfg.bandwidth_speed_m_s).abs() < 1e-9] if not df.empty else df
        cols = {s: f"e2e_latency_ms_{s}" for s in ("mean", "min", "max")}
        if at.empty or not all(c in at.columns for c in cols.values()):
            w.fig(name, False, f"no flights at {cfg.bandwidth_speed_m_s:g} m/s carry "
                  "e2e_latency_ms")  # fmt: skip
            return
        keys = ["world", "method", "trace"]
        parts = {s: by_trace(at, c, traces).set_index(keys)[s] for s, c in cols.items()}
        agg = pd.DataFrame(parts).reset_index()
        agg = agg[agg["method"].isin(ms)].dropna()
        drawn = plots.plot_grid([(agg, "e2e latency, ms")], "trace", list(traces),
                                "bandwidth trace", worlds, ms, labels,
                                "End-to-end latency by bandwidth trace", out / name)  # fmt: skip
        w.fig(name, drawn, "no flights of these methods")
        if drawn:
            w.p("<details><summary>table</summary>\n")
            w.p(md_table(agg.round(1)))
            w.p("</details>")

    w.h("## Flight distance by speed (paper: fig:res:distance)")
    speed_fig(
        "distance_m", "distance, m", "Flight distance by speed", "distance_by_speed.png", methods
    )
    w.h("## QoN by speed (paper: fig:res:qon_distance)")
    speed_fig("qon", "QoN", "Quality of navigation by speed", "qon_by_speed.png", methods)
    w.h(f"## QoN by bandwidth, at {cfg.bandwidth_speed_m_s:g} m/s (paper: fig:res:qon_bandwidth)")
    trace_fig([("qon", "QoN")], "QoN by bandwidth trace", "qon_by_bandwidth.png", methods)
    w.h("## End-to-end latency by bandwidth (paper: fig:res:latency)")
    w.p("From the flight records' `e2e_latency_ms` (mean / min / max per flight): the marker "
        "is the mean of the flights' means, the bar runs from the least minimum to the "
        "greatest maximum.")  # fmt: skip
    w.p("")
    latency_fig(methods)
    vlm_pair = [m for m in (cfg.vlm_method, cfg.vlm_ablation) if m in methods]
    w.h(
        f"## CoDrone vs CoDrone w/o VLM by bandwidth, at {cfg.bandwidth_speed_m_s:g} m/s "
        "(paper: fig:res:llm-bandwidth)"
    )
    if len(vlm_pair) < 2:
        w.fig("vlm_by_bandwidth.png", False, "the VLM method or its ablation is not available")
    else:
        trace_fig([("distance_m", "distance, m"), ("qon", "QoN")], "VLM vs ablation by trace",
                  "vlm_by_bandwidth.png", vlm_pair)  # fmt: skip
    w.h("## CoDrone vs CoDrone w/o VLM by speed (paper: fig:res:llm-speed)")
    if len(vlm_pair) < 2:
        w.fig("vlm_by_speed.png", False, "the VLM method or its ablation is not available")
    else:
        aggs = [(aggregate(df, m, ("world", "method", "speed_m_s")), y)
                for m, y in (("distance_m", "distance, m"), ("qon", "QoN"))]  # fmt: skip
        drawn = plots.plot_grid(aggs, "speed_m_s", speeds, "V_max, m/s", worlds, vlm_pair, labels,
                                "VLM vs ablation by speed", out / "vlm_by_speed.png")  # fmt: skip
        w.fig("vlm_by_speed.png", drawn, "no flights of these methods")

    w.h("## Case study: one flight's decisions over time (paper: fig:res:case_study)")
    w.p(f"{inputs.case_note}.")
    w.p("")
    if case_df_records:
        rec = case_df_records[-1]
        spec, res = rec["spec"], rec["result"]
        title = (f"{labels.get(spec['method'], spec['method'])}: {spec['world']} seed "
                 f"{spec['seed']}, {spec['speed_m_s']:g} m/s, trace {spec['trace'] or 'none'}; "
                 f"{res['end_reason']} after {res['distance_m']:.0f} m")  # fmt: skip
        fields = plots.plot_case_study(res.get("timeline") or [], title, out / "case_study.png")
        w.fig("case_study.png", bool(fields), "the flight record carries no timeline")
        absent = [k for k, _ in plots.TIMELINE_PANELS if k not in fields]
        if fields and absent:
            w.p(f"Panels the record does not carry (so not drawn): {', '.join(absent)}.")
        w.p(_case_recording(out, rec))
    else:
        w.fig("case_study.png", False, "no case-study flight is stored")

    w.h("## Per method: end reasons, actions, VLM sessions, policy compute")
    if not df.empty:
        rows = []
        for (world, method), g in df.groupby(["world", "method"]):
            ends = g["end_reason"].value_counts()
            row = {"world": world, "method": method, "flights": len(g),
                   "end reasons": ", ".join(f"{k} {v}" for k, v in ends.items())}  # fmt: skip
            row["action mix (share of decisions)"] = _action_mix(g)
            for col, name in (("e2e_latency_ms_mean", "e2e ms (mean)"),
                              ("edge_share", "edge share"), ("fallbacks", "fallbacks / flight"),
                              ("vlm_sessions", "VLM sessions / flight"),
                              ("vlm_rescued", "rescued / flight"),
                              ("policy_compute_ms_mean", "compute ms (mean)"),
                              ("wall_s", "wall s / flight")):  # fmt: skip
                row[name] = g[col].mean() if col in g.columns else math.nan
            rows.append(row)
        w.p(md_table(pd.DataFrame(rows)))
        w.p(
            "The action mix is the mean share of decisions per action as run (`>fallback`: "
            "the edge's reply missed the safety bound, onboard NavNet was flown); e2e is "
            "capture to command in simulated time from the latency model (the references "
            "fly a plain policy with no latency model, so they have none). Compute is the "
            "wall time of each decision's policy or pipeline on this shared 2-core machine "
            "(several flights in parallel): its cost here, not an end-to-end latency. "
            "`rescued`: VLM sessions after which the drone gained ≥ 5 m of road in 20 s."
        )

    w.h("## The paper's claims, measured here")
    roles = cfg.claim_roles()
    claims = evaluate_claims(with_roles(load_claims(), roles), df, traces,
                             cfg.bandwidth_speed_m_s, nav, unavailable)  # fmt: skip
    (out / "claims.json").write_text(json.dumps([asdict(c) for c in claims], indent=2) + "\n")
    w.p(f"Judged on `{roles['codrone']}` (CoDrone) and `{roles['codrone-novlm']}` (CoDrone "
        "w/o VLM).")
    w.p(md_table(_claims_table(claims)))
    w.p(
        "Tally: " + _tally([c.verdict for c in claims]) + ". A share of 1.0 means "
        "the comparison went the paper's way in every (world, speed or trace, statistic) cell; "
        "a gain claim holds when ours reaches at least half the paper's magnitude, and is "
        "\"weaker than the paper\" when it is positive but smaller (the ratio is in its "
        "detail) — our worlds are not the paper's AirSim coastline. The tests are in "
        "`config/paper-claims.toml`. The by-trace claims are measured at "
        f"{cfg.bandwidth_speed_m_s:g} m/s (`[report].bandwidth_speed_m_s`; the paper's text "
        "says 1.5 m/s)."
    )

    if cfg.ours_method is not None:
        ours_roles = cfg.claim_roles(ours=True)
        w.h("## Where our CoDrone stands against each claim")
        ours = evaluate_claims(with_roles(load_claims(), ours_roles), df, traces,
                               cfg.bandwidth_speed_m_s, nav, unavailable)  # fmt: skip
        (out / "claims_ours.json").write_text(json.dumps([asdict(c) for c in ours], indent=2)
                                              + "\n")  # fmt: skip
        w.p(f"The same claims and tests, with `{ours_roles['codrone']}` in CoDrone's place and "
            f"`{ours_roles['codrone-novlm']}` in its ablation's: not the paper's design, so "
            "not a verdict on the paper.")
        w.p(md_table(_claims_table(ours)))
        w.p("Tally: " + _tally([c.verdict for c in ours]) + ".")

    if inputs.before:
        _before_after(w, inputs.before, df, claims)

    spot = out / "spot_check.json"
    w.h("## Real-time spot check")
    if spot.exists():
        s = json.loads(spot.read_text())
        w.p(s["note"])
        w.p("")
        w.p(md_table(pd.DataFrame(s["rows"])))
        w.p(
            f"Tolerance: |real-time − simulated-time distance| ≤ max({s['tolerance_m']:g} m, "
            f"{100 * s['tolerance_share']:g} %) and the same end reason, judged on the "
            "twin started at the real-time flight's world time (`aligned sim`: the world's "
            "moving obstacles then stand where the real-time drone met them) where the "
            f"bridge reports it. Agreed: {s['agreed']} of {len(s['rows'])}."
        )
    else:
        w.p("Not run for this report (`codrone eval paper --spot-check`).")
    path = out / "report.md"
    path.write_text("\n".join(w.lines).rstrip() + "\n")
    return path

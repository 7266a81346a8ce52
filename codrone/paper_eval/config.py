"""The evaluation's config file (``config/paper-eval.toml``), read and checked.

Every key is validated here, so a typo is a clear :class:`ConfigError` naming the key, not
a grid that silently lacks a method.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from codrone.seeds import parse_seeds

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "paper-eval.toml"
# Keys of a method table that describe it; every other key is a keyword for fly().
METHOD_META_KEYS = ("label", "policy", "network", "reference")


class ConfigError(ValueError):
    """The config file is missing, not TOML, or has a bad or unknown key."""


@dataclass(frozen=True)
class MethodConfig:
    name: str
    label: str
    policy: str
    network: bool
    reference: bool
    options: tuple[tuple[str, Any], ...]  # keyword arguments for fly(), sorted by name


@dataclass(frozen=True)
class GridConfig:
    worlds: tuple[str, ...]
    traces: tuple[str, ...]
    speeds_m_s: tuple[float, ...]
    seeds: tuple[int, ...]
    methods: tuple[str, ...]
    time_limit_s: float


@dataclass(frozen=True)
class CaseStudyConfig:
    methods: tuple[str, ...]
    world: str
    trace: str
    seed: int
    speed_m_s: float
    time_limit_s: float
    quick_time_limit_s: float


@dataclass(frozen=True)
class SpotCheckConfig:
    methods: tuple[str, ...]
    worlds: tuple[str, ...]
    speed_m_s: float
    seeds: tuple[int, ...]
    time_limit_s: float
    distance_tolerance_m: float
    distance_tolerance_share: float
    trace: str = "bw2"  # the link's trace, for the methods that use it


@dataclass(frozen=True)
class PaperConfig:
    path: str
    decision_hz: float
    network_options: tuple[tuple[str, Any], ...]
    grid: GridConfig
    quick: GridConfig
    case_study: CaseStudyConfig
    spot_check: SpotCheckConfig
    methods: dict[str, MethodConfig] = field(default_factory=dict)
    latency_options: tuple[tuple[str, Any], ...] = ()
    nav_runtime: str = "torch"  # codrone.sim.navnet_runtime: torch or onnx
    bandwidth_speed_m_s: float = 1.5
    vlm_method: str = "codrone"
    vlm_ablation: str = "codrone-novlm"
    # Which methods the claims' roles ("codrone", "codrone-novlm" in paper-claims.toml)
    # are judged on, and, when set, a second table for another pair (ours beside the
    # paper-faithful one).
    claims_method: str = "codrone"
    claims_ablation: str = "codrone-novlm"
    ours_method: str | None = None
    ours_ablation: str | None = None

    def claim_roles(self, ours: bool = False) -> dict[str, str]:
        """The claims' method roles -> the methods they are judged on."""
        if ours:
            assert self.ours_method is not None and self.ours_ablation is not None
            return {"codrone": self.ours_method, "codrone-novlm": self.ours_ablation}
        return {"codrone": self.claims_method, "codrone-novlm": self.claims_ablation}


def _table(d: dict, key: str, where: str) -> dict:
    value = d.get(key)
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: missing table [{key}]")
    return value


def _pos(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ConfigError(f"{where} must be a number > 0, not {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{where} must be finite")
    return float(value)


def _strs(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{where} must be a non-empty list of strings")
    return tuple(value)


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    try:
        return tuple(parse_seeds(str(value)))
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _known(d: dict, keys: tuple[str, ...], where: str) -> None:
    unknown = sorted(set(d) - set(keys))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}")


def _grid(d: dict, where: str, default_time_s: float, methods: dict) -> GridConfig:
    _known(d, ("worlds", "traces", "speeds_m_s", "seeds", "methods", "time_limit_s"), where)
    speeds = d.get("speeds_m_s")
    if not isinstance(speeds, list) or not speeds:
        raise ConfigError(f"{where}.speeds_m_s must be a non-empty list")
    names = _strs(d.get("methods"), f"{where}.methods")
    for name in names:
        if name not in methods:
            raise ConfigError(f"{where}.methods: {name!r} has no [methods.{name}] table")
    return GridConfig(
        worlds=_strs(d.get("worlds"), f"{where}.worlds"),
        traces=_strs(d.get("traces"), f"{where}.traces"),
        speeds_m_s=tuple(_pos(v, f"{where}.speeds_m_s") for v in speeds),
        seeds=_seeds(d.get("seeds"), f"{where}.seeds"),
        methods=names,
        time_limit_s=_pos(d.get("time_limit_s", default_time_s), f"{where}.time_limit_s"),
    )


def _method(name: str, d: Any) -> MethodConfig:
    where = f"[methods.{name}]"
    if not isinstance(d, dict):
        raise ConfigError(f"{where} must be a table")
    for key in ("label", "policy"):
        if not isinstance(d.get(key), str) or not d[key]:
            raise ConfigError(f"{where}.{key} must be a non-empty string")
    for key in ("network", "reference"):
        if not isinstance(d.get(key, False), bool):
            raise ConfigError(f"{where}.{key} must be true or false")
    options = tuple(sorted((k, v) for k, v in d.items() if k not in METHOD_META_KEYS))
    for k, v in options:
        if not isinstance(v, str | int | float | bool):
            raise ConfigError(f"{where}.{k} must be a string, number or boolean")
    return MethodConfig(name, d["label"], d["policy"], bool(d.get("network", False)),
                        bool(d.get("reference", False)), options)  # fmt: skip


def _options(raw: dict, key: str, types: dict[str, type], where: str) -> dict[str, Any]:
    """A table of flight keywords (``[network]``, ``[latency]``): known keys, right types."""
    table = raw.get(key, {})
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: [{key}] must be a table")
    _known(table, tuple(types), f"{where} [{key}]")
    out: dict[str, Any] = {}
    for k, v in table.items():
        if types[k] is float:
            out[k] = _pos(v, f"[{key}].{k}")
        elif not isinstance(v, str) or not v:
            raise ConfigError(f"[{key}].{k} must be a non-empty string")
        else:
            out[k] = v
    return out


def _spot_check(sc: dict, methods: dict) -> SpotCheckConfig:
    """``[spot_check]``: ``methods`` and ``worlds`` (lists), or the older single ``method``
    and ``world`` (the committed results' configs)."""
    _known(sc, ("methods", "method", "worlds", "world", "trace", "speed_m_s", "seeds",
                "time_limit_s", "distance_tolerance_m", "distance_tolerance_share"),
           "[spot_check]")  # fmt: skip
    lists = {}
    for key in ("methods", "worlds"):
        one = key[:-1]
        if key in sc and one in sc:
            raise ConfigError(f"[spot_check]: give {key} or {one}, not both")
        lists[key] = (_strs(sc[key], f"[spot_check].{key}") if key in sc
                      else _strs([sc.get(one, "medium" if one == "world" else None)],
                                 f"[spot_check].{one}"))  # fmt: skip
    for name in lists["methods"]:
        if name not in methods:
            raise ConfigError(f"[spot_check].methods: {name!r} has no [methods.{name}] table")
    trace = sc.get("trace", "bw2")
    if not isinstance(trace, str) or not trace:
        raise ConfigError("[spot_check].trace must be a non-empty string")
    return SpotCheckConfig(
        methods=lists["methods"],
        worlds=lists["worlds"],
        trace=trace,
        speed_m_s=_pos(sc.get("speed_m_s", 2.0), "[spot_check].speed_m_s"),
        seeds=_seeds(sc.get("seeds", "4000"), "[spot_check].seeds"),
        time_limit_s=_pos(sc.get("time_limit_s", 60.0), "[spot_check].time_limit_s"),
        distance_tolerance_m=_pos(
            sc.get("distance_tolerance_m", 10.0), "[spot_check].distance_tolerance_m"
        ),  # fmt: skip
        distance_tolerance_share=_pos(
            sc.get("distance_tolerance_share", 0.2), "[spot_check].distance_tolerance_share"
        ),  # fmt: skip
    )


def parse_config(raw: dict, path: str = "<config>") -> PaperConfig:
    """A :class:`PaperConfig` from the TOML's dict; raises :class:`ConfigError`."""
    where = Path(path).name
    flight = _table(raw, "flight", where)
    _known(flight, ("time_limit_s", "decision_hz", "nav_runtime"), f"{where} [flight]")
    nav_runtime = flight.get("nav_runtime", "torch")
    if nav_runtime not in ("torch", "onnx"):
        raise ConfigError(f"{where} [flight].nav_runtime must be \"torch\" or \"onnx\", "
                          f"got {nav_runtime!r}")  # fmt: skip
    time_limit = _pos(flight.get("time_limit_s", 300.0), "[flight].time_limit_s")
    methods_raw = _table(raw, "methods", where)
    methods = {name: _method(name, d) for name, d in methods_raw.items()}
    network = _options(raw, "network", {"rtt_ms": float}, where)
    latency_keys = {"profile": str, "edge_profile": str, "deadline_ms": float}
    latency = _options(raw, "latency", latency_keys, where)
    cs = _table(raw, "case_study", where)
    _known(cs, ("methods", "world", "trace", "seed", "speed_m_s", "time_limit_s",
                "quick_time_limit_s"), "[case_study]")  # fmt: skip
    case_methods = _strs(cs.get("methods"), "[case_study].methods")
    for name in case_methods:
        if name not in methods:
            raise ConfigError(f"[case_study].methods: {name!r} has no [methods.{name}] table")
    if not isinstance(cs.get("seed"), int):
        raise ConfigError("[case_study].seed must be an integer")
    spot_check = _spot_check(_table(raw, "spot_check", where), methods)
    report = raw.get("report", {})
    _known(report, ("bandwidth_speed_m_s", "vlm_method", "vlm_ablation", "claims_method",
                    "claims_ablation", "ours_method", "ours_ablation"), "[report]")  # fmt: skip
    vlm_defaults = {"vlm_method": "codrone", "vlm_ablation": "codrone-novlm",
                    "claims_method": "codrone", "claims_ablation": "codrone-novlm"}  # fmt: skip
    for key, default in vlm_defaults.items():
        if report.get(key, default) not in methods:
            raise ConfigError(f"[report].{key} names no method")
    ours = [report.get(k) for k in ("ours_method", "ours_ablation")]
    if any(v is not None for v in ours) and not all(v in methods for v in ours):
        raise ConfigError("[report].ours_method and ours_ablation come together, each "
                          "naming a method")  # fmt: skip
    unknown = sorted(set(raw) - {"flight", "network", "latency", "grid", "quick", "case_study",
                                 "spot_check", "report", "methods"})  # fmt: skip
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {', '.join(unknown)}")
    return PaperConfig(
        path=str(path),
        decision_hz=_pos(flight.get("decision_hz", 10.0), "[flight].decision_hz"),
        nav_runtime=nav_runtime,
        network_options=tuple(sorted(network.items())),
        grid=_grid(_table(raw, "grid", where), "[grid]", time_limit, methods),
        quick=_grid(_table(raw, "quick", where), "[quick]", time_limit, methods),
        case_study=CaseStudyConfig(
            methods=case_methods,
            world=str(cs.get("world", "medium")),
            trace=str(cs.get("trace", "bw4")),
            seed=int(cs["seed"]),
            speed_m_s=_pos(cs.get("speed_m_s", 1.5), "[case_study].speed_m_s"),
            time_limit_s=_pos(cs.get("time_limit_s", 300.0), "[case_study].time_limit_s"),
            quick_time_limit_s=_pos(
                cs.get("quick_time_limit_s", 20.0), "[case_study].quick_time_limit_s"
            ),  # fmt: skip
        ),
        spot_check=spot_check,
        methods=methods,
        latency_options=tuple(sorted(latency.items())),
        bandwidth_speed_m_s=_pos(
            report.get("bandwidth_speed_m_s", 1.5), "[report].bandwidth_speed_m_s"
        ),  # fmt: skip
        vlm_method=report.get("vlm_method", "codrone"),
        vlm_ablation=report.get("vlm_ablation", "codrone-novlm"),
        claims_method=report.get("claims_method", "codrone"),
        claims_ablation=report.get("claims_ablation", "codrone-novlm"),
        ours_method=ours[0],
        ours_ablation=ours[1],
    )


def load_config(path: str | Path | None = None) -> PaperConfig:
    """Read and check the config file (the checked-in one by default)."""
    p = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        raw = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read {p}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    return parse_config(raw, str(p))

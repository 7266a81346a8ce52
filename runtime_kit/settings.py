"""Layered settings for any long-running process, like mavlink-router's configuration.

Layers, later ones win: built-in defaults → a TOML file → ``<file>.d/*.toml`` in name order
→ ``<PREFIX><NAME>`` environment variables → command-line options. Unknown keys and values
of the wrong type are errors that name the key and the layer they came from: a typo in a
config file must not fly silently.

One rule for every number: each int or float field declares its range with
:func:`setting` (``x_s: float = setting(2.0, gt=0.0, le=60.0)``), and :func:`check_numbers`
— called by every settings class's ``__post_init__`` and again by :func:`load_layered` on
what it builds — refuses NaN, ±inf and anything out of range. A numeric field that
declares no range is itself an error, so a new setting cannot forget its bound.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeVar

from runtime_kit.errors import StartupError

T = TypeVar("T")


class SettingsError(StartupError, ValueError):
    """A configuration value that cannot be used; the message says which and why."""


RANGE = "codrone_range"  # the metadata key of a field's range


@dataclass(frozen=True)
class Range:
    """Where a number may lie: ``ge`` / ``gt`` below, ``le`` / ``lt`` above (None: open)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None

    def holds(self, x: float) -> bool:
        return math.isfinite(x) and not (
            (self.ge is not None and not x >= self.ge)
            or (self.gt is not None and not x > self.gt)
            or (self.le is not None and not x <= self.le)
            or (self.lt is not None and not x < self.lt)
        )

    def __str__(self) -> str:
        low = high = ""
        if self.ge is not None or self.gt is not None:
            low = f"[{self.ge:g}" if self.ge is not None else f"({self.gt:g}"
        if self.le is not None or self.lt is not None:
            high = f"{self.le:g}]" if self.le is not None else f"{self.lt:g})"
        if low and high:
            return f"in {low}, {high}"
        if low:
            return f"{'>=' if low[0] == '[' else '>'} {low[1:]}"
        if high:
            return f"{'<=' if high[-1] == ']' else '<'} {high[:-1]}"
        return "finite"


def setting(
    default: T,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
) -> T:
    """A settings field with its default and range (a number's range is required)."""
    bounds = Range(ge, gt, le, lt)
    return dataclasses.field(default=default, metadata={RANGE: bounds})


def _is_number_field(f: dataclasses.Field[Any]) -> bool:
    return str(f.type) in ("int", "float") or f.type in (int, float)


def check_numbers(obj: Any) -> None:
    """Every int / float field of the settings dataclass ``obj``: finite, within the range
    its field declares. Raises SettingsError naming the field (also for a numeric field
    that declares no range: the class must say where its numbers may lie)."""
    for f in fields(obj):
        if not _is_number_field(f):
            continue
        bounds = f.metadata.get(RANGE)
        if not isinstance(bounds, Range):
            raise SettingsError(
                f"{type(obj).__name__}.{f.name} declares no range: use runtime_kit.settings.setting"
            )
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SettingsError(f"{f.name} must be a number, got {value!r}")
        try:
            inside = bounds.holds(float(value))
        except OverflowError:  # an int too large for a float is out of any range
            inside = False
        if not inside:
            raise SettingsError(f"{f.name} must be a number {bounds}, got {value!r}")


def _coerce(kind: str, name: str, value: Any, source: str) -> Any:
    try:
        if kind == "bool":
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("1", "true", "yes", "on"):
                return True
            if isinstance(value, str) and value.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(value)
        if kind == "int":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError(value)
            return int(value)
        if kind == "float":
            if isinstance(value, bool):
                raise ValueError(value)
            return float(value)
        if not isinstance(value, str):
            raise ValueError(value)
        return value
    except (TypeError, ValueError, OverflowError):
        raise SettingsError(f"{source}: {name} expects {kind}, got {str(value)[:40]!r}") from None


def _apply(
    kinds: Mapping[str, str],
    values: dict[str, Any],
    layer: Mapping[str, Any],
    source: str,
    origins: dict[str, str] | None = None,
) -> None:
    for key, value in layer.items():
        name = key.replace("-", "_")
        if name not in kinds:
            raise SettingsError(f"{source}: unknown setting {key!r}")
        values[name] = _coerce(kinds[name], name, value, source)
        if origins is not None:
            origins[name] = source


def _read_toml(
    path: Path, section: str, section_only: bool = False, other_sections: tuple[str, ...] = ()
) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise SettingsError(f"cannot read config file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError(f"{path}: not valid TOML: {exc}") from None
    if section_only:  # only the [section] table counts; a file without one gives nothing
        table = data.get(section, {})
    elif section in data:
        table = data[section]
    else:  # a flat file: its keys, less the tables other settings read from it
        table = {k: v for k, v in data.items() if k not in other_sections}
    if not isinstance(table, dict):
        raise SettingsError(f"{path}: [{section}] must be a table")
    return table


def load_layered(
    cls: type[T],
    section: str,
    env_prefix: str,
    config_path: str | Path | None = None,
    environ: Mapping[str, str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    section_only: bool = False,
    other_sections: tuple[str, ...] = (),
    late_files: tuple[str | Path, ...] = (),
) -> T:
    """Any flat settings dataclass (fields of type bool / int / float / str) from the
    layers: defaults → TOML file (flat or ``[section]``) → ``FILE.d/*.toml`` →
    ``<env_prefix><NAME>`` environment variables → ``late_files`` (files named on the
    command line, their ``[section]``) → ``overrides`` (None values skipped).
    ``section_only``: read only the ``[section]`` table of each file (a table of a file
    that holds several); ``other_sections``: tables of a flat file that belong to other
    settings. Raises SettingsError naming the bad value and its layer."""
    kinds = {f.name: str(f.type) for f in fields(cls)}  # type: ignore[arg-type]
    values: dict[str, Any] = {}
    origins: dict[str, str] = {}  # setting → the layer that gave its value

    def read(path: Path, only: bool) -> None:
        label = f"{path} [{section}]" if only else str(path)
        _apply(kinds, values, _read_toml(path, section, only, other_sections), label, origins)

    if config_path:
        path = Path(config_path)
        read(path, section_only)
        dropins = path.with_name(path.name + ".d")
        if dropins.is_dir():
            for extra in sorted(dropins.glob("*.toml")):
                read(extra, section_only)
    environ = os.environ if environ is None else environ
    env_layer = {
        key[len(env_prefix) :].lower(): value
        for key, value in environ.items()
        if key.startswith(env_prefix) and key[len(env_prefix) :].lower() in kinds
    }
    _apply(kinds, values, env_layer, "environment", origins)
    for late in late_files:
        read(Path(late), True)
    if overrides:
        given = {k: v for k, v in overrides.items() if v is not None}
        _apply(kinds, values, given, "command line", origins)
    try:
        built = dataclasses.replace(cls(), **values)  # type: ignore[type-var]
        check_numbers(built)  # the one rule for numbers, whatever the class checks itself
        return built
    except (TypeError, ValueError) as exc:  # a range check: say where the value came from
        message = str(exc)
        named = sorted({src for n, src in origins.items() if re.search(rf"\b{n}\b", message)})
        raise SettingsError(f"{', '.join(named)}: {message}" if named else message) from None

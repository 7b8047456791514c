"""Expanding a batch file's ``runs``: ``set`` overrides, ``sequences`` substituted into a template config
(``${var}``), and ``matrix`` parameter grids, each checked with one-line errors naming the file's line."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import _Lines, yaml_load
from .errors import ConfigError
from .registry import did_you_mean

DEMO = "demo"  # ``config: demo`` is the embedded demo pipeline
RUN_KEYS = ("id", "config", "set", "sequences", "matrix", "thumbnail")
_VARIABLE = re.compile(r"\$\{([^}]*)\}")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


@dataclass
class _Draft:
    """A run while it is being expanded."""

    id: str
    group: str
    config: str
    sets: list[tuple[str, Any]]
    params: dict
    variables: dict
    thumbnail: str | None
    index: int  # the runs entry


def substitute(value: Any, variables: dict[str, Any]) -> Any:
    """``value`` with every ``${name}`` in its strings replaced (``$${`` stays a literal ``${``).

    >>> substitute({"path": "logs/${log}.gz", "n": 3}, {"log": "intel"})
    {'path': 'logs/intel.gz', 'n': 3}
    """
    if isinstance(value, dict):
        return {k: substitute(v, variables) for k, v in value.items()}
    if isinstance(value, list):
        return [substitute(v, variables) for v in value]
    if not isinstance(value, str) or "${" not in value:
        return value
    whole = _VARIABLE.fullmatch(value)
    if whole is not None and whole.group(1) in variables:  # "${frames}" alone keeps the value's type
        return variables[whole.group(1)]

    def one(match: re.Match) -> str:
        if match.start() > 0 and value[match.start() - 1] == "$":
            return match.group(0)
        name = match.group(1)
        if name not in variables:
            known = f"{did_you_mean(name, variables)}" if variables else " (this run has no sequences)"
            raise ConfigError(f"unknown variable ${{{name}}}{known}")
        return str(variables[name])

    return _VARIABLE.sub(one, value).replace("$${", "${")


def value_text(value: Any) -> str:
    """A YAML value as ``--set`` text that parses back to the same value (JSON is YAML)."""
    if isinstance(value, float) and not math.isfinite(value):
        return ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf")
    return json.dumps(value)


def _short(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    return _UNSAFE.sub("_", os.path.basename(text.rstrip("/")) if "/" in text else text)


def _safe_id(text: str) -> str:
    return _UNSAFE.sub("_", text).strip("._")


class _Checker:
    """Collects one-line problems that name the batch file's line."""

    def __init__(self, source: str, text: str | None) -> None:
        self.source, self.lines, self.problems = source, _Lines(text), []

    def where(self, *path: Any) -> str:
        line = self.lines.get(*path)
        return f"{self.source}:{line}" if line is not None else self.source

    def add(self, path: tuple, message: str) -> None:
        self.problems.append(f"{self.where(*path)}: {message}")


def _parse_sets(raw: Any, at: tuple, label: str, check: _Checker) -> list[tuple[str, Any]]:
    if raw is None:
        return []
    if isinstance(raw, dict):
        items = list(raw.items())
    elif isinstance(raw, list) and all(isinstance(x, str) for x in raw):
        items = []
        for text in raw:
            if "=" not in text:
                check.add(at, f"{label}: set {text!r}: expected stage.param=value")
                continue
            key, value_raw = text.split("=", 1)
            items.append((key.strip(), yaml_load(value_raw) if value_raw.strip() else ""))
    else:
        check.add(at, f"{label}: 'set' must map stage.param to a value (or list 'stage.param=value' strings)")
        return []
    good = []
    for key, value in items:
        if not isinstance(key, str) or "." not in key:
            check.add((*at, key), f"{label}: set key {key!r} must be stage.param")
        elif key in ("output_dir", "cache_dir"):
            check.add((*at, key), f"{label}: {key} is set for the whole batch, not per run")
        else:
            good.append((key, value))
    return good


def _parse_sequences(raw: Any, at: tuple, label: str, check: _Checker) -> list[dict]:
    """The variable sets of a ``sequences`` entry: ``{var: [v1, v2]}`` (zipped) or ``[{var: v1}, ...]``."""
    if raw is None:
        return [{}]
    if isinstance(raw, dict):
        columns = {k: (v if isinstance(v, list) else [v]) for k, v in raw.items()}
        lengths = {len(v) for v in columns.values()}
        if len(lengths) > 1:
            check.add(at, f"{label}: the 'sequences' lists have different lengths "
                      f"({', '.join(f'{k}: {len(v)}' for k, v in columns.items())})")
            return [{}]
        rows = [dict(zip(columns, values, strict=True)) for values in zip(*columns.values(), strict=True)]
    elif isinstance(raw, list) and all(isinstance(x, dict) for x in raw):
        rows = raw
    else:
        check.add(at, f"{label}: 'sequences' must map a variable to its values, or list mappings of variables")
        return [{}]
    if not rows:
        check.add(at, f"{label}: 'sequences' is empty")
        return [{}]
    for row in rows:
        for name, value in row.items():
            if not isinstance(name, str) or not _NAME.match(name):
                check.add(at, f"{label}: sequence variable {name!r} must be a name (letters, digits, _)")
            elif not isinstance(value, str | int | float) or isinstance(value, bool):
                check.add((*at, name), f"{label}: sequence variable {name!r}: value {value!r} must be a string "
                          "or a number")
    return rows


def _parse_matrix(raw: Any, at: tuple, label: str, check: _Checker) -> list[dict]:
    """The points of a ``matrix``: the Cartesian product of its lists, in key order."""
    if raw is None:
        return [{}]
    if not isinstance(raw, dict) or not raw:
        check.add(at, f"{label}: 'matrix' must map stage.param to a list of values")
        return [{}]
    for key, values in raw.items():
        if not isinstance(key, str) or "." not in key:
            check.add((*at, key), f"{label}: matrix key {key!r} must be stage.param")
            return [{}]
        if not isinstance(values, list) or not values:
            check.add((*at, key), f"{label}: matrix {key!r} must be a non-empty list of values (got {values!r})")
            return [{}]
    return [dict(zip(raw, combo, strict=True)) for combo in itertools.product(*raw.values())]


def _base_id(entry: dict, label: str, at: tuple, check: _Checker) -> str:
    if "id" in entry:
        if not isinstance(entry["id"], str) or not entry["id"]:
            check.add((*at, "id"), f"{label}: 'id' must be a non-empty string")
            return f"run{at[-1] + 1}"
        return entry["id"]
    config = entry.get("config")
    return DEMO if config == DEMO else Path(str(config)).stem


def _matrix_suffix(point: dict) -> str:
    names = [k.rsplit(".", 1)[-1] for k in point]
    parts = [f"{k if names.count(n) > 1 else n}={_short(v)}" for (k, v), n in zip(point.items(), names, strict=True)]
    return "-".join(parts)


def _expand_entry(entry: Any, i: int, check: _Checker) -> list[_Draft]:
    at = ("runs", i)
    label = f"run {i + 1}"
    if not isinstance(entry, dict):
        check.add(at, f"{label}: must be a mapping {{config: ..., set: ...}}")
        return []
    for key in entry:
        if key not in RUN_KEYS:
            check.add((*at, key), f"{label}: unknown key {key!r}{did_you_mean(key, RUN_KEYS)}")
    config = entry.get("config")
    if not isinstance(config, str) or not config:
        check.add(at, f"{label}: missing 'config' (a config file, or '{DEMO}' for the embedded demo)")
        return []
    thumbnail = entry.get("thumbnail")
    if thumbnail is not None and not isinstance(thumbnail, str):
        check.add((*at, "thumbnail"), f"{label}: 'thumbnail' must name an export.png stage")
        thumbnail = None
    base = _base_id(entry, label, at, check)
    sets = _parse_sets(entry.get("set"), (*at, "set"), label, check)
    sequences = _parse_sequences(entry.get("sequences"), (*at, "sequences"), label, check)
    points = _parse_matrix(entry.get("matrix"), (*at, "matrix"), label, check)
    for key in (points[0] if points else {}):
        if key in dict(sets):
            check.add((*at, "matrix", key), f"{label}: {key!r} is both in 'set' and in 'matrix'")
    drafts = []
    for variables in sequences:
        try:
            group = substitute(base, variables)
            if variables and "${" not in base:
                group = "-".join([base, *(_short(v) for v in variables.values())])
            config_path = substitute(config, variables)
            run_sets = [(k, substitute(v, variables)) for k, v in sets]
            # a set value made of the variables says nothing they do not: params are what the run chooses
            chosen = {k: v for (k, v), (_, raw) in zip(run_sets, sets, strict=True) if "${" not in json.dumps(raw)}
        except ConfigError as exc:
            check.add(at, f"{label}: {exc}")
            continue
        for point in points:
            run_id = _safe_id(f"{group}-{_matrix_suffix(point)}" if point else group)
            params = {**variables, **chosen, **point}
            drafts.append(_Draft(run_id or f"run{i + 1}", _safe_id(group), config_path,
                                 [*run_sets, *point.items()], params, variables, thumbnail, i))
    return drafts



"""Batch files: many pipeline runs described by one strict YAML file (``cloudgrid batch``; docs/batch.md).

    output_dir: ../out/batch          # relative to this file; run ID writes into output_dir/ID
    runs:
      - id: carmen-${log}             # one run per sequence: ${log} is substituted in the id, the config
        config: carmen_intel.yaml     #   path, the set values and every string of the config itself
        sequences: {log: [intel, fhw]}
        set: {load.carmen.path: "../../shared/data/carmen/${log}-corrected.log.gz"}
      - config: demo                  # the embedded demo, or a config file relative to this file
        matrix:                       # one run per combination (2 × 3 = 6 runs)
          sparse.counters.resolution: [0.05, 0.1]
          sparse.probability.visit_thresh: [0, 2, 5]
    objective: [{metric: score.sparse_vs_truth.f1, maximize: true}]   # optional (pipeline.batch_tune)

Unknown keys are errors with a did-you-mean. Every expanded run is validated (params, wiring, input
files) before anything runs; each problem is one line naming the batch file's line and the run.
"""

from __future__ import annotations

import fnmatch
import functools
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from .batch_expand import DEMO, RUN_KEYS, _Checker, _Draft, _expand_entry, substitute, value_text  # noqa: F401
from .batch_tune import Objective, check_objective_stages, parse_objectives
from .config import apply_overrides, read_config_file, validate_config, yaml_load
from .errors import ConfigError
from .registry import all_stages, did_you_mean, path_role

BATCH_KEYS = ("description", "output_dir", "cache_dir", "runs", "objective")


@dataclass(frozen=True)
class RunSpec:
    """One expanded, validated run: everything a worker needs (plain data, picklable)."""

    id: str
    group: str  # the runs entry it came from (after sequence substitution): tuning ranks within a group
    config: str  # the config file (absolute), or "demo"
    data: dict  # the raw config after substitution and overrides
    base_dir: str  # relative input paths in ``data`` are relative to this folder
    output_dir: str
    cache_dir: str
    params: dict  # what this run sets: sequence variables, ``set`` and ``matrix`` values
    thumbnail: str | None = None  # the export stage whose PNG is the run's thumbnail


@dataclass(frozen=True)
class Batch:
    """A validated batch file."""

    source: str
    base_dir: Path
    output_dir: Path
    cache_dir: Path
    runs: tuple[RunSpec, ...]
    objectives: tuple[Objective, ...] = ()
    description: str = ""
    raw: dict = field(default_factory=dict, repr=False, compare=False)


def _display(path: Path) -> str:
    """``path`` relative to the working directory when it is below it (shorter messages)."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def demo_config() -> dict:
    """The embedded demo pipeline (``pipeline/demo.yaml``)."""
    return yaml_load(resources.files("pipeline").joinpath("demo.yaml").read_text())


def read_batch_file(path: str | Path) -> tuple[dict, str]:
    """Parse a batch file with the configs' safe loader; errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: batch file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read batch file: {exc.strerror}") from None
    try:
        data = yaml_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else f"{path}"
        raise ConfigError(f"{where}: invalid YAML: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}:1: a batch file must be a mapping with a 'runs' list")
    return data, text


def _param_role(data: dict, key: str) -> str | None:
    """The path role of the param an override key ``stage.param`` names in a raw config (None: not a path)."""
    registry = all_stages()
    for entry in data.get("stages") or []:
        if not isinstance(entry, dict):
            continue
        for alias in sorted({str(entry.get("name")), str(entry.get("stage"))}, key=len, reverse=True):
            if key.startswith(alias + ".") and entry.get("stage") in registry:
                model = registry[entry["stage"]].params
                name = key[len(alias) + 1:]
                return path_role(model, name) if name in model.model_fields else None
    return None


def _override_items(data: dict, sets: list[tuple[str, Any]], base: Path) -> list[str]:
    """``--set`` strings; input paths relative to the batch file made absolute (apply_overrides takes
    relative ones as relative to the working directory)."""
    items = []
    for key, value in sets:
        if isinstance(value, str) and _param_role(data, key) in ("input", "input_location"):
            path = Path(os.path.expanduser(value))
            value = os.path.normpath(path if path.is_absolute() else base / path)
        items.append(f"{key}={value_text(value)}")
    return items


def _build_run(draft: _Draft, ctx: dict, check: _Checker) -> RunSpec | None:
    """Substitute, override and validate one draft; its problems are prefixed by the run's id."""
    at = ("runs", draft.index)
    prefix = f"run '{draft.id}'"
    batch_dir: Path = ctx["base_dir"]
    try:
        if draft.config == DEMO:
            data, text, source, base = demo_config(), None, DEMO, batch_dir
        else:
            path = Path(os.path.expanduser(draft.config))
            path = (path if path.is_absolute() else batch_dir / path).resolve()
            source, base = _display(path), path.parent
            data, text = ctx["read"](str(path))  # read once per batch: many runs share a template
        data = substitute(data, draft.variables)
        items = _override_items(data, draft.sets, batch_dir) + list(ctx["overrides"])
        data = apply_overrides(data, items)
        output_dir = ctx["output_dir"] / draft.id
        cfg = validate_config(data, source=source, base_dir=base, text=text, check_files=ctx["check_files"],
                              output_dir=output_dir, cache_dir=ctx["cache_dir"])
    except ConfigError as exc:
        for line in str(exc).splitlines():
            check.add(at, f"{prefix}: {line}")
        return None
    cache_dir = cfg.cache_dir or ctx["default_cache"]
    config = DEMO if draft.config == DEMO else str(path)
    return RunSpec(draft.id, draft.group, config, data, str(base), str(cfg.output_dir), str(cache_dir),
                   draft.params, draft.thumbnail)


def _check_thumbnail(spec: RunSpec, index: int, check: _Checker) -> None:
    names = {e.get("name", e.get("stage")): e.get("stage") for e in spec.data["stages"] if isinstance(e, dict)}
    if spec.thumbnail is not None and names.get(spec.thumbnail) != "export.png":
        pngs = [n for n, s in names.items() if s == "export.png"]
        check.add(("runs", index, "thumbnail"), f"run '{spec.id}': thumbnail {spec.thumbnail!r} is not an "
                  f"export.png stage{did_you_mean(spec.thumbnail, pngs)}")


def _resolve_dir(value: Any, key: str, cli: str | Path | None, base: Path, check: _Checker) -> Path | None:
    if cli is not None:
        return Path(os.path.abspath(os.path.expanduser(cli)))
    if value is None:
        return None
    if not isinstance(value, str):
        check.add((key,), f"'{key}' must be a path (got {value!r})")
        return None
    path = Path(os.path.expanduser(value))
    return Path(os.path.normpath(path if path.is_absolute() else base / path))


def _select(drafts: list[_Draft], only: tuple[str, ...], check: _Checker) -> list[_Draft]:
    if not only:
        return drafts
    chosen = [d for d in drafts if any(fnmatch.fnmatchcase(d.id, p) or fnmatch.fnmatchcase(d.group, p) for p in only)]
    if not chosen:
        check.add((), f"--only {' '.join(only)}: no run matches{did_you_mean(only[0], [d.id for d in drafts])}")
    return chosen


def load_batch(path: str | Path, *, overrides: list[str] | tuple[str, ...] = (), output_dir: str | Path | None = None,
               cache_dir: str | Path | None = None, only: tuple[str, ...] = (), check_files: bool = True) -> Batch:
    """Read, expand and validate a batch file; a ConfigError lists every problem, one per line.

    ``overrides`` are ``--set`` items applied to every run after its own; ``only`` keeps the runs whose id
    (or group) matches one of the glob patterns.
    """
    from .cache import default_cache_dir

    data, text = read_batch_file(path)
    source, base = str(path), Path(path).resolve().parent
    check = _Checker(source, text)
    for key in data:
        if key not in BATCH_KEYS:
            check.add((key,), f"unknown top-level key {key!r}{did_you_mean(key, BATCH_KEYS)}")
    out = _resolve_dir(data.get("output_dir"), "output_dir", output_dir, base, check) \
        or base / "out" / Path(path).stem
    cache = _resolve_dir(data.get("cache_dir"), "cache_dir", cache_dir, base, check)
    objectives = parse_objectives(data.get("objective"), check)
    entries = data.get("runs")
    if not isinstance(entries, list) or not entries:
        check.add(("runs",), "'runs' must be a non-empty list of {config: ..., set: ...}")
        raise ConfigError("\n".join(check.problems))
    drafts = [d for i, entry in enumerate(entries) for d in _expand_entry(entry, i, check)]
    seen: dict[str, int] = {}
    for d in drafts:
        if d.id in seen:
            check.add(("runs", d.index), f"run '{d.id}': duplicate run id (also from run {seen[d.id] + 1}); "
                      "give the runs distinct 'id's")
        seen.setdefault(d.id, d.index)
    ctx = {"base_dir": base, "output_dir": out, "cache_dir": cache, "overrides": tuple(overrides),
           "check_files": check_files, "default_cache": cache or default_cache_dir(),
           "read": functools.lru_cache(maxsize=None)(read_config_file)}
    specs = []
    for d in _select(drafts, tuple(only), check):
        spec = _build_run(d, ctx, check)
        if spec is not None:
            _check_thumbnail(spec, d.index, check)
            check_objective_stages(objectives, spec, d.index, check)
            specs.append(spec)
    if check.problems:
        raise ConfigError("\n".join(check.problems))
    description = data.get("description", "")
    return Batch(source, base, out, Path(ctx["default_cache"]), tuple(specs), tuple(objectives),
                 description if isinstance(description, str) else "", data)

"""Pipeline configs: load (``yaml.safe_load`` semantics), apply ``--set`` overrides, validate strictly.

A config is a YAML mapping::

    output_dir: ../out/kitti00        # relative to this file
    cache_dir: ~/.cache/cloudgrid     # optional
    stages:
      - stage: load.orbslam           # a registered stage
        name: slam                    # optional; defaults to the stage name
        params: {trajectory: ..., map_points: ...}
      - stage: grid.counters
        inputs: {cloud: slam}         # optional; defaults to the latest stage producing each kind
        params: {resolution: 0.1}
      - stage: post.boundary
        enabled: false                # optional; a disabled stage is validated, then skipped

Validation reads no data: it checks every key and value, that input files exist, and that each stage's
inputs are produced by an earlier stage. Every problem is reported on its own line naming the file,
line, stage and parameter, with a did-you-mean for misspelt names.
"""

from __future__ import annotations

import copy
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .config_checks import (
    check_finite,
    check_input_files,
    check_output_dir,
    check_output_paths,
    format_pydantic_error,
    run_settings,
)
from .config_yaml import ConfigLoader, _Lines, lines_of, read_config_file, yaml_load  # noqa: F401 (re-exported)
from .errors import ConfigError
from .registry import STANDS_IN, StageParams, StageSpec, all_stages, did_you_mean, path_role

TOP_LEVEL_KEYS = ("stages", "output_dir", "cache_dir", "description", "max_memory", "allow_outside_output")
PATH_KEYS = ("output_dir", "cache_dir")


STAGE_KEYS = ("stage", "name", "params", "inputs", "enabled")
#: a stage name is identifiers joined by dots (it names a cache folder: no '/', no '..')
STAGE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*(\.[A-Za-z_][A-Za-z0-9_-]*)*")


@dataclass(frozen=True)
class StageConfig:
    """One validated stage of a pipeline."""

    index: int
    name: str
    spec: StageSpec
    params: StageParams
    inputs: dict[str, str]  # artifact kind → name of the producing stage
    #: kind actually taken from the producer, where it differs (a ternary serving as a reference)
    input_kinds: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class PipelineConfig:
    """A validated pipeline, ready to run."""

    source: str  # file path, or "<dict>"
    base_dir: Path
    output_dir: Path
    cache_dir: Path | None
    stages: tuple[StageConfig, ...]
    description: str = ""
    raw: dict = field(default_factory=dict, repr=False, compare=False)
    #: the most bytes a grid or its buffers may take (None: half the available RAM)
    max_memory: int | None = None
    #: outputs may be written outside ``output_dir``
    allow_outside_output: bool = False


def _parse_override(item: str) -> tuple[str, Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected stage.param=value (or output_dir=PATH)")
    key, value_text = item.split("=", 1)
    try:
        value = yaml_load(value_text) if value_text.strip() else ""
    except yaml.YAMLError:
        value = value_text
    return key.strip(), value


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...]) -> dict:
    """Apply ``--set`` items (``stage.param=value``; ``stage`` is a stage's name or type) to a raw config.

    Values are parsed as YAML (``0.5`` → float, ``true`` → bool, ``[1, 2]`` → list).
    """
    return _apply_overrides(data, overrides)[0]


def _apply_overrides(data: dict, overrides: list[str] | tuple[str, ...]) -> tuple[dict, dict[tuple, str]]:
    """:func:`apply_overrides`, and the config path each ``--set`` item set (so errors blame the item)."""
    origin: dict[tuple, str] = {}
    data = copy.deepcopy(data)
    stages = data.get("stages") if isinstance(data.get("stages"), list) else []
    for item in overrides:
        key, value = _parse_override(item)
        if key in TOP_LEVEL_KEYS and key != "stages":
            # a path typed on the command line is relative to the working directory
            data[key] = os.path.abspath(os.path.expanduser(value)) if key in PATH_KEYS and isinstance(value, str) \
                else value
            origin[(key,)] = item
            continue
        names: dict[str, list[int]] = {}
        for i, entry in enumerate(stages):
            if isinstance(entry, dict):
                for alias in {entry.get("name"), entry.get("stage")} - {None}:
                    names.setdefault(str(alias), []).append(i)
        # stage types contain dots themselves: take the longest known prefix
        match = next((key[: len(a)] for a in sorted(names, key=len, reverse=True)
                      if key.startswith(a + ".")), None)
        if match is None:
            prefix = key.rsplit(".", 1)[0]
            raise ConfigError(f"--set {item!r}: no stage named {prefix!r} in the config"
                              f"{did_you_mean(prefix, names) if names else ''}")
        targets = names[match]
        if len(targets) > 1:
            raise ConfigError(f"--set {item!r}: {len(targets)} stages match {match!r}; "
                              "give them distinct 'name's and use the name")
        entry = stages[targets[0]]
        param_name = key[len(match) + 1:]
        if param_name == "enabled":  # --set post.boundary.enabled=false switches a stage off
            entry["enabled"] = value
            origin[("stages", targets[0], "enabled")] = item
            continue
        spec = all_stages().get(entry.get("stage"))
        if (spec is not None and param_name in spec.params.model_fields and isinstance(value, str)
                and path_role(spec.params, param_name) in ("input", "input_location")):
            value = os.path.abspath(os.path.expanduser(value))
        if not isinstance(entry.get("params"), dict):
            entry["params"] = {}
        entry["params"][param_name] = value
        origin[("stages", targets[0], "params", param_name)] = item
    return data, origin


def _resolve(path: str, base: Path) -> str:
    p = Path(os.path.expanduser(path))
    return os.path.normpath(p if p.is_absolute() else (base / p))


class _Validation:
    """What validating one config collects: the problems, and what earlier stages produce. (A plain
    class: a dataclass costs about 2 ms to define, at every ``cloudgrid`` start-up.)"""

    def __init__(self, source: str, lines: _Lines, registry: Mapping[str, StageSpec], *,
                 overridden: dict[tuple, str] | None = None) -> None:
        self.source, self.lines, self.registry = source, lines, registry
        self.problems: list[str] = []
        self.produced: dict[str, str] = {}  # kind → latest stage name producing it
        self.producers: dict[str, tuple[str, ...]] = {}  # stage name → kinds it produces
        self.overridden: dict[tuple, str] = dict(overridden or {})  # config path → the --set item that set it

    def where(self, *path: Any) -> str:
        for at, item in self.overridden.items():
            if path[:len(at)] == at:
                return f"--set {item}"
        line = self.lines.get(*path)
        return f"{self.source}:{line}" if line is not None and self.source != "<dict>" else self.source

    def problem(self, path: tuple, message: str) -> None:
        self.problems.append(f"{self.where(*path)}: {message}")


def _check_top_level(v: _Validation, data: dict) -> list:
    for key in data:
        if key not in TOP_LEVEL_KEYS:
            v.problem((key,), f"unknown top-level key {key!r}{did_you_mean(key, TOP_LEVEL_KEYS)}")
    raw_stages = data.get("stages")
    if not isinstance(raw_stages, list) or not raw_stages:
        v.problem(("stages",), "'stages' must be a non-empty list of {stage: ..., params: ...}")
        raise ConfigError("\n".join(v.problems))
    return raw_stages


def _resolve_dirs(v: _Validation, data: dict, base: Path, output_dir: str | Path | None,
                  cache_dir: str | Path | None) -> tuple[Path, Path | None]:
    """The run's output and cache folders: given on the command line (relative to the cwd) or in the config
    (relative to it)."""
    out_value = output_dir if output_dir is not None else data.get("output_dir", "out")
    if not isinstance(out_value, str | os.PathLike):
        v.problem(("output_dir",), f"'output_dir' must be a path (got {out_value!r})")
        out_value = "out"
    out_dir = Path(_resolve(str(out_value), Path.cwd() if output_dir is not None else base))
    check_output_dir(v.problem, out_dir)
    cache_value = cache_dir if cache_dir is not None else data.get("cache_dir")
    cache_path = None
    if cache_value is not None:
        if not isinstance(cache_value, str | os.PathLike):
            v.problem(("cache_dir",), f"'cache_dir' must be a path (got {cache_value!r})")
        else:
            cache_path = Path(_resolve(str(cache_value), Path.cwd() if cache_dir is not None else base))
    return out_dir, cache_path


def _stage_identity(v: _Validation, i: int, entry: Any) -> tuple[StageSpec, str, bool, str] | None:
    """(spec, name, enabled, message prefix) of stage entry ``i``, or None when it cannot be checked further."""
    label = f"stage {i + 1}"
    if not isinstance(entry, dict):
        v.problem(("stages", i), f"{label}: must be a mapping {{stage: ..., params: ...}}")
        return None
    for key in entry:
        if key not in STAGE_KEYS:
            v.problem(("stages", i, key), f"{label}: unknown key {key!r}{did_you_mean(key, STAGE_KEYS)}")
    stage_type = entry.get("stage")
    if not isinstance(stage_type, str):
        v.problem(("stages", i), f"{label}: missing 'stage' (a registered stage name)")
        return None
    if stage_type not in v.registry:
        v.problem(("stages", i, "stage"), f"{label}: unknown stage {stage_type!r}"
                                          f"{did_you_mean(stage_type, v.registry)}")
        return None
    name = entry.get("name", stage_type)
    if not isinstance(name, str) or not name:
        v.problem(("stages", i, "name"), f"{label} '{stage_type}': 'name' must be a string")
        name = stage_type
    elif not STAGE_NAME.fullmatch(name):
        v.problem(("stages", i, "name"), f"{label} '{stage_type}': 'name' must be identifiers joined by dots "
                                         f"(letters, digits, '_', '-'; no '/' or '..'), got {name!r}")
        name = stage_type
    enabled = entry.get("enabled", True)
    if not isinstance(enabled, bool):
        v.problem(("stages", i, "enabled"), f"{label} '{stage_type}': 'enabled' must be true or false "
                                            f"(got {enabled!r})")
        enabled = True
    if name in v.producers:
        v.problem(("stages", i), f"{label} '{stage_type}': duplicate stage name {name!r}; "
                                 "give each one a distinct 'name'")
    prefix = f"{label} '{name}'" if name == stage_type else f"{label} '{name}' ({stage_type})"
    return v.registry[stage_type], name, enabled, prefix


def _resolved_params(model: type[StageParams], params: dict, base: Path, out_dir: Path) -> dict:
    """``params`` with input paths resolved against the config's folder and output paths against ``out_dir``."""
    params = dict(params)
    for key, info in model.model_fields.items():
        role = path_role(model, key)
        if role == "output" and key not in params and isinstance(info.default, str):
            params[key] = info.default  # a default output path is relative to output_dir too
        value = params.get(key)
        if isinstance(value, str) and role in ("input", "input_location"):
            params[key] = _resolve(value, base)
        elif isinstance(value, str) and role == "output":
            params[key] = _resolve(value, out_dir)
    return params


def _validate_params(v: _Validation, i: int, entry: dict, spec: StageSpec, prefix: str, base: Path,
                     out_dir: Path, check_files: bool) -> StageParams | None:
    params = entry.get("params") or {}
    if not isinstance(params, dict):
        v.problem(("stages", i, "params"), f"{prefix}: 'params' must be a mapping")
        params = {}
    model = spec.params
    try:
        validated = model(**_resolved_params(model, params, base, out_dir))
    except ValidationError as exc:
        for err in exc.errors():
            fieldname, msg = format_pydantic_error(err, model)
            at = ("stages", i, "params", fieldname) if fieldname else ("stages", i, "params")
            pname = f": param '{fieldname}'" if fieldname and err.get("type") != "extra_forbidden" else ""
            v.problem(at, f"{prefix}{pname}: {msg}")
        return None
    except TypeError as exc:  # e.g. a non-string key
        v.problem(("stages", i, "params"), f"{prefix}: {exc}")
        return None
    check_finite(v.problem, i, validated, prefix)
    if check_files:
        check_input_files(v.problem, i, validated, prefix)
    return validated


def _explicit_inputs(v: _Validation, i: int, wiring: dict, spec: StageSpec, prefix: str
                     ) -> tuple[dict[str, str], dict[str, str]]:
    """The inputs a stage entry wires by name (``inputs: {cloud: slam}``), checked against the producers."""
    inputs: dict[str, str] = {}
    input_kinds: dict[str, str] = {}
    accepted = (*spec.inputs, *spec.optional_inputs)
    for kind, source_name in wiring.items():
        at = ("stages", i, "inputs", kind)
        if kind not in accepted:
            v.problem(at, f"{prefix}: takes no input {kind!r}{did_you_mean(kind, accepted)}")
        elif source_name not in v.producers:
            v.problem(at, f"{prefix}: input {kind!r} names {source_name!r}, which is not an earlier stage"
                          f"{did_you_mean(source_name, v.producers)}")
        elif kind in v.producers[source_name]:
            inputs[kind] = source_name
        elif any(k in v.producers[source_name] for k in STANDS_IN.get(kind, ())):
            inputs[kind] = source_name
            input_kinds[kind] = next(k for k in STANDS_IN[kind] if k in v.producers[source_name])
        else:
            v.problem(at, f"{prefix}: stage {source_name!r} produces "
                          f"{', '.join(v.producers[source_name]) or 'nothing'}, not {kind!r}")
    return inputs, input_kinds


def _wire_inputs(v: _Validation, i: int, entry: dict, spec: StageSpec, prefix: str
                 ) -> tuple[dict[str, str], dict[str, str]]:
    """Each input kind of a stage → the stage producing it: wired by name, else the latest producer."""
    wiring = entry.get("inputs") or {}
    if not isinstance(wiring, dict):
        v.problem(("stages", i, "inputs"), f"{prefix}: 'inputs' must map kind → stage name")
        wiring = {}
    inputs, input_kinds = _explicit_inputs(v, i, wiring, spec, prefix)
    for kind in spec.inputs:
        if kind in inputs:
            continue
        if kind in v.produced:
            inputs[kind] = v.produced[kind]
        else:
            makers = sorted(s for s, sp in v.registry.items() if kind in sp.outputs)
            v.problem(("stages", i, "stage"), f"{prefix}: needs a {kind!r} input but no earlier stage produces "
                                              f"one (add one of: {', '.join(makers)})")
    for kind in spec.optional_inputs:
        if kind not in inputs and kind in v.produced:
            inputs[kind] = v.produced[kind]
    if spec.needs_one_of and not any(k in inputs for k in spec.needs_one_of):
        v.problem(("stages", i, "stage"), f"{prefix}: needs one of the inputs "
                                          f"{', '.join(repr(k) for k in spec.needs_one_of)} but no earlier stage "
                                          "produces one")
    return inputs, input_kinds


def validate_config(data: dict, *, source: str = "<dict>", base_dir: str | Path | None = None,
                    text: str | None = None, check_files: bool = True,
                    output_dir: str | Path | None = None, cache_dir: str | Path | None = None,
                    overridden: dict[tuple, str] | None = None) -> PipelineConfig:
    """Validate a raw config mapping; raise ConfigError listing every problem, one per line.

    ``overridden`` maps the config paths that ``--set`` items set to the items, which their errors name.
    """
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a config must be a mapping with a 'stages' list")
    v = _Validation(source, lines_of(text), all_stages(), overridden=overridden)
    raw_stages = _check_top_level(v, data)
    out_dir, cache_path = _resolve_dirs(v, data, base, output_dir, cache_dir)
    max_memory, allow_outside, description = run_settings(v.problem, data)
    validated: list[StageConfig] = []
    for i, entry in enumerate(raw_stages):
        identity = _stage_identity(v, i, entry)
        if identity is None:
            continue
        spec, name, enabled, prefix = identity
        params = _validate_params(v, i, entry, spec, prefix, base, out_dir, check_files)
        before_wiring = len(v.problems)
        inputs, input_kinds = _wire_inputs(v, i, entry, spec, prefix)
        if not enabled:  # its params are checked; its wiring does not matter, it is left out of the run
            del v.problems[before_wiring:]
            continue
        v.producers[name] = spec.outputs
        for kind in spec.outputs:
            v.produced[kind] = name
        if params is not None:
            validated.append(StageConfig(i, name, spec, params, inputs, input_kinds))
    check_output_paths(v.problem, validated, out_dir, allow_outside)
    if v.problems:
        raise ConfigError("\n".join(v.problems))
    return PipelineConfig(source, base, out_dir, cache_path, tuple(validated), description, data,
                          max_memory=max_memory, allow_outside_output=allow_outside)


def load_config(config: str | Path | dict, *, overrides: list[str] | tuple[str, ...] = (),
                check_files: bool = True, output_dir: str | Path | None = None,
                cache_dir: str | Path | None = None) -> PipelineConfig:
    """Load and validate a config file (paths relative to it) or a dict (paths relative to the cwd)."""
    if isinstance(config, dict):
        data, text, source, base = config, None, "<dict>", Path.cwd()
    else:
        data, text = read_config_file(config)
        source, base = str(config), Path(config).resolve().parent
    overridden: dict[tuple, str] = {}
    if overrides:
        data, overridden = _apply_overrides(data, overrides)
    return validate_config(data, source=source, base_dir=base, text=text, check_files=check_files,
                           output_dir=output_dir, cache_dir=cache_dir, overridden=overridden)

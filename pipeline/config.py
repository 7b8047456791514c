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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .errors import ConfigError
from .registry import STANDS_IN, StageParams, StageSpec, all_stages, did_you_mean, path_role

TOP_LEVEL_KEYS = ("stages", "output_dir", "cache_dir", "description")
PATH_KEYS = ("output_dir", "cache_dir")


class ConfigLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading floats as YAML 1.2 does: ``1e-3`` is a float, not a string."""


ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+][0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def yaml_load(text: str):
    """Parse YAML with :class:`ConfigLoader` (safe: plain data only, no Python objects)."""
    return yaml.load(text, Loader=ConfigLoader)  # noqa: S506 - a SafeLoader subclass
STAGE_KEYS = ("stage", "name", "params", "inputs", "enabled")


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


class _Lines:
    """Line numbers of the keys of a YAML document, by path (("stages", 2, "params", "resolution"))."""

    def __init__(self, text: str | None) -> None:
        self.lines: dict[tuple, int] = {}
        if text is None:
            return
        try:
            node = yaml.compose(text, Loader=ConfigLoader)
        except yaml.YAMLError:
            return
        self._walk(node, ())

    def _walk(self, node: Any, path: tuple) -> None:
        if node is None:
            return
        self.lines.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                self.lines[(*path, key.value)] = key.start_mark.line + 1
                self._walk(value, (*path, key.value))
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                self._walk(item, (*path, i))

    def get(self, *path: Any) -> int | None:
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return self.lines.get(())


def read_config_file(path: str | Path) -> tuple[dict, str]:
    """Parse a config file with the safe loader; YAML errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from None
    try:
        data = yaml_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else f"{path}"
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: invalid YAML: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}:1: a config must be a mapping with a 'stages' list")
    return data, text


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
    data = copy.deepcopy(data)
    stages = data.get("stages") if isinstance(data.get("stages"), list) else []
    for item in overrides:
        key, value = _parse_override(item)
        if key in TOP_LEVEL_KEYS and key != "stages":
            # a path typed on the command line is relative to the working directory
            data[key] = os.path.abspath(os.path.expanduser(value)) if key in PATH_KEYS and isinstance(value, str) \
                else value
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
                              f"{did_you_mean(prefix, names)}")
        targets = names[match]
        if len(targets) > 1:
            raise ConfigError(f"--set {item!r}: {len(targets)} stages match {match!r}; "
                              "give them distinct 'name's and use the name")
        entry = stages[targets[0]]
        param_name = key[len(match) + 1:]
        if param_name == "enabled":  # --set post.boundary.enabled=false switches a stage off
            entry["enabled"] = value
            continue
        spec = all_stages().get(entry.get("stage"))
        if (spec is not None and param_name in spec.params.model_fields and isinstance(value, str)
                and path_role(spec.params, param_name) in ("input", "input_location")):
            value = os.path.abspath(os.path.expanduser(value))
        if not isinstance(entry.get("params"), dict):
            entry["params"] = {}
        entry["params"][param_name] = value
    return data


def _format_pydantic_error(err: dict, model: type[StageParams]) -> tuple[str | None, str]:
    """(field, message) for one pydantic error, in our words."""
    loc = [str(p) for p in err.get("loc", ())]
    fieldname = loc[0] if loc else None
    kind = err.get("type", "")
    value = err.get("input")
    if kind == "extra_forbidden":
        return fieldname, f"unknown param {fieldname!r}{did_you_mean(fieldname, model.model_fields)}"
    if kind == "missing":
        return fieldname, "required param is missing"
    msg = err.get("msg", "invalid value")
    msg = msg.removeprefix("Value error, ")
    if fieldname is None:
        return None, msg
    annotation = model.model_fields[fieldname].annotation if fieldname in model.model_fields else None
    type_name = getattr(annotation, "__name__", None) or str(annotation).replace("typing.", "")
    if kind in ("literal_error", "enum"):  # the message already lists the options
        return fieldname, f"{msg[0].lower()}{msg[1:]} (got {value!r})"
    if kind.endswith("_type"):
        return fieldname, f"{msg[0].lower()}{msg[1:]} (got {value!r}; expected {type_name})"
    return fieldname, f"{msg[0].lower()}{msg[1:]} (got {value!r})"


def _resolve(path: str, base: Path) -> str:
    p = Path(os.path.expanduser(path))
    return os.path.normpath(p if p.is_absolute() else (base / p))


def validate_config(data: dict, *, source: str = "<dict>", base_dir: str | Path | None = None,
                    text: str | None = None, check_files: bool = True,
                    output_dir: str | Path | None = None, cache_dir: str | Path | None = None
                    ) -> PipelineConfig:
    """Validate a raw config mapping; raise ConfigError listing every problem, one per line."""
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    lines = _Lines(text)
    problems: list[str] = []

    def where(*path: Any) -> str:
        line = lines.get(*path)
        return f"{source}:{line}" if line is not None and source != "<dict>" else source

    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a config must be a mapping with a 'stages' list")
    for key in data:
        if key not in TOP_LEVEL_KEYS:
            problems.append(f"{where(key)}: unknown top-level key {key!r}{did_you_mean(key, TOP_LEVEL_KEYS)}")
    raw_stages = data.get("stages")
    if not isinstance(raw_stages, list) or not raw_stages:
        problems.append(f"{where('stages')}: 'stages' must be a non-empty list of {{stage: ..., params: ...}}")
        raise ConfigError("\n".join(problems))

    out_value = output_dir if output_dir is not None else data.get("output_dir", "out")
    if not isinstance(out_value, str | os.PathLike):
        problems.append(f"{where('output_dir')}: 'output_dir' must be a path (got {out_value!r})")
        out_value = "out"
    out_dir = Path(_resolve(str(out_value), Path.cwd() if output_dir is not None else base))
    cache_value = cache_dir if cache_dir is not None else data.get("cache_dir")
    cache_path = None
    if cache_value is not None:
        if not isinstance(cache_value, str | os.PathLike):
            problems.append(f"{where('cache_dir')}: 'cache_dir' must be a path (got {cache_value!r})")
        else:
            cache_path = Path(_resolve(str(cache_value), Path.cwd() if cache_dir is not None else base))

    registry = all_stages()
    produced: dict[str, str] = {}  # kind → latest stage name producing it
    producers: dict[str, tuple[str, ...]] = {}  # stage name → kinds it produces
    validated: list[StageConfig] = []
    for i, entry in enumerate(raw_stages):
        label = f"stage {i + 1}"
        if not isinstance(entry, dict):
            problems.append(f"{where('stages', i)}: {label}: must be a mapping {{stage: ..., params: ...}}")
            continue
        for key in entry:
            if key not in STAGE_KEYS:
                problems.append(f"{where('stages', i, key)}: {label}: unknown key {key!r}"
                                f"{did_you_mean(key, STAGE_KEYS)}")
        stage_type = entry.get("stage")
        if not isinstance(stage_type, str):
            problems.append(f"{where('stages', i)}: {label}: missing 'stage' (a registered stage name)")
            continue
        if stage_type not in registry:
            problems.append(f"{where('stages', i, 'stage')}: {label}: unknown stage {stage_type!r}"
                            f"{did_you_mean(stage_type, registry)}")
            continue
        spec = registry[stage_type]
        name = entry.get("name", stage_type)
        if not isinstance(name, str) or not name:
            problems.append(f"{where('stages', i, 'name')}: {label} '{stage_type}': 'name' must be a string")
            name = stage_type
        enabled = entry.get("enabled", True)
        if not isinstance(enabled, bool):
            problems.append(f"{where('stages', i, 'enabled')}: {label} '{stage_type}': 'enabled' must be true or "
                            f"false (got {enabled!r})")
            enabled = True
        if name in producers:
            problems.append(f"{where('stages', i)}: {label} '{stage_type}': duplicate stage name {name!r}; "
                            "give each one a distinct 'name'")
        prefix = f"{label} '{name}'" if name == stage_type else f"{label} '{name}' ({stage_type})"

        params = entry.get("params") or {}
        if not isinstance(params, dict):
            problems.append(f"{where('stages', i, 'params')}: {prefix}: 'params' must be a mapping")
            params = {}
        params = dict(params)
        model = spec.params
        for key, info in model.model_fields.items():
            role = path_role(model, key)
            if role == "output" and key not in params and isinstance(info.default, str):
                params[key] = info.default  # a default output path is relative to output_dir too
            value = params.get(key)
            if isinstance(value, str) and role in ("input", "input_location"):
                params[key] = _resolve(value, base)
            elif isinstance(value, str) and role == "output":
                params[key] = _resolve(value, out_dir)
        try:
            validated_params = model(**params)
        except ValidationError as exc:
            for err in exc.errors():
                fieldname, msg = _format_pydantic_error(err, model)
                at = where("stages", i, "params", fieldname) if fieldname else where("stages", i, "params")
                pname = f": param '{fieldname}'" if fieldname and err.get("type") != "extra_forbidden" else ""
                problems.append(f"{at}: {prefix}{pname}: {msg}")
            validated_params = None
        except TypeError as exc:  # e.g. a non-string key
            problems.append(f"{where('stages', i, 'params')}: {prefix}: {exc}")
            validated_params = None
        if validated_params is not None and check_files:
            for fname in model.model_fields:
                value = getattr(validated_params, fname)
                role = path_role(model, fname)
                if role == "input" and value is not None and not Path(value).is_file():
                    problems.append(f"{where('stages', i, 'params', fname)}: {prefix}: param '{fname}': "
                                    f"input file not found: {value}")
                elif role == "input_location" and value is not None and not Path(value).exists():
                    problems.append(f"{where('stages', i, 'params', fname)}: {prefix}: param '{fname}': "
                                    f"input file or folder not found: {value}")

        before_wiring = len(problems)
        wiring = entry.get("inputs") or {}
        if not isinstance(wiring, dict):
            problems.append(f"{where('stages', i, 'inputs')}: {prefix}: 'inputs' must map kind → stage name")
            wiring = {}
        inputs: dict[str, str] = {}
        input_kinds: dict[str, str] = {}
        for kind, source_name in wiring.items():
            if kind not in (*spec.inputs, *spec.optional_inputs):
                accepted = (*spec.inputs, *spec.optional_inputs)
                problems.append(f"{where('stages', i, 'inputs', kind)}: {prefix}: takes no input {kind!r}"
                                f"{did_you_mean(kind, accepted)}")
            elif source_name not in producers:
                problems.append(f"{where('stages', i, 'inputs', kind)}: {prefix}: input {kind!r} names "
                                f"{source_name!r}, which is not an earlier stage{did_you_mean(source_name, producers)}")
            elif kind in producers[source_name]:
                inputs[kind] = source_name
            elif any(k in producers[source_name] for k in STANDS_IN.get(kind, ())):
                inputs[kind] = source_name
                input_kinds[kind] = next(k for k in STANDS_IN[kind] if k in producers[source_name])
            else:
                problems.append(f"{where('stages', i, 'inputs', kind)}: {prefix}: stage {source_name!r} "
                                f"produces {', '.join(producers[source_name]) or 'nothing'}, not {kind!r}")
        for kind in spec.inputs:
            if kind in inputs:
                continue
            if kind in produced:
                inputs[kind] = produced[kind]
            else:
                makers = sorted(s for s, sp in registry.items() if kind in sp.outputs)
                problems.append(f"{where('stages', i, 'stage')}: {prefix}: needs a {kind!r} input but no earlier "
                                f"stage produces one (add one of: {', '.join(makers)})")
        for kind in spec.optional_inputs:
            if kind not in inputs and kind in produced:
                inputs[kind] = produced[kind]
        if spec.needs_one_of and not any(k in inputs for k in spec.needs_one_of):
            problems.append(f"{where('stages', i, 'stage')}: {prefix}: needs one of the inputs "
                            f"{', '.join(repr(k) for k in spec.needs_one_of)} but no earlier stage produces one")
        if not enabled:  # its params are checked; its wiring does not matter, it is left out of the run
            del problems[before_wiring:]
            continue
        producers[name] = spec.outputs
        for kind in spec.outputs:
            produced[kind] = name
        if validated_params is not None:
            validated.append(StageConfig(i, name, spec, validated_params, inputs, input_kinds))

    if problems:
        raise ConfigError("\n".join(problems))
    description = data.get("description", "")
    return PipelineConfig(source, base, out_dir, cache_path, tuple(validated),
                          description if isinstance(description, str) else "", data)


def load_config(config: str | Path | dict, *, overrides: list[str] | tuple[str, ...] = (),
                check_files: bool = True, output_dir: str | Path | None = None,
                cache_dir: str | Path | None = None) -> PipelineConfig:
    """Load and validate a config file (paths relative to it) or a dict (paths relative to the cwd)."""
    if isinstance(config, dict):
        data, text, source, base = config, None, "<dict>", Path.cwd()
    else:
        data, text = read_config_file(config)
        source, base = str(config), Path(config).resolve().parent
    if overrides:
        data = apply_overrides(data, overrides)
    return validate_config(data, source=source, base_dir=base, text=text, check_files=check_files,
                           output_dir=output_dir, cache_dir=cache_dir)

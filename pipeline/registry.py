"""The stage registry: namespaced names → (params model, run function, version, wiring).

A stage is a frozen, validated params model plus a pure ``run(inputs, params) -> outputs``:

>>> @stage("post.example", version=1, params=ExampleParams, inputs=("counters",),
...        outputs=("probability",), description="What it does, in one line")
... def run_example(inputs, params): ...

``inputs`` and ``outputs`` name artifact kinds (``cloud``, ``counters``, ``probability``, ``ternary``,
``files``); the runner hands each stage the latest artifact of each kind it needs, or the one of a
named earlier stage when the config says so.
"""

from __future__ import annotations

import difflib
import importlib
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from .errors import ConfigError

# Artifact kinds a stage may consume or produce.
KINDS = ("cloud", "counters", "probability", "ternary", "files", "depth", "scans", "reference")
#: an input of the key's kind may be wired explicitly (``inputs: {reference: stage}``) to a stage that
#: produces one of these kinds instead: any ternary map can serve as the reference of a comparison, and
#: a reference (ground truth) can be exported or drawn like any ternary map
STANDS_IN = {"reference": ("ternary",), "ternary": ("reference",)}


class StageParams(BaseModel):
    """Base of every stage's params: frozen, strict about types, unknown keys are errors."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, validate_default=True)


class _PathRole:
    def __init__(self, role: str) -> None:
        self.role = role

    def __repr__(self) -> str:
        return f"PathRole({self.role})"


#: A param that names a data file read by the stage: resolved relative to the config file, must exist,
#: and keyed in the cache by the file's content rather than its name.
InputPath = Annotated[str, _PathRole("input")]
#: A param that names a file the stage writes: resolved relative to the run's ``output_dir``.
OutputPath = Annotated[str, _PathRole("output")]
def _vector3_from_list(value: Any) -> Any:
    if isinstance(value, list | tuple):  # YAML has no tuples; the items are still checked strictly
        if len(value) != 3:
            raise ValueError(f"must be 3 numbers x, y, z (got {len(value)})")
        return tuple(value)
    return value


#: A 3-vector param (a direction, a gravity vector), written in YAML as a list ``[x, y, z]``.
Vector3 = Annotated[tuple[float, float, float], BeforeValidator(_vector3_from_list)]
#: A param that names a data file *or folder* (a sequence of images): resolved relative to the config
#: file, must exist; a folder is keyed in the cache by its listing (names and sizes), a file by content.
InputLocation = Annotated[str, _PathRole("input_location")]


def param(default: Any = ..., *, unit: str = "", description: str = "", **constraints: Any) -> Any:
    """A params field with its unit and a one-line description (shown by ``cloudgrid stages``)."""
    extra = {"unit": unit} if unit else None
    return Field(default, description=description, json_schema_extra=extra, **constraints)


def path_role(model: type[BaseModel], name: str) -> str | None:
    """``"input"`` / ``"output"`` if field ``name`` of ``model`` is an InputPath / OutputPath."""
    info = model.model_fields[name]
    candidates = list(info.metadata)
    # an optional path (InputPath | None) keeps its marker inside the union's arguments
    for arg in typing.get_args(info.annotation):
        if typing.get_origin(arg) is Annotated:
            candidates.extend(arg.__metadata__)
    for meta in candidates:
        if isinstance(meta, _PathRole):
            return meta.role
    return None


@dataclass(frozen=True)
class StageSpec:
    name: str
    version: int
    params: type[StageParams]
    run: Callable[[dict[str, Any], StageParams], dict[str, Any]]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    description: str
    optional_inputs: tuple[str, ...] = ()
    #: sinks (exporters) write files; they always run and are never cached
    sink: bool = False
    #: at least one of these (optional) inputs must be wired
    needs_one_of: tuple[str, ...] = ()

    @property
    def family(self) -> str:
        return self.name.split(".", 1)[0]


_REGISTRY: dict[str, StageSpec] = {}
_STAGE_MODULES = ("stages.load", "stages.transform", "stages.filter", "stages.classify", "stages.grid", "stages.post",
                  "stages.export", "stages.rgbd", "stages.scan", "stages.logodds", "stages.eval",
                  "stages.scene", "stages.keypoints")


def stage(
    name: str,
    *,
    version: int,
    params: type[StageParams],
    inputs: tuple[str, ...] = (),
    outputs: tuple[str, ...] = (),
    description: str,
    optional_inputs: tuple[str, ...] = (),
    sink: bool = False,
    needs_one_of: tuple[str, ...] = (),
) -> Callable:
    """Register ``run(inputs, params) -> outputs`` as stage ``name`` (``family.name``)."""
    if "." not in name:
        raise ValueError(f"stage name must be namespaced as family.name, got {name!r}")
    for kind in (*inputs, *outputs, *optional_inputs):
        if kind not in KINDS:
            raise ValueError(f"stage {name!r}: unknown artifact kind {kind!r} (one of {KINDS})")

    def register(run: Callable) -> Callable:
        if name in _REGISTRY and _REGISTRY[name].run is not run:
            raise ValueError(f"stage {name!r} registered twice")
        _REGISTRY[name] = StageSpec(name, version, params, run, tuple(inputs), tuple(outputs),
                                    description, tuple(optional_inputs), sink, tuple(needs_one_of))
        return run

    return register


def load_builtin_stages() -> None:
    """Import the stage modules shipped with cloudgrid so that they register themselves."""
    for module in _STAGE_MODULES:
        importlib.import_module(module)


FAMILY_ORDER = ("load", "transform", "filter", "classify", "grid", "post", "eval", "export")


def all_stages() -> dict[str, StageSpec]:
    """Every registered stage, in pipeline order (load → transform → grid → post → export)."""
    load_builtin_stages()

    def order(name: str) -> tuple:
        family = name.split(".", 1)[0]
        rank = FAMILY_ORDER.index(family) if family in FAMILY_ORDER else len(FAMILY_ORDER)
        return (rank, name)

    return {name: _REGISTRY[name] for name in sorted(_REGISTRY, key=order)}


def get_stage(name: str) -> StageSpec:
    """The stage registered as ``name``; a ConfigError with a did-you-mean otherwise."""
    stages = all_stages()
    if name not in stages:
        raise ConfigError(f"unknown stage {name!r}{did_you_mean(name, stages)}")
    return stages[name]


def did_you_mean(word: str, choices: Any) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices``, or the list of choices."""
    choices = list(choices)
    close = difflib.get_close_matches(str(word), choices, n=1, cutoff=0.6)
    if close:
        return f" (did you mean {close[0]!r}?)"
    if len(choices) <= 12:
        return f" (expected one of: {', '.join(choices)})"
    return ""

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

import importlib
import pkgutil
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError

# the params kinds live in .params; re-exported here for declarations written against the registry
from .params import (  # noqa: F401
    InputLocation,
    InputPath,
    OutputPath,
    StageParams,
    Vector3,
    param,
    path_role,
)
from .suggest import did_you_mean  # (also imported from here by the config and the batch code)

# Artifact kinds a stage may consume or produce.
KINDS = ("cloud", "counters", "probability", "ternary", "files", "depth", "scans", "reference")
#: an input of the key's kind may be wired explicitly (``inputs: {reference: stage}``) to a stage that
#: produces one of these kinds instead: any ternary map can serve as the reference of a comparison, and
#: a reference (ground truth) can be exported or drawn like any ternary map
STANDS_IN = {"reference": ("ternary",), "ternary": ("reference",)}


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
    #: the data files a stage reads beyond its path params (the frames of a sequence folder, a map's
    #: sidecar): ``reads(params) -> paths``. The cache keys the stage by their content.
    reads: Callable[[Any], Iterable[str]] | None = None
    #: the module that declared it (for error messages and docs)
    module: str = ""

    @property
    def family(self) -> str:
        return self.name.split(".", 1)[0]


_REGISTRY: dict[str, StageSpec] = {}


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
    reads: Callable[[Any], Iterable[str]] | None = None,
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
                                    description, tuple(optional_inputs), sink, tuple(needs_one_of), reads,
                                    run.__module__)
        return run

    return register


ENTRY_POINT_GROUP = "cloudgrid.stages"
_loaded = False


def builtin_modules() -> list[str]:
    """The declaration modules shipped with cloudgrid: every module under ``pipeline.stages``."""
    package = importlib.import_module("pipeline.stages")
    return sorted(info.name for info in pkgutil.walk_packages(package.__path__, "pipeline.stages.")
                  if not info.ispkg)


def load_builtin_stages() -> None:
    """Import the built-in declaration modules, then every ``cloudgrid.stages`` entry point, so that
    their stages register themselves (once per process)."""
    global _loaded
    if _loaded:
        return
    from .stage_catalogue import plugins_may_be_installed

    for module in builtin_modules():
        importlib.import_module(module)
    # importlib.metadata (~50-90 ms to import and scan) only when some distribution may declare the group
    entries = () if not plugins_may_be_installed() else _entry_points()
    for entry in entries:
        try:
            entry.load()
        except Exception as exc:  # a broken plug-in must say which one it is
            raise ConfigError(f"stage plug-in {entry.name!r} ({entry.value}) failed to load: {exc}") from exc
    _loaded = True


def _entry_points() -> Iterable[Any]:
    from importlib import metadata

    return metadata.entry_points(group=ENTRY_POINT_GROUP)


FAMILY_ORDER = ("load", "transform", "filter", "classify", "grid", "post", "eval", "export")


def _order(name: str) -> tuple:
    family = name.split(".", 1)[0]
    rank = FAMILY_ORDER.index(family) if family in FAMILY_ORDER else len(FAMILY_ORDER)
    return (rank, name)


def registered_stages() -> dict[str, StageSpec]:
    """Every stage, with every built-in declaration module and plug-in imported, in pipeline order."""
    load_builtin_stages()
    return {name: _REGISTRY[name] for name in sorted(_REGISTRY, key=_order)}


class _StageTable(Mapping):
    """:func:`all_stages` while the generated catalogue (pipeline/stage_catalogue.py) is current: the names
    come from it, and a stage's declaration module is imported when the stage itself is looked up, so that
    validating a config imports only the declarations it uses. Iterating over the values imports them all.
    Stages registered in this process beyond the catalogue's (a test's) are listed too."""

    def __init__(self, names: list[str], modules: dict[str, str]) -> None:
        self._order, self._modules = list(names), dict(modules)

    def _names(self) -> list[str]:
        extra = [n for n in _REGISTRY if n not in self._modules]
        return sorted([*self._order, *extra], key=_order) if extra else list(self._order)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._modules or name in _REGISTRY

    def __getitem__(self, name: str) -> StageSpec:
        if name not in _REGISTRY and name in self._modules:
            importlib.import_module(self._modules[name])
            if name not in _REGISTRY:  # (a catalogue that misplaced it: everything, then)
                load_builtin_stages()
        return _REGISTRY[name]


_table: _StageTable | None = None


def all_stages() -> Mapping[str, StageSpec]:
    """Every registered stage, in pipeline order (load → transform → grid → post → export): a mapping
    that imports a declaration module when one of its stages is looked up (see :class:`_StageTable`),
    or, without a current catalogue or with plug-ins installed, a dict of them all imported."""
    global _table
    if _table is None and not _loaded:
        from .stage_catalogue import load_catalogue

        catalogue = load_catalogue()
        if catalogue is not None and isinstance(catalogue.get("modules"), dict):
            _table = _StageTable(catalogue["names"], catalogue["modules"])
    if _table is not None and not _loaded:
        return _table
    return registered_stages()


def get_stage(name: str) -> StageSpec:
    """The stage registered as ``name``; a ConfigError with a did-you-mean otherwise."""
    stages = all_stages()
    if name not in stages:
        raise ConfigError(f"unknown stage {name!r}{did_you_mean(name, stages)}")
    return stages[name]

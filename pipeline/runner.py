"""Run a validated pipeline: each stage computed or taken from the cache, with its time printed."""

from __future__ import annotations

import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stages.memory import memory_limit

from .cache import Cache, default_cache_dir, key_material, stage_key
from .config import PipelineConfig, StageConfig, load_config
from .errors import StageError, as_stage_error
from .gc_policy import fewer_collections
from .memory_guard import check_grid_memory
from .registry import path_role
from .staging import Staging, disk_error


@dataclass
class StageRecord:
    """What happened to one stage in a run."""

    name: str
    stage: str
    status: str  # "computed", "cached" or "written" (sinks)
    seconds: float
    key: str
    report: dict = field(default_factory=dict)


@dataclass
class RunResult:
    """The outputs of every stage (``result["grid.counters"]["counters"]``) and what each one did."""

    config: PipelineConfig
    outputs: dict[str, dict[str, Any]]
    records: list[StageRecord]

    def __getitem__(self, stage_name: str) -> dict[str, Any]:
        return self.outputs[stage_name]

    def last(self, kind: str) -> Any:
        """The artifact of ``kind`` produced by the last stage that made one."""
        for record in reversed(self.records):
            if kind in self.outputs[record.name]:
                return self.outputs[record.name][kind]
        raise KeyError(kind)

    @property
    def files(self) -> list[str]:
        paths: list[str] = []
        for record in self.records:
            fileset = self.outputs[record.name].get("files")
            if fileset is not None:
                paths.extend(fileset.paths.values())
        return paths


def _format_report(report: dict) -> str:
    parts = []
    for k, v in report.items():
        parts.append(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}")
    return " ".join(parts)


def run_stage(sc: StageConfig, outputs: dict[str, dict[str, Any]], keys: dict[str, str], cache: Cache | None,
              *, force: bool = False) -> tuple[dict[str, Any], str, str]:
    """Compute one configured stage, or take it from the cache: ``(outputs, status, key)``.

    ``outputs`` and ``keys`` hold what the earlier stages made; the stage's cache key is made of its name,
    version, params (input files by content) and its inputs' keys. Library errors come back as one-line
    errors naming the configured stage (:class:`StageError`).
    """
    spec = sc.spec
    input_keys = {kind: keys[src] for kind, src in sc.inputs.items()}
    material = key_material(spec, sc.params, input_keys)
    key = stage_key(material)
    if cache is not None and not force and not spec.sink:
        result = cache.load(sc.name, key)
        if result is not None:
            return result, "cached", key
    inputs = {kind: outputs[src][sc.input_kinds.get(kind, kind)] for kind, src in sc.inputs.items()}
    try:
        check_grid_memory(spec.name, sc.params, inputs)  # refuse a grid that would not fit, before allocating it
        result = spec.run(inputs, sc.params)
    except Exception as exc:
        error = as_stage_error(sc.name, exc)
        if error is None or error is exc:
            raise
        raise error from exc
    missing = [k for k in spec.outputs if k not in result]
    if missing:
        raise StageError(sc.name, f"produced no {', '.join(missing)} (a bug in the stage)")
    if spec.sink:
        return result, "written", key
    if cache is not None:
        try:
            cache.store(sc.name, key, result, material)
        except OSError as exc:  # a full or read-only cache must not lose the run
            warnings.warn(f"could not write the cache entry of {sc.name} ({exc}); continuing", stacklevel=2)
    return result, "computed", key


def _read_files(config: PipelineConfig) -> set[str]:
    """Every file the run reads (input params and the files stages declare), resolved."""
    read: set[str] = set()
    for sc in config.stages:
        model = type(sc.params)
        for fname in model.model_fields:
            value = getattr(sc.params, fname)
            if value is not None and path_role(model, fname) in ("input", "input_location"):
                read.add(os.path.realpath(value))
        if sc.spec.reads is not None:
            read.update(os.path.realpath(p) for p in sc.spec.reads(sc.params))
    return read


def run_pipeline(config: PipelineConfig, *, force: bool = False, use_cache: bool = True,
                 echo: Callable[[str], None] | None = print) -> RunResult:
    """Run ``config``. ``force`` recomputes every stage (and refreshes the cache).

    All or nothing: the sinks write into a staging folder inside ``output_dir``, moved into place when every
    stage succeeded; a failed run leaves none of its files. Grids are refused above ``config.max_memory``.
    """
    staging = Staging(config.output_dir)
    try:
        with memory_limit(config.max_memory), fewer_collections():
            result = _run_stages(config, staging, force=force, use_cache=use_cache, echo=echo)
        staging.commit(_read_files(config))
    except BaseException:
        staging.abort()
        raise
    return result


def _run_stages(config: PipelineConfig, staging: Staging, *, force: bool, use_cache: bool,
                echo: Callable[[str], None] | None) -> RunResult:
    cache = Cache(config.cache_dir or default_cache_dir(), background=True) if use_cache else None
    try:
        return _stage_loop(config, staging, cache, force=force, echo=echo)
    finally:
        for name, exc in cache.wait() if cache is not None else ():  # the sidecars hashed in the background
            warnings.warn(f"could not write the cache entry of {name} ({exc}); continuing", stacklevel=2)


def _stage_loop(config: PipelineConfig, staging: Staging, cache: Cache | None, *, force: bool,
                echo: Callable[[str], None] | None) -> RunResult:
    outputs: dict[str, dict[str, Any]] = {}
    keys: dict[str, str] = {}
    records: list[StageRecord] = []
    n = len(config.stages)
    width = max(len(s.name) for s in config.stages)
    if echo:
        echo(f"cloudgrid: {config.source} → {config.output_dir}")
    for position, sc in enumerate(config.stages, 1):
        start = time.perf_counter()
        staged = staging.redirect(sc)
        try:
            result, status, key = run_stage(staged, outputs, keys, cache, force=force)
        except OSError as exc:  # a full disk, a read-only folder, a folder where a file should be
            raise disk_error(staged, exc, staging) from None
        result = staging.final_result(result)
        seconds = time.perf_counter() - start
        report = dict(result.get("report") or {})
        if sc.spec.sink and "files" in result:
            report = {**report, **{role: _relative(p) for role, p in result["files"].paths.items()}}
        outputs[sc.name] = result
        keys[sc.name] = key
        records.append(StageRecord(sc.name, sc.spec.name, status, seconds, key, report))
        if echo:
            counter = f"[{position:>{len(str(n))}}/{n}]"
            echo(f"  {counter} {sc.name:<{width}}  {status:<8} {seconds:7.2f} s  {_format_report(report)}".rstrip())
    if echo:
        echo(f"  done in {sum(r.seconds for r in records):.2f} s")
    return RunResult(config, outputs, records)


def metrics_table(result: RunResult) -> str | None:
    """A Markdown table of every ``eval.compare`` stage's metrics in a run (None if there is none)."""
    rows = [r for r in result.records if r.stage == "eval.compare"]
    if not rows:
        return None
    from stages.eval.metrics import REPORTED_METRICS

    lines = ["| comparison | " + " | ".join(REPORTED_METRICS) + " |",
             "|---|" + "---|" * len(REPORTED_METRICS)]
    for r in rows:
        values = [r.report.get(k) for k in REPORTED_METRICS]
        cells = [f"{v:.3f}" if isinstance(v, float) else str(v) for v in values]
        lines.append(f"| {r.name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _relative(path: str) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def run(config: str | Path | dict, *, overrides: list[str] | tuple[str, ...] = (), force: bool = False,
        use_cache: bool = True, output_dir: str | Path | None = None, cache_dir: str | Path | None = None,
        echo: Callable[[str], None] | None = None) -> RunResult:
    """Validate and run a pipeline config (a YAML path or a dict); returns every stage's outputs.

    >>> result = run("configs/kitti00.yaml")                     # doctest: +SKIP
    >>> result["grid.counters"]["counters"].visit.shape          # doctest: +SKIP
    (600, 540)
    """
    cfg = load_config(config, overrides=overrides, output_dir=output_dir, cache_dir=cache_dir)
    return run_pipeline(cfg, force=force, use_cache=use_cache, echo=echo)


def eprint(text: str) -> None:
    print(text, file=sys.stderr)

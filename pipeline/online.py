"""``cloudgrid online``: replay a pipeline's keyframes as a stream into an incremental map.

The stages before the config's ``grid.counters`` run as in batch (cached); the grid stage's params set
up a :class:`stages.online.IncrementalMapper`, which integrates the keyframes one at a time; the
stages downstream of the grid stage turn the mapper's counters into maps, each run by the runner's own
:func:`pipeline.runner.run_stage` (errors worded as in batch), never cached. The algorithm is
:mod:`stages.online`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from stages.grid import fixed_geometry
from stages.io.files import atomic_write_text
from stages.model import CounterGrid, PointMap
from stages.online import IncrementalMapper, replay

from .config import PipelineConfig, StageConfig
from .runner import RunResult, _read_files, run_pipeline, run_stage
from .staging import Staging, disk_error


def _split_at_grid(cfg: PipelineConfig) -> tuple[tuple[StageConfig, ...], StageConfig, tuple[StageConfig, ...]]:
    """The stages before the first ``grid.counters``, that stage, and the stages after it."""
    for k, sc in enumerate(cfg.stages):
        if sc.spec.name == "grid.counters":
            return cfg.stages[:k], sc, cfg.stages[k + 1:]
    raise ValueError("the config has no grid.counters stage to run online")


def _downstream(later: tuple[StageConfig, ...], grid_name: str, available: set[str], *,
                snapshot_path: Path | None = None) -> tuple[StageConfig, ...]:
    """The stages of ``later`` downstream of the grid stage whose inputs are all made (``available``: the
    stages before it, by name); stages of other branches are left out. With ``snapshot_path`` only the
    map_server export of the sinks is kept, writing there."""
    available = {*available, grid_name}
    downstream = {grid_name}
    chosen = []
    for sc in later:
        sources = set(sc.inputs.values())
        if not (sources & downstream) or not sources <= available:
            continue
        if sc.spec.sink and snapshot_path is not None and sc.spec.name != "export.map_server":
            continue
        if snapshot_path is not None and sc.spec.name == "export.map_server":
            sc = dataclasses.replace(sc, params=sc.params.model_copy(update={"path": str(snapshot_path)}))
        chosen.append(sc)
        available.add(sc.name)
        downstream.add(sc.name)
    return tuple(chosen)


def _maps_from_counters(counters: CounterGrid, grid_name: str, later: tuple[StageConfig, ...], upstream: RunResult,
                        output_dir: Path, read_files: set[str], *, snapshot_path: Path | None = None) -> dict:
    """Run the stages downstream of the grid stage on ``counters``, one by one through the runner's
    :func:`run_stage` without a cache (``upstream``: the run of the stages before it), their files staged
    in ``output_dir`` and moved into place together when all are written (none may overwrite one of
    ``read_files``). Returns the outputs by stage name."""
    outputs = {**upstream.outputs, grid_name: {"counters": counters}}
    # the grid's key is a placeholder, not of the counters' content: nothing downstream may be cached
    keys = {**{r.name: r.key for r in upstream.records}, grid_name: "online"}
    # all or nothing, as a batch run: the sinks write into a staging folder, moved into place at the end
    staging = Staging(output_dir)
    try:
        for sc in _downstream(later, grid_name, set(upstream.outputs), snapshot_path=snapshot_path):
            staged = staging.redirect(sc)
            try:
                result, _, keys[sc.name] = run_stage(staged, outputs, keys, None)
            except OSError as exc:  # a full disk, a read-only folder
                raise disk_error(staged, exc, staging) from None
            outputs[sc.name] = staging.final_result(result)
        staging.commit(read_files)
    except BaseException:
        staging.abort()
        raise
    return outputs


def check_online_grid(grid_stage: StageConfig) -> None:
    """Refuse grid params the incremental mapper cannot honour, before anything runs: it casts footprint
    rays (every Bresenham cell of a ray), so a map made online with band or column free space would
    silently differ from the batch map. ``free_margin`` is a step on the counters and is applied online."""
    free_space = grid_stage.params.free_space
    if free_space != "footprint":
        raise ValueError(f"stage {grid_stage.name!r}: free_space {free_space!r} is not supported online (the "
                         f"incremental mapper casts footprint rays); use --set {grid_stage.name}.free_space=footprint "
                         f"or `cloudgrid run`")


def _with_free_margin(counters: CounterGrid, cloud: PointMap, grid_stage: StageConfig) -> CounterGrid:
    """The mapper's counters with the grid stage's ``free_margin`` applied, as a batch run applies it."""
    if grid_stage.params.free_margin <= 0:
        return counters
    from .stages.grid import _free_margin

    return _free_margin(cloud, counters, grid_stage.params, {})[0]


def _mapper(grid_stage: StageConfig, *, rebuild_every: int, pose_tolerance: float) -> IncrementalMapper:
    """An incremental mapper set up as the grid stage's params say."""
    p = grid_stage.params
    geometry = None
    if p.extent == "fixed":
        geometry = fixed_geometry(p.x_min, p.x_max, p.y_min, p.y_max, p.resolution)
    return IncrementalMapper(resolution=p.resolution, geometry=geometry, padding=p.padding,
                             local=p.local_counters, ground_rays=p.ground_rays, pose_tolerance=pose_tolerance,
                             rebuild_every=rebuild_every)


def _replay(cloud: PointMap, mapper: IncrementalMapper, *, snapshot_every: int, online_dir: Path,
            snapshot: Callable[[Path], None], echo: Callable[[str], None] | None) -> tuple[list[float], list[str]]:
    """Feed every keyframe to ``mapper``, writing a snapshot every ``snapshot_every`` keyframes and at the
    end. Returns the latencies (seconds) and the rows of ``latency.csv``."""
    latencies, rows = [], ["index,time,seconds,rebuilt,grew"]
    window: list[float] = []
    marks: list[str] = []
    for update in replay(cloud, mapper):
        latencies.append(update.seconds)
        window.append(update.seconds)
        rows.append(f"{update.index},{mapper.keyframes[-1].time!r},{update.seconds:.6f},{int(update.rebuilt)},"
                    f"{int(update.grew)}")
        if update.rebuilt:
            marks.append(f"REBUILD at keyframe {update.index + 1}")
        n = update.index + 1
        if snapshot_every and (n % snapshot_every == 0 or n == cloud.n_frames):
            path = online_dir / f"snapshot_{n:06d}.yaml"
            snapshot(path)
            if echo:
                w = np.array(window) * 1e3
                echo(f"    keyframe {n:>6}/{cloud.n_frames}  latency median {np.median(w):.2f} ms, "
                     f"p95 {np.percentile(w, 95):.2f} ms, max {w.max():.2f} ms  {'; '.join(marks)}".rstrip()
                     + f"  → {path.name}")
            window, marks = [], []
    return latencies, rows


def run_online(cfg: PipelineConfig, *, snapshot_every: int = 100, rebuild_every: int = 0,
               pose_tolerance: float = 0.05, echo: Callable[[str], None] | None = print) -> dict:
    """Replay the keyframes of a pipeline config through an :class:`IncrementalMapper`.

    The stages before ``grid.counters`` run as in batch (cached); its params set up the mapper; the
    stages downstream of it (other branches are left out) turn the counters into maps: every
    ``snapshot_every`` keyframes a map_server snapshot ``online/snapshot_<k>.yaml``, and at the end the
    config's own outputs. Per-keyframe latencies go to ``online/latency.csv``. Returns summary
    statistics.
    """
    before, grid_stage, later = _split_at_grid(cfg)
    check_online_grid(grid_stage)
    result = run_pipeline(dataclasses.replace(cfg, stages=before), echo=echo)
    cloud: PointMap = result.last("cloud")
    mapper = _mapper(grid_stage, rebuild_every=rebuild_every, pose_tolerance=pose_tolerance)
    online_dir = cfg.output_dir / "online"
    online_dir.mkdir(parents=True, exist_ok=True)
    if echo:
        echo(f"  online: replaying {cloud.n_frames} keyframes (snapshot every {snapshot_every}, "
             f"rebuild every {rebuild_every or 'never'})")

    read = _read_files(cfg)

    def snapshot(path: Path) -> None:
        _maps_from_counters(_with_free_margin(mapper.counters(), cloud, grid_stage), grid_stage.name, later, result,
                            online_dir, read, snapshot_path=path)

    latencies, rows = _replay(cloud, mapper, snapshot_every=snapshot_every, online_dir=online_dir,
                              snapshot=snapshot, echo=echo)
    atomic_write_text(online_dir / "latency.csv", "\n".join(rows) + "\n")
    start = time.perf_counter()
    mapper.rebuild(count=False)
    rebuild_seconds = time.perf_counter() - start
    board = _maps_from_counters(_with_free_margin(mapper.counters(), cloud, grid_stage), grid_stage.name, later, result,
                                cfg.output_dir, read)
    lat = np.array(latencies) * 1e3
    stats = {"keyframes": len(latencies), "median_ms": float(np.median(lat)), "p95_ms": float(np.percentile(lat, 95)),
             "max_ms": float(lat.max()), "rebuilds": mapper.rebuilds, "full_rebuild_s": rebuild_seconds}
    if echo:
        echo(f"  online: {stats['keyframes']} keyframes, latency median {stats['median_ms']:.2f} ms, "
             f"p95 {stats['p95_ms']:.2f} ms; {stats['rebuilds']} rebuilds; a full rebuild takes "
             f"{rebuild_seconds:.3f} s")
    stats["board"] = board
    stats["mapper"] = mapper
    return stats

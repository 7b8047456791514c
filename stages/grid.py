"""``grid.*`` stages: project observations to the ground plane and ray-cast them into counters.

Plain functions: :func:`auto_geometry`, :func:`fixed_geometry`, :func:`cast_counters` (the compiled
Bresenham kernel of :mod:`stages.raycast`) and :func:`count_observations` (a PointMap →
:class:`~stages.types.CounterGrid`).
"""

from __future__ import annotations

import math
import os
from typing import Literal

import numba
import numpy as np
from pydantic import model_validator

from pipeline.errors import StageError
from pipeline.progress import progress_enabled, track
from pipeline.registry import StageParams, param, stage

from .raycast import END_VISIT, RAY_HIT, RAY_PASS, cast_frames_parallel
from .types import GROUND, IGNORED, OBSTACLE, CounterGrid, GridGeometry, PointMap

# TBB is often too old where pip installs numba; prefer OpenMP, then numba's own work queue
numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

MAX_CELLS = 400_000_000  # refuse grids that would not fit in memory (int32 counters, x2, per thread)


def fixed_geometry(x_min: float, x_max: float, y_min: float, y_max: float, resolution: float) -> GridGeometry:
    """Grid covering ``[x_min, x_max] × [y_min, y_max]`` (map units) with cells of ``resolution``."""
    if not (x_max > x_min and y_max > y_min):
        raise ValueError(f"empty extent x[{x_min}, {x_max}] y[{y_min}, {y_max}]")
    width = max(1, math.ceil((x_max - x_min) / resolution - 1e-9))
    height = max(1, math.ceil((y_max - y_min) / resolution - 1e-9))
    return GridGeometry(float(x_min), float(y_min), float(resolution), int(width), int(height))


def auto_geometry(xy: np.ndarray, resolution: float, padding: float) -> GridGeometry:
    """Grid over the bounds of ``xy`` (N, 2) plus ``padding`` on every side, snapped to whole cells."""
    if xy.size == 0:
        raise ValueError("no points to take the bounds of")
    lo = np.floor((xy.min(axis=0) - padding) / resolution) * resolution
    hi = np.ceil((xy.max(axis=0) + padding) / resolution) * resolution
    hi = np.maximum(hi, lo + resolution)
    return fixed_geometry(lo[0], hi[0], lo[1], hi[1], resolution)


def default_threads() -> int:
    """Threads for the kernel: ``CLOUDGRID_THREADS`` or numba's thread count."""
    return max(1, int(os.environ.get("CLOUDGRID_THREADS", numba.config.NUMBA_NUM_THREADS)))


def cast_counters(origin_cells: np.ndarray, indptr: np.ndarray, end_cells: np.ndarray, end_kind: np.ndarray,
                  *, width: int, height: int, local: bool = True, threads: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Bresenham ray casting of frames' observations into visit/occupied counters.

    Parameters
    ----------
    origin_cells : (F, 2) int
        Cell ``(ix, iy)`` of each frame's sensor; may lie outside the grid (its ray is then clipped).
    indptr : (F + 1,) int
        Observations of frame ``f`` are ``end_cells[indptr[f]:indptr[f + 1]]``.
    end_cells : (E, 2) int
        Cell of each observed point; **must lie inside the grid**.
    end_kind : (E,) uint8
        :data:`RAY_HIT` (obstacle), :data:`RAY_PASS` (ground, ray visits only) or :data:`END_VISIT`
        (ground, a visit at its own cell only).
    width, height : int
        Grid size in cells.
    local : bool
        Local counters: within one frame a cell gets at most one visit and one occupied vote (occupied
        wins over a ray passing through), so far points cannot clear nearer collinear obstacles.
    threads : int, optional
        Frames are split into this many contiguous chunks with their own counters, summed at the end.

    Returns
    -------
    visit, occupied : (height, width) int32
        Counter arrays, row 0 = bottom (y = origin_y).
    """
    origin_cells = np.ascontiguousarray(origin_cells, np.int64)
    end_cells = np.ascontiguousarray(end_cells, np.int64)
    end_kind = np.ascontiguousarray(end_kind, np.uint8)
    indptr = np.ascontiguousarray(indptr, np.int64)
    if end_cells.size and ((end_cells[:, 0] < 0).any() or (end_cells[:, 0] >= width).any()
                           or (end_cells[:, 1] < 0).any() or (end_cells[:, 1] >= height).any()):
        raise ValueError("end_cells must lie inside the grid")
    if len(indptr) != len(origin_cells) + 1 or indptr[-1] != len(end_cells):
        raise ValueError("indptr does not match origin_cells / end_cells")
    threads = default_threads() if threads is None else max(1, int(threads))
    n_chunks = max(1, min(threads, len(origin_cells)))
    return cast_frames_parallel(origin_cells, indptr, end_cells, end_kind, int(width), int(height), bool(local),
                                n_chunks)


def count_observations(cloud: PointMap, geometry: GridGeometry, *, local: bool = True,
                       ground_rays: bool = True, threads: int | None = None,
                       progress: bool = False) -> tuple[CounterGrid, dict]:
    """Ray-cast every (frame, observed point) pair of a z-up ``cloud`` into a :class:`CounterGrid`.

    Obstacle points add visits along their ray and an occupied vote at their cell; ground points add
    visits only (along their ray when ``ground_rays``, else at their own cell only); ignored points and
    points outside the grid are skipped.

    Returns
    -------
    counters : CounterGrid
    report : dict
        ``rays`` cast and ``skipped_outside`` observations whose point falls outside the grid.
    """
    if geometry.width * geometry.height > MAX_CELLS:
        raise ValueError(f"grid of {geometry.width}x{geometry.height} cells is too large "
                         f"(max {MAX_CELLS}); raise the resolution or shrink the extent")
    point_cells = geometry.cell_of(cloud.points[:, :2])
    origin_cells = geometry.cell_of(cloud.frame_position[:, :2])
    cls = cloud.point_class[cloud.obs_point]
    cells = point_cells[cloud.obs_point]
    inside = geometry.inside(cells)
    keep = inside & (cls != IGNORED)
    frames = cloud.obs_frame[keep]
    cells = cells[keep]
    ground_kind = RAY_PASS if ground_rays else END_VISIT
    kind = np.where(cls[keep] == GROUND, ground_kind, RAY_HIT).astype(np.uint8)
    counts = np.bincount(frames, minlength=cloud.n_frames)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    visit = np.zeros(geometry.shape, np.int32)
    occupied = np.zeros(geometry.shape, np.int32)
    # batches of frames, so that long runs can show progress; local stamps never span frames
    n_batches = 1 if not (progress and progress_enabled()) else min(50, max(1, cloud.n_frames // 20))
    bounds = np.linspace(0, cloud.n_frames, n_batches + 1).astype(np.int64)
    for b in track(range(n_batches), total=n_batches, description="ray casting", enabled=progress):
        f0, f1 = bounds[b], bounds[b + 1]
        e0, e1 = indptr[f0], indptr[f1]
        v, o = cast_counters(origin_cells[f0:f1], indptr[f0:f1 + 1] - e0, cells[e0:e1], kind[e0:e1],
                             width=geometry.width, height=geometry.height, local=local, threads=threads)
        visit += v
        occupied += o
    counters = CounterGrid(geometry, visit, occupied, cloud.frame_position[:, :2].copy())
    report = {"rays": int(keep.sum()), "skipped_outside": int((~inside & (cls != IGNORED)).sum()),
              "grid": f"{geometry.width}x{geometry.height}"}
    return counters, report


class CountersParams(StageParams):
    resolution: float = param(0.1, unit="units/cell", gt=0,
                              description="cell size (m per cell for metric maps; 1/scale_factor of the source)")
    extent: Literal["auto", "fixed"] = param(
        "auto", description="'auto': bounds of keyframes and observed points + padding; 'fixed': x/y min/max")
    padding: float = param(1.0, unit="units", ge=0, description="margin around the automatic bounds")
    x_min: float | None = param(None, unit="units", description="fixed extent (map x = world x)")
    x_max: float | None = param(None, unit="units", description="fixed extent")
    y_min: float | None = param(None, unit="units", description="fixed extent (ORB-SLAM: map y = world z)")
    y_max: float | None = param(None, unit="units", description="fixed extent")
    local_counters: bool = param(True, description="at most one vote per cell per keyframe, occupied wins")
    ground_rays: bool = param(True, description="ground points also clear their ray (False: visit own cell only)")
    threads: int = param(0, ge=0, le=256, description="kernel threads (0 = all cores)")

    @model_validator(mode="after")
    def _check_extent(self) -> CountersParams:
        bounds = {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max}
        if self.extent == "fixed":
            missing = [k for k, v in bounds.items() if v is None]
            if missing:
                raise ValueError(f"extent 'fixed' needs {', '.join(missing)}")
            if self.x_min >= self.x_max:
                raise ValueError(f"'x_min' ({self.x_min}) must be < 'x_max' ({self.x_max})")
            if self.y_min >= self.y_max:
                raise ValueError(f"'y_min' ({self.y_min}) must be < 'y_max' ({self.y_max})")
            cells = ((self.x_max - self.x_min) / self.resolution) * ((self.y_max - self.y_min) / self.resolution)
            if cells > MAX_CELLS:
                raise ValueError(f"'resolution' {self.resolution} gives {cells:.3g} cells (max {MAX_CELLS:.3g})")
        else:
            given = [k for k, v in bounds.items() if v is not None]
            if given:
                raise ValueError(f"{', '.join(given)} given but extent is 'auto' (set extent: fixed)")
        return self


@stage("grid.counters", version=1, params=CountersParams, inputs=("cloud",), outputs=("counters",),
       description="Bresenham ray casting of keyframe→point rays into visit/occupied counters")
def run_counters(inputs: dict, params: CountersParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    name = "grid.counters"
    if cloud.up != "+z":
        raise StageError(name, f"cloud is not in the z-up ground frame (up is {cloud.up!r}); "
                               "add a transform.ground_frame stage before it")
    if cloud.n_frames == 0:
        raise StageError(name, "cloud has no frames (empty trajectory)")
    if cloud.n_observations == 0:
        raise StageError(name, "cloud has no observations: no frame observes any point (empty cloud?)")
    if not np.isfinite(cloud.frame_position).all():
        bad = int(np.flatnonzero(~np.isfinite(cloud.frame_position).all(axis=1))[0])
        raise StageError(name, f"frame {bad} (t={cloud.frame_time[bad]}) has a non-finite position")
    if params.extent == "fixed":
        geometry = fixed_geometry(params.x_min, params.x_max, params.y_min, params.y_max, params.resolution)
    else:
        used = np.unique(cloud.obs_point[cloud.point_class[cloud.obs_point] != IGNORED])
        xy = np.vstack([cloud.frame_position[:, :2], cloud.points[used, :2]])
        geometry = auto_geometry(xy, params.resolution, params.padding)
        if geometry.width * geometry.height > MAX_CELLS:
            raise StageError(name, f"automatic extent gives {geometry.width}x{geometry.height} cells; "
                                   "raise 'resolution' or use a fixed extent")
    counters, report = count_observations(cloud, geometry, local=params.local_counters,
                                          ground_rays=params.ground_rays,
                                          threads=params.threads or None, progress=True)
    if report["rays"] == 0:
        raise StageError(name, "no observed point falls inside the grid extent "
                               f"(x[{geometry.origin_x:.3g}, ...], y[{geometry.origin_y:.3g}, ...])")
    return {"counters": counters, "report": report}


__all__ = ["END_VISIT", "GROUND", "OBSTACLE", "RAY_HIT", "RAY_PASS", "auto_geometry", "cast_counters",
           "count_observations", "fixed_geometry"]

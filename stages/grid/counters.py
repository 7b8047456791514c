"""The counter model: Bresenham ray casting of frame → point rays into visit / occupied counters.

:func:`cast_counters` is the compiled kernel on cells (:mod:`stages.grid._counter_kernels`);
:func:`count_observations` casts every observation of a z-up :class:`~stages.model.PointMap` into a
:class:`~stages.model.CounterGrid`, and :func:`counter_geometry` is the automatic extent it is cast on.
"""

from __future__ import annotations

import os

import numba
import numpy as np

from ..model import GROUND, IGNORED, CounterGrid, GridGeometry, PointMap
from ..progress import ProgressCallback, tracked
from ._counter_kernels import END_VISIT, RAY_HIT, RAY_PASS, cast_frames_parallel
from ._numba_blas import preload_blas_table
from .geometry import MAX_CELLS, auto_geometry

preload_blas_table()  # numba's first kernel load then skips `import scipy.linalg` (0.25 s)


def default_threads() -> int:
    """Threads for the kernel: ``CLOUDGRID_THREADS`` or numba's thread count.

    Returns
    -------
    int
        At least 1.

    Examples
    --------
    >>> default_threads() >= 1
    True
    """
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
        Kernel threads. Global counters: each thread counts the cells of its band of rows in one set of
        counters; local counters: each thread casts a contiguous chunk of frames into its own counters,
        summed at the end. Either way the counts are those of one thread, exactly.

    Returns
    -------
    visit, occupied : (height, width) int32
        Counter arrays (votes), row 0 = bottom (y = origin_y).

    Examples
    --------
    >>> visit, occupied = cast_counters(np.array([[0, 0]]), np.array([0, 1]), np.array([[2, 0]]),
    ...                                 np.array([RAY_HIT], np.uint8), width=3, height=1)
    >>> visit.tolist(), occupied.tolist()
    ([[1, 1, 1]], [[0, 0, 1]])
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


def counter_geometry(cloud: PointMap, *, resolution: float, padding: float) -> GridGeometry:
    """Find the automatic extent of the counter model: the frames and the points not IGNORED, plus padding.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud.
    resolution : float
        Cell size, map units per cell.
    padding : float
        Margin around the bounds, map units.

    Returns
    -------
    GridGeometry
        On the lattice of whole cells (:func:`~stages.grid.auto_geometry`).

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.2, 0.2, 0.5]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> counter_geometry(cloud, resolution=0.5, padding=0.0).shape  # the sensor at (0, 0), the point at (1.2, 0.2)
    (1, 3)
    """
    used = np.unique(cloud.obs_point[cloud.point_class[cloud.obs_point] != IGNORED])
    xy = np.vstack([cloud.frame_position[:, :2], cloud.points[used, :2]])
    return auto_geometry(xy, resolution, padding)


def _observation_rays(cloud: PointMap, geometry: GridGeometry, ground_rays: bool) -> dict:
    """Collect the rays of every usable observation, CSR by frame, and the report counts."""
    point_cells = geometry.cell_of(cloud.points[:, :2])
    cls = cloud.point_class[cloud.obs_point]
    cells = point_cells[cloud.obs_point]
    inside = geometry.inside(cells)
    keep = inside & (cls != IGNORED)
    frames = cloud.obs_frame[keep]
    ground_kind = RAY_PASS if ground_rays else END_VISIT
    kind = np.where(cls[keep] == GROUND, ground_kind, RAY_HIT).astype(np.uint8)
    counts = np.bincount(frames, minlength=cloud.n_frames)
    return {"origin_cells": geometry.cell_of(cloud.frame_position[:, :2]),
            "indptr": np.concatenate([[0], np.cumsum(counts)]), "cells": cells[keep], "kind": kind,
            "rays": int(keep.sum()), "skipped_outside": int((~inside & (cls != IGNORED)).sum())}


def count_observations(cloud: PointMap, geometry: GridGeometry, *, local: bool = True,
                       ground_rays: bool = True, threads: int | None = None,
                       progress: ProgressCallback | None = None) -> tuple[CounterGrid, dict]:
    """Ray-cast every (frame, observed point) pair of a z-up ``cloud`` into a :class:`CounterGrid`.

    Obstacle points add visits along their ray and an occupied vote at their cell; ground points add
    visits only (along their ray when ``ground_rays``, else at their own cell only); ignored points and
    points outside the grid are skipped.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud (map units).
    geometry : GridGeometry
        The grid; at most :data:`~stages.grid.MAX_CELLS` cells.
    local : bool
        Local counters (at most one vote per cell per frame, occupied wins); see :func:`cast_counters`.
    ground_rays : bool
        Ground points clear their ray (False: a visit at their own cell only).
    threads : int, optional
        Kernel threads (default :func:`default_threads`).
    progress : ProgressCallback, optional
        Told of the batches of frames cast (the frames are cast in batches only when it is given).

    Returns
    -------
    counters : CounterGrid
        Visit and occupied votes, and the frames' ground-plane positions.
    report : dict
        ``rays`` cast, ``skipped_outside`` observations whose point falls outside the grid, and the
        ``grid`` size ``"WxH"``.

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.2, 0.2, 0.5]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> counters, report = count_observations(cloud, GridGeometry(0.0, 0.0, 0.5, 3, 1))
    >>> counters.visit.tolist(), counters.occupied.tolist(), report["rays"]
    ([[1, 1, 1]], [[0, 0, 1]], 1)
    """
    if geometry.width * geometry.height > MAX_CELLS:
        raise ValueError(f"grid of {geometry.width}x{geometry.height} cells is too large "
                         f"(max {MAX_CELLS}); raise the resolution or shrink the extent")
    rays = _observation_rays(cloud, geometry, ground_rays)
    origin_cells, indptr, cells, kind = rays["origin_cells"], rays["indptr"], rays["cells"], rays["kind"]
    visit = np.zeros(geometry.shape, np.int32)
    occupied = np.zeros(geometry.shape, np.int32)
    # batches of frames, so that long runs can show progress; local stamps never span frames
    n_batches = 1 if progress is None else min(50, max(1, cloud.n_frames // 20))
    bounds = np.linspace(0, cloud.n_frames, n_batches + 1).astype(np.int64)
    for b in tracked(range(n_batches), total=n_batches, description="ray casting", progress=progress):
        f0, f1 = bounds[b], bounds[b + 1]
        e0, e1 = indptr[f0], indptr[f1]
        v, o = cast_counters(origin_cells[f0:f1], indptr[f0:f1 + 1] - e0, cells[e0:e1], kind[e0:e1],
                             width=geometry.width, height=geometry.height, local=local, threads=threads)
        visit += v
        occupied += o
    counters = CounterGrid(geometry, visit, occupied, cloud.frame_position[:, :2].copy())
    report = {"rays": rays["rays"], "skipped_outside": rays["skipped_outside"],
              "grid": f"{geometry.width}x{geometry.height}"}
    return counters, report

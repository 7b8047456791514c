"""Column free space: the band split into height slabs, a cell as free as its most occupied slab.

Band free space (:mod:`stages.grid.band`) lets a ray that passes over a kitchen island at 1.0 m clear
the island's cell, since 1.0 m is inside a 0.1 … 1.2 m band: one pass at one height says nothing about
the slab below it. Here the band is split into ``n_slabs`` slabs of equal height; each keeps its own
visit / occupied counters (or log-odds), a ray cell updating the slabs its 3D segment crosses there and
an end point the slab of its height (:mod:`stages.grid._slab_kernels`). A 2D cell then takes the state
of its **most occupied observed slab** (OctoMap's projected map, octomap_server's rule: occupied if any
slab is, free if an observed slab is free and none is occupied, else unknown): passes over the island
top no longer outvote the top's own hits below them. ``require_bottom`` (log-odds and counters) is stricter:
a cell with no occupied slab is known only when its bottom slab was observed, so rays that passed over a
seat or a crate top (its solid below them never seen) do not make it free.
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..model import GROUND, IGNORED, CounterGrid, GridGeometry, PointMap
from ..progress import ProgressCallback, tracked
from ._counter_kernels import END_VISIT, RAY_HIT, RAY_PASS
from ._slab_kernels import slab_cast_parallel
from ._slab_logodds_kernels import frame_apply, frame_collect
from .band import _beams_by_frame, _cloud_beams_3d, _continuous
from .counters import default_threads
from .geometry import MAX_CELLS

#: the most (slab, cell) pairs of one slab state (int32 counters and stamps: 16 bytes each per thread)
MAX_SLAB_CELLS = 64_000_000


def _check(geometry: GridGeometry, z_lo: float, z_hi: float, n_slabs: int) -> None:
    if not z_lo < z_hi:
        raise ValueError(f"the band must have z_lo < z_hi (got {z_lo}, {z_hi})")
    if n_slabs < 1:
        raise ValueError(f"n_slabs must be >= 1 (got {n_slabs})")
    if geometry.width * geometry.height > MAX_CELLS or geometry.width * geometry.height * n_slabs > MAX_SLAB_CELLS:
        raise ValueError(f"grid of {geometry.width}x{geometry.height} cells x {n_slabs} slabs is too large "
                         f"(max {MAX_SLAB_CELLS} slab cells): lower 'band_slabs' or raise 'resolution'")


def column_counters(visit: np.ndarray, occupied: np.ndarray, *, require_bottom: bool = False
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Per cell, the counters of its most occupied visited slab (ties: the most visited).

    Parameters
    ----------
    visit, occupied : (S, H, W) int
        Per-slab counters.
    require_bottom : bool
        A cell with no occupied vote in any slab keeps its visits only when its bottom slab was visited: a
        ray reached the band's bottom over it (it saw the floor there), rather than only passing over it
        higher up, over an island top or a seat it cannot tell from floor (:func:`column_logodds`' rule).

    Returns
    -------
    visit, occupied : (H, W) int32
        The chosen slab's counters; 0 / 0 where no slab was visited (and, with ``require_bottom``, visit 0
        where no slab was hit and the bottom slab was not visited: unknown).

    Examples
    --------
    >>> v = np.array([[[4]], [[10]]]); o = np.array([[[2]], [[0]]])
    >>> [a.item() for a in column_counters(v, o)]
    [4, 2]

    Two slabs: a cell passed in its top slab only, one passed in both; with ``require_bottom`` the first is
    unknown (visit 0):

    >>> v = np.array([[[0, 2]], [[3, 2]]]); o = np.zeros_like(v)
    >>> column_counters(v, o)[0].tolist(), column_counters(v, o, require_bottom=True)[0].tolist()
    ([[3, 2]], [[0, 2]])
    """
    ratio = np.where(visit > 0, occupied / np.maximum(visit, 1), -1.0)
    key = ratio * 1e9 + np.minimum(visit, 10 ** 8) / 10.0  # ratio first, then visits
    pick = np.argmax(key, axis=0)[None]
    visit2 = np.take_along_axis(visit, pick, 0)[0].astype(np.int32)
    occupied2 = np.take_along_axis(occupied, pick, 0)[0].astype(np.int32)
    if require_bottom:
        visit2[(occupied2 == 0) & (visit[0] == 0)] = 0
    return visit2, occupied2


def column_logodds(logodds: np.ndarray, observed: np.ndarray, *, require_bottom: bool = False,
                   l0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per cell, the log-odds of its most occupied observed slab.

    Parameters
    ----------
    logodds : (S, H, W) float
        Per-slab log-odds.
    observed : (S, H, W) bool
        Slabs ever updated.
    require_bottom : bool
        A cell whose most occupied slab holds no occupied evidence (log-odds ``<= l0``) is observed only
        when its bottom slab is: a ray reached the bottom of the band over it (it saw the floor there),
        rather than only passing over it higher up, above a seat or a crate top it cannot tell from floor.
    l0 : float
        The prior log-odds (``require_bottom``).

    Returns
    -------
    logodds : (H, W) float64
        The highest log-odds among the observed slabs (0 where none is).
    observed : (H, W) bool
        Cells with an observed slab (and, with ``require_bottom``, free ones with an observed bottom slab).

    Examples
    --------
    Two slabs: a cell passed in its top slab only, a cell passed in both, a cell hit in its top slab.

    >>> lo = np.array([[[0.0, -0.4, 0.0]], [[-0.4, -0.4, 0.85]]]); seen = lo != 0
    >>> column_logodds(lo, seen)[1].tolist(), column_logodds(lo, seen, require_bottom=True)[1].tolist()
    ([[True, True, True]], [[False, True, True]])
    """
    known = observed.any(axis=0)
    top = np.where(known, np.where(observed, logodds, -np.inf).max(axis=0), 0.0)
    if require_bottom:
        known &= (top > l0) | observed[0]
    return top, known


def count_observations_slabs(cloud: PointMap, geometry: GridGeometry, *, z_lo: float, z_hi: float, n_slabs: int,
                             local: bool = True, ground_rays: bool = True, threads: int | None = None,
                             progress: ProgressCallback | None = None,
                             ground_end: bool = True) -> tuple[np.ndarray, np.ndarray, dict]:
    """Per-slab :func:`~stages.grid.count_observations` of a z-up cloud.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud.
    geometry : GridGeometry
        The grid.
    z_lo, z_hi : float
        The band, map z (:func:`~stages.grid.band.band_limits`).
    n_slabs : int
        Slabs of equal height the band is split into (1: band free space).
    local, ground_rays, threads, progress
        As :func:`~stages.grid.count_observations`.
    ground_end : bool
        A ground point's end cell gets a visit in the bottom slab (True, as band free space), or only
        where its segment crosses the band over it, like the ray's other cells (False: a floor point at
        the foot of a wall, in the wall's cell, does not clear it).

    Returns
    -------
    visit, occupied : (n_slabs, H, W) int32
        Per-slab votes (:func:`column_counters` makes a 2D grid of them).
    report : dict
        ``rays``, ``skipped_outside``, ``grid``, ``slabs``, ``band_cells`` (slab visits of ray cells, end
        cells excluded) and ``off_band_cells``.

    Examples
    --------
    A sensor 1 m up sees an obstacle point at z 0.4 three cells on; the band [0.2, 0.6] in two slabs. The
    ray is above the band over cells 0 and 1, in the upper slab over cell 2, and ends in the upper slab:

    >>> cloud = PointMap(np.zeros(1), np.array([[0.5, 0.5, 1.0]]), np.eye(3)[None], np.array([[3.5, 0.5, 0.4]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> visit, occupied, report = count_observations_slabs(cloud, GridGeometry(0.0, 0.0, 1.0, 4, 1), z_lo=0.2,
    ...                                                    z_hi=0.6, n_slabs=2, threads=1)
    >>> visit[:, 0].tolist(), occupied[:, 0].tolist(), report["off_band_cells"]
    ([[0, 0, 0, 0], [0, 0, 1, 1]], [[0, 0, 0, 0], [0, 0, 0, 1]], 2)
    """
    _check(geometry, z_lo, z_hi, n_slabs)
    cls = cloud.point_class[cloud.obs_point]
    cells = geometry.cell_of(cloud.points[:, :2])[cloud.obs_point]
    inside = geometry.inside(cells)
    keep = inside & (cls != IGNORED)
    frames = cloud.obs_frame[keep]
    kind = np.where(cls[keep] == GROUND, RAY_PASS if ground_rays else END_VISIT, RAY_HIT).astype(np.uint8)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(frames, minlength=cloud.n_frames))]).astype(np.int64)
    origin = np.ascontiguousarray(geometry.cell_of(cloud.frame_position[:, :2]), np.int64)
    origin_cont = np.ascontiguousarray(_continuous(geometry, cloud.frame_position))
    end_cells = np.ascontiguousarray(cells[keep], np.int64)
    end_cont = np.ascontiguousarray(_continuous(geometry, cloud.points[cloud.obs_point[keep]]))
    threads = default_threads() if threads is None else max(1, int(threads))
    visit = np.zeros((n_slabs, *geometry.shape), np.int32)
    occupied = np.zeros((n_slabs, *geometry.shape), np.int32)
    n_in = n_out = 0
    n_batches = 1 if progress is None else min(50, max(1, cloud.n_frames // 20))
    bounds = np.linspace(0, cloud.n_frames, n_batches + 1).astype(np.int64)
    for b in tracked(range(n_batches), total=n_batches, description="ray casting (slabs)", progress=progress):
        f0, f1 = bounds[b], bounds[b + 1]
        e0, e1 = indptr[f0], indptr[f1]
        v, o, a, c = slab_cast_parallel(origin[f0:f1], origin_cont[f0:f1], indptr[f0:f1 + 1] - e0,
                                        end_cells[e0:e1], end_cont[e0:e1], kind[e0:e1], geometry.width,
                                        geometry.height, local, z_lo, z_hi, n_slabs,
                                        max(1, min(threads, int(f1 - f0))), ground_end)
        visit += v
        occupied += o
        n_in += a
        n_out += c
    report = {"rays": int(keep.sum()), "skipped_outside": int((~inside & (cls != IGNORED)).sum()),
              "grid": f"{geometry.width}x{geometry.height}", "slabs": int(n_slabs), "band_cells": n_in,
              "off_band_cells": n_out}
    return visit, occupied, report


def count_observations_column(cloud: PointMap, geometry: GridGeometry, *, require_bottom: bool = False,
                              **kwargs) -> tuple[CounterGrid, dict]:
    """:func:`count_observations_slabs` made 2D by :func:`column_counters`: a :class:`CounterGrid`.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud.
    geometry : GridGeometry
        The grid.
    require_bottom : bool
        :func:`column_counters`' rule: a cell with no occupied vote is known only with its bottom slab visited.
    **kwargs
        As :func:`count_observations_slabs`.

    Returns
    -------
    counters : CounterGrid
        Each cell's most occupied slab's counters.
    report : dict
        As :func:`count_observations_slabs`.

    Examples
    --------
    The ray of :func:`count_observations_slabs`' example: each cell keeps its upper slab's counters.

    >>> cloud = PointMap(np.zeros(1), np.array([[0.5, 0.5, 1.0]]), np.eye(3)[None], np.array([[3.5, 0.5, 0.4]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> counters, _ = count_observations_column(cloud, GridGeometry(0.0, 0.0, 1.0, 4, 1), z_lo=0.2, z_hi=0.6,
    ...                                         n_slabs=2, threads=1)
    >>> counters.visit.tolist(), counters.occupied.tolist()
    ([[0, 0, 1, 1]], [[0, 0, 0, 1]])
    """
    visit, occupied, report = count_observations_slabs(cloud, geometry, **kwargs)
    visit2, occupied2 = column_counters(visit, occupied, require_bottom=require_bottom)
    return CounterGrid(geometry, visit2, occupied2, cloud.frame_position[:, :2].copy()), report


def map_logodds_slabs(cloud: PointMap, geometry: GridGeometry, *, z_lo: float, z_hi: float, n_slabs: int,
                      l_occ: float = 1.0, l_free: float = -1.0, l0: float = 0.0, alpha: float = 0.1,
                      z_max: float = 6.0, clear_range: float | None = None, l_min: float = -2.0,
                      l_max: float = 3.5, progress: ProgressCallback | None = None, ground_end: bool = True,
                      per_slab: bool = False, require_bottom: bool = False, threads: int | None = None
                      ) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`~stages.grid.map_logodds` of a z-up cloud (ray variant) with column free space.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud (metres).
    geometry : GridGeometry
        The grid.
    z_lo, z_hi : float
        The band, map z (:func:`~stages.grid.band.band_limits`).
    n_slabs : int
        Slabs of equal height the band is split into (1 … 64).
    l_occ, l_free, l0, alpha, z_max, clear_range, l_min, l_max, progress
        As :func:`~stages.grid.map_logodds`.
    ground_end : bool
        The end cell of a clearing beam (a ground point, a beam cut at ``clear_range``) is freed in the
        slab of its height (True), or only where the segment crosses the band over it (False).
    per_slab : bool
        Return the ``(n_slabs, H, W)`` state instead of the column (:func:`column_logodds`).
    require_bottom : bool
        :func:`column_logodds`' rule: a cell with no occupied slab is known only with its bottom slab.
    threads : int, optional
        Frames whose beams are collected at once in parallel (default :func:`~stages.grid.default_threads`);
        the map is the same for any number.

    Returns
    -------
    logodds, observed : (H, W) or (n_slabs, H, W)
        As :func:`~stages.grid.map_logodds`, per cell its most occupied observed slab.
    report : dict
        As :func:`~stages.grid.map_logodds`, and ``slabs``.

    Examples
    --------
    A camera 1 m up in cell 0 sees a point 0.4 m up in cell 3 (band 0.2 … 0.6 m, two slabs): the segment
    enters the band in cell 2, so only cells 2 and 3 are updated, in the upper slab, free and occupied:

    >>> cloud = PointMap(np.zeros(1), np.array([[0.5, 0.5, 1.0]]), np.eye(3)[None], np.array([[3.5, 0.5, 0.4]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> logodds, observed, report = map_logodds_slabs(cloud, GridGeometry(0.0, 0.0, 1.0, 4, 1), z_lo=0.2,
    ...                                               z_hi=0.6, n_slabs=2, alpha=0.0, threads=1)
    >>> logodds[0].tolist(), observed[0].tolist(), report["occupied_updates"], report["free_updates"]
    ([0.0, 0.0, -1.0, 1.0], [False, False, True, True], 1, 1)
    """
    _check(geometry, z_lo, z_hi, n_slabs)
    if n_slabs > 64:
        raise ValueError(f"n_slabs must be <= 64 for log-odds (got {n_slabs}): a cell's slabs are one 64-bit mask")
    clear = z_max if clear_range is None else clear_range
    lanes = default_threads() if threads is None else max(1, int(threads))
    beams = _cloud_beams_3d(cloud, z_max=z_max, clear_range=clear)
    start = time.perf_counter()
    model = (float(l_occ - l0), float(l_free - l0), float(alpha / 2 / geometry.resolution), float(l_min),
             float(l_max), float(z_lo), float(z_hi), int(n_slabs), bool(ground_end))
    logodds, stamp, n_occ, n_free = _logodds_batches(_beams_by_frame(cloud, geometry, beams), geometry, l0, model,
                                                     lanes, progress)
    slab_lo, slab_seen = _per_slab(logodds, stamp >= 0, geometry, n_slabs)
    lo2, observed = ((slab_lo, slab_seen) if per_slab
                     else column_logodds(slab_lo, slab_seen, require_bottom=require_bottom, l0=l0))
    report = {"frames": int(cloud.n_frames), **beams["counts"], "slabs": int(n_slabs), "occupied_updates": n_occ,
              "free_updates": n_free, "known_cells": int(slab_seen.any(axis=0).sum()),
              "grid": f"{geometry.width}x{geometry.height}",
              "fps": round(cloud.n_frames / max(time.perf_counter() - start, 1e-9), 1)}
    return lo2, observed, report


def _logodds_batches(arrays: tuple, geometry: GridGeometry, l0: float, model: tuple, lanes: int,
                     progress: ProgressCallback | None) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The slab log-odds of :func:`~stages.grid.band._beams_by_frame`'s ``arrays``: ``lanes`` threads collect
    frames (:func:`frame_collect`, each into its own buffers, a few frames ahead) while this one applies them
    in frame order (:func:`frame_apply`), so the state is the same for any number of lanes (with clamping the
    order matters). Returns the cell-major state (log-odds, stamps) and the occupied / free updates.
    """
    indptr, origin, origin_cont, end_cells, end_cont, kind = arrays
    d_occ, d_free, half_alpha, l_min, l_max, z_lo, z_hi, n, ground_end = model
    n_frames, width, height = len(origin), geometry.width, geometry.height
    size = width * height * n
    logodds = np.full(size, l0, np.float64)
    stamp = np.full(size, -1, np.int32)
    slots = [(np.zeros(width * height, np.uint64), np.zeros(width * height, np.uint64),
              np.empty(width * height, np.int32)) for _ in range(1 if lanes == 1 else lanes + 1)]

    def collect(f: int, slot: int) -> int:
        return int(frame_collect(f, indptr, origin, origin_cont, end_cells, end_cont, kind, width, height,
                                 half_alpha, z_lo, z_hi, n, ground_end, *slots[slot]))
    n_occ = n_free = 0
    with ThreadPoolExecutor(lanes) as pool:
        pending: deque = deque()
        free, ahead = list(range(len(slots))), 0
        for f in tracked(range(n_frames), total=n_frames, description="log-odds (slabs)", progress=progress):
            while lanes > 1 and free and ahead < n_frames:
                slot = free.pop()
                pending.append((slot, pool.submit(collect, ahead, slot)))
                ahead += 1
            slot, count = (pending.popleft() if lanes > 1 else (0, None))
            count = collect(f, 0) if lanes == 1 else count.result()
            o, fr = frame_apply(slots[slot][2], count, slots[slot][0], slots[slot][1], logodds, stamp, f, n, d_occ,
                                d_free, l_min, l_max)
            n_occ, n_free = n_occ + int(o), n_free + int(fr)
            free.append(slot)
    return logodds, stamp, n_occ, n_free


def _per_slab(logodds: np.ndarray, seen: np.ndarray, geometry: GridGeometry, n_slabs: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's cell-major ``(H * W * n_slabs,)`` state as ``(n_slabs, H, W)`` arrays."""
    shape = (*geometry.shape, n_slabs)
    return (np.ascontiguousarray(np.moveaxis(logodds.reshape(shape), 2, 0)),
            np.ascontiguousarray(np.moveaxis(seen.reshape(shape), 2, 0)))

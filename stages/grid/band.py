"""Band free space: a ray clears a cell only where it passes through the robot's height band there.

The footprint model (:func:`~stages.grid.count_observations`, :func:`~stages.grid.map_logodds`) casts
every ray in 2D and clears every cell under it, so a camera that looks down over a kitchen island at
the floor behind it clears the island. With band free space a cell of the ray (its Bresenham cells,
unchanged) gets its visit / free update only where the 3D segment from the sensor to the point lies
inside ``[floor + min_obstacle_height, floor + max_obstacle_height]`` somewhere over that cell; the end
cell is classified as in the footprint model. The kernels are :mod:`stages.grid._band_kernels`.
"""

from __future__ import annotations

import time

import numpy as np

from ..model import GROUND, IGNORED, OBSTACLE, CounterGrid, GridGeometry, PointMap
from ..progress import ProgressCallback, tracked
from ._band_kernels import band_cast_parallel, band_logodds_kernel
from ._beam_kernels import beam_cells, cloud_beams_by_frame
from ._counter_kernels import END_VISIT, RAY_HIT, RAY_PASS
from .counters import default_threads
from .geometry import MAX_CELLS
from .logodds import new_state


def band_limits(cloud: PointMap, *, min_obstacle_height: float | None, max_obstacle_height: float | None,
                floor_height: float | None = None) -> tuple[float, float, dict]:
    """Map z of the band ``[z_lo, z_hi]`` of a z-up cloud.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud whose points are classified.
    min_obstacle_height, max_obstacle_height : float, optional
        The band above the floor (map units). ``None`` (both): the z range of the cloud's OBSTACLE points,
        which a height band classification put there.
    floor_height : float, optional
        Map z of the floor; default: the median z of the GROUND points.

    Returns
    -------
    z_lo, z_hi : float
        The band in map z.
    report : dict
        ``band_z`` and, when estimated, ``floor_height``.

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[0, 0, -1.0], [1, 0, 0.0]]),
    ...                  np.array([GROUND, OBSTACLE], np.uint8), np.zeros(2, np.int32), np.arange(2, dtype=np.int32))
    >>> band_limits(cloud, min_obstacle_height=0.1, max_obstacle_height=1.2)[:2]
    (-0.9, 0.2)
    """
    report: dict = {}
    if min_obstacle_height is None or max_obstacle_height is None:
        z = cloud.points[cloud.point_class == OBSTACLE, 2]
        if z.size == 0:
            raise ValueError("free_space 'band' needs the band heights: give 'min_obstacle_height' and "
                             "'max_obstacle_height' (the cloud has no obstacle points to take them from)")
        z_lo, z_hi = float(z.min()), float(z.max())
    else:
        if floor_height is None:
            ground = cloud.points[cloud.point_class == GROUND, 2]
            if ground.size == 0:
                raise ValueError("free_space 'band' cannot find the floor (no ground points); give 'floor_height'")
            floor_height = float(np.median(ground))
            report["floor_height"] = round(floor_height, 4)
        z_lo, z_hi = floor_height + min_obstacle_height, floor_height + max_obstacle_height
    report["band_z"] = [round(z_lo, 4), round(z_hi, 4)]
    return round(z_lo, 12), round(z_hi, 12), report


def _continuous(geometry: GridGeometry, xyz: np.ndarray) -> np.ndarray:
    """``(u, v, z)``: x, y in cells from the grid origin, and z."""
    return np.stack([(xyz[:, 0] - geometry.origin_x) / geometry.resolution,
                     (xyz[:, 1] - geometry.origin_y) / geometry.resolution, xyz[:, 2]], axis=1)


def count_observations_band(cloud: PointMap, geometry: GridGeometry, *, z_lo: float, z_hi: float,
                            local: bool = True, ground_rays: bool = True, threads: int | None = None,
                            progress: ProgressCallback | None = None) -> tuple[CounterGrid, dict]:
    """:func:`~stages.grid.count_observations` with band free space.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud.
    geometry : GridGeometry
        The grid.
    z_lo, z_hi : float
        The band, map z (:func:`band_limits`).
    local, ground_rays, threads, progress
        As :func:`~stages.grid.count_observations`.

    Returns
    -------
    counters : CounterGrid
        Visit and occupied votes.
    report : dict
        ``rays``, ``skipped_outside``, ``grid``, and ``band_cells`` / ``off_band_cells``: ray cells (end
        cells excluded) that got a visit, and that did not because the segment was outside the band.

    Examples
    --------
    A sensor 1 m up at x = 0.5 sees an obstacle at x = 3.5, z = 0.4 on a row of four 1 m cells. The ray
    descends 0.2 m per metre: over cells 0 and 1 it is above the band [0.2, 0.6] (z from 1.0 to 0.7),
    over cell 2 it enters it (0.7 to 0.5), cell 3 is its end:

    >>> cloud = PointMap(np.zeros(1), np.array([[0.5, 0.5, 1.0]]), np.eye(3)[None], np.array([[3.5, 0.5, 0.4]]),
    ...                  np.full(1, OBSTACLE, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> geometry = GridGeometry(0.0, 0.0, 1.0, 4, 1)
    >>> counters, report = count_observations_band(cloud, geometry, z_lo=0.2, z_hi=0.6, threads=1)
    >>> counters.visit.tolist(), counters.occupied.tolist(), report["band_cells"], report["off_band_cells"]
    ([[0, 0, 1, 1]], [[0, 0, 0, 1]], 1, 2)
    """
    if geometry.width * geometry.height > MAX_CELLS:
        raise ValueError(f"grid of {geometry.width}x{geometry.height} cells is too large (max {MAX_CELLS})")
    if not z_lo < z_hi:
        raise ValueError(f"the band must have z_lo < z_hi (got {z_lo}, {z_hi})")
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
    visit = np.zeros(geometry.shape, np.int32)
    occupied = np.zeros(geometry.shape, np.int32)
    n_in = n_out = 0
    n_batches = 1 if progress is None else min(50, max(1, cloud.n_frames // 20))
    bounds = np.linspace(0, cloud.n_frames, n_batches + 1).astype(np.int64)
    for b in tracked(range(n_batches), total=n_batches, description="ray casting (band)", progress=progress):
        f0, f1 = bounds[b], bounds[b + 1]
        e0, e1 = indptr[f0], indptr[f1]
        v, o, a, c = band_cast_parallel(origin[f0:f1], origin_cont[f0:f1], indptr[f0:f1 + 1] - e0,
                                        end_cells[e0:e1], end_cont[e0:e1], kind[e0:e1], geometry.width,
                                        geometry.height, local, z_lo, z_hi, max(1, min(threads, int(f1 - f0))))
        visit += v
        occupied += o
        n_in += a
        n_out += c
    report = {"rays": int(keep.sum()), "skipped_outside": int((~inside & (cls != IGNORED)).sum()),
              "grid": f"{geometry.width}x{geometry.height}", "band_cells": n_in, "off_band_cells": n_out}
    return CounterGrid(geometry, visit, occupied, cloud.frame_position[:, :2].copy()), report


def _cloud_beams_3d(cloud: PointMap, *, z_max: float, clear_range: float) -> dict:
    """Usable observations as 3D beams sorted by frame (stable): each frame's slice ``indptr``, the end points
    (shortened beyond ``z_max``) and kinds (:func:`~stages.grid._beam_kernels.cloud_beams_by_frame`).
    """
    indptr, end, kind, counts = cloud_beams_by_frame(
        np.ascontiguousarray(cloud.points, np.float64), np.ascontiguousarray(cloud.point_class),
        np.ascontiguousarray(cloud.obs_point), np.ascontiguousarray(cloud.obs_frame),
        np.ascontiguousarray(cloud.frame_position, np.float64), float(z_max), float(clear_range), int(IGNORED),
        int(GROUND))
    return {"indptr": indptr, "end": end, "kind": kind,
            "counts": dict(zip(("hits", "clears", "ground", "skipped"), counts.tolist(), strict=True))}


def _beams_by_frame(cloud: PointMap, geometry: GridGeometry, beams: dict) -> tuple[np.ndarray, ...]:
    """The log-odds kernels' inputs: each frame's slice ``indptr`` of the beams (sorted by frame), the
    sensors' and the ends' cells and continuous grid coordinates, and the beams' kinds.
    """
    end = beams["end"]
    origin = np.ascontiguousarray(geometry.cell_of(cloud.frame_position[:, :2]), np.int64)
    origin_cont = np.ascontiguousarray(_continuous(geometry, cloud.frame_position))
    res = geometry.resolution
    k_x, k_y = geometry.origin_x / res, geometry.origin_y / res  # GridGeometry.cell_of's rule
    end_cells, end_cont = beam_cells(np.ascontiguousarray(end, np.float64), float(geometry.origin_x),
                                     float(geometry.origin_y), float(res), abs(k_x - round(k_x)) < 1e-9,
                                     int(round(k_x)), abs(k_y - round(k_y)) < 1e-9, int(round(k_y)))
    return beams["indptr"], origin, origin_cont, end_cells, end_cont, beams["kind"]


def map_logodds_band(cloud: PointMap, geometry: GridGeometry, *, z_lo: float, z_hi: float, l_occ: float = 1.0,
                     l_free: float = -1.0, l0: float = 0.0, alpha: float = 0.1, z_max: float = 6.0,
                     clear_range: float | None = None, l_min: float = -2.0, l_max: float = 3.5,
                     progress: ProgressCallback | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`~stages.grid.map_logodds` of a z-up cloud (ray variant) with band free space.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud (metres).
    geometry : GridGeometry
        The grid.
    z_lo, z_hi : float
        The band, map z (:func:`band_limits`).
    l_occ, l_free, l0, alpha, z_max, clear_range, l_min, l_max, progress
        As :func:`~stages.grid.map_logodds`.

    Returns
    -------
    logodds, observed : (H, W)
        As :func:`~stages.grid.map_logodds`.
    report : dict
        As :func:`~stages.grid.map_logodds`.

    Examples
    --------
    A sensor 1 m up at x = 0.5 sees an obstacle at x = 3.5, z = 0.4 on a row of four 1 m cells. The ray
    descends 0.2 m per metre: over cells 0 and 1 it is above the band [0.2, 0.6] (z from 1.0 to 0.7),
    over cell 2 it enters it (0.7 to 0.5), cell 3 is its end:

    >>> cloud = PointMap(np.zeros(1), np.array([[0.5, 0.5, 1.0]]), np.eye(3)[None], np.array([[3.5, 0.5, 0.4]]),
    ...                  np.full(1, OBSTACLE, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> geometry = GridGeometry(0.0, 0.0, 1.0, 4, 1)
    >>> logodds, observed, report = map_logodds_band(cloud, geometry, z_lo=0.2, z_hi=0.6)
    >>> logodds.tolist(), observed.tolist(), report["free_updates"]
    ([[0.0, 0.0, -1.0, 1.0]], [[False, False, True, True]], 1)
    """
    clear = z_max if clear_range is None else clear_range
    beams = _cloud_beams_3d(cloud, z_max=z_max, clear_range=clear)
    indptr, origin, origin_cont, end_cells, end_cont, kind = _beams_by_frame(cloud, geometry, beams)
    logodds, stamp, _ = new_state(geometry, l0)
    n_occ = n_free = 0
    start = time.perf_counter()
    n_batches = 1 if progress is None else min(50, max(1, cloud.n_frames // 20))
    bounds = np.linspace(0, cloud.n_frames, n_batches + 1).astype(np.int64)
    for b in tracked(range(n_batches), total=n_batches, description="log-odds (band)", progress=progress):
        f0, f1 = bounds[b], bounds[b + 1]
        e0, e1 = indptr[f0], indptr[f1]
        o, fr = band_logodds_kernel(origin[f0:f1], origin_cont[f0:f1], indptr[f0:f1 + 1] - e0, end_cells[e0:e1],
                                    end_cont[e0:e1], kind[e0:e1], logodds, stamp, int(f0), float(l_occ - l0),
                                    float(l_free - l0), float(alpha / 2 / geometry.resolution), float(l_min),
                                    float(l_max), float(z_lo), float(z_hi))
        n_occ += int(o)
        n_free += int(fr)
    observed = stamp >= 0
    report = {"frames": int(cloud.n_frames), **beams["counts"], "occupied_updates": n_occ, "free_updates": n_free,
              "known_cells": int(observed.sum()), "grid": f"{geometry.width}x{geometry.height}",
              "fps": round(cloud.n_frames / max(time.perf_counter() - start, 1e-9), 1)}
    return logodds, observed, report

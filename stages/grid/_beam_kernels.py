"""Compiled set-up of the 3D log-odds kernels (numba, nopython, cached): a cloud's beams, sorted by frame.

See :func:`stages.grid.band._cloud_beams_3d`. One pass over the observations instead of a dozen NumPy
gathers and masks of them, with the same floating-point operations (the same beams to the bit).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def cloud_beams_by_frame(points, point_class, obs_point, obs_frame, frame_position, z_max, clear_range, ignored,
                         ground):
    """The usable observations as 3D beams grouped by frame (stable: in observation order within a frame).

    An observation of an ``ignored`` point is skipped; its beam runs from its frame's sensor to the point,
    shortened to ``clear_range`` when it is ``z_max`` or longer (skipped then if ``clear_range <= 0``), and
    is of kind 1 (clearing) when shortened or when the point is ``ground``, else 0 (a return). Returns
    ``indptr`` (each frame's slice), the beams' ``end`` points and ``kind``, and ``counts``: hits, clears,
    ground, skipped.
    """
    n_frames = frame_position.shape[0]
    n_obs = obs_point.shape[0]
    kind = np.full(n_obs, 255, np.uint8)  # 255: skipped
    scale = np.empty(n_obs)
    per_frame = np.zeros(n_frames + 1, np.int64)
    counts = np.zeros(4, np.int64)
    for k in range(n_obs):
        p = obs_point[k]
        f = obs_frame[k]
        if f < 0 or f >= n_frames:
            raise ValueError("an observation's frame is not one of the cloud's frames")
        if point_class[p] == ignored:
            counts[3] += 1
            continue
        dx = points[p, 0] - frame_position[f, 0]
        dy = points[p, 1] - frame_position[f, 1]
        dz = points[p, 2] - frame_position[f, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        far = dist >= z_max
        if far and not clear_range > 0:
            counts[3] += 1
            continue
        scale[k] = min(dist, clear_range) / max(dist, 1e-300) if far else 1.0
        kind[k] = 1 if far or point_class[p] == ground else 0
        counts[kind[k]] += 1
        counts[2] += point_class[p] == ground
        per_frame[f + 1] += 1
    indptr = np.cumsum(per_frame)
    fill = indptr[:-1].copy()
    end = np.empty((indptr[-1], 3))
    kinds = np.empty(indptr[-1], np.uint8)
    for k in range(n_obs):
        if kind[k] == 255:
            continue
        p = obs_point[k]
        f = obs_frame[k]
        i = fill[f]
        fill[f] += 1
        for a in range(3):
            end[i, a] = frame_position[f, a] + (points[p, a] - frame_position[f, a]) * scale[k]
        kinds[i] = kind[k]
    return indptr, end, kinds, counts


@numba.njit(cache=True, nogil=True)
def beam_cells(end, origin_x, origin_y, resolution, on_lattice_x, k_x, on_lattice_y, k_y):
    """The end points' cells and continuous grid coordinates, as :meth:`~stages.model.GridGeometry.cell_of`
    and :func:`stages.grid.band._continuous` compute them (``on_lattice_*``: the origin is ``k_*`` whole cells,
    the cell is ``floor(v / resolution) - k``; else ``floor((v - origin) / resolution)``).
    """
    m = end.shape[0]
    cells = np.empty((m, 2), np.int64)
    cont = np.empty((m, 3))
    for i in range(m):
        x = end[i, 0]
        y = end[i, 1]
        cells[i, 0] = int(math.floor(x / resolution)) - k_x if on_lattice_x else int(math.floor((x - origin_x)
                                                                                                 / resolution))
        cells[i, 1] = int(math.floor(y / resolution)) - k_y if on_lattice_y else int(math.floor((y - origin_y)
                                                                                                 / resolution))
        cont[i, 0] = (x - origin_x) / resolution
        cont[i, 1] = (y - origin_y) / resolution
        cont[i, 2] = end[i, 2]
    return cells, cont

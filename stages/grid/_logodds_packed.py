"""The ray log-odds kernel on a (value, stamp) grid: separate float64 + int32 grids or one packed buffer.

``val`` holds cell ``i``'s log-odds at ``val[i * stride]`` and ``mark`` its stamp (frame tag × 2 +
occupied) at ``mark[i * stride + m0]``: a packed layout (:func:`stages.grid.new_state`) is ``stride = 2,
m0 = 1`` over one buffer (``mark`` an integer view of ``val``), the separate one ``stride = 1, m0 = 0``.
The geometry (which cells a beam updates) is :mod:`stages.grid._logodds_rays`'s. The occupied updates of a
frame are made in one call (:func:`occupied_packed`; for α = 0 the end cells, written out in its loop): a
call per beam that passes arrays costs more than the update.
"""

from __future__ import annotations

import numba
import numpy as np

from ._logodds_rays import BEAM_HIT, free_span, occupied_cells


@numba.njit(cache=True, nogil=True)
def walk_packed(val, mark, m0, stride, p, count, major, minor, e, two_dx, two_dy, tag2, delta, l_min, l_max):
    """Update ``count`` cells of a walk (:func:`free_span`) by the Bresenham error; the number updated.

    Every cell is loaded and stored (its new value or its old one), so the loads of the next cells need not
    wait for this one's. (The compact grid's fixed-point walk, written out in the beam loop, was slower
    here on W2: 1.04-1.06 × C against 0.75-0.89 with this walk; CPU time, same process.)
    """
    up = np.int64(p * stride)
    umajor = major * stride
    step_p = umajor + minor * stride
    n = 0
    tag = tag2 >> 1
    e -= two_dx  # the error kept in [-2 ddx, 0): a step when it reaches 0
    step_e = two_dy - two_dx
    for _ in range(count):
        m = mark[np.uint64(up + m0)]
        fresh = (m >> 1) != tag
        value = val[np.uint64(up)]
        new = value + delta
        new = l_min if new < l_min else new
        new = l_max if new > l_max else new
        val[np.uint64(up)] = new if fresh else value
        mark[np.uint64(up + m0)] = tag2 if fresh else m
        n += fresh
        a = e + two_dy
        b = e + step_e
        step = a >= 0
        e = b if step else a
        up += step_p if step else umajor
    return n


@numba.njit(cache=True, nogil=True)
def occupied_packed(val, mark, m0, stride, ox, oy, end_cells, flags, e0, e1, half_alpha, width, height, row_lo,
                    row_hi, tag, delta, l_min, l_max):
    """The occupied updates of a frame's returns ``e0:e1`` (the cells of :func:`occupied_cells`); their number."""
    n = 0
    if half_alpha <= 0.0:  # the end cell alone: no call per beam
        for e in range(e0, e1):
            ex = end_cells[e, 0]
            ey = end_cells[e, 1]
            if flags[e] & 1 and 0 <= ex < width and row_lo <= ey < row_hi:
                p = (ey * width + ex) * stride
                if (mark[p + m0] >> 1) != tag:
                    mark[p + m0] = tag * 2 + 1
                    val[p] = min(max(val[p] + delta, l_min), l_max)
                    n += 1
        return n
    scratch = np.empty(2 * int(np.ceil(half_alpha)) + 6, np.int64)
    for e in range(e0, e1):
        if not flags[e] & 1:
            continue
        for i in range(occupied_cells(ox, oy, end_cells[e, 0], end_cells[e, 1], half_alpha, width, height,
                                      row_lo, row_hi, scratch)):
            p = scratch[i] * stride
            if (mark[p + m0] >> 1) != tag:
                mark[p + m0] = tag * 2 + 1
                val[p] = min(max(val[p] + delta, l_min), l_max)
                n += 1
    return n


@numba.njit(cache=True, nogil=True)
def logodds_band(origin_cells, indptr, end_cells, end_kind, flags, val, mark, m0, stride, width, height,
                 row_lo, row_hi, frame_offset, d_occ, d_free, half_alpha, l_min, l_max):
    """Trace every frame's beams, updating only the cells of rows ``[row_lo, row_hi)``.

    Every beam is walked in frame order, so each cell of the band sees exactly the updates, in the
    order, of a serial run; see :func:`stages.grid.cast_logodds`. Returns the numbers of occupied and
    free updates.
    """
    n_occ = 0
    n_free = 0
    for f in range(origin_cells.shape[0]):
        tag = frame_offset + f
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1]
        n_occ += occupied_packed(val, mark, m0, stride, ox, oy, end_cells, flags, indptr[f], indptr[f + 1],
                                 half_alpha, width, height, row_lo, row_hi, tag, d_occ, l_min, l_max)
        for e in range(indptr[f], indptr[f + 1]):
            if not flags[e] & 2:
                continue
            p, count, major, minor, err, two_dx, two_dy = free_span(
                ox, oy, end_cells[e, 0], end_cells[e, 1], end_kind[e] == BEAM_HIT, half_alpha, width, row_lo, row_hi)
            if count <= 0:
                continue
            n_free += walk_packed(val, mark, m0, stride, p, count, major, minor, err, two_dx, two_dy, tag * 2, d_free,
                                  l_min, l_max)
    return n_occ, n_free


@numba.njit(cache=True, nogil=True, parallel=True)
def logodds_bands(origin_cells, indptr, end_cells, end_kind, flags, val, mark, m0, stride, width, height,
                  bounds, frame_offset, d_occ, d_free, half_alpha, l_min, l_max):
    """:func:`logodds_band` on the row bands ``bounds[b]:bounds[b + 1]``, one per thread; the counts summed."""
    n_bands = bounds.shape[0] - 1
    counts = np.zeros((n_bands, 2), np.int64)
    for b in numba.prange(n_bands):
        o, fr = logodds_band(origin_cells, indptr, end_cells, end_kind, flags, val, mark, m0, stride, width,
                             height, bounds[b], bounds[b + 1], frame_offset, d_occ, d_free, half_alpha, l_min,
                             l_max)
        counts[b, 0] = o
        counts[b, 1] = fr
    return counts[:, 0].sum(), counts[:, 1].sum()

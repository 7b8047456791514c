"""The ray log-odds kernel on the compact table grid: 2 bytes a cell (see :mod:`stages.grid.logodds_compact`).

A cell is a ``uint16``: the low byte indexes the model's table of reachable log-odds values (0: never
updated), the high byte is the stamp of the last frame that updated it (``tag % 255 + 1``; 0: none since
the last clearing). An update looks the new index up in the table of its kind (occupied or free), so the
values are exactly the float64 ones. The stamps are cleared in the band's rows at the start of every call
and of every 255th frame, so a stamp equals the current one only if this frame set it. The geometry
(which cells a beam updates) is :mod:`stages.grid._logodds_rays`'s.

The free walk is written out in :func:`compact_band`'s beam loop (no call per beam) and finds cell ``t``'s
minor offset ``(e + 2 ddy t) // (2 ddx)`` in fixed point: ``pos = ceil(e 2^40 / 2 ddx)`` and
``inc = ceil(2 ddy 2^40 / 2 ddx)`` once per beam, then ``pos >> 40`` is the offset while
``2 ddx (t + 1) < 2^40`` (the rounding up adds less than ``(t + 1) / 2^40`` and the true value lies at least
``1 / (2 ddx)`` below the next integer), which holds for every line shorter than :data:`LONG_LINE`; longer
lines take the incremental Bresenham error (:func:`walk_error`). Each cell is loaded and stored back
(its new value when this frame has not updated it, else unchanged), so a frame's sporadic fresh cells
cost no mispredicted branch.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._logodds_rays import BEAM_HIT, LONG_LINE, SHIFT, fixed_ratio, free_span, occupied_cells

STAMP_PERIOD = 255  #: frames between two clearings of the stamps (the stamps 1..255)


@numba.njit(cache=True, nogil=True)
def _clear_stamps(cells, lo, hi):
    for i in range(lo, hi):
        cells[i] &= np.uint16(0xFF)


@numba.njit(cache=True, nogil=True)
def walk_error(cells, p, count, major, minor, e, two_dx, two_dy, cur, table):
    """Update ``count`` cells of a walk (:func:`~stages.grid._logodds_rays.free_span`) by the Bresenham error.

    For the lines of :data:`LONG_LINE` steps or more; ``cur`` is the frame's stamp << 8, ``table`` the next
    value index of each index. Returns the number of cells updated.
    """
    up = np.int64(p)
    n = 0
    e -= two_dx  # the error kept in [-2 ddx, 0): a step when it reaches 0
    step_e = two_dy - two_dx
    step_p = major + minor
    for _ in range(count):
        c = np.int64(cells[np.uint64(up)])  # signed: uint64 against int64 would compare in float64
        if (c ^ cur) >= 256:
            cells[np.uint64(up)] = cur | table[c & 0xFF]
            n += 1
        a = e + two_dy
        b = e + step_e
        step = a >= 0
        e = b if step else a
        up += step_p if step else major
    return n


@numba.njit(cache=True, nogil=True)
def occupied_frame(cells, ox, oy, end_cells, flags, e0, e1, half_alpha, width, height, row_lo, row_hi, cur, table):
    """The occupied updates of a frame's returns ``e0:e1`` when α > 0 (the cells of :func:`occupied_cells`)."""
    n = 0
    scratch = np.empty(2 * int(math.ceil(half_alpha)) + 6, np.int64)
    for e in range(e0, e1):
        if flags[e] & 1:
            for i in range(occupied_cells(ox, oy, end_cells[e, 0], end_cells[e, 1], half_alpha, width, height,
                                          row_lo, row_hi, scratch)):
                c = np.int64(cells[scratch[i]])
                if (c ^ cur) >= 256:
                    cells[scratch[i]] = cur | table[c & 0xFF]
                    n += 1
    return n


@numba.njit(cache=True, nogil=True)
def compact_band(origin_cells, indptr, end_cells, end_kind, flags, cells, occ_next, free_next, width, height,
                 row_lo, row_hi, frame_offset, half_alpha):
    """Trace every frame's beams into the flat compact grid ``cells``, updating only rows ``[row_lo, row_hi)``.

    As :func:`~stages.grid._logodds_packed.logodds_band`: every beam walked in frame order, so each cell of
    the band sees exactly the updates, in the order, of a serial run. Returns the numbers of occupied and
    free updates.
    """
    n_occ = 0
    n_free = 0
    for f in range(origin_cells.shape[0]):
        tag = frame_offset + f
        if f == 0 or tag % STAMP_PERIOD == 0:
            _clear_stamps(cells, row_lo * width, row_hi * width)
        cur = (tag % STAMP_PERIOD + 1) << 8
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1]
        if half_alpha > 0.0:
            n_occ += occupied_frame(cells, ox, oy, end_cells, flags, indptr[f], indptr[f + 1], half_alpha, width,
                                    height, row_lo, row_hi, cur, occ_next)
        else:  # the end cell alone, written out here: a call per beam costs more than the update
            for e in range(indptr[f], indptr[f + 1]):
                ex = end_cells[e, 0]
                ey = end_cells[e, 1]
                if flags[e] & 1 and 0 <= ex < width and row_lo <= ey < row_hi:
                    c = np.int64(cells[ey * width + ex])
                    if (c ^ cur) >= 256:
                        cells[ey * width + ex] = cur | occ_next[c & 0xFF]
                        n_occ += 1
        for e in range(indptr[f], indptr[f + 1]):
            if not flags[e] & 2:
                continue
            p, count, major, minor, err, two_dx, two_dy = free_span(
                ox, oy, end_cells[e, 0], end_cells[e, 1], end_kind[e] == BEAM_HIT, half_alpha, width, row_lo, row_hi)
            if count <= 0:
                continue
            if two_dx >= 2 * LONG_LINE:
                n_free += walk_error(cells, p, count, major, minor, err, two_dx, two_dy, cur, free_next)
                continue
            pos = fixed_ratio(err, two_dx) if two_dx > 0 else 0
            inc = fixed_ratio(two_dy, two_dx) if two_dx > 0 else 0
            q = np.int64(p)
            for _ in range(count):
                up = np.uint64(q + (pos >> SHIFT) * minor)
                c = np.int64(cells[up])
                fresh = (c ^ cur) >= 256
                new = cur | free_next[c & 0xFF]
                cells[up] = new if fresh else c
                n_free += fresh
                q += major
                pos += inc
    return n_occ, n_free


@numba.njit(cache=True, nogil=True, parallel=True)
def compact_bands(origin_cells, indptr, end_cells, end_kind, flags, cells, occ_next, free_next, width, height,
                  bounds, frame_offset, half_alpha):
    """:func:`compact_band` on the row bands ``bounds[b]:bounds[b + 1]``, one per thread; the counts summed."""
    n_bands = bounds.shape[0] - 1
    counts = np.zeros((n_bands, 2), np.int64)
    for b in numba.prange(n_bands):
        o, fr = compact_band(origin_cells, indptr, end_cells, end_kind, flags, cells, occ_next, free_next, width,
                             height, bounds[b], bounds[b + 1], frame_offset, half_alpha)
        counts[b, 0] = o
        counts[b, 1] = fr
    return counts[:, 0].sum(), counts[:, 1].sum()

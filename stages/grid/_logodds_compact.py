"""The ray log-odds kernel on the compact table grid: 2 bytes a cell (see :mod:`stages.grid.logodds_compact`).

A cell is a ``uint16``: the low byte indexes the model's table of reachable log-odds values (0: never
updated), the high byte is the stamp of the last frame that updated it (``tag % 255 + 1``; 0: none since
the last clearing). An update looks the new index up in the table of its kind (occupied or free), so the
values are exactly the float64 ones. The stamps are cleared in the band's rows at the start of every call
and of every 255th frame, so a stamp equals the current one only if this frame set it. The geometry
(which cells a beam updates) is :mod:`stages.grid._logodds_rays`'s.
"""

from __future__ import annotations

import math
import sys

import numba
import numpy as np

from ._logodds_rays import BEAM_HIT, free_span, occupied_cells

STAMP_PERIOD = 255  #: frames between two clearings of the stamps (the stamps 1..255)
_HIGH = 1 if sys.byteorder == "little" else 0  #: the byte of a uint16 cell that holds its stamp


@numba.njit(cache=True, nogil=True)
def _clear_stamps(cells, lo, hi):
    for i in range(lo, hi):
        cells[i] &= np.uint16(0xFF)


@numba.njit(cache=True, nogil=True)
def walk_compact(cells, stamps, p, count, major, minor, e, two_dx, two_dy, cur, table):
    """Update ``count`` cells of a walk (:func:`~stages.grid._logodds_rays.free_span`); the number updated.

    ``stamps`` is ``cells`` viewed as bytes: a cell's stamp is its high byte, so a cell this frame already
    updated costs one byte load and compare. ``cur`` is the frame's stamp << 8, ``table`` the next value
    index of each index.
    """
    up = np.int64(p)
    stamp = np.uint8(cur >> 8)
    n = 0
    # the error kept in [-2 ddx, 0): a step when it reaches 0; both candidates computed, then selected
    # (no branch to mispredict, a two-instruction dependency from one cell to the next)
    e -= two_dx
    step_e = two_dy - two_dx
    step_p = major + minor
    for _ in range(count):
        if stamps[np.uint64(2 * up + _HIGH)] != stamp:
            c = np.int64(cells[np.uint64(up)])  # signed: uint64 against int64 would compare in float64
            cells[np.uint64(up)] = cur | table[c & 0xFF]
            n += 1
        a = e + two_dy
        b = e + step_e
        step = a >= 0
        e = b if step else a
        up += step_p if step else major
    return n


@numba.njit(cache=True, nogil=True, inline="always")
def _touch(cells, i, cur, table):
    """One update of cell ``i`` unless it had one in this frame."""
    c = np.int64(cells[i])
    if (c >> 8) == (cur >> 8):
        return 0
    cells[i] = cur | table[c & 0xFF]
    return 1


@numba.njit(cache=True, nogil=True, inline="always")
def _occupied_beam(cells, ox, oy, ex, ey, half_alpha, width, height, row_lo, row_hi, scratch, cur, table):
    """The occupied updates of one return (its end cell alone when α = 0); their number."""
    if half_alpha <= 0.0:
        return _touch(cells, ey * width + ex, cur, table) if 0 <= ex < width and row_lo <= ey < row_hi else 0
    n = 0
    for i in range(occupied_cells(ox, oy, ex, ey, half_alpha, width, height, row_lo, row_hi, scratch)):
        n += _touch(cells, scratch[i], cur, table)
    return n


@numba.njit(cache=True, nogil=True)
def compact_band(origin_cells, indptr, end_cells, end_kind, flags, cells, occ_next, free_next, width, height,
                 row_lo, row_hi, frame_offset, half_alpha):
    """Trace every frame's beams into the flat compact grid ``cells``, updating only rows ``[row_lo, row_hi)``.

    As :func:`~stages.grid._logodds_rays.logodds_band`: every beam walked in frame order, so each cell of
    the band sees exactly the updates, in the order, of a serial run. Returns the numbers of occupied and
    free updates.
    """
    n_occ = 0
    n_free = 0
    scratch = np.empty(2 * int(math.ceil(max(half_alpha, 0.0))) + 6, np.int64)
    stamps = cells.view(np.uint8)
    for f in range(origin_cells.shape[0]):
        tag = frame_offset + f
        if f == 0 or tag % STAMP_PERIOD == 0:
            _clear_stamps(cells, row_lo * width, row_hi * width)
        cur = (tag % STAMP_PERIOD + 1) << 8
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1]
        for e in range(indptr[f], indptr[f + 1]):
            if flags[e] & 1:
                n_occ += _occupied_beam(cells, ox, oy, end_cells[e, 0], end_cells[e, 1], half_alpha, width, height,
                                        row_lo, row_hi, scratch, cur, occ_next)
        for e in range(indptr[f], indptr[f + 1]):
            if flags[e] & 2:
                p, count, major, minor, err, two_dx, two_dy = free_span(
                    ox, oy, end_cells[e, 0], end_cells[e, 1], end_kind[e] == BEAM_HIT, half_alpha, width, row_lo,
                    row_hi)
                if count > 0:
                    n_free += walk_compact(cells, stamps, p, count, major, minor, err, two_dx, two_dy, cur,
                                           free_next)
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

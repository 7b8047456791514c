"""Compiled kernels of column (slab) free space (numba, nopython, cached); see :mod:`stages.grid.slabs`.

The band ``[z_lo, z_hi]`` (map z) is split into ``n`` slabs of equal height. A ray walks exactly the
Bresenham cells of the band kernels (:mod:`stages.grid._band_kernels`); over each cell other than its
end cell the 3D segment spans the heights ``z(t_in) … z(t_out)`` (the band kernel's parameter range
over the cell's column), and the cell gets its visit (counters) or free update (log-odds) **in every
slab that height range overlaps** (none outside the band). The end cell is classified as in the
footprint model, in the slab of the point's height clamped into the band (a ground point: the bottom
slab). State is per slab and cell: flat arrays of ``n · H · W``; the counters put slab ``s`` of cell
``i`` at ``s · H · W + i``, the log-odds kernel (:mod:`stages.grid._slab_logodds_kernels`) at ``i · n + s``
(cell-major).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._band_kernels import _vote
from ._counter_kernels import END_VISIT, RAY_HIT, RAY_PASS


@numba.njit(cache=True, nogil=True, inline="always")
def slab_of(z, z_lo, h, n):
    """Slab of height ``z``, clamped into ``0 … n - 1``."""
    s = int(math.floor((z - z_lo) / h))
    return min(n - 1, max(0, s))


@numba.njit(cache=True, nogil=True, inline="always")
def slab_span(major_lo, p0a, p1a, z0, z1, z_lo, z_hi, n):
    """Slabs ``s_lo … s_hi`` the segment crosses over the cell column ``[major_lo, major_lo + 1]``.

    ``p0a``/``p1a`` are the segment's ends along the major axis (cell units), ``z0``/``z1`` their map z.
    ``s_lo > s_hi`` when the segment is outside the band there.
    """
    d = p1a - p0a
    if abs(d) < 1e-12:
        lo, hi = 0.0, 1.0
    else:
        ta = (major_lo - p0a) / d
        tb = (major_lo + 1.0 - p0a) / d
        lo = max(0.0, min(ta, tb))
        hi = min(1.0, max(ta, tb))
        if lo > hi:  # a Bresenham cell the continuous segment only grazes: its nearest point
            mid = min(1.0, max(0.0, (major_lo + 0.5 - p0a) / d))
            lo = mid
            hi = mid
    za = z0 + lo * (z1 - z0)
    zb = z0 + hi * (z1 - z0)
    z_min = min(za, zb)
    z_max = max(za, zb)
    if z_max < z_lo or z_min > z_hi:
        return 1, 0
    h = (z_hi - z_lo) / n
    return slab_of(max(z_min, z_lo), z_lo, h, n), slab_of(min(z_max, z_hi), z_lo, h, n)


@numba.njit(cache=True, nogil=True)
def slab_cast_frames(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, first, last,  # noqa: C901
                     width, height, local, z_lo, z_hi, n, visit, occupied, visit_stamp, hit_stamp, ground_end=True):
    """Cast frames ``first`` .. ``last - 1`` into flat int32 ``visit`` / ``occupied`` (``n · H · W``), in place.

    As :func:`stages.grid._band_kernels.band_cast_frames`, per slab. Without ``ground_end`` the end cell
    of a ground point (``RAY_PASS``) gets no visit of its own but is walked like the ray's other cells
    (a visit where the segment crosses the band over it). Returns the number of (cell, slab) visits of
    ray cells (end cells excluded) and the number of ray cells outside the band.
    """
    W = width
    size = width * height
    h = (z_hi - z_lo) / n
    n_in = 0
    n_out = 0
    for f in range(first, last):
        x0 = origin_cells[f, 0]
        y0 = origin_cells[f, 1]
        for e in range(indptr[f], indptr[f + 1]):
            x1 = end_cells[e, 0]
            y1 = end_cells[e, 1]
            kind = end_kind[e]
            i_end = slab_of(end_cont[e, 2], z_lo, h, n) * size + y1 * W + x1
            if kind != RAY_PASS or ground_end:
                _vote(visit, visit_stamp, i_end, f, local)
            if kind == RAY_HIT:
                _vote(occupied, hit_stamp, i_end, f, local)
            if kind == END_VISIT:
                continue
            dx = abs(x1 - x0)
            dy = abs(y1 - y0)
            shallow = dx >= dy
            if (shallow and x0 <= x1) or (not shallow and y0 <= y1):
                ax, ay, bx, by = x0, y0, x1, y1
            else:
                ax, ay, bx, by = x1, y1, x0, y0
            xstep = 1 if ax < bx else -1
            ystep = 1 if ay < by else -1
            d_major, d_minor = (dx, dy) if shallow else (dy, dx)
            axis = 0 if shallow else 1
            p0a = origin_cont[f, axis]
            p1a = end_cont[e, axis]
            z0 = origin_cont[f, 2]
            z1 = end_cont[e, 2]
            x = ax
            y = ay
            err = 0
            for _ in range(d_major + 1):
                if (x != x1 or y != y1 or not ground_end) and 0 <= x < W and 0 <= y < height:
                    major_lo = float(x) if shallow else float(y)
                    s_lo, s_hi = slab_span(major_lo, p0a, p1a, z0, z1, z_lo, z_hi, n)
                    if s_lo > s_hi:
                        n_out += 1
                    for s in range(s_lo, s_hi + 1):
                        _vote(visit, visit_stamp, s * size + y * W + x, f, local)
                        n_in += 1
                if shallow:
                    x += 1
                else:
                    y += 1
                err += 2 * d_minor
                if err >= d_major:
                    if shallow:
                        y += ystep
                    else:
                        x += xstep
                    err -= 2 * d_major
    return n_in, n_out


@numba.njit(cache=True, parallel=True, nogil=True)
def _slab_parallel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, width, height, local,
                   z_lo, z_hi, n, visit, occupied, visit_stamp, hit_stamp, counts, ground_end):
    n_chunks = visit.shape[0]
    n_frames = origin_cells.shape[0]
    for c in numba.prange(n_chunks):
        a, b = slab_cast_frames(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind,
                                c * n_frames // n_chunks, (c + 1) * n_frames // n_chunks, width, height, local,
                                z_lo, z_hi, n, visit[c], occupied[c], visit_stamp[c], hit_stamp[c], ground_end)
        counts[c, 0] = a
        counts[c, 1] = b


def slab_cast_parallel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, width: int, height: int,
                       local: bool, z_lo: float, z_hi: float, n_slabs: int,
                       n_chunks: int, ground_end: bool = True) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Cast all frames in ``n_chunks`` contiguous chunks with their own buffers (summed: exact).

    Returns ``(visit, occupied)`` as (n_slabs, height, width) int32 and the in-band / out-of-band counts.
    """
    size = int(width) * int(height) * int(n_slabs)
    visit = np.zeros((n_chunks, size), np.int32)
    occupied = np.zeros((n_chunks, size), np.int32)
    visit_stamp = np.full((n_chunks, size), -1, np.int32)
    hit_stamp = np.full((n_chunks, size), -1, np.int32)
    counts = np.zeros((n_chunks, 2), np.int64)
    _slab_parallel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, int(width), int(height),
                   bool(local), float(z_lo), float(z_hi), int(n_slabs), visit, occupied, visit_stamp, hit_stamp,
                   counts, bool(ground_end))
    shape = (int(n_slabs), int(height), int(width))
    return (visit.sum(axis=0, dtype=np.int32).reshape(shape), occupied.sum(axis=0, dtype=np.int32).reshape(shape),
            int(counts[:, 0].sum()), int(counts[:, 1].sum()))

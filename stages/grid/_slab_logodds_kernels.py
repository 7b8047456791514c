"""Compiled kernels of column (slab) log-odds free space (numba, nopython, cached); see :mod:`stages.grid.slabs`.

The slab geometry (:func:`stages.grid._slab_kernels.slab_of`, :func:`stages.grid._slab_kernels.slab_span`) is
that of the counter kernels in :mod:`stages.grid._slab_kernels`. State is per slab and cell, cell-major: slab
``s`` of cell ``i`` at ``i · n + s``. The kernel walks only the part of a line over which its segment can be
inside the band (:func:`_band_cells`), and collects a frame's hits and passes as two slab bit masks per cell
before updating each (slab, cell) once.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._band_kernels import _line
from ._slab_kernels import slab_of, slab_span


@numba.njit(cache=True, nogil=True, inline="always")
def _band_cells(p0a, p1a, z0, z1, z_lo, z_hi, ax0, ax1, a_end):
    """The line's major-axis cells ``a_lo … a_hi`` (within ``ax0 … ax1``) over which the segment can be in the band.

    The segment's heights run linearly from ``z0`` (at ``p0a`` on the major axis) to ``z1`` (at ``p1a``): it
    is inside ``[z_lo, z_hi]`` for ``t`` in one interval, over the major-axis range ``P_lo … P_hi``; every
    cell column ``[a, a + 1]`` meeting it lies in ``floor(P_lo) - 1 … floor(P_hi) + 1``. The end cell
    ``a_end`` is always included (a clearing beam's end cell is freed whatever its height).
    """
    if abs(z1 - z0) < 1e-12:
        if z0 < z_lo or z0 > z_hi:
            return a_end, a_end
        return ax0, ax1
    ta = (z_lo - z0) / (z1 - z0)
    tb = (z_hi - z0) / (z1 - z0)
    t_lo = max(0.0, min(ta, tb))
    t_hi = min(1.0, max(ta, tb))
    if t_lo > t_hi:
        return a_end, a_end
    pa = p0a + t_lo * (p1a - p0a)
    pb = p0a + t_hi * (p1a - p0a)
    lo = max(ax0, int(math.floor(min(pa, pb))) - 1)
    hi = min(ax1, int(math.floor(max(pa, pb))) + 1)
    return min(lo, a_end), max(hi, a_end)


@numba.njit(cache=True, nogil=True, inline="always")
def _boundary(j, p0a, d, z0, dz, z_lo, h, n):
    """The segment's parameter at the cell border ``j`` (major axis), its height there and the slab of it."""
    t = (float(j) - p0a) / d
    z = z0 + min(1.0, max(0.0, t)) * dz
    return t, z, slab_of(z, z_lo, h, n)


#: uint64 ones of the slab bit masks (a cell's slabs, bit ``s`` for slab ``s``: at most 64 slabs)
ONE = np.uint64(1)
TWO = np.uint64(2)


#: uint64 ones of the slab bit masks (a cell's slabs, bit ``s`` for slab ``s``: at most 64 slabs)
ONE = np.uint64(1)
TWO = np.uint64(2)

@numba.njit(cache=True, nogil=True)
def _hit_cells(f, e, origin_cells, end_cells, end_cont, width, height, half_alpha, z_lo, z_hi, n, hit_mask,
               pass_mask, cells, n_cells):
    """Flag the slabs return ``e`` of frame ``f`` hits in ``hit_mask`` (bit ``s`` of a cell: slab ``s``): its end
    cell and the cells of its line within ``half_alpha`` cells of it, in the slab of the return's height. A cell
    whose masks were empty is listed in ``cells``; returns the new number of listed cells.
    """
    ox = origin_cells[f, 0]
    oy = origin_cells[f, 1]
    ex = end_cells[e, 0]
    ey = end_cells[e, 1]
    bit = ONE << np.uint64(slab_of(end_cont[e, 2], z_lo, (z_hi - z_lo) / n, n))
    dxf = float(ex - ox)
    dyf = float(ey - oy)
    zc = math.sqrt(dxf * dxf + dyf * dyf)
    if 0 <= ex < width and 0 <= ey < height:
        c = ey * width + ex
        if hit_mask[c] == 0 and pass_mask[c] == 0:
            cells[n_cells] = c
            n_cells += 1
        hit_mask[c] |= bit
    if half_alpha <= 0.0 or zc == 0.0:
        return n_cells
    x1 = int(math.floor(ex + half_alpha * dxf / zc + 0.5))
    y1 = int(math.floor(ey + half_alpha * dyf / zc + 0.5))
    steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, x1, y1)
    a_end = ey if steep else ex
    reach = int(math.ceil(1.5 * half_alpha)) + 2
    for a in range(max(ax0, a_end - reach), min(ax1, a_end + reach) + 1):
        minor = ay0 + ystep * ((2 * ddy * (a - ax0) + ddx) // (2 * ddx)) if ddx > 0 else ay0
        cx, cy = (minor, a) if steep else (a, minor)
        if not (0 <= cx < width and 0 <= cy < height) or (cx == ex and cy == ey):
            continue
        qx = float(cx - ox)
        qy = float(cy - oy)
        if abs(math.sqrt(qx * qx + qy * qy) - zc) <= half_alpha:
            c = cy * width + cx
            if hit_mask[c] == 0 and pass_mask[c] == 0:
                cells[n_cells] = c
                n_cells += 1
            hit_mask[c] |= bit
    return n_cells


@numba.njit(cache=True, nogil=True)
def _pass_cells(f, e, origin_cells, origin_cont, end_cells, end_cont, kind, width, height,  # noqa: C901
                half_alpha, z_lo, z_hi, n, ground_end, hit_mask, pass_mask, cells, n_cells):
    """Flag the slabs beam ``e`` of frame ``f`` passes in ``pass_mask``: the cells of its line nearer than
    ``distance - half_alpha`` (a return, kind 0) or all of them (kind 1), in the slabs the segment crosses there
    (:func:`~stages.grid._slab_kernels.slab_span`), within :func:`_band_cells`' range, and the end cell of a
    kind-1 beam in the slab of its height (without ``ground_end``: like its other cells). Returns the new
    number of listed cells.

    The same slabs as ``slab_span`` cell by cell, with the same floating-point operations: each cell border's
    parameter, height and slab are computed once and shared by the two cells it separates (``slab_span``'s
    clamping changes nothing but at a cell the segment only grazes, which calls it); the Bresenham minor
    coordinate is stepped, not divided.
    """
    ox = origin_cells[f, 0]
    oy = origin_cells[f, 1]
    ex = end_cells[e, 0]
    ey = end_cells[e, 1]
    h = (z_hi - z_lo) / n
    dxf = float(ex - ox)
    dyf = float(ey - oy)
    zc = math.sqrt(dxf * dxf + dyf * dyf)
    steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, ex, ey)
    a_end = ey if steep else ex
    axis = 1 if steep else 0
    major_n = height if steep else width
    reach = int(math.ceil(1.5 * half_alpha)) + 2
    p0a, p1a, z0, z1 = origin_cont[f, axis], end_cont[e, axis], origin_cont[f, 2], end_cont[e, 2]
    a_lo, a_hi = _band_cells(p0a, p1a, z0, z1, z_lo, z_hi, ax0, ax1, a_end)
    a_lo = max(a_lo, 0)
    a_hi = min(a_hi, major_n - 1)
    d = p1a - p0a
    dz = z1 - z0
    stepped = abs(d) >= 1e-12
    t1, zb, sb = _boundary(a_lo, p0a, d, z0, dz, z_lo, h, n) if stepped else (0.0, 0.0, 0)
    num = 2 * ddy * (a_lo - ax0) + ddx
    quo = num // (2 * ddx) if ddx > 0 else 0
    rem = num - quo * 2 * ddx
    for a in range(a_lo, a_hi + 1):
        minor = ay0 + ystep * quo
        rem += 2 * ddy
        if rem >= 2 * ddx and ddx > 0:
            rem -= 2 * ddx
            quo += 1
        t0, za, sa = t1, zb, sb
        if stepped:
            t1, zb, sb = _boundary(a + 1, p0a, d, z0, dz, z_lo, h, n)
        cx, cy = (minor, a) if steep else (a, minor)
        if not (0 <= cx < width and 0 <= cy < height):
            continue
        if cx == ex and cy == ey and (kind == 0 or ground_end):
            if kind == 0:
                continue
            bits = ONE << np.uint64(slab_of(z1, z_lo, h, n))
        else:
            if kind == 0 and abs(a - a_end) <= reach:
                qx = float(cx - ox)
                qy = float(cy - oy)
                if math.sqrt(qx * qx + qy * qy) >= zc - half_alpha:
                    continue
            if not stepped or min(t0, t1) > 1.0 or max(t0, t1) < 0.0:
                s_lo, s_hi = slab_span(float(a), p0a, p1a, z0, z1, z_lo, z_hi, n)
            elif max(za, zb) < z_lo or min(za, zb) > z_hi:
                continue
            else:
                s_lo, s_hi = min(sa, sb), max(sa, sb)
            if s_lo > s_hi:
                continue
            bits = (TWO << np.uint64(s_hi)) - (ONE << np.uint64(s_lo))
        c = cy * width + cx
        if hit_mask[c] == 0 and pass_mask[c] == 0:
            cells[n_cells] = c
            n_cells += 1
        pass_mask[c] |= bits
    return n_cells


@numba.njit(cache=True, nogil=True)
def frame_collect(f, indptr, origin_cells, origin_cont, end_cells, end_cont, end_kind, width, height, half_alpha,
                  z_lo, z_hi, n, ground_end, hit_mask, pass_mask, cells):
    """Frame ``f``'s hits and passes as two slab bit masks per cell (``hit_mask``, ``pass_mask``: all zero
    before), the cells they touch listed in ``cells``; returns how many. A frame updates each (slab, cell)
    once, so what it does is the union of its beams' pairs whatever their order: the masks are that union.
    Releases the GIL, so frames can be collected in threads, each into its own buffers.
    """
    n_cells = 0
    for e in range(indptr[f], indptr[f + 1]):
        if end_kind[e] == 0:
            n_cells = _hit_cells(f, e, origin_cells, end_cells, end_cont, width, height, half_alpha, z_lo, z_hi, n,
                                 hit_mask, pass_mask, cells, n_cells)
        n_cells = _pass_cells(f, e, origin_cells, origin_cont, end_cells, end_cont, end_kind[e], width, height,
                              half_alpha, z_lo, z_hi, n, ground_end, hit_mask, pass_mask, cells, n_cells)
    return n_cells


@numba.njit(cache=True, nogil=True)
def frame_apply(cells, count, hit_mask, pass_mask, logodds, stamp, tag, n, d_occ, d_free, l_min, l_max):
    """Update the slabs of the ``count`` listed ``cells`` once each, in frame ``tag``: occupied where
    ``hit_mask`` has the slab (occupied wins), else free where ``pass_mask`` has it, clamped to ``l_min …
    l_max``; ``stamp`` the last frame of each, the masks cleared. Returns ``(n_occupied, n_free)``.
    """
    n_occ = 0
    n_free = 0
    for k in range(count):
        c = cells[k]
        mh = hit_mask[c]
        mp = pass_mask[c] & ~mh
        hit_mask[c] = 0
        pass_mask[c] = 0
        s = 0
        while mh != 0 or mp != 0:
            if mh & ONE:
                i = c * n + s
                stamp[i] = tag
                logodds[i] = min(l_max, max(l_min, logodds[i] + d_occ))
                n_occ += 1
            elif mp & ONE:
                i = c * n + s
                stamp[i] = tag
                logodds[i] = min(l_max, max(l_min, logodds[i] + d_free))
                n_free += 1
            mh >>= ONE
            mp >>= ONE
            s += 1
    return n_occ, n_free


@numba.njit(cache=True, nogil=True)
def slab_logodds_kernel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, logodds, stamp,
                        width, height, d_occ, d_free, half_alpha, l_min, l_max, z_lo, z_hi, n, ground_end=True):
    """Log-odds ray variant with slab free space, on flat ``logodds`` / ``stamp`` of ``H · W · n`` (cell-major:
    slab ``s`` of cell ``i`` at ``i · n + s``), frame by frame.

    As :func:`stages.grid._band_kernels.band_logodds_kernel`, per slab (``n`` at most 64: a cell's slabs are
    one 64-bit mask): each frame's hits and passes are collected (:func:`frame_collect`) and applied
    (:func:`frame_apply`) in frame order (with clamping the order matters; the threaded driver
    :func:`stages.grid.slabs.map_logodds_slabs` keeps it). ``stamp`` holds the last frame that touched a
    (slab, cell) (-1: never). Returns ``(n_occupied, n_free)`` updates.
    """
    hit_mask = np.zeros(width * height, np.uint64)
    pass_mask = np.zeros(width * height, np.uint64)
    cells = np.empty(width * height, np.int32)
    n_occ = 0
    n_free = 0
    for f in range(origin_cells.shape[0]):
        count = frame_collect(f, indptr, origin_cells, origin_cont, end_cells, end_cont, end_kind, width, height,
                           half_alpha, z_lo, z_hi, n, ground_end, hit_mask, pass_mask, cells)
        o, fr = frame_apply(cells, count, hit_mask, pass_mask, logodds, stamp, f, n, d_occ, d_free, l_min, l_max)
        n_occ += o
        n_free += fr
    return n_occ, n_free

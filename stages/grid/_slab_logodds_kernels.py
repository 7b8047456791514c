"""Compiled kernels of column (slab) log-odds free space (numba, nopython, cached); see :mod:`stages.grid.slabs`.

The slab geometry (:func:`stages.grid._slab_kernels.slab_of`, :func:`stages.grid._slab_kernels.slab_span`) is
that of the counter kernels in :mod:`stages.grid._slab_kernels`. State is per slab and cell, cell-major: slab
``s`` of cell ``i`` at ``i · n + s``. The kernel walks only the part of a line over which its segment can be
inside the band (:func:`_band_cells`), and counts a frame's hits per (slab, cell) before updating each once.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._band_kernels import _line
from ._slab_kernels import slab_of, slab_span


@numba.njit(cache=True, nogil=True, inline="always")
def _tally(hit_flag, stamp, touched, n_touched, i, tag, hit):
    """Touch (slab, cell) ``i`` in frame ``tag`` (a hit when ``hit``); list ``i`` when the frame first touches it."""
    if stamp[i] != tag:
        stamp[i] = tag
        touched[n_touched] = i
        n_touched += 1
    if hit:
        hit_flag[i] = 1
    return n_touched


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


@numba.njit(cache=True, nogil=True)
def _hit_tally(f, e, origin_cells, end_cells, end_cont, width, height, half_alpha, z_lo, z_hi, n, hits, stamp,
               touched, n_touched, tag):
    """The (slab, cell) pairs return ``e`` of frame ``f`` hits: its end cell and the cells of its line within
    ``half_alpha`` cells of it, in the slab of the return's height. Returns the new number of touched pairs.
    """
    ox = origin_cells[f, 0]
    oy = origin_cells[f, 1]
    ex = end_cells[e, 0]
    ey = end_cells[e, 1]
    s_end = slab_of(end_cont[e, 2], z_lo, (z_hi - z_lo) / n, n)
    dxf = float(ex - ox)
    dyf = float(ey - oy)
    zc = math.sqrt(dxf * dxf + dyf * dyf)
    if 0 <= ex < width and 0 <= ey < height:
        n_touched = _tally(hits, stamp, touched, n_touched, (ey * width + ex) * n + s_end, tag, True)
    if half_alpha <= 0.0 or zc == 0.0:
        return n_touched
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
            n_touched = _tally(hits, stamp, touched, n_touched, (cy * width + cx) * n + s_end, tag, True)
    return n_touched


@numba.njit(cache=True, nogil=True, inline="always")
def _boundary(j, p0a, d, z0, dz, z_lo, h, n):
    """The segment's parameter at the cell border ``j`` (major axis), its height there and the slab of it."""
    t = (float(j) - p0a) / d
    z = z0 + min(1.0, max(0.0, t)) * dz
    return t, z, slab_of(z, z_lo, h, n)


#: uint64 ones of the slab bit masks (a cell's slabs, bit ``s`` for slab ``s``: at most 64 slabs)
ONE = np.uint64(1)
TWO = np.uint64(2)


@numba.njit(cache=True, nogil=True)
def _beam_masks(f, e, origin_cont, end_cont, axis, ax0, ax1, a_end, major_n, z_lo, z_hi, n, masks):
    """OR the slabs beam ``e`` of frame ``f`` passes over each cell of its line into ``masks[a]`` (``a``: the
    major-axis cell, bit ``s``: slab ``s``), within the band range of :func:`_band_cells` clipped to the grid's
    ``0 … major_n - 1``; return that range.

    The same slabs as :func:`~stages.grid._slab_kernels.slab_span` cell by cell, with the same floating-point
    operations: each cell border's parameter, height and slab are computed once and shared by the two cells it
    separates (``slab_span``'s clamping changes nothing but at a cell the segment only grazes, which calls it).
    """
    p0a, p1a, z0, z1 = origin_cont[f, axis], end_cont[e, axis], origin_cont[f, 2], end_cont[e, 2]
    a_lo, a_hi = _band_cells(p0a, p1a, z0, z1, z_lo, z_hi, ax0, ax1, a_end)
    a_lo = max(a_lo, 0)
    a_hi = min(a_hi, major_n - 1)
    h = (z_hi - z_lo) / n
    d = p1a - p0a
    dz = z1 - z0
    stepped = abs(d) >= 1e-12
    t1, zb, sb = _boundary(a_lo, p0a, d, z0, dz, z_lo, h, n) if stepped else (0.0, 0.0, 0)
    for a in range(a_lo, a_hi + 1):
        t0, za, sa = t1, zb, sb
        if stepped:
            t1, zb, sb = _boundary(a + 1, p0a, d, z0, dz, z_lo, h, n)
        if not stepped or min(t0, t1) > 1.0 or max(t0, t1) < 0.0:
            s_lo, s_hi = slab_span(float(a), p0a, p1a, z0, z1, z_lo, z_hi, n)
        elif max(za, zb) < z_lo or min(za, zb) > z_hi:
            continue
        else:
            s_lo, s_hi = min(sa, sb), max(sa, sb)
        if s_lo <= s_hi:
            masks[a] |= (TWO << np.uint64(s_hi)) - (ONE << np.uint64(s_lo))
    return a_lo, a_hi


@numba.njit(cache=True, nogil=True)
def _group_tally(f, e, origin_cells, end_cells, s_end, kind, width, height, half_alpha, n, ground_end, masks,
                 a_lo, a_hi, hits, stamp, touched, n_touched, tag):
    """Tally the passes of a group of beams of frame ``f`` that end in beam ``e``'s cell (kind ``kind``, end slab
    ``s_end``): over the cells ``a_lo … a_hi`` of their common line, the slabs of ``masks`` (cleared on the way)
    of the cells nearer than ``distance - half_alpha`` (a return, kind 0) or all of them (kind 1), and the end
    cell of kind 1 in ``s_end`` (without ``ground_end``: its mask, as the other cells). The Bresenham minor
    coordinate is stepped, not divided. Returns the new number of touched (slab, cell) pairs.
    """
    ox = origin_cells[f, 0]
    oy = origin_cells[f, 1]
    ex = end_cells[e, 0]
    ey = end_cells[e, 1]
    dxf = float(ex - ox)
    dyf = float(ey - oy)
    zc = math.sqrt(dxf * dxf + dyf * dyf)
    steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, ex, ey)
    a_end = ey if steep else ex
    reach = int(math.ceil(1.5 * half_alpha)) + 2
    num = 2 * ddy * (a_lo - ax0) + ddx
    quo = num // (2 * ddx) if ddx > 0 else 0
    rem = num - quo * 2 * ddx
    for a in range(a_lo, a_hi + 1):
        minor = ay0 + ystep * quo
        rem += 2 * ddy
        if rem >= 2 * ddx and ddx > 0:
            rem -= 2 * ddx
            quo += 1
        m = masks[a]
        masks[a] = 0
        cx, cy = (minor, a) if steep else (a, minor)
        if not (0 <= cx < width and 0 <= cy < height):
            continue
        i = cy * width + cx
        if cx == ex and cy == ey and (kind == 0 or ground_end):
            if kind == 1:
                n_touched = _tally(hits, stamp, touched, n_touched, i * n + s_end, tag, False)
            continue
        if kind == 0 and abs(a - a_end) <= reach:
            qx = float(cx - ox)
            qy = float(cy - oy)
            if math.sqrt(qx * qx + qy * qy) >= zc - half_alpha:
                continue
        s = 0
        while m != 0:
            if m & ONE:
                n_touched = _tally(hits, stamp, touched, n_touched, i * n + s, tag, False)
            m >>= ONE
            s += 1
    return n_touched


@numba.njit(cache=True, nogil=True)
def _radix_order(keys):
    """The order of ``keys`` (non-negative int64 below 2 ** 48), stable: an LSD radix sort of 16-bit digits."""
    m = keys.shape[0]
    order = np.arange(m)
    tmp = np.empty(m, np.int64)
    count = np.empty(65537, np.int64)
    top = keys.max() if m else 0
    shift = 0
    while shift < 48 and (top >> shift) > 0:
        count[:] = 0
        for i in range(m):
            count[((keys[order[i]] >> shift) & 65535) + 1] += 1
        for i in range(65536):
            count[i + 1] += count[i]
        for i in range(m):
            digit = (keys[order[i]] >> shift) & 65535
            tmp[count[digit]] = order[i]
            count[digit] += 1
        order, tmp = tmp, order
        shift += 16
    return order


@numba.njit(cache=True, nogil=True)
def _frame_tally(f, indptr, origin_cells, origin_cont, end_cells, end_cont, end_kind, width, height, half_alpha,
                 z_lo, z_hi, n, ground_end, hits, stamp, touched, tag, masks, grouped=True):
    """Collect frame ``f``'s touched (slab, cell) pairs into ``touched`` (their hits in ``hits``); return how many.

    The frame's beams are grouped by (end cell, end slab, kind) (sorted by that key; the order of a frame's
    beams changes nothing, each (slab, cell) being updated once per frame): a group's beams walk the same
    Bresenham line and make the same hits, so its hits are tallied once (:func:`_hit_tally`), its passes'
    slabs OR-ed per cell (:func:`_beam_masks`) and tallied in one walk (:func:`_group_tally`). Exact: the same
    pairs as beam by beam (``grouped=False``: every beam its own group).
    """
    e0 = indptr[f]
    m = indptr[f + 1] - e0
    if m == 0:
        return 0
    h = (z_hi - z_lo) / n
    x_lo = end_cells[e0:e0 + m, 0].min()
    y_lo = end_cells[e0:e0 + m, 1].min()
    nx = end_cells[e0:e0 + m, 0].max() - x_lo + 1
    ny = end_cells[e0:e0 + m, 1].max() - y_lo + 1
    keys = np.empty(m, np.int64)
    group = grouped and nx < 2 ** 20 and ny < 2 ** 20
    for k in range(m):
        e = e0 + k
        if group:
            keys[k] = (((end_cells[e, 0] - x_lo) * ny + end_cells[e, 1] - y_lo) * n
                       + slab_of(end_cont[e, 2], z_lo, h, n)) * 2 + end_kind[e]
        else:
            keys[k] = k
    order = _radix_order(keys)  # keys below 2 ** 47
    ox = origin_cells[f, 0]
    oy = origin_cells[f, 1]
    n_touched = 0
    k = 0
    while k < m:
        e = e0 + order[k]
        key = keys[order[k]]
        kind = end_kind[e]
        ex = end_cells[e, 0]
        ey = end_cells[e, 1]
        if kind == 0:
            n_touched = _hit_tally(f, e, origin_cells, end_cells, end_cont, width, height, half_alpha, z_lo, z_hi,
                                   n, hits, stamp, touched, n_touched, tag)
        steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, ex, ey)
        a_end = ey if steep else ex
        axis = 1 if steep else 0
        major_n = height if steep else width
        g_lo = major_n
        g_hi = -1
        j = k
        while j < m and keys[order[j]] == key:
            lo, hi = _beam_masks(f, e0 + order[j], origin_cont, end_cont, axis, ax0, ax1, a_end, major_n, z_lo, z_hi,
                                 n, masks)
            if lo <= hi:
                g_lo = min(g_lo, lo)
                g_hi = max(g_hi, hi)
            j += 1
        if g_lo <= g_hi:
            n_touched = _group_tally(f, e, origin_cells, end_cells, slab_of(end_cont[e, 2], z_lo, h, n), kind, width,
                                     height, half_alpha, n, ground_end, masks, g_lo, g_hi, hits, stamp, touched,
                                     n_touched, tag)
        k = j
    return n_touched


@numba.njit(cache=True, nogil=True)
def frame_collect(f, indptr, origin_cells, origin_cont, end_cells, end_cont, end_kind, width, height, half_alpha,
                  z_lo, z_hi, n, ground_end, hits, seen, touched, masks, grouped=True):
    """Frame ``f``'s touched (slab, cell) pairs into ``touched`` (hits flagged in ``hits``, ``seen`` stamped with
    ``f``, ``masks`` all zero before and after): :func:`_frame_tally`. Returns how many; releases the GIL, so
    frames can be collected in threads, each into its own buffers.
    """
    return _frame_tally(f, indptr, origin_cells, origin_cont, end_cells, end_cont, end_kind, width, height,
                        half_alpha, z_lo, z_hi, n, ground_end, hits, seen, touched, f, masks, grouped)


@numba.njit(cache=True, nogil=True)
def frame_apply(touched, count, hits, logodds, stamp, tag, d_occ, d_free, l_min, l_max):
    """Update the ``count`` pairs of ``touched`` once each, in frame ``tag``: occupied where ``hits`` (then
    cleared), else free, clamped to ``l_min … l_max``; ``stamp`` the last frame of each. Returns ``(n_occupied,
    n_free)``.
    """
    n_occ = 0
    for k in range(count):
        i = touched[k]
        stamp[i] = tag
        if hits[i] > 0:
            logodds[i] = min(l_max, max(l_min, logodds[i] + d_occ))
            n_occ += 1
            hits[i] = 0
        else:
            logodds[i] = min(l_max, max(l_min, logodds[i] + d_free))
    return n_occ, count - n_occ


@numba.njit(cache=True, nogil=True)
def slab_logodds_kernel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, logodds, stamp,
                        width, height, d_occ, d_free, half_alpha, l_min, l_max, z_lo, z_hi, n, ground_end=True,
                        grouped=True):
    """Log-odds ray variant with slab free space, on flat ``logodds`` / ``stamp`` of ``H · W · n`` (cell-major:
    slab ``s`` of cell ``i`` at ``i · n + s``, so a ray cell's slabs are neighbours in memory), frame by frame.

    As :func:`stages.grid._band_kernels.band_logodds_kernel`, per slab (:func:`frame_collect`: the hits and
    the passes of each frame's beams, collected per frame; ``n`` at most 64, then :func:`frame_apply`). Each
    frame updates each (slab, cell) it touches once: occupied when one of its beams ends there (occupied
    wins, as the band kernel), else free, in frame order (with clamping the order matters; the threaded
    driver :func:`stages.grid.slabs.map_logodds_slabs` keeps it). ``stamp`` holds the last frame that touched
    a (slab, cell) (-1: never). Returns ``(n_occupied, n_free)`` updates.
    """
    size = width * height * n
    hits = np.zeros(size, np.uint8)
    seen = np.full(size, -1, np.int32)
    touched = np.empty(size, np.int32)
    masks = np.zeros(max(width, height), np.uint64)
    n_occ = 0
    n_free = 0
    for f in range(origin_cells.shape[0]):
        count = frame_collect(f, indptr, origin_cells, origin_cont, end_cells, end_cont, end_kind, width, height,
                              half_alpha, z_lo, z_hi, n, ground_end, hits, seen, touched, masks, grouped)
        o, fr = frame_apply(touched, count, hits, logodds, stamp, f, d_occ, d_free, l_min, l_max)
        n_occ += o
        n_free += fr
    return n_occ, n_free

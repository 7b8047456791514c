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
def _beam_tally(p, f, e, origin_cells, origin_cont, end_cells, end_cont, kind, width, height,  # noqa: C901
                half_alpha, z_lo, z_hi, n, ground_end, hits, stamp, touched, n_touched, tag):
    """Pass ``p`` of beam ``e`` of frame ``f``: the (slab, cell) pairs it hits (p = 0) or passes (p = 1).

    Pass 0 counts a return's end cell and the cells of its line within ``half_alpha`` cells of it in the
    slab of the return's height; pass 1 counts the cells of the line nearer than ``distance - half_alpha``
    (a return, kind 0) or all of them (kind 1) in the slabs the segment crosses there, and the end cell of
    a kind-1 beam in the slab of its height (without ``ground_end``: like its other cells). Returns the
    new number of touched (slab, cell) pairs.
    """
    ox = origin_cells[f, 0]
    oy = origin_cells[f, 1]
    ex = end_cells[e, 0]
    ey = end_cells[e, 1]
    s_end = slab_of(end_cont[e, 2], z_lo, (z_hi - z_lo) / n, n)
    dxf = float(ex - ox)
    dyf = float(ey - oy)
    zc = math.sqrt(dxf * dxf + dyf * dyf)
    if p == 0:
        if 0 <= ex < width and 0 <= ey < height:
            n_touched = _tally(hits, stamp, touched, n_touched, (ey * width + ex) * n + s_end, tag, True)
        if half_alpha <= 0.0 or zc == 0.0:
            return n_touched
        x1 = int(math.floor(ex + half_alpha * dxf / zc + 0.5))
        y1 = int(math.floor(ey + half_alpha * dyf / zc + 0.5))
    else:
        x1, y1 = ex, ey
    steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, x1, y1)
    a_end = ey if steep else ex
    axis = 1 if steep else 0
    reach = int(math.ceil(1.5 * half_alpha)) + 2
    if p == 0:
        a_lo = max(ax0, a_end - reach)
        a_hi = min(ax1, a_end + reach)
    else:
        a_lo, a_hi = _band_cells(origin_cont[f, axis], end_cont[e, axis], origin_cont[f, 2], end_cont[e, 2], z_lo,
                                 z_hi, ax0, ax1, a_end)
    for a in range(a_lo, a_hi + 1):
        minor = ay0 + ystep * ((2 * ddy * (a - ax0) + ddx) // (2 * ddx)) if ddx > 0 else ay0
        cx, cy = (minor, a) if steep else (a, minor)
        if not (0 <= cx < width and 0 <= cy < height):
            continue
        is_end = cx == ex and cy == ey
        i = cy * width + cx
        q = zc - reach - 1.0  # far enough from the return: the exact distance matters within reach only
        if abs(a - a_end) <= reach:
            qx = float(cx - ox)
            qy = float(cy - oy)
            q = math.sqrt(qx * qx + qy * qy)
        if p == 0:
            if not is_end and abs(q - zc) <= half_alpha:
                n_touched = _tally(hits, stamp, touched, n_touched, i * n + s_end, tag, True)
            continue
        if is_end and (kind == 0 or ground_end):
            if kind == 1:
                n_touched = _tally(hits, stamp, touched, n_touched, i * n + s_end, tag, False)
            continue
        if kind == 0 and q >= zc - half_alpha:
            continue
        s_lo, s_hi = slab_span(float(a), origin_cont[f, axis], end_cont[e, axis], origin_cont[f, 2],
                               end_cont[e, 2], z_lo, z_hi, n)
        for s in range(s_lo, s_hi + 1):
            n_touched = _tally(hits, stamp, touched, n_touched, i * n + s, tag, False)
    return n_touched


@numba.njit(cache=True, nogil=True)
def _frame_tally(f, indptr, origin_cells, origin_cont, end_cells, end_cont, end_kind, width, height, half_alpha,
                 z_lo, z_hi, n, ground_end, hits, stamp, touched, tag):
    """Collect frame ``f``'s touched (slab, cell) pairs into ``touched`` (their hits in ``hits``); return how many."""
    n_touched = 0
    for p in range(2):
        for e in range(indptr[f], indptr[f + 1]):
            kind = end_kind[e]
            if p == 0 and kind != 0:
                continue
            n_touched = _beam_tally(p, f, e, origin_cells, origin_cont, end_cells, end_cont, kind, width, height,
                                    half_alpha, z_lo, z_hi, n, ground_end, hits, stamp, touched, n_touched, tag)
    return n_touched


@numba.njit(cache=True, nogil=True, parallel=True)
def slab_logodds_kernel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, logodds, stamp,
                        width, height, frame_offset, d_occ, d_free, half_alpha, l_min, l_max, z_lo, z_hi, n,
                        ground_end=True, lanes=1):
    """Log-odds ray variant with slab free space, on flat ``logodds`` / ``stamp`` of ``H · W · n`` (cell-major:
    slab ``s`` of cell ``i`` at ``i · n + s``, so a ray cell's slabs are neighbours in memory).

    As :func:`stages.grid._band_kernels.band_logodds_kernel`, per slab (:func:`_beam_tally`: the hits and
    the passes of each beam, collected per frame). Each frame updates each (slab, cell) it touches once:
    occupied when one of its beams ends there (occupied wins, as the band kernel), else free. ``lanes``
    frames are collected at a time in parallel, each into its own buffers, and applied in frame order (with
    clamping the order matters), so the result is the same for any number of lanes. ``stamp`` holds the last
    frame that touched a (slab, cell) (-1: never). Returns ``(n_occupied, n_free)`` updates.
    """
    size = width * height * n
    hits = np.zeros((lanes, size), np.uint8)
    seen = np.full((lanes, size), -1, np.int32)
    touched = np.empty((lanes, size), np.int32)
    counts = np.zeros(lanes, np.int64)
    n_frames = origin_cells.shape[0]
    n_occ = 0
    n_free = 0
    for f0 in range(0, n_frames, lanes):
        for lane in numba.prange(lanes):
            counts[lane] = 0
            if f0 + lane < n_frames:
                counts[lane] = _frame_tally(f0 + lane, indptr, origin_cells, origin_cont, end_cells, end_cont,
                                            end_kind, width, height, half_alpha, z_lo, z_hi, n, ground_end,
                                            hits[lane], seen[lane], touched[lane], frame_offset + f0 + lane)
        for lane in range(lanes):
            for k in range(counts[lane]):
                i = touched[lane, k]
                stamp[i] = frame_offset + f0 + lane
                if hits[lane, i] > 0:
                    logodds[i] = min(l_max, max(l_min, logodds[i] + d_occ))
                    n_occ += 1
                else:
                    logodds[i] = min(l_max, max(l_min, logodds[i] + d_free))
                    n_free += 1
                hits[lane, i] = 0
    return n_occ, n_free

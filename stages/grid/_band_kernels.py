"""Compiled kernels of band free space (numba, nopython, cached); see :mod:`stages.grid.band`.

A ray from the sensor to an observed point walks exactly the Bresenham cells of the counter model
(:mod:`stages.grid._counter_kernels`: steep lines swapped, drawn from the left or bottom end, stepping
when the slope error reaches one half). Each cell of the ray **other than its end cell** gets its visit
(counters) or its free update (log-odds) only where the 3D segment passes through the robot's height
band ``[z_lo, z_hi]`` (map z) at that cell: the segment's parameter range ``[t_in, t_out]`` over the
cell is its range over the cell's column along the ray's major axis (in continuous cell coordinates),
and its height there runs linearly from ``z(t_in)`` to ``z(t_out)``, with
``z(t) = z_sensor + t (z_point - z_sensor)``. The end cell is classified as in the footprint model.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._counter_kernels import END_VISIT, RAY_HIT


@numba.njit(cache=True, nogil=True, inline="always")
def in_band(major_lo, p0a, p1a, z0, z1, z_lo, z_hi):
    """Whether the segment crosses the band over the cell column ``[major_lo, major_lo + 1]``.

    ``p0a``/``p1a`` are the segment's ends along the major axis (cell units), ``z0``/``z1`` their map z.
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
    return max(za, zb) >= z_lo and min(za, zb) <= z_hi


@numba.njit(cache=True, nogil=True, inline="always")
def _vote(counts, stamp, i, tag, local):
    if local:
        if stamp[i] == tag:
            return
        stamp[i] = tag
    counts[i] += 1


@numba.njit(cache=True, nogil=True)
def band_cast_frames(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, first, last,
                     width, height, local, z_lo, z_hi, visit, occupied, visit_stamp, hit_stamp):
    """Cast frames ``first`` .. ``last - 1`` into flat int32 ``visit`` / ``occupied`` (row-major), in place.

    ``origin_cont`` (F, 3) and ``end_cont`` (E, 3) are the continuous ``(u, v, z)`` of the sensors and
    points (``u, v`` in cells from the grid origin, ``z`` map z). With ``local``, a cell takes at most one
    visit and one occupied vote per frame (``*_stamp`` int64 scratch, start at -1). Returns the number of
    ray cells (end cells excluded) that got a visit, and the number left out because the segment was
    outside the band there.
    """
    W = width
    H = height
    n_in = 0
    n_out = 0
    for f in range(first, last):
        x0 = origin_cells[f, 0]
        y0 = origin_cells[f, 1]
        for e in range(indptr[f], indptr[f + 1]):
            x1 = end_cells[e, 0]
            y1 = end_cells[e, 1]
            kind = end_kind[e]
            i_end = y1 * W + x1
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
                if (x != x1 or y != y1) and 0 <= x < W and 0 <= y < H:
                    major_lo = float(x) if shallow else float(y)
                    if in_band(major_lo, p0a, p1a, z0, z1, z_lo, z_hi):
                        _vote(visit, visit_stamp, y * W + x, f, local)
                        n_in += 1
                    else:
                        n_out += 1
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
def _band_parallel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, width, height, local,
                   z_lo, z_hi, visit, occupied, visit_stamp, hit_stamp, counts):
    n_chunks = visit.shape[0]
    n_frames = origin_cells.shape[0]
    for c in numba.prange(n_chunks):
        a, b = band_cast_frames(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind,
                                c * n_frames // n_chunks, (c + 1) * n_frames // n_chunks, width, height, local,
                                z_lo, z_hi, visit[c], occupied[c], visit_stamp[c], hit_stamp[c])
        counts[c, 0] = a
        counts[c, 1] = b


def band_cast_parallel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, width: int, height: int,
                       local: bool, z_lo: float, z_hi: float, n_chunks: int) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Cast all frames in ``n_chunks`` contiguous chunks with their own buffers (summed: exact).

    Returns ``(visit, occupied)`` as (height, width) int32 and the in-band / out-of-band ray cell counts.
    """
    size = int(width) * int(height)
    visit = np.zeros((n_chunks, size), np.int32)
    occupied = np.zeros((n_chunks, size), np.int32)
    visit_stamp = np.full((n_chunks, size), -1, np.int64)
    hit_stamp = np.full((n_chunks, size), -1, np.int64)
    counts = np.zeros((n_chunks, 2), np.int64)
    _band_parallel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, int(width), int(height),
                   bool(local), float(z_lo), float(z_hi), visit, occupied, visit_stamp, hit_stamp, counts)
    shape = (int(height), int(width))
    return (visit.sum(axis=0, dtype=np.int32).reshape(shape), occupied.sum(axis=0, dtype=np.int32).reshape(shape),
            int(counts[:, 0].sum()), int(counts[:, 1].sum()))


@numba.njit(cache=True, nogil=True, inline="always")
def _lo_update(logodds, stamp, i, tag, occupied, delta, l_min, l_max):
    v = stamp[i]
    if v >= 0 and (v >> 1) == tag:
        return 0
    stamp[i] = tag * 2 + (1 if occupied else 0)
    value = logodds[i] + delta
    logodds[i] = min(l_max, max(l_min, value))
    return 1


@numba.njit(cache=True, nogil=True, inline="always")
def _line(ox, oy, x1, y1):
    """The footprint kernel's Bresenham line: steep lines swapped, drawn from the left end."""
    steep = abs(y1 - oy) > abs(x1 - ox)
    if steep:
        ax0, ay0, ax1, ay1 = oy, ox, y1, x1
    else:
        ax0, ay0, ax1, ay1 = ox, oy, x1, y1
    if ax0 > ax1:
        ax0, ax1 = ax1, ax0
        ay0, ay1 = ay1, ay0
    return steep, ax0, ay0, ax1, ax1 - ax0, abs(ay1 - ay0), 1 if ay0 < ay1 else -1


@numba.njit(cache=True, nogil=True)
def band_logodds_kernel(origin_cells, origin_cont, indptr, end_cells, end_cont, end_kind, logodds, stamp,  # noqa: C901
                        frame_offset, d_occ, d_free, half_alpha, l_min, l_max, z_lo, z_hi):
    """Log-odds ray variant with band free space, on flat ``logodds`` / ``stamp`` of ``(H, W)`` grids.

    Pass 0 marks every return's end cell and the cells of its line within ``half_alpha`` cells of it
    occupied (as the footprint kernel); pass 1 frees the cells of each beam's line nearer than
    ``distance - half_alpha`` (a return, kind 0) or all of them (kind 1), the end cell of a kind-1 beam
    always and every other cell only where the segment passes through the band. One update per cell per
    frame, the first (occupied wins). Returns ``(n_occupied, n_free)`` updates.
    """
    height = stamp.shape[0]
    width = stamp.shape[1]
    n_occ = 0
    n_free = 0
    lo = logodds.reshape(logodds.size)
    st = stamp.reshape(stamp.size)
    for f in range(origin_cells.shape[0]):
        tag = frame_offset + f
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1]
        for p in range(2):
            for e in range(indptr[f], indptr[f + 1]):
                kind = end_kind[e]
                if p == 0 and kind != 0:
                    continue
                ex = end_cells[e, 0]
                ey = end_cells[e, 1]
                dxf = float(ex - ox)
                dyf = float(ey - oy)
                zc = math.sqrt(dxf * dxf + dyf * dyf)
                inside_end = 0 <= ex < width and 0 <= ey < height
                if p == 0:
                    if inside_end:
                        n_occ += _lo_update(lo, st, ey * width + ex, tag, True, d_occ, l_min, l_max)
                    if half_alpha <= 0.0 or zc == 0.0:
                        continue
                    x1 = int(math.floor(ex + half_alpha * dxf / zc + 0.5))
                    y1 = int(math.floor(ey + half_alpha * dyf / zc + 0.5))
                else:
                    x1, y1 = ex, ey
                steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, x1, y1)
                a_end = ey if steep else ex
                a_lo, a_hi = ax0, ax1
                if p == 0:
                    reach = int(math.ceil(half_alpha)) + 2
                    a_lo = max(ax0, a_end - reach)
                    a_hi = min(ax1, a_end + reach)
                axis = 1 if steep else 0
                p0a = origin_cont[f, axis]
                p1a = end_cont[e, axis]
                for a in range(a_lo, a_hi + 1):
                    minor = ay0 + ystep * ((2 * ddy * (a - ax0) + ddx) // (2 * ddx)) if ddx > 0 else ay0
                    cx, cy = (minor, a) if steep else (a, minor)
                    if not (0 <= cx < width and 0 <= cy < height):
                        continue
                    is_end = cx == ex and cy == ey
                    if p == 1 and not is_end and not in_band(float(a), p0a, p1a, origin_cont[f, 2], end_cont[e, 2],
                                                       z_lo, z_hi):
                        continue
                    i = cy * width + cx
                    if kind == 1:
                        n_free += _lo_update(lo, st, i, tag, False, d_free, l_min, l_max)
                        continue
                    if is_end:
                        continue
                    qx = float(cx - ox)
                    qy = float(cy - oy)
                    d = math.sqrt(qx * qx + qy * qy)
                    if p == 0:
                        if abs(d - zc) <= half_alpha:
                            n_occ += _lo_update(lo, st, i, tag, True, d_occ, l_min, l_max)
                    elif d < zc - half_alpha:
                        n_free += _lo_update(lo, st, i, tag, False, d_free, l_min, l_max)
    return n_occ, n_free

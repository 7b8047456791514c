"""Today's (issue 4) ray log-odds kernel, kept as the reference the new kernel is tested against.

Not used by the library: :func:`stages.grid._logodds_kernels.logodds_band` replaced it (no per-cell
division or square root, a packed value-and-stamp grid, row bands). Same arguments as before:
``logodds`` float64, ``stamp`` and ``cast`` int32 grids.
"""

from __future__ import annotations

import math

import numba


@numba.njit(cache=True, nogil=True, inline="always")
def _update(logodds, stamp, x, y, tag, occupied, delta, l_min, l_max):
    """Apply one update to cell (x, y) unless it was updated in this frame (stamp >> 1 == tag)."""
    v = stamp[y, x]
    if v >= 0 and (v >> 1) == tag:
        return 0
    stamp[y, x] = tag * 2 + (1 if occupied else 0)
    value = logodds[y, x] + delta
    if value < l_min:
        value = l_min
    elif value > l_max:
        value = l_max
    logodds[y, x] = value
    return 1


@numba.njit(cache=True, nogil=True, inline="always")
def _first_trace(cast, ex, ey, tag, bit):
    """Mark beam kind ``bit`` of frame ``tag`` as traced at its end cell; False if it already was."""
    height, width = cast.shape
    if not (0 <= ex < width and 0 <= ey < height):
        return True
    v = cast[ey, ex]
    if v >= 0 and (v >> 3) == tag:
        if v & bit:
            return False
        cast[ey, ex] = v | bit
    else:
        cast[ey, ex] = tag * 8 + bit
    return True


@numba.njit(cache=True, nogil=True)
def reference_logodds_kernel(origin_cells, indptr, end_cells, end_kind, logodds, stamp, cast, frame_offset,  # noqa: C901
                    d_occ, d_free, half_alpha, l_min, l_max):
    """Trace every frame's beams into ``logodds`` in place; see :func:`stages.grid.cast_logodds`."""
    height, width = logodds.shape
    n_occ = 0
    n_free = 0
    for f in range(origin_cells.shape[0]):
        tag = frame_offset + f
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1]
        for p in range(2):  # pass 0: occupied cells of every return; pass 1: free cells
            for e in range(indptr[f], indptr[f + 1]):
                kind = end_kind[e]
                if p == 0 and kind != 0:
                    continue
                ex = end_cells[e, 0]
                ey = end_cells[e, 1]
                # identical beams (same frame, end cell, kind and pass) are traced once
                if not _first_trace(cast, ex, ey, tag, 1 if p == 0 else (2 if kind == 0 else 4)):
                    continue
                dxf = float(ex - ox)
                dyf = float(ey - oy)
                zc = math.sqrt(dxf * dxf + dyf * dyf)
                if p == 0:
                    if 0 <= ex < width and 0 <= ey < height:
                        n_occ += _update(logodds, stamp, ex, ey, tag, True, d_occ, l_min, l_max)
                    if half_alpha <= 0.0 or zc == 0.0:
                        continue
                    ux = dxf / zc
                    uy = dyf / zc
                    x0 = ox
                    y0 = oy
                    x1 = int(math.floor(ex + half_alpha * ux + 0.5))
                    y1 = int(math.floor(ey + half_alpha * uy + 0.5))
                else:
                    x0, y0, x1, y1 = ox, oy, ex, ey
                # the source system's Bresenham, as in grid.counters (steep lines swapped, drawn from the
                # left end); cell k of the line is at minor offset (2 dy k + dx) // (2 dx), exactly the
                # incremental error rule, so the occupied pass visits only the cells around the return
                steep = abs(y1 - y0) > abs(x1 - x0)
                if steep:
                    ax0, ay0, ax1, ay1 = y0, x0, y1, x1
                    a_end = ey
                else:
                    ax0, ay0, ax1, ay1 = x0, y0, x1, y1
                    a_end = ex
                if ax0 > ax1:
                    ax0, ax1 = ax1, ax0
                    ay0, ay1 = ay1, ay0
                ddx = ax1 - ax0
                ddy = abs(ay1 - ay0)
                ystep = 1 if ay0 < ay1 else -1
                a_lo, a_hi = ax0, ax1
                if p == 0:
                    reach = int(math.ceil(half_alpha)) + 2
                    a_lo = max(ax0, a_end - reach)
                    a_hi = min(ax1, a_end + reach)
                for a in range(a_lo, a_hi + 1):
                    minor = ay0 + ystep * ((2 * ddy * (a - ax0) + ddx) // (2 * ddx)) if ddx > 0 else ay0
                    if steep:
                        cx, cy = minor, a
                    else:
                        cx, cy = a, minor
                    if not (0 <= cx < width and 0 <= cy < height):
                        continue
                    if kind == 1:
                        n_free += _update(logodds, stamp, cx, cy, tag, False, d_free, l_min, l_max)
                        continue
                    if cx == ex and cy == ey:
                        continue
                    qx = float(cx - ox)
                    qy = float(cy - oy)
                    d = math.sqrt(qx * qx + qy * qy)
                    if p == 0:
                        if abs(d - zc) <= half_alpha:
                            n_occ += _update(logodds, stamp, cx, cy, tag, True, d_occ, l_min, l_max)
                    elif d < zc - half_alpha:
                        n_free += _update(logodds, stamp, cx, cy, tag, False, d_free, l_min, l_max)
    return n_occ, n_free

"""The compiled kernels of the log-odds model (numba, nopython, cached); see :mod:`stages.grid.logodds`.

- :func:`cloud_beams`: the beams of a point cloud's observations (one per observation);
- :func:`logodds_kernel`: the ray variant, each beam traced on the grid (Bresenham);
- :func:`beam_kernel`: the source system's per-cell cone model (scans only).

They are serial: with clamping the result depends on the order of the frames.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..model import GROUND, IGNORED, OBSTACLE

BEAM_HIT = 0  #: a return: free on the way, occupied within α/2 of it
BEAM_FREE = 1  #: free all the way to and including the end cell, nothing occupied (no return, ground point)


@numba.njit(cache=True, nogil=True)
def cloud_beams(frame_position, points, point_class, obs_frame, obs_point, origin_x, origin_y, resolution,
                 z_max, clear_range):
    """Return the end cell, kind and frame of every usable observation, and the counts.

    The counts are hits, clears, ground, skipped; see :func:`stages.grid.beams_from_cloud`.
    """
    n = obs_frame.shape[0]
    end_cells = np.empty((n, 2), np.int64)
    kind = np.empty(n, np.uint8)
    frame = np.empty(n, np.int64)
    counts = np.zeros(4, np.int64)  # hits, clears, ground, skipped
    m = 0
    for k in range(n):
        f = obs_frame[k]
        i = obs_point[k]
        cls = point_class[i]
        if cls == IGNORED:
            counts[3] += 1
            continue
        dx = points[i, 0] - frame_position[f, 0]
        dy = points[i, 1] - frame_position[f, 1]
        dz = points[i, 2] - frame_position[f, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        x = points[i, 0]
        y = points[i, 1]
        if dist >= z_max:
            if clear_range <= 0.0:
                counts[3] += 1
                continue
            scale = min(dist, clear_range) / dist
            x = frame_position[f, 0] + dx * scale
            y = frame_position[f, 1] + dy * scale
            kind[m] = BEAM_FREE
            counts[1] += 1
        elif cls == OBSTACLE:
            kind[m] = BEAM_HIT
            counts[0] += 1
        else:  # GROUND
            kind[m] = BEAM_FREE
            counts[1] += 1
        if cls == GROUND:
            counts[2] += 1
        end_cells[m, 0] = int(math.floor((x - origin_x) / resolution))
        end_cells[m, 1] = int(math.floor((y - origin_y) / resolution))
        frame[m] = f
        m += 1
    return end_cells[:m], kind[:m], frame[:m], counts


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
def logodds_kernel(origin_cells, indptr, end_cells, end_kind, logodds, stamp, cast, frame_offset,  # noqa: C901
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


@numba.njit(cache=True, nogil=True)
def beam_kernel(sensor, bearing, length, is_hit, beta, half_alpha, logodds, stamp, frame_offset,  # noqa: C901
                 d_occ, d_free, l_min, l_max):
    """Apply the per-cell cone model of every scan to ``logodds`` in place.

    See :func:`stages.grid.beam_model_logodds`.
    """
    height, width = logodds.shape
    n_occ = 0
    n_free = 0
    for s in range(sensor.shape[0]):
        tag = frame_offset + s
        sx = sensor[s, 0]
        sy = sensor[s, 1]
        valid = np.flatnonzero(np.isfinite(length[s]))
        if valid.size == 0:
            continue
        ref = bearing[s, valid[0]]
        rel = np.empty(valid.size)
        reach = 0.0
        for i in range(valid.size):
            b = valid[i]
            rel[i] = (bearing[s, b] - ref + math.pi) % (2 * math.pi) - math.pi
            r = length[s, b] + (half_alpha if is_hit[s, b] else 0.0)
            if r > reach:
                reach = r
        order = np.argsort(rel)
        rel_sorted = rel[order]
        beam_sorted = valid[order]
        x_lo = max(0, int(math.floor(sx - reach)) - 1)
        x_hi = min(width - 1, int(math.floor(sx + reach)) + 1)
        y_lo = max(0, int(math.floor(sy - reach)) - 1)
        y_hi = min(height - 1, int(math.floor(sy + reach)) + 1)
        for iy in range(y_lo, y_hi + 1):
            for ix in range(x_lo, x_hi + 1):
                dx = ix + 0.5 - sx
                dy = iy + 0.5 - sy
                r = math.sqrt(dx * dx + dy * dy)
                if r > reach:
                    continue
                phi = (math.atan2(dy, dx) - ref + math.pi) % (2 * math.pi) - math.pi
                # the nearest beam in bearing: a neighbour in sorted order, wrapping around the circle
                k = np.searchsorted(rel_sorted, phi)
                best = -1
                gap = 1e300
                for c in ((k - 1) % rel_sorted.size, k % rel_sorted.size):
                    g = abs((phi - rel_sorted[c] + math.pi) % (2 * math.pi) - math.pi)
                    if g < gap:
                        gap = g
                        best = c
                if gap > beta / 2:
                    continue
                b = beam_sorted[best]
                z = length[s, b]
                hit = is_hit[s, b]
                if r > (z + half_alpha if hit else z):
                    continue
                if hit and abs(r - z) < half_alpha:
                    delta = d_occ
                    flag = 1
                    n_occ += 1
                elif r <= z:
                    delta = d_free
                    flag = 0
                    n_free += 1
                else:
                    continue
                stamp[iy, ix] = tag * 2 + flag
                value = logodds[iy, ix] + delta
                logodds[iy, ix] = min(max(value, l_min), l_max)
    return n_occ, n_free

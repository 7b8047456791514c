"""The ray log-odds kernel: every beam traced on the grid, no per-cell division or square root.

Per beam, once: the Bresenham set-up, the squared-distance thresholds that reproduce the reference's
``sqrt(d) < zc - α/2`` / ``|sqrt(d) - zc| <= α/2`` tests exactly (found with a few square roots per ray),
the index along the major axis where free turns into occupied, and the clipping of the line to the grid
and to a row band (one division per bound). Per cell: one stamp test, an add, a clamp and the incremental
Bresenham error. The grid is one buffer of (value, stamp) pairs (:func:`stages.grid.new_state`).
The replaced kernel is :mod:`stages.grid._logodds_reference`, the tests' reference.
"""

from __future__ import annotations

import math

import numba
import numpy as np

BEAM_HIT = 0  #: a return: free on the way, occupied within α/2 of it
BEAM_FREE = 1  #: free all the way to and including the end cell, nothing occupied (no return, ground point)


@numba.njit(cache=True, nogil=True)
def trace_flags(indptr, end_cells, end_kind, cast, frame_offset):
    """Which beams to trace: bit 1 in the occupied pass, bit 2 in the free pass (the first of identical beams).

    Identical beams (same frame, end cell and kind) give identical updates, and a cell takes one update
    per frame, so tracing them once changes nothing but the time. ``cast`` (int32 grid) keeps per end
    cell the frame tag × 8 + the kinds already traced; end cells outside the grid are always traced.
    """
    height, width = cast.shape
    flags = np.zeros(end_kind.shape[0], np.uint8)
    for f in range(indptr.shape[0] - 1):
        tag = frame_offset + f
        for e in range(indptr[f], indptr[f + 1]):
            hit = end_kind[e] == BEAM_HIT
            ex = end_cells[e, 0]
            ey = end_cells[e, 1]
            if not (0 <= ex < width and 0 <= ey < height):
                flags[e] = 3 if hit else 2
                continue
            v = cast[ey, ex]
            bits = v & 7 if (v >= 0 and (v >> 3) == tag) else 0
            free_bit = 2 if hit else 4
            out = 0
            if hit and not bits & 1:
                out |= 1
                bits |= 1
            if not bits & free_bit:
                out |= 2
                bits |= free_bit
            cast[ey, ex] = tag * 8 + bits
            flags[e] = out
    return flags


@numba.njit(cache=True, nogil=True, inline="always")
def _first_step(k, ddx, ddy):
    """The first step ``t >= 0`` of a line (major run ``ddx``, minor run ``ddy``) whose minor offset is >= ``k``."""
    if k <= 0:
        return 0
    if ddy == 0:
        return 1 << 40
    return (2 * ddx * k - ddx + 2 * ddy - 1) // (2 * ddy)


@numba.njit(cache=True, nogil=True, inline="always")
def _clip_minor(a_lo, a_hi, ax0, ay0, ddx, ddy, ystep, m_lo, m_hi):
    """Narrow the major range ``[a_lo, a_hi]`` to the cells whose minor coordinate lies in ``[m_lo, m_hi]``.

    The minor offset ``(2 ddy t + ddx) // (2 ddx)`` never decreases with ``t = a - ax0``: one division per
    bound and ray, none per cell.
    """
    if ystep > 0:
        k0 = m_lo - ay0
        k1 = m_hi - ay0
    else:
        k0 = ay0 - m_hi
        k1 = ay0 - m_lo
    if k1 < 0 or k0 > ddy:
        return 1, 0
    a_lo = max(a_lo, ax0 + _first_step(k0, ddx, ddy))
    a_hi = min(a_hi, ax0 + _first_step(k1 + 1, ddx, ddy) - 1)
    return a_lo, a_hi


@numba.njit(cache=True, nogil=True, inline="always")
def _free_threshold(zc, half_alpha):
    """The least squared cell distance ``q`` with ``not sqrt(q) < zc - half_alpha`` (the reference's test)."""
    limit = zc - half_alpha
    if not limit > 0.0:
        return 0
    q = int(limit * limit)
    while q > 0 and not math.sqrt(float(q - 1)) < limit:
        q -= 1
    while math.sqrt(float(q)) < limit:
        q += 1
    return q


@numba.njit(cache=True, nogil=True, inline="always")
def _occupied_interval(zc, half_alpha):
    """The squared cell distances ``[q_lo, q_hi]`` with ``abs(sqrt(q) - zc) <= half_alpha`` (the reference's test)."""
    lo = max(zc - half_alpha, 0.0)
    q_lo = int(lo * lo)
    while q_lo > 0 and math.sqrt(float(q_lo - 1)) - zc >= -half_alpha:
        q_lo -= 1
    while not math.sqrt(float(q_lo)) - zc >= -half_alpha:
        q_lo += 1
    hi = zc + half_alpha
    q_hi = int(hi * hi) + 1
    while not math.sqrt(float(q_hi)) - zc <= half_alpha:
        q_hi -= 1
    while math.sqrt(float(q_hi + 1)) - zc <= half_alpha:
        q_hi += 1
    return q_lo, q_hi


@numba.njit(cache=True, nogil=True, inline="always")
def _touch(val, mark, p, m0, tag2, delta, l_min, l_max):
    """One update of the cell at ``val[p]`` (stamp ``mark[p + m0]``) unless it had one in this frame."""
    if (mark[p + m0] >> 1) == (tag2 >> 1):
        return 0
    mark[p + m0] = tag2
    value = val[p] + delta
    if value < l_min:
        value = l_min
    elif value > l_max:
        value = l_max
    val[p] = value
    return 1


@numba.njit(cache=True, nogil=True)
def _walk(val, mark, m0, stride, width, a_lo, a_hi, ax0, ay0, ddx, ddy, ystep, steep, tag2, delta, l_min, l_max):
    """Update the cells ``a_lo..a_hi`` (major axis) of a line: incremental Bresenham error, no division."""
    if a_hi < a_lo:
        return 0
    two_dx = 2 * ddx
    two_dy = 2 * ddy
    if ddx > 0:
        num = two_dy * (a_lo - ax0) + ddx
        minor = ay0 + ystep * (num // two_dx)
        rem = num % two_dx
    else:
        minor = ay0
        rem = 0
    if steep:
        p = (a_lo * width + minor) * stride
        major_step = width * stride
        minor_step = ystep * stride
    else:
        p = (minor * width + a_lo) * stride
        major_step = stride
        minor_step = ystep * width * stride
    n = 0
    tag = tag2 >> 1
    for _ in range(a_hi - a_lo + 1):
        # _touch, written out: a call per cell costs more than the update
        if (mark[p + m0] >> 1) != tag:
            mark[p + m0] = tag2
            value = val[p] + delta
            if value < l_min:
                value = l_min
            elif value > l_max:
                value = l_max
            val[p] = value
            n += 1
        p += major_step
        rem += two_dy
        if rem >= two_dx:
            rem -= two_dx
            p += minor_step
    return n


@numba.njit(cache=True, nogil=True, inline="always")
def _line(x0, y0, x1, y1):
    """The reference's Bresenham set-up: steep lines swapped, drawn from the left end."""
    steep = abs(y1 - y0) > abs(x1 - x0)
    if steep:
        ax0, ay0, ax1, ay1 = y0, x0, y1, x1
    else:
        ax0, ay0, ax1, ay1 = x0, y0, x1, y1
    if ax0 > ax1:
        ax0, ax1 = ax1, ax0
        ay0, ay1 = ay1, ay0
    ddx = ax1 - ax0
    ddy = abs(ay1 - ay0)
    ystep = 1 if ay0 < ay1 else -1
    return steep, ax0, ay0, ax1, ddx, ddy, ystep


@numba.njit(cache=True, nogil=True, inline="always")
def _dist2(a, ax0, ay0, ddx, ddy, ystep, oa, om):
    """Squared distance (cells²) from the origin ``(oa, om)`` to the line's cell at major coordinate ``a``."""
    minor = ay0 + ystep * ((2 * ddy * (a - ax0) + ddx) // (2 * ddx)) if ddx > 0 else ay0
    return (a - oa) * (a - oa) + (minor - om) * (minor - om)


@numba.njit(cache=True, nogil=True, inline="always")
def _clip(a_lo, a_hi, ax0, ay0, ddx, ddy, ystep, steep, width, row_lo, row_hi):
    """Clip a major range to the grid's columns and the band's rows."""
    if steep:  # major = row, minor = column
        a_lo = max(a_lo, row_lo)
        a_hi = min(a_hi, row_hi - 1)
        return _clip_minor(a_lo, a_hi, ax0, ay0, ddx, ddy, ystep, 0, width - 1)
    a_lo = max(a_lo, 0)
    a_hi = min(a_hi, width - 1)
    return _clip_minor(a_lo, a_hi, ax0, ay0, ddx, ddy, ystep, row_lo, row_hi - 1)


@numba.njit(cache=True, nogil=True)
def _free_beam(val, mark, m0, stride, width, row_lo, row_hi, ox, oy, ex, ey, hit, tag2, d_free, half_alpha,
               l_min, l_max):
    """The free cells of one beam: the whole line (no return), or the prefix nearer than ``zc - α/2``."""
    if max(oy, ey) < row_lo or min(oy, ey) >= row_hi:
        return 0
    steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, ex, ey)
    a_lo, a_hi = ax0, ax1
    if hit:
        dxf = float(ex - ox)
        dyf = float(ey - oy)
        q_free = _free_threshold(math.sqrt(dxf * dxf + dyf * dyf), half_alpha)
        oa, om = (oy, ox) if steep else (ox, oy)
        # the free cells are the first n from the origin (the distance grows along the line), end excluded
        n = 0 if q_free <= 0 else min(ddx, int(math.sqrt(float(q_free)) * ddx / math.sqrt(dxf * dxf + dyf * dyf)))
        sdir = 1 if oa == ax0 else -1
        while n < ddx and _dist2(oa + sdir * n, ax0, ay0, ddx, ddy, ystep, oa, om) < q_free:
            n += 1
        while n > 0 and _dist2(oa + sdir * (n - 1), ax0, ay0, ddx, ddy, ystep, oa, om) >= q_free:
            n -= 1
        if n == 0:
            return 0
        if sdir > 0:
            a_hi = ax0 + n - 1
        else:
            a_lo = ax1 - n + 1
    a_lo, a_hi = _clip(a_lo, a_hi, ax0, ay0, ddx, ddy, ystep, steep, width, row_lo, row_hi)
    return _walk(val, mark, m0, stride, width, a_lo, a_hi, ax0, ay0, ddx, ddy, ystep, steep, tag2, d_free,
                 l_min, l_max)


@numba.njit(cache=True, nogil=True)
def _occupied_beam(val, mark, m0, stride, width, height, row_lo, row_hi, ox, oy, ex, ey, tag2, d_occ, half_alpha,
                   l_min, l_max):
    """The occupied cells of one return: its end cell, and the cells around it within ``α/2`` in distance."""
    n = 0
    if 0 <= ex < width and 0 <= ey < height and row_lo <= ey < row_hi:
        n += _touch(val, mark, (ey * width + ex) * stride, m0, tag2, d_occ, l_min, l_max)
    if half_alpha <= 0.0 or (ex == ox and ey == oy):
        return n
    reach = int(math.ceil(half_alpha)) + 2
    if ey + reach < row_lo or ey - reach >= row_hi:
        return n
    dxf = float(ex - ox)
    dyf = float(ey - oy)
    zc = math.sqrt(dxf * dxf + dyf * dyf)
    q_lo, q_hi = _occupied_interval(zc, half_alpha)
    x1 = int(math.floor(ex + half_alpha * (dxf / zc) + 0.5))
    y1 = int(math.floor(ey + half_alpha * (dyf / zc) + 0.5))
    steep, ax0, ay0, ax1, ddx, ddy, ystep = _line(ox, oy, x1, y1)
    a_end = ey if steep else ex
    a_lo = max(ax0, a_end - reach)
    a_hi = min(ax1, a_end + reach)
    if ddx > 0:
        num = 2 * ddy * (a_lo - ax0) + ddx
        minor = ay0 + ystep * (num // (2 * ddx))
        rem = num % (2 * ddx)
    else:
        minor = ay0
        rem = 0
    for a in range(a_lo, a_hi + 1):
        cx, cy = (minor, a) if steep else (a, minor)
        if (0 <= cx < width and row_lo <= cy < row_hi and cy < height and cy >= 0 and not (cx == ex and cy == ey)
                and q_lo <= (cx - ox) * (cx - ox) + (cy - oy) * (cy - oy) <= q_hi):
            n += _touch(val, mark, (cy * width + cx) * stride, m0, tag2, d_occ, l_min, l_max)
        rem += 2 * ddy
        if rem >= 2 * ddx:
            rem -= 2 * ddx
            minor += ystep
    return n


@numba.njit(cache=True, nogil=True)
def logodds_band(origin_cells, indptr, end_cells, end_kind, flags, val, mark, m0, stride, width, height,
                 row_lo, row_hi, frame_offset, d_occ, d_free, half_alpha, l_min, l_max):
    """Trace every frame's beams, updating only the cells of rows ``[row_lo, row_hi)``.

    ``val`` holds cell ``i``'s log-odds at ``val[i * stride]`` and ``mark`` its stamp (frame tag × 2 +
    occupied) at ``mark[i * stride + m0]``: a packed layout is ``stride = 2, m0 = 1`` over one buffer
    (``mark`` an integer view of ``val``). Every beam is walked in frame order, so each cell of the band
    sees exactly the updates, in the order, of a serial run; see :func:`stages.grid.cast_logodds`.
    """
    n_occ = 0
    n_free = 0
    for f in range(origin_cells.shape[0]):
        tag = frame_offset + f
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1]
        for e in range(indptr[f], indptr[f + 1]):
            if flags[e] & 1:
                n_occ += _occupied_beam(val, mark, m0, stride, width, height, row_lo, row_hi, ox, oy,
                                        end_cells[e, 0], end_cells[e, 1], tag * 2 + 1, d_occ, half_alpha,
                                        l_min, l_max)
        for e in range(indptr[f], indptr[f + 1]):
            if flags[e] & 2:
                n_free += _free_beam(val, mark, m0, stride, width, row_lo, row_hi, ox, oy, end_cells[e, 0],
                                     end_cells[e, 1], end_kind[e] == BEAM_HIT, tag * 2, d_free, half_alpha,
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

"""The ray log-odds kernels' geometry: which cells a beam updates, with no per-cell division or square root.

Per beam, once: the Bresenham set-up (walked from the sensor's cell), the squared-distance thresholds that
reproduce the reference's ``sqrt(d) < zc - α/2`` / ``|sqrt(d) - zc| <= α/2`` tests exactly (found with a
few square roots per ray; none when α = 0), the number of free cells from the sensor, and, only for a line
that leaves the grid or the row band, its clipping (one division per bound); the walk's fixed-point set-up
(:func:`fixed_ratio`). Also the frames' identical beams (:func:`frame_flags`) and the row bands' work
(:func:`row_work`). Two representations share the geometry: the (value, stamp) grids of
:func:`stages.grid.new_state` (:mod:`stages.grid._logodds_packed`) and the compact table grid
(:mod:`stages.grid._logodds_compact`). The replaced kernel is :mod:`stages.grid._logodds_reference`, the
tests' reference.

The reference draws a line from its left end (the end with the lower major coordinate): cell ``t`` of it
has the minor offset ``(2 ddy t + ddx) // (2 ddx)``. Walked from the sensor, ``t`` steps away, the offset
is ``(e0 + 2 ddy t) // (2 ddx)`` with ``e0 = ddx`` when the sensor is the left end and ``ddx - 1`` when it
is the right end, so the same incremental rule (``e += 2 ddy``; step when ``e >= 2 ddx``) walks either way.
"""

from __future__ import annotations

import math

import numba
import numpy as np

BEAM_HIT = 0  #: a return: free on the way, occupied within α/2 of it
BEAM_FREE = 1  #: free all the way to and including the end cell, nothing occupied (no return, ground point)
SHIFT = 40  #: fraction bits of the walks' fixed-point minor offset (see :mod:`stages.grid._logodds_compact`)
LONG_LINE = 1 << 19  #: lines with at least this many steps (``ddx``) take the Bresenham error walk


@numba.njit(cache=True, nogil=True, inline="always")
def _trace_bits(bits, hit):
    """A beam's trace flags (bit 1 occupied pass, bit 2 free pass) given the kinds its end cell has traced
    this frame (``bits``: 1 a return, 2 a return's free pass, 4 a no-return's free pass); the new ``bits``.
    """
    free_bit = 2 if hit else 4
    out = 0
    if hit and not bits & 1:
        out |= 1
        bits |= 1
    if not bits & free_bit:
        out |= 2
        bits |= free_bit
    return out, bits


@numba.njit(cache=True, nogil=True)
def _grid_flags(indptr, end_cells, end_kind, width, height):
    """:func:`frame_flags` with a temporary per-cell grid (frame × 8 + the kinds traced): for many beams a cell."""
    cast = np.full(width * height, -1, np.int32)
    flags = np.zeros(end_kind.shape[0], np.uint8)
    for f in range(indptr.shape[0] - 1):
        for e in range(indptr[f], indptr[f + 1]):
            hit = end_kind[e] == BEAM_HIT
            ex = end_cells[e, 0]
            ey = end_cells[e, 1]
            if not (0 <= ex < width and 0 <= ey < height):
                flags[e] = 3 if hit else 2
                continue
            v = cast[ey * width + ex]
            flags[e], bits = _trace_bits(v & 7 if (v >> 3) == f else 0, hit)
            cast[ey * width + ex] = f * 8 + bits
    return flags


@numba.njit(cache=True, nogil=True)
def frame_flags(indptr, end_cells, end_kind, width, height):
    """Which beams to trace: bit 1 in the occupied pass, bit 2 in the free pass (the first of identical beams).

    Identical beams (same frame, end cell and kind) give identical updates, and a cell takes one update
    per frame, so tracing them once changes nothing but the time; end cells outside the grid are always
    traced. With fewer beams than a quarter of the cells, each frame's end cells are kept in a hash table
    with at least twice as many slots as the largest frame has beams, each slot tagged with the frame that
    filled it (so it is never cleared): it stays in cache, where a per-cell grid takes a cache miss a beam
    (W1: 0.21 s → 0.03–0.06 s); with more, a temporary per-cell grid (:func:`_grid_flags`; W2, 3 beams a
    cell: the hash table cost twice as much).
    """
    if 4 * end_kind.shape[0] >= width * height:
        return _grid_flags(indptr, end_cells, end_kind, width, height)
    most = 1
    for f in range(indptr.shape[0] - 1):
        most = max(most, indptr[f + 1] - indptr[f])
    bits_log = 6
    while (1 << bits_log) < 2 * most:
        bits_log += 1
    mask = (1 << bits_log) - 1
    keys = np.empty(mask + 1, np.int64)
    owner = np.full(mask + 1, -1, np.int32)
    traced = np.zeros(mask + 1, np.uint8)
    flags = np.zeros(end_kind.shape[0], np.uint8)
    for f in range(indptr.shape[0] - 1):
        for e in range(indptr[f], indptr[f + 1]):
            hit = end_kind[e] == BEAM_HIT
            ex = end_cells[e, 0]
            ey = end_cells[e, 1]
            if not (0 <= ex < width and 0 <= ey < height):
                flags[e] = 3 if hit else 2
                continue
            key = ey * width + ex
            h = ((key * np.int64(-7046029254386353131)) >> (64 - bits_log)) & mask  # Fibonacci hashing
            while owner[h] == f and keys[h] != key:
                h = (h + 1) & mask
            if owner[h] != f:
                owner[h] = f
                keys[h] = key
                traced[h] = 0
            flags[e], traced[h] = _trace_bits(traced[h], hit)
    return flags


@numba.njit(cache=True, nogil=True)
def row_work(origin_cells, indptr, end_cells, row_lo, row_hi):
    """The estimated work of each row of ``[row_lo, row_hi)``: each beam's cells spread evenly over its rows."""
    height = row_hi - row_lo
    diff = np.zeros(max(height, 0) + 1)
    if height <= 0:
        return diff[:0]
    for f in range(origin_cells.shape[0]):
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1] - row_lo
        for e in range(indptr[f], indptr[f + 1]):
            ey = end_cells[e, 1] - row_lo
            lo = min(max(min(oy, ey), 0), height - 1)
            hi = min(max(max(oy, ey), 0), height - 1)
            density = (max(abs(end_cells[e, 0] - ox), abs(ey - oy)) + 1.0) / (hi - lo + 1)
            diff[lo] += density
            diff[hi + 1] -= density
    return np.cumsum(diff)[:height]


@numba.njit(cache=True, nogil=True, inline="always")
def _setup(ox, oy, ex, ey):
    """The reference's line from the sensor cell ``(ox, oy)`` to ``(ex, ey)``, set up to be walked from the sensor.

    Returns steep, the sensor's major and minor coordinates, the major and minor directions towards the
    end, ``ddx``, ``ddy`` and the error ``e0`` at the sensor (see the module's docstring).
    """
    dx = ex - ox
    dy = ey - oy
    steep = abs(dy) > abs(dx)
    if steep:
        oa, om, da, dm = oy, ox, dy, dx
    else:
        oa, om, da, dm = ox, oy, dx, dy
    ddx = abs(da)
    sa = 1 if da >= 0 else -1
    sm = 1 if dm >= 0 else -1
    return steep, oa, om, sa, sm, ddx, abs(dm), ddx if da >= 0 else ddx - 1


@numba.njit(cache=True, nogil=True, inline="always")
def _first_step(k, e0, two_dx, two_dy):
    """The fewest steps from the sensor after which the minor offset ``(e0 + two_dy t) // two_dx`` is >= ``k``."""
    if k <= 0:
        return 0
    if two_dy == 0:
        return 1 << 40
    return (two_dx * k - e0 + two_dy - 1) // two_dy


@numba.njit(cache=True, nogil=True, inline="always")
def _clip_steps(t_lo, t_hi, oa, om, sa, sm, e0, two_dx, two_dy, a_lo, a_hi, m_lo, m_hi):
    """Narrow the steps ``[t_lo, t_hi]`` to the cells with major in ``[a_lo, a_hi]`` and minor in ``[m_lo, m_hi]``.

    The major coordinate is ``oa + sa t``; the minor offset never decreases with ``t``: one division per
    bound, none per cell.
    """
    if sa > 0:
        t_lo = max(t_lo, a_lo - oa)
        t_hi = min(t_hi, a_hi - oa)
    else:
        t_lo = max(t_lo, oa - a_hi)
        t_hi = min(t_hi, oa - a_lo)
    k0, k1 = (m_lo - om, m_hi - om) if sm > 0 else (om - m_hi, om - m_lo)
    if k1 < 0 or t_hi < t_lo:
        return 1, 0
    return max(t_lo, _first_step(k0, e0, two_dx, two_dy)), min(t_hi, _first_step(k1 + 1, e0, two_dx, two_dy) - 1)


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
def _dist2(t, e0, two_dx, two_dy):
    """Squared distance (cells²) from the sensor of the cell ``t`` steps from it."""
    m = (e0 + two_dy * t) // two_dx
    return t * t + m * m


@numba.njit(cache=True, nogil=True)
def _free_count(ddx, ddy, e0, half_alpha):
    """How many cells from the sensor lie nearer than ``zc - α/2`` (the distance grows along the line)."""
    if ddx == 0:
        return 0
    zc = math.sqrt(float(ddx * ddx + ddy * ddy))
    q_free = _free_threshold(zc, half_alpha)
    if q_free <= 0:
        return 0
    n = min(ddx, int(math.sqrt(float(q_free)) * ddx / zc))
    while n < ddx and _dist2(n, e0, 2 * ddx, 2 * ddy) < q_free:
        n += 1
    while n > 0 and _dist2(n - 1, e0, 2 * ddx, 2 * ddy) >= q_free:
        n -= 1
    return n


@numba.njit(cache=True, nogil=True, inline="always")
def free_span(ox, oy, ex, ey, hit, half_alpha, width, row_lo, row_hi):
    """The free cells of one beam as a walk from the sensor, clipped to the grid's columns and the band's rows.

    The whole line for a no-return; for a return (``hit``) the cells nearer than ``zc - α/2``, the end
    excluded (all but the end when α = 0: every other cell is nearer). Returns the flat index of the
    first cell, the number of cells (0: none), the major and minor steps (flat) and the error and its
    bounds ``2 ddx``, ``2 ddy`` for :func:`~stages.grid._logodds_packed.walk_packed` / the compact walk.
    """
    if max(oy, ey) < row_lo or min(oy, ey) >= row_hi:
        return 0, 0, 0, 0, 0, 0, 0
    steep, oa, om, sa, sm, ddx, ddy, e0 = _setup(ox, oy, ex, ey)
    n = ddx + 1
    if hit:
        n = ddx if half_alpha <= 0.0 else _free_count(ddx, ddy, e0, half_alpha)
    two_dx = 2 * ddx
    two_dy = 2 * ddy
    t_lo, t_hi = 0, n - 1
    if not (0 <= ox < width and row_lo <= oy < row_hi and 0 <= ex < width and row_lo <= ey < row_hi):
        if steep:  # major = row, minor = column
            t_lo, t_hi = _clip_steps(t_lo, t_hi, oa, om, sa, sm, e0, two_dx, two_dy, row_lo, row_hi - 1, 0, width - 1)
        else:
            t_lo, t_hi = _clip_steps(t_lo, t_hi, oa, om, sa, sm, e0, two_dx, two_dy, 0, width - 1, row_lo, row_hi - 1)
    if t_hi < t_lo:
        return 0, 0, 0, 0, 0, 0, 0
    e = e0
    m = om
    if t_lo > 0:
        num = e0 + two_dy * t_lo
        m = om + sm * (num // two_dx)
        e = num % two_dx
    a = oa + sa * t_lo
    if steep:
        return a * width + m, t_hi - t_lo + 1, sa * width, sm, e, two_dx, two_dy
    return m * width + a, t_hi - t_lo + 1, sa, sm * width, e, two_dx, two_dy


@numba.njit(cache=True, nogil=True)
def occupied_cells(ox, oy, ex, ey, half_alpha, width, height, row_lo, row_hi, out):
    """The occupied cells of one return in the band (flat indices into ``out``; their number returned).

    Its end cell, and the cells of the line from the sensor to ``end + α/2·u`` within ``α/2`` of the
    return's distance. ``out`` needs ``2 ceil(α/2) + 6`` entries.
    """
    n = 0
    if 0 <= ex < width and 0 <= ey < height and row_lo <= ey < row_hi:
        out[0] = ey * width + ex
        n = 1
    reach = int(math.ceil(half_alpha)) + 2
    if half_alpha <= 0.0 or (ex == ox and ey == oy) or ey + reach < row_lo or ey - reach >= row_hi:
        return n
    dxf = float(ex - ox)
    dyf = float(ey - oy)
    zc = math.sqrt(dxf * dxf + dyf * dyf)
    q_lo, q_hi = _occupied_interval(zc, half_alpha)
    x1 = int(math.floor(ex + half_alpha * (dxf / zc) + 0.5))
    y1 = int(math.floor(ey + half_alpha * (dyf / zc) + 0.5))
    steep, oa, om, sa, sm, ddx, ddy, e0 = _setup(ox, oy, x1, y1)
    a_end = ey if steep else ex
    t_lo, t_hi = _clip_steps(0, ddx, oa, om, sa, sm, e0, 2 * ddx, 2 * ddy, a_end - reach, a_end + reach, -(1 << 40),
                             1 << 40)
    if t_hi < t_lo or ddx == 0:
        return n
    num = e0 + 2 * ddy * t_lo
    m = om + sm * (num // (2 * ddx))
    e = num % (2 * ddx)
    a = oa + sa * t_lo
    for _ in range(t_hi - t_lo + 1):
        cx, cy = (m, a) if steep else (a, m)
        if (0 <= cx < width and row_lo <= cy < row_hi and 0 <= cy < height and not (cx == ex and cy == ey)
                and q_lo <= (cx - ox) * (cx - ox) + (cy - oy) * (cy - oy) <= q_hi):
            out[n] = cy * width + cx
            n += 1
        a += sa
        e += 2 * ddy
        if e >= 2 * ddx:
            e -= 2 * ddx
            m += sm
    return n


@numba.njit(cache=True, nogil=True, inline="always")
def fixed_ratio(num, den):
    """``ceil(num 2^40 / den)`` for ``0 <= num <= den < 2^21`` (a float estimate, then exact integer fix-ups)."""
    q = np.int64(float(num) * float(1 << SHIFT) / float(den))
    target = np.int64(num) << SHIFT
    while q * den < target:
        q += 1
    while q > 0 and (q - 1) * den >= target:
        q -= 1
    return q

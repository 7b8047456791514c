"""Global counters: every cell of every ray counted, walked from the sensor, serially or in row bands.

- **Walk**: a ray is the reference's Bresenham line (drawn from its left end, steep lines swapped), walked
  from the sensor's cell in the row-major ``visit``: cell ``t`` has the minor offset
  ``(e0 + 2 ddy t) // (2 ddx)`` with ``e0 = ddx`` when the sensor is the left end and ``ddx - 1`` when it
  is the right end, so one incremental rule walks either way; the minor step is selected without a branch.
- **uint16 counts, no check per cell**: a ray adds at most one to a cell, so after a *spill* (every count
  of 4096 or more moves its multiples of 4096 into the int32 ``over``: total = ``visit + 4096 · over``),
  which leaves every count below 4096, 61,440 more rays cannot wrap any count. The kernel counts the rays
  it casts and spills its rows when that budget runs out (the budget is kept in ``state`` between calls).
- **Row bands**: with several threads, each walks every ray but counts only the cells of its rows
  ``[row_lo, row_hi)``: a ray is clipped to the band once (one division per bound, for the rays that cross a
  band's edge), so a cell is counted by exactly one thread, every ray through it, with no per-thread copies;
  each thread spills and converts its own rows, so the one parallel region is the only synchronisation.

A frame whose sensor cell lies outside the grid takes a slower walk that checks every cell.
"""

from __future__ import annotations

import numba
import numpy as np

from ._counter_kernels import BUDGET, END_VISIT, RAY_HIT, UNIT

#: the longest steep ray (major steps) walked in fixed point: its numerators, times 2^32, fit in an int64
FX_MAX = 32_000


@numba.njit(cache=True, nogil=True)
def spill(visit, over, state, lo, hi):
    """Move the multiples of :data:`UNIT` of ``visit[lo:hi]`` into ``over``; reset the ray budget."""
    moved = 0
    for i in range(lo, hi):
        v = visit[i]
        if v >= UNIT:
            over[i] += np.int32(v >> 12)
            visit[i] = v & np.uint16(UNIT - 1)
            moved = 1
    state[0] = BUDGET
    state[1] |= moved  # whether ``over`` may hold anything


@numba.njit(cache=True, nogil=True)
def totals(out, visit, over, state, lo, hi, add):
    """``out[lo:hi]`` (int32) = (or ``+=`` with ``add``) the counts ``visit + UNIT · over``."""
    if state[1]:
        for i in range(lo, hi):
            v = np.int32(visit[i]) + over[i] * UNIT
            out[i] = out[i] + v if add else v
    else:
        for i in range(lo, hi):
            out[i] = out[i] + np.int32(visit[i]) if add else np.int32(visit[i])


@numba.njit(cache=True, nogil=True, inline="always")
def _first_t(k, ddx, ddy, e0):
    """The fewest steps from the sensor after which the walk's minor offset is >= ``k``."""
    if k <= 0:
        return 0
    if ddy == 0:
        return 1 << 40
    num = 2 * ddx * k - e0  # > 0; ceil(num / (2 ddy)) by a float division, made exact
    q = np.int64(num / (2 * ddy))
    while q * 2 * ddy < num:
        q += 1
    while (q - 1) * 2 * ddy >= num:
        q -= 1
    return q


@numba.njit(cache=True, nogil=True, inline="always")
def _band_steps(y0, steep, sa, sm, ddx, ddy, e0, row_lo, row_hi):
    """The steps ``t`` in ``[0, ddx]`` from the sensor's row ``y0`` whose cells lie in rows ``[row_lo, row_hi)``."""
    if steep:  # major = row
        t_lo, t_hi = (row_lo - y0, row_hi - 1 - y0) if sa > 0 else (y0 - row_hi + 1, y0 - row_lo)
        return max(t_lo, 0), min(t_hi, ddx)
    k_lo, k_hi = (row_lo - y0, row_hi - 1 - y0) if sm > 0 else (y0 - row_hi + 1, y0 - row_lo)
    if k_hi < 0:
        return 1, 0
    return _first_t(k_lo, ddx, ddy, e0), min(ddx, _first_t(k_hi + 1, ddx, ddy, e0) - 1)


@numba.njit(cache=True, nogil=True, inline="always")
def _walk(counts, i, n, major, minor, two_minor, two_major, err):
    """Add one to ``n`` cells from flat index ``i`` (the error kept in [-2 ddx, 0): a minor step at >= 0)."""
    step_err = two_minor - two_major
    both = major + minor
    for _ in range(n):
        counts[np.uint64(i)] += np.uint16(1)
        a = err + two_minor
        b = err + step_err  # both candidates from err: a two-instruction dependency (add, cmov) per cell
        step = a >= 0
        err = b if step else a
        i += both if step else major


@numba.njit(cache=True, nogil=True, inline="always")
def _fx_ceil(num, den):
    """``ceil(num · 2^32 / den)`` for ``0 <= num < 2^31``, ``0 < den``: a float division, made exact."""
    n = num << 32
    q = np.int64(num * 4294967296.0 / den)  # within one or two of the exact quotient
    while q * den < n:
        q += 1
    while (q - 1) * den >= n:
        q -= 1
    return q


@numba.njit(cache=True, nogil=True, inline="always")
def _walk_unit(counts, i, n, major, sm, frac, step):
    """:func:`_walk` for a minor stride ``sm`` of +-1 (steep rays): one add per cell.

    The index is the high half of a 32.32 fixed-point sum of ``i`` (the index without the minor offset)
    and the minor offset: ``frac`` = ``ceil(num · 2^32 / (2 ddx))`` at the first cell (``num``: the error
    numerator there), plus ``step`` = ``ceil(2 ddy · 2^32 / (2 ddx))`` a cell. Rounded up, the sum's integer
    part is the exact offset while ``(n + 1) · 2 ddx <= 2^32`` (see :data:`FX_MAX`).
    """
    if sm > 0:
        acc = (i << 32) + frac
        delta = (major << 32) + step
    else:  # i - floor(x) = floor(i + (2^32 - 1 - x · 2^32) / 2^32)
        acc = (i << 32) - frac + ((1 << 32) - 1)
        delta = (major << 32) - step
    for _ in range(n):
        counts[np.uint64(acc) >> np.uint64(32)] += np.uint16(1)
        acc += delta


@numba.njit(cache=True, nogil=True, inline="always")
def _walk_rows(counts, i, n, major, minor, frac, step):
    """:func:`_walk_unit` for shallow rays: the minor offset (in 32.32 fixed point) times the row stride.

    ``i``: the index without the minor offset; ``frac``, ``step`` as for :func:`_walk_unit`.
    """
    acc = frac
    for _ in range(n):
        counts[np.uint64(i + (acc >> 32) * minor)] += np.uint16(1)
        acc += step
        i += major


@numba.njit(cache=True, nogil=True)
def _walk_checked(x, y, n, steep, sa, sm, ddx, ddy, e0, width, row_lo, row_hi, visit):
    """Walk as :func:`_walk` in (x, y), counting only the cells inside the grid's band (sensor outside)."""
    err = e0 - 2 * ddx
    for _ in range(n):
        if 0 <= x < width and row_lo <= y < row_hi:
            visit[y * width + x] += np.uint16(1)
        err += 2 * ddy
        step = err >= 0
        if step:
            err -= 2 * ddx
        if steep:
            y += sa
            x += sm if step else 0
        else:
            x += sa
            y += sm if step else 0


@numba.njit(cache=True, nogil=True, inline="always")
def _ray_whole(x0, y0, x1, y1, W, visit):
    """Count every cell of one ray inside the grid, walked from its left (shallow) or bottom (steep) end."""
    dx = x1 - x0
    dy = y1 - y0
    adx = abs(dx)
    ady = abs(dy)
    if ady > adx:
        if ady >= FX_MAX:
            _walk(visit, y0 * W + x0, ady + 1, W if dy >= 0 else -W, 1 if dx >= 0 else -1, 2 * adx, 2 * ady,
                  -ady if dy >= 0 else -ady - 1)
        elif dy >= 0:  # at the bottom end the error is exactly one half
            _walk_unit(visit, y0 * W + x0, ady + 1, W, 1 if dx >= 0 else -1, 1 << 31, _fx_ceil(adx, ady))
        else:
            _walk_unit(visit, y1 * W + x1, ady + 1, W, 1 if dx <= 0 else -1, 1 << 31, _fx_ceil(adx, ady))
    elif adx == 0:  # the sensor's own cell
        visit[y0 * W + x0] += np.uint16(1)
    elif adx >= FX_MAX:
        _walk(visit, y0 * W + x0, adx + 1, 1 if dx >= 0 else -1, W if dy >= 0 else -W, 2 * ady, 2 * adx,
              -adx if dx >= 0 else -adx - 1)
    elif dx >= 0:  # at the left end too
        _walk_rows(visit, y0 * W + x0, adx + 1, 1, W if dy >= 0 else -W, 1 << 31, _fx_ceil(ady, adx))
    else:
        _walk_rows(visit, y1 * W + x1, adx + 1, 1, W if dy <= 0 else -W, 1 << 31, _fx_ceil(ady, adx))


@numba.njit(cache=True, nogil=True, inline="always")
def _ray(x0, y0, x1, y1, inside, W, row_lo, row_hi, visit):
    """Count the cells of one ray (sensor ``(x0, y0)`` to ``(x1, y1)``) that lie in rows ``[row_lo, row_hi)``."""
    if inside and row_lo <= y0 < row_hi and row_lo <= y1 < row_hi:
        _ray_whole(x0, y0, x1, y1, W, visit)
        return
    dx = x1 - x0
    dy = y1 - y0
    steep = abs(dy) > abs(dx)
    da, dm = (dy, dx) if steep else (dx, dy)
    ddx = abs(da)
    ddy = abs(dm)
    sa = 1 if da >= 0 else -1
    sm = 1 if dm >= 0 else -1
    e0 = ddx if da >= 0 else ddx - 1
    if not inside:
        _walk_checked(x0, y0, ddx + 1, steep, sa, sm, ddx, ddy, e0, W, row_lo, row_hi, visit)
        return
    t_lo, t_hi = _band_steps(y0, steep, sa, sm, ddx, ddy, e0, row_lo, row_hi)
    if t_hi < t_lo:
        return
    two_major = 2 * ddx  # > 0: a one-cell ray lies in the band or not at all
    num = e0 + 2 * ddy * t_lo  # the error numerator at t_lo
    n = t_hi - t_lo + 1
    if ddx < FX_MAX:
        frac, step = _fx_ceil(num, two_major), _fx_ceil(ddy, ddx)
        if steep:
            _walk_unit(visit, (y0 + sa * t_lo) * W + x0, n, sa * W, sm, frac, step)
        else:
            _walk_rows(visit, y0 * W + x0 + sa * t_lo, n, sa, sm * W, frac, step)
        return
    m = num // two_major  # the minor offset at t_lo, and the error there
    if steep:
        i, major, minor = (y0 + sa * t_lo) * W + x0 + sm * m, sa * W, sm
    else:
        i, major, minor = (y0 + sm * m) * W + x0 + sa * t_lo, sa, sm * W
    _walk(visit, i, n, major, minor, 2 * ddy, two_major, num - two_major * (m + 1))


@numba.njit(cache=True, nogil=True)
def _rays(end_cells, end_kind, e_lo, e_hi, x0, y0, inside, W, row_lo, row_hi, visit, occupied):
    """Count the rays ``e_lo .. e_hi - 1`` of one frame (sensor ``(x0, y0)``), only in rows ``[row_lo, row_hi)``."""
    for e in range(e_lo, e_hi):
        x1 = end_cells[e, 0]
        y1 = end_cells[e, 1]
        kind = end_kind[e]
        in_band = row_lo <= y1 < row_hi
        if kind == END_VISIT:
            if in_band:
                visit[y1 * W + x1] += np.uint16(1)
            continue
        if (y0 < row_lo and y1 < row_lo) or (y0 >= row_hi and y1 >= row_hi):
            continue
        _ray(x0, y0, x1, y1, inside, W, row_lo, row_hi, visit)
        if kind == RAY_HIT and in_band:
            occupied[y1 * W + x1] += 1


@numba.njit(cache=True, nogil=True)
def _rays_inside(end_cells, end_kind, e_lo, e_hi, x0, y0, W, visit, occupied):
    """:func:`_rays` for a sensor inside the grid, all rows (no clipping)."""
    for e in range(e_lo, e_hi):
        x1 = end_cells[e, 0]
        y1 = end_cells[e, 1]
        kind = end_kind[e]
        if kind == END_VISIT:
            visit[y1 * W + x1] += np.uint16(1)
            continue
        _ray_whole(x0, y0, x1, y1, W, visit)
        if kind == RAY_HIT:
            occupied[y1 * W + x1] += 1


@numba.njit(cache=True, nogil=True)
def cast_band(origin_cells, indptr, end_cells, end_kind, first, last, width, height, row_lo, row_hi, visit, over,
              occupied, state):
    """Global counters of frames ``first .. last - 1``, only the cells of rows ``[row_lo, row_hi)`` (in place).

    ``visit`` (uint16) + :data:`UNIT` · ``over`` (int32) and ``occupied`` (int32) are row-major
    (``iy * width + ix``); ``state`` = (rays left before the next spill, whether ``over`` was written).
    """
    W = width
    H = height
    if W * H >= 1 << 31:  # the fixed-point walk keeps an index in the high half of an int64
        raise ValueError("the counter kernels take grids of fewer than 2^31 cells")
    whole = row_lo == 0 and row_hi == H
    for f in range(first, last):
        x0 = origin_cells[f, 0]
        y0 = origin_cells[f, 1]
        inside = 0 <= x0 < W and 0 <= y0 < H
        e = indptr[f]
        while e < indptr[f + 1]:
            if state[0] == 0:
                spill(visit, over, state, row_lo * W, row_hi * W)
            stop = min(indptr[f + 1], e + state[0])
            state[0] -= stop - e
            if inside and whole:
                _rays_inside(end_cells, end_kind, e, stop, x0, y0, W, visit, occupied)
            else:
                _rays(end_cells, end_kind, e, stop, x0, y0, inside, W, row_lo, row_hi, visit, occupied)
            e = stop


@numba.njit(cache=True, nogil=True, parallel=True)
def cast_bands(origin_cells, indptr, end_cells, end_kind, width, height, bounds, visit, over, occupied, state, out):
    """:func:`cast_band` of all frames on the row bands ``bounds[b]:bounds[b + 1]``, one per thread, into the
    same buffers (``state[b]`` per band); each thread then writes its rows' counts into ``out`` (int32).
    """
    for b in numba.prange(bounds.shape[0] - 1):
        lo, hi = bounds[b], bounds[b + 1]
        cast_band(origin_cells, indptr, end_cells, end_kind, 0, origin_cells.shape[0], width, height, lo, hi, visit,
                  over, occupied, state[b])
        totals(out, visit, over, state[b], lo * width, hi * width, False)


@numba.njit(cache=True, nogil=True, parallel=True)
def cast_chunks(origin_cells, indptr, end_cells, end_kind, width, height, visit, over, occupied, state):
    """:func:`cast_band` on all rows, the frames split into ``len(visit)`` contiguous chunks, one per thread,
    each into its own buffers.
    """
    n_chunks = visit.shape[0]
    n_frames = origin_cells.shape[0]
    for c in numba.prange(n_chunks):
        cast_band(origin_cells, indptr, end_cells, end_kind, c * n_frames // n_chunks, (c + 1) * n_frames // n_chunks,
                  width, height, 0, height, visit[c], over[c], occupied[c], state[c])


@numba.njit(cache=True, nogil=True, parallel=True)
def sum_chunks(out, visit, over, state, n_parts):
    """``out`` (int32) = the counts of every chunk, summed, in ``n_parts`` contiguous parts, one per thread."""
    size = out.shape[0]
    for k in numba.prange(n_parts):
        lo, hi = k * size // n_parts, (k + 1) * size // n_parts
        for c in range(visit.shape[0]):
            totals(out, visit[c], over[c], state[c], lo, hi, c > 0)

"""Global counters on several threads in row bands: one set of counters, no per-thread copies, no sum.

Each thread walks every ray of every frame but counts only the cells of its rows ``[row_lo, row_hi)``: a
ray is clipped to the band once (one division per bound, for the rays that cross a band's edge), so a
cell is counted by exactly one thread, the visits of every ray through it, as the serial kernel counts
them (same Bresenham line, same uint16 counts with the exact int32 overflow carry). The bands write
disjoint parts of the one row-major ``visit`` and of the one transposed ``visit_t`` (steep rays, index
``ix · height + iy``: a band is a range of ``iy`` in every column), so the threads share no cache line
they both write but at band edges, and the whole working set is that of one thread.
"""

from __future__ import annotations

import numba
import numpy as np

from ._counter_kernels import END_VISIT, RAY_HIT, _bump


@numba.njit(cache=True, nogil=True, inline="always")
def _first_t(k, d_major, d_minor):
    """The fewest cells from the walk's start after which its minor offset is >= ``k``.

    The offset after ``t`` cells is ``(2 d_minor t + d_major) // (2 d_major)``.
    """
    if k <= 0:
        return 0
    if d_minor == 0:
        return 1 << 40
    return (2 * d_major * k - d_major + 2 * d_minor - 1) // (2 * d_minor)


@numba.njit(cache=True, nogil=True, inline="always")
def _band_steps(ay, ystep, shallow, d_major, d_minor, row_lo, row_hi):
    """The cells ``t`` in ``[0, d_major]`` of a walk from row ``ay`` that lie in rows ``[row_lo, row_hi)``."""
    if not shallow:  # major = row, walked upwards (the steep walk starts at its bottom end)
        return max(0, row_lo - ay), min(d_major, row_hi - 1 - ay)
    k_lo, k_hi = (row_lo - ay, row_hi - 1 - ay) if ystep > 0 else (ay - row_hi + 1, ay - row_lo)
    if k_hi < 0:
        return 1, 0
    return _first_t(k_lo, d_major, d_minor), min(d_major, _first_t(k_hi + 1, d_major, d_minor) - 1)


@numba.njit(cache=True, nogil=True)
def _walk_checked(x, y, n, shallow, xstep, ystep, d_major, d_minor, width, height, row_lo, row_hi, visit, over,
                  visit_t, over_t):
    """Walk as :func:`~stages.grid._counter_kernels._walk_counts` in (x, y), checking every cell (sensor outside)."""
    err = 0
    for _ in range(n):
        if 0 <= x < width and row_lo <= y < row_hi:
            if shallow:
                _bump(visit, over, y * width + x)
            else:
                _bump(visit_t, over_t, x * height + y)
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


@numba.njit(cache=True, nogil=True)
def _ray_in_band(x0, y0, x1, y1, inside, W, H, row_lo, row_hi, visit, over, visit_t, over_t):
    """Count the cells of one ray (from the sensor ``(x0, y0)`` to ``(x1, y1)``) that lie in the band."""
    if max(y0, y1) < row_lo or min(y0, y1) >= row_hi:
        return
    dx = abs(x1 - x0)
    dy = abs(y1 - y0)
    shallow = dx >= dy
    if (shallow and x0 <= x1) or (not shallow and y0 <= y1):  # from the left (shallow) or bottom (steep) end
        ax, ay, bx, by = x0, y0, x1, y1
    else:
        ax, ay, bx, by = x1, y1, x0, y0
    xstep = 1 if ax < bx else -1
    ystep = 1 if ay < by else -1
    d_major, d_minor = (dx, dy) if shallow else (dy, dx)
    if not inside:
        _walk_checked(ax, ay, d_major + 1, shallow, xstep, ystep, d_major, d_minor, W, H, row_lo, row_hi, visit, over,
                      visit_t, over_t)
        return
    t_lo, t_hi = 0, d_major
    if not (row_lo <= y0 < row_hi and row_lo <= y1 < row_hi):
        t_lo, t_hi = _band_steps(ay, ystep, shallow, d_major, d_minor, row_lo, row_hi)
        if t_hi < t_lo:
            return
    # the walk's state t_lo cells from its start: minor offset m, error 2 d_minor t + d_major - 2 d_major (m + 1)
    num = 2 * d_minor * t_lo + d_major
    m = num // (2 * d_major) if t_lo > 0 else 0
    if shallow:
        i, major, minor = (ay + ystep * m) * W + ax + t_lo, 1, ystep * W
        counts, overflow = visit, over
    else:
        i, major, minor = (ax + xstep * m) * H + ay + t_lo, 1, xstep * H
        counts, overflow = visit_t, over_t
    _walk_counts_from(counts, overflow, i, t_hi - t_lo + 1, major, minor, d_major, d_minor,
                      num - 2 * d_major * (m + 1))


@numba.njit(cache=True, nogil=True, inline="always")
def _walk_counts_from(counts, over, i, n, major_step, minor_step, d_major, d_minor, err):
    """:func:`~stages.grid._counter_kernels._walk_counts` from a given error (the walk's state mid-line)."""
    two_minor = 2 * d_minor
    step_err = 2 * d_minor - 2 * d_major
    both = major_step + minor_step
    for _ in range(n):
        _bump(counts, over, np.uint64(i))
        a = err + two_minor
        b = err + step_err
        step = a >= 0
        err = b if step else a
        i += both if step else major_step


@numba.njit(cache=True, nogil=True)
def cast_band(origin_cells, indptr, end_cells, end_kind, width, height, row_lo, row_hi, visit, over, visit_t, over_t,
              occupied):
    """Global counters of every frame's rays, counting only the cells of rows ``[row_lo, row_hi)`` (in place)."""
    W = width
    H = height
    for f in range(origin_cells.shape[0]):
        x0 = origin_cells[f, 0]
        y0 = origin_cells[f, 1]
        inside = 0 <= x0 < W and 0 <= y0 < H
        for e in range(indptr[f], indptr[f + 1]):
            x1 = end_cells[e, 0]
            y1 = end_cells[e, 1]
            kind = end_kind[e]
            in_band = row_lo <= y1 < row_hi
            if kind == END_VISIT:
                if in_band:
                    _bump(visit, over, y1 * W + x1)
                continue
            _ray_in_band(x0, y0, x1, y1, inside, W, H, row_lo, row_hi, visit, over, visit_t, over_t)
            if kind == RAY_HIT and in_band:
                occupied[y1 * W + x1] += 1


@numba.njit(cache=True, nogil=True, parallel=True)
def cast_bands(origin_cells, indptr, end_cells, end_kind, width, height, bounds, visit, over, visit_t, over_t,
               occupied):
    """:func:`cast_band` on the row bands ``bounds[b]:bounds[b + 1]``, one per thread, into the same counters."""
    for b in numba.prange(bounds.shape[0] - 1):
        cast_band(origin_cells, indptr, end_cells, end_kind, width, height, bounds[b], bounds[b + 1], visit, over,
                  visit_t, over_t, occupied)

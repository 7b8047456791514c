"""The compiled Bresenham ray-casting kernels of the counter model (numba, nopython, cached).

Used by :func:`stages.grid.cast_counters` (batch) and :class:`stages.online.IncrementalMapper` (kept
between keyframes); the public entry points are :class:`CounterBuffers` and :func:`cast_frames_parallel`.

- **Global counters** (every cell of every ray counted): the kernels of :mod:`stages.grid._counter_bands`,
  walked from the sensor in the row-major ``visit``, serially, in row bands of one set of buffers (each
  thread counts the cells of its rows) or in chunks of frames with their own buffers.
- **Counts**: visits are counted in uint16 (half the memory traffic of int32) with an int32 ``over`` part
  in units of 4096: the total is ``visit + 4096 · over``. Global counters spill a count's multiples of
  4096 into ``over`` every 61,440 rays (no check per cell; ``state`` keeps the budget); local counters
  carry a count that wraps past 65535 as 16 units (rare, and exact).
- **Local counters** (one vote per cell per frame): a ray only sets bits in a per-frame bitmap
  (``W·H/8`` bytes, which stays in L2), without a branch per cell; at the end of the frame the words
  inside the frame's bounding box are scanned, adding one vote per set bit to ``visit`` in memory
  order, and cleared. Hits go through a second bitmap, so a cell any ray of the frame hit gets one
  occupied vote ("occupied wins").
- **Threads**: local counters split the frames into contiguous chunks, each with its own buffers; the
  chunks are summed, so the result equals the serial one exactly (integer counts, no races).

Ray cells are the source system's Bresenham line (steep lines swapped, drawn from the left end,
stepping when the slope error reaches one half), in exact integer arithmetic; both ends count as
visits. A frame whose sensor cell lies outside the grid takes a slower path that bounds-checks every
cell. End cells must lie inside the grid.
"""

from __future__ import annotations

import numba
import numpy as np

# TBB is often too old where pip installs numba; prefer OpenMP, then numba's own work queue
numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

# end kinds of a ray
RAY_HIT = 0  #: visits along the ray, one occupied vote at the end cell
RAY_PASS = 1  #: visits along the ray and at the end cell, no occupied vote (ground points)
END_VISIT = 2  #: a visit at the end cell only, no ray (ground points, source-system behaviour)

# index of the lowest set bit of a 64-bit word from a de Bruijn multiplication
_DEBRUIJN = np.uint64(0x03F79D71B4CB0A89)
_DEBRUIJN_TABLE = np.array([0, 1, 48, 2, 57, 49, 28, 3, 61, 58, 50, 42, 38, 29, 17, 4, 62, 55, 59, 36, 53, 51, 43,
                            22, 45, 39, 33, 30, 24, 18, 12, 5, 63, 47, 56, 27, 60, 41, 37, 16, 54, 35, 52, 21, 44,
                            32, 23, 11, 46, 26, 40, 15, 34, 20, 31, 10, 25, 14, 19, 9, 13, 8, 7, 6], np.int64)
UNIT = 4096  #: the unit of the int32 overflow part of a count (global counters: total = visit + UNIT · over)
BUDGET = 65535 - (UNIT - 1)  #: global counters: rays that cannot wrap a uint16 count that is below the unit


def new_state(n: int) -> np.ndarray:
    """The kernels' ``state`` of ``n`` sets of fresh counters: (rays left before a spill, ``over`` written).

    Here, not in :mod:`stages.grid._counter_bands` (whose kernels spend and reset it), so that local counters, which
    have no state, do not import the band kernels.
    """
    state = np.zeros((n, 2), np.int64)
    state[:, 0] = BUDGET
    return state


@numba.njit(cache=True, inline="always")
def _bump(counts, over, i):
    """Add one to ``counts[i]`` in uint16, carrying a wrap into the int32 overflow array (65536 = 16 units)."""
    counts[i] = counts[i] + np.uint16(1)  # wraps at 65536 (this form compiles to a tight loop)
    if counts[i] == 0:
        over[i] += 16


@numba.njit(cache=True, inline="always")
def _or_word(bits, touched, n_touched, word, mask):
    old = bits[word]
    if old == 0:
        touched[n_touched] = word
        n_touched += 1
    bits[word] = old | mask
    return n_touched


@numba.njit(cache=True, inline="always")
def _word_votes(b, base, counts, over, table, carry):
    """Add one vote per set bit of word ``b`` (cells ``base`` .. ``base + 63``).

    Into uint16 ``counts`` with an overflow carry (``carry``), or straight into int32 ``counts``.
    """
    while b:
        low = b & (~b + np.uint64(1))
        i = base + table[(low * _DEBRUIJN) >> np.uint64(58)]
        if carry:
            _bump(counts, over, i)
        else:
            counts[i] += 1
        b ^= low


@numba.njit(cache=True, nogil=True)
def _flush(bits, touched, n_touched, counts, over, table, carry):
    """Add the votes of the touched words (see :func:`_word_votes`) and clear them."""
    for k in range(n_touched):
        word = touched[k]
        b = bits[word]
        bits[word] = np.uint64(0)
        _word_votes(b, word << 6, counts, over, table, carry)


@numba.njit(cache=True, nogil=True)
def _walk_bits(bits, touched, n_touched, i, n, major_step, minor_step, d_major, d_minor):
    """Set the bits of ``n`` cells of a Bresenham walk over flat indices (no branch per cell)."""
    # the error kept in [-d_major, d_major): a minor step when it reaches 0, selected without a branch
    err = -d_major
    two_minor = 2 * d_minor
    step_err = 2 * d_minor - 2 * d_major
    both = major_step + minor_step
    for _ in range(n):
        u = np.uint64(i)  # unsigned: no wrap-around fix-up per access
        bits[u >> np.uint64(6)] |= np.uint64(1) << (u & np.uint64(63))
        a = err + two_minor
        b = err + step_err  # both candidates from err: a two-instruction dependency (add, cmov) per cell
        step = a >= 0
        err = b if step else a
        i += both if step else major_step
    return n_touched


@numba.njit(cache=True, nogil=True)
def _flush_box(bits, x_lo, x_hi, y_lo, y_hi, width, counts, over, table):
    """Add a vote per set bit within rows ``y_lo..y_hi``, columns ``x_lo..x_hi``; clear the bits."""
    for y in range(y_lo, y_hi + 1):
        for word in range((y * width + x_lo) >> 6, ((y * width + x_hi) >> 6) + 1):
            b = bits[word]
            if b:
                bits[word] = np.uint64(0)
                _word_votes(b, word << 6, counts, over, table, True)


@numba.njit(cache=True, nogil=True)
def _walk_clipped(x, y, n, shallow, xstep, ystep, d_major, d_minor, width, height, bits, touched, n_touched):
    """Walk as :func:`_walk_bits` in (x, y), bounds-checking every cell (for sensors outside the grid)."""
    err = 0
    for _ in range(n):
        if 0 <= x < width and 0 <= y < height:
            i = y * width + x
            n_touched = _or_word(bits, touched, n_touched, i >> 6, np.uint64(1) << np.uint64(i & 63))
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
    return n_touched


@numba.njit(cache=True, nogil=True)
def cast_frames_into(origin_cells, indptr, end_cells, end_kind, first, last, width, height, visit, over, occupied,
                     seen, seen_touched, hit, hit_touched):
    """Ray-cast frames ``first`` .. ``last - 1`` into flat local counter buffers (serial, in place).

    ``visit`` (uint16) + 4096 · ``over`` (int32) and ``occupied`` (int32) are row-major
    (``iy * width + ix``). ``seen``/``hit`` are zeroed bitmaps of ``ceil(width·height/64)`` words,
    ``*_touched`` int64 scratch of the same length; they are left zeroed.
    """
    W = width
    H = height
    table = _DEBRUIJN_TABLE
    for f in range(first, last):
        x0 = origin_cells[f, 0]
        y0 = origin_cells[f, 1]
        inside = 0 <= x0 < W and 0 <= y0 < H
        n_seen = 0
        n_hit = 0
        bx_lo = bx_hi = min(max(x0, 0), W - 1)
        by_lo = by_hi = min(max(y0, 0), H - 1)
        for e in range(indptr[f], indptr[f + 1]):
            x1 = end_cells[e, 0]
            y1 = end_cells[e, 1]
            kind = end_kind[e]
            i_end = y1 * W + x1
            bx_lo = min(bx_lo, x1)
            bx_hi = max(bx_hi, x1)
            by_lo = min(by_lo, y1)
            by_hi = max(by_hi, y1)
            if kind != END_VISIT:
                dx = abs(x1 - x0)
                dy = abs(y1 - y0)
                shallow = dx >= dy
                # walk from the left end (shallow) or the bottom end (steep), as the source's Bresenham does
                if (shallow and x0 <= x1) or (not shallow and y0 <= y1):
                    ax, ay, bx, by = x0, y0, x1, y1
                else:
                    ax, ay, bx, by = x1, y1, x0, y0
                xstep = 1 if ax < bx else -1
                ystep = 1 if ay < by else -1
                d_major, d_minor = (dx, dy) if shallow else (dy, dx)
                if not inside:
                    n_seen = _walk_clipped(ax, ay, d_major + 1, shallow, xstep, ystep, d_major, d_minor, W, H, seen,
                                           seen_touched, n_seen)
                else:
                    major, minor = (1, ystep * W) if shallow else (W, xstep)
                    n_seen = _walk_bits(seen, seen_touched, n_seen, ay * W + ax, d_major + 1, major, minor, d_major,
                                        d_minor)
            if kind == END_VISIT:
                n_seen = _or_word(seen, seen_touched, n_seen, i_end >> 6, np.uint64(1) << np.uint64(i_end & 63))
            elif kind == RAY_HIT:
                n_hit = _or_word(hit, hit_touched, n_hit, i_end >> 6, np.uint64(1) << np.uint64(i_end & 63))
        if inside:
            _flush_box(seen, bx_lo, bx_hi, by_lo, by_hi, W, visit, over, table)
        else:
            _flush(seen, seen_touched, n_seen, visit, over, table, True)
        _flush(hit, hit_touched, n_hit, occupied, over, table, False)


@numba.njit(cache=True, parallel=True, nogil=True)
def _cast_parallel(origin_cells, indptr, end_cells, end_kind, width, height, visit, over, occupied, seen, seen_touched,
                   hit, hit_touched):
    n_chunks = visit.shape[0]
    n_frames = origin_cells.shape[0]
    for c in numba.prange(n_chunks):
        cast_frames_into(origin_cells, indptr, end_cells, end_kind, c * n_frames // n_chunks,
                         (c + 1) * n_frames // n_chunks, width, height, visit[c], over[c], occupied[c], seen[c],
                         seen_touched[c], hit[c], hit_touched[c])


def _total(visit16: np.ndarray, over: np.ndarray) -> np.ndarray:
    total = visit16.astype(np.int32)
    if over.any():
        total += over * UNIT
    return total


class CounterBuffers:
    """Flat counter buffers of one grid (uint16 visits with int32 overflow, int32 hits, bitmaps).

    Used by the batch kernel (one chunk per thread) and by the online mapper (kept between keyframes). A row
    per chunk: ``visit`` uint16, ``over``, ``occupied`` int32 (``W·H``), ``state`` int64 (2: the global
    counters' spill budget and whether ``over`` was written); local: bitmaps ``seen`` / ``hit`` (uint64,
    ``ceil(W·H / 64)`` words) and int64 touched lists; unused: 1.
    """

    def __init__(self, width: int, height: int, local: bool, chunks: int = 1) -> None:
        self.width, self.height, self.local = int(width), int(height), bool(local)
        size = self.width * self.height
        n_words = (size + 63) >> 6 if local else 1
        # allocated by NumPy, which asks for transparent huge pages on large arrays (fewer TLB misses)
        self.visit = np.zeros((chunks, size), np.uint16)
        self.over = np.zeros((chunks, size), np.int32)
        self.occupied = np.zeros((chunks, size), np.int32)
        self.state = new_state(chunks)  # global counters: rays left before a spill, whether over was written
        self.seen = np.zeros((chunks, n_words), np.uint64)
        self.hit = np.zeros((chunks, n_words), np.uint64)
        self.seen_touched = np.empty((chunks, n_words), np.int64)
        self.hit_touched = np.empty((chunks, n_words), np.int64)

    def cast(self, origin_cells, indptr, end_cells, end_kind, first: int, last: int) -> None:
        """Cast frames ``first`` .. ``last - 1`` serially into chunk 0."""
        if self.local:
            cast_frames_into(origin_cells, indptr, end_cells, end_kind, first, last, self.width, self.height,
                             self.visit[0], self.over[0], self.occupied[0], self.seen[0], self.seen_touched[0],
                             self.hit[0], self.hit_touched[0])
        else:
            from ._counter_bands import cast_band

            cast_band(origin_cells, indptr, end_cells, end_kind, first, last, self.width, self.height, 0, self.height,
                      self.visit[0], self.over[0], self.occupied[0], self.state[0])

    def cast_parallel(self, origin_cells, indptr, end_cells, end_kind) -> None:
        """Cast all frames, split into contiguous chunks, one per thread."""
        if self.local:
            _cast_parallel(origin_cells, indptr, end_cells, end_kind, self.width, self.height, self.visit, self.over,
                           self.occupied, self.seen, self.seen_touched, self.hit, self.hit_touched)
        else:
            from ._counter_bands import cast_chunks

            cast_chunks(origin_cells, indptr, end_cells, end_kind, self.width, self.height, self.visit, self.over,
                        self.occupied, self.state)

    def counters(self, copy: bool = True, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Return (visit, occupied) as (height, width) int32, summed over the chunks.

        With ``copy=False`` and one chunk, ``occupied`` is a view of the buffer (for a last call).
        ``threads``: global counters are summed serially for one chunk on one thread, else in parallel in
        ``max(chunks, threads)`` parts.
        """
        h, w = self.height, self.width
        if self.local:
            visit = np.zeros((h, w), np.int32)
            for c in range(len(self.visit)):
                visit += _total(self.visit[c], self.over[c]).reshape(h, w)
        else:
            from ._counter_bands import sum_chunks, totals

            visit = np.empty((h, w), np.int32)
            parts = max(len(self.visit), threads)
            if parts == 1:
                totals(visit.reshape(-1), self.visit[0], self.over[0], self.state[0], 0, w * h, False)
            else:
                sum_chunks(visit.reshape(-1), self.visit, self.over, self.state, parts)
        if not copy and len(self.occupied) == 1:
            return visit, self.occupied[0].reshape(h, w)
        return visit, self.occupied.sum(axis=0, dtype=np.int32).reshape(h, w)

    def set_counters(self, visit: np.ndarray, occupied: np.ndarray) -> None:
        """Replace the contents with given (height, width) counters (chunk 0; other chunks cleared)."""
        self.clear()
        flat = np.asarray(visit, np.int64).ravel()
        self.visit[0] = (flat % UNIT).astype(np.uint16)
        self.over[0] = (flat // UNIT).astype(np.int32)
        self.state[0, 1] = self.over[0].any()
        self.occupied[0] = np.asarray(occupied, np.int32).ravel()

    def clear(self) -> None:
        """Zero every counter (the bitmaps are left zeroed by the kernels themselves)."""
        for array in (self.visit, self.over, self.occupied):
            array[:] = 0
        self.state[:] = (BUDGET, 0)


def cast_frames_parallel(origin_cells, indptr, end_cells, end_kind, width: int, height: int, local: bool,
                         n_chunks: int, row_bands: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cast all frames on ``n_chunks`` threads (local counters: contiguous chunks of frames with their own
    buffers, summed; global counters: row bands of one set of buffers, :mod:`stages.grid._counter_bands`).

    ``row_bands`` (global counters) picks the scheme; by default bands when there are no more rays than
    grid cells. Each band's thread walks every ray, so with many short rays on a small grid (W2: 3 rays
    a cell) the per-ray set-up outweighs the per-thread buffers and their sum that bands save (W1: 0.16).
    Bands need global counters, ``n_chunks > 1`` and ``height >= 2 · n_chunks``; else ``n_chunks`` chunks (same
    counts). Returns ``(visit, occupied)`` as (height, width) int32, row 0 = bottom; ``occupied`` is the
    buffer itself, not a copy, when there is one set of buffers (bands, or one chunk).
    """
    if row_bands is None:
        row_bands = len(end_cells) <= width * height
    if local or n_chunks == 1 or height < 2 * n_chunks or not row_bands:
        buffers = CounterBuffers(width, height, local, chunks=n_chunks)
        buffers.cast_parallel(origin_cells, indptr, end_cells, end_kind)
        return buffers.counters(copy=False)
    from ._counter_bands import cast_bands
    from .logodds_state import _row_bands

    buffers = CounterBuffers(width, height, False)
    bounds = _row_bands(origin_cells, indptr, end_cells, 0, height, n_chunks)
    visit = np.empty((height, width), np.int32)
    cast_bands(origin_cells, indptr, end_cells, end_kind, width, height, bounds, buffers.visit[0], buffers.over[0],
               buffers.occupied[0], new_state(len(bounds) - 1), visit.reshape(-1))
    return visit, buffers.occupied[0].reshape(height, width)

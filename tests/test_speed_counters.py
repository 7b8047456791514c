"""Issue 13: global counters on several threads in row bands (one set of counters) count what one thread counts.

The row-band kernel (``stages.grid._counter_bands``) clips every ray to each thread's rows; these tests
compare it with the serial kernel and with the naive reference of ``tests/test_grid.py`` on rays that
cross band edges in every direction, sensors outside the grid, single-cell rays and thin grids.
"""

from __future__ import annotations

import numpy as np
import pytest

from stages.grid import END_VISIT, RAY_HIT, RAY_PASS, cast_counters
from stages.grid._counter_bands import BUDGET, FX_MAX, _band_steps
from stages.grid._counter_kernels import CounterBuffers, cast_frames_parallel
from stages.grid.logodds_state import _row_bands
from tests.test_grid import _kernel_inputs, reference_counters


def _random_frames(rng, w, h, n_frames):
    margin = 4  # some sensors outside the grid
    origins, rays = [], []
    for _ in range(n_frames):
        origins.append((int(rng.integers(-margin, w + margin)), int(rng.integers(-margin, h + margin))))
        kinds = rng.choice([RAY_HIT, RAY_HIT, RAY_PASS, END_VISIT], int(rng.integers(0, 30)))
        rays.append([(int(rng.integers(0, w)), int(rng.integers(0, h)), int(kind)) for kind in kinds])
    return origins, rays


@pytest.mark.parametrize("seed", range(2))
def test_row_bands_count_exactly_what_one_thread_counts(seed):
    rng = np.random.default_rng(seed)
    for _ in range(15):
        w, h = int(rng.integers(1, 40)), int(rng.integers(1, 40))
        origins, rays = _random_frames(rng, w, h, int(rng.integers(1, 6)))
        inputs = _kernel_inputs(origins, rays)
        ref_visit, ref_occupied = reference_counters(origins, rays, w, h, False)
        for threads in (2, 3):
            for row_bands in (None, True, False):  # the default rule, and either scheme
                visit, occupied = cast_frames_parallel(*inputs, w, h, False, threads, row_bands=row_bands)
                assert np.array_equal(visit, ref_visit) and np.array_equal(occupied, ref_occupied), (w, h, threads)


def test_a_fan_of_long_rays_across_every_band_edge():
    # one sensor in the middle of a tall grid, rays to every border cell: each crosses several band edges,
    # shallow and steep, upwards and downwards
    w, h = 41, 97
    border = [(x, 0) for x in range(w)] + [(x, h - 1) for x in range(w)] + [(0, y) for y in range(h)]
    border += [(w - 1, y) for y in range(h)]
    origins, rays = [(20, 48)], [[(x, y, RAY_HIT) for x, y in border]]
    ref_visit, ref_occupied = reference_counters(origins, rays, w, h, False)
    for threads in (2, 4, 7):
        visit, occupied = cast_counters(*_kernel_inputs(origins, rays), width=w, height=h, local=False,
                                        threads=threads)
        assert np.array_equal(visit, ref_visit) and np.array_equal(occupied, ref_occupied)


def test_band_steps_are_the_cells_of_the_walk_in_the_band():
    # the clipped range of a walk from the sensor is exactly its cells whose row lies in the band:
    # shallow (the row is the minor offset) and steep (the row is the major step), either direction
    rng = np.random.default_rng(3)
    for _ in range(600):
        ddx = int(rng.integers(1, 60))
        ddy = int(rng.integers(0, ddx + 1))
        y0, steep = int(rng.integers(-20, 80)), bool(rng.integers(0, 2))
        sa, sm = int(rng.choice([-1, 1])), int(rng.choice([-1, 1]))
        e0 = ddx if sa > 0 else ddx - 1  # the sensor is the line's left end, or its right end
        row_lo = int(rng.integers(-10, 70))
        row_hi = row_lo + int(rng.integers(1, 30))
        if steep:
            rows = [y0 + sa * t for t in range(ddx + 1)]
        else:
            rows = [y0 + sm * ((e0 + 2 * ddy * t) // (2 * ddx)) for t in range(ddx + 1)]
        inside = [t for t, y in enumerate(rows) if row_lo <= y < row_hi]
        t_lo, t_hi = _band_steps(y0, steep, sa, sm, ddx, ddy, e0, row_lo, row_hi)
        assert list(range(t_lo, t_hi + 1)) == inside, (ddx, ddy, y0, steep, sa, sm, row_lo, row_hi)


def test_bands_split_the_rows_and_the_counts_carry_past_65535():
    # the bands tile the rows; 70,000 steep rays through the band edge carry into the overflow exactly
    n = 70_000
    origins = np.array([[1, 0]])
    ends = np.tile([[2, 9]], (n, 1))
    bounds = _row_bands(origins, np.array([0, n]), ends, 0, 10, 2)
    assert bounds[0] == 0 and bounds[-1] == 10 and len(bounds) == 3 and 0 < bounds[1] < 10
    visit, occupied = cast_frames_parallel(origins, np.array([0, n]), ends, np.zeros(n, np.uint8), 3, 10, False, 2,
                                           row_bands=True)
    one, _ = reference_counters([(1, 0)], [[(2, 9, RAY_HIT)]], 3, 10, False)
    assert np.array_equal(visit, one * n) and occupied[9, 2] == n and occupied.sum() == n


def test_many_rays_on_a_small_grid_count_alike_in_either_scheme():
    # more rays than cells (the W2 case, where the default takes per-thread counters): both schemes agree
    origins = np.array([[0, 0], [3, 3]])
    ends = np.tile([[3, 0], [0, 3]], (20, 1))
    kinds = np.zeros(len(ends), np.uint8)
    indptr = np.array([0, 20, 40])
    one = cast_frames_parallel(origins, indptr, ends, kinds, 4, 4, False, 1)
    for row_bands in (None, True, False):
        two = cast_frames_parallel(origins, indptr, ends, kinds, 4, 4, False, 2, row_bands=row_bands)
        assert all(np.array_equal(a, b) for a, b in zip(one, two, strict=True))


def test_counts_spill_exactly_across_calls_and_after_set_counters():
    # the online mapper's path: CounterBuffers.cast frame by frame; 3 frames of 30,000 rays along one line
    # (90,000 > 65,535 through each of its cells) spill mid-frame and across calls, the budget kept in state
    n = 30_000
    origins = np.array([[0, 1], [0, 1], [0, 1]])
    ends = np.tile([[9, 4]], (3 * n, 1))
    indptr = np.arange(4) * n
    line, line_occupied = reference_counters([(0, 1)], [[(9, 4, RAY_HIT)]], 10, 6, False)
    buffers = CounterBuffers(10, 6, False)
    for f in range(3):
        buffers.cast(origins, indptr, ends, np.zeros(3 * n, np.uint8), f, f + 1)
        visit, occupied = buffers.counters()
        assert np.array_equal(visit, line * n * (f + 1)) and np.array_equal(occupied, line_occupied * n * (f + 1))
    assert buffers.over.any() and buffers.state[0, 1] == 1 and buffers.state[0, 0] < BUDGET  # spilled, mid-budget
    buffers.set_counters(visit, occupied)  # 90,000 a cell, then 90,000 more
    for f in range(3):
        buffers.cast(origins, indptr, ends, np.zeros(3 * n, np.uint8), f, f + 1)
    visit, occupied = buffers.counters()
    assert np.array_equal(visit, line * 6 * n) and np.array_equal(occupied, line_occupied * 6 * n)


def test_rays_longer_than_the_fixed_point_walk_takes_count_alike():
    # rays of FX_MAX major steps or more take the error walk (shorter ones the fixed-point walk): steep and
    # shallow, up and down, serially and in bands; against the reference line's closed form (_line_counts)
    n = FX_MAX + 3
    for w, h, origins, rays in ((4, n, [(1, 0), (2, n - 1)], [[(3, n - 1, RAY_HIT)], [(0, 0, RAY_PASS)]]),
                                (n, 4, [(0, 1), (n - 1, 2)], [[(n - 1, 3, RAY_HIT)], [(0, 0, RAY_PASS)]])):
        expected = sum(_line_counts(w, h, *o, x, y) for o, frame in zip(origins, rays, strict=True)
                       for x, y, _ in frame)
        for threads in (1, 2):
            visit, occupied = cast_counters(*_kernel_inputs(origins, rays), width=w, height=h, local=False,
                                            threads=threads)
            assert np.array_equal(visit, expected) and occupied.sum() == 1, (w, h, threads)


def _line_counts(w, h, x0, y0, x1, y1):
    """The counts of the reference's line by its closed form (cell ``t`` from the left / bottom end has the
    minor offset ``(2 ddy t + ddx) // (2 ddx)``), with NumPy: for lines too long for the Python reference."""
    steep = abs(y1 - y0) > abs(x1 - x0)
    if steep:
        x0, y0, x1, y1 = y0, x0, y1, x1
    if x0 > x1:
        x0, y0, x1, y1 = x1, y1, x0, y0
    ddx, ddy = x1 - x0, abs(y1 - y0)
    t = np.arange(ddx + 1)
    a, m = x0 + t, y0 + (1 if y1 >= y0 else -1) * ((2 * ddy * t + ddx) // (2 * ddx))
    counts = np.zeros((h, w), np.int32)
    np.add.at(counts, (a, m) if steep else (m, a), 1)
    return counts


def test_the_line_closed_form_is_the_reference_line():
    rng = np.random.default_rng(4)
    for _ in range(200):
        x0, y0, x1, y1 = (int(v) for v in rng.integers(0, 30, 4))
        if (x0, y0) != (x1, y1):
            expected, _ = reference_counters([(x0, y0)], [[(x1, y1, RAY_PASS)]], 30, 30, False)
            assert np.array_equal(_line_counts(30, 30, x0, y0, x1, y1), expected)


def test_the_fixed_point_walk_is_exact_up_to_its_limit():
    # lines of FX_MAX - 1 major steps at slopes whose 32.32 steps round (ddy / ddx = 97 / 31999 ...), steep
    # and shallow, both directions, from sensors at either end; in bands the walk starts mid-line
    n = FX_MAX
    for w, h in ((98, n), (n, 98)):
        ends = [(97, n - 1), (13, n - 1), (1, n - 1), (96, 1)] if h == n else [(n - 1, 97), (n - 1, 13), (1, 96)]
        origins = [(0, 0), (w - 1, h - 1)]
        frames = [[(x, y, RAY_HIT) for x, y in ends], [(w - 1 - x, h - 1 - y, RAY_HIT) for x, y in ends]]
        expected = sum(_line_counts(w, h, *o, x, y) for o, rays in zip(origins, frames, strict=True)
                       for x, y, _ in rays)
        for threads in (1, 2, 3):
            visit, _ = cast_counters(*_kernel_inputs(origins, frames), width=w, height=h, local=False,
                                     threads=threads)
            assert np.array_equal(visit, expected), (w, h, threads)

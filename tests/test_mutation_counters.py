"""The Python part of the counter model (``stages/grid/counters.py`` and the buffers of
``stages/grid/_counter_kernels.py``) on scenes small enough to count by hand (issue 16).

The numba kernels themselves are pinned by the independent reference implementation in
``tests/test_grid.py``; mutmut cannot mutate decorated (``@numba.njit``) functions (docs/mutation.md).
Rules, from the docstrings: obstacle points add visits along their ray and an occupied vote at their
cell; ground points add visits only (along their ray with ``ground_rays``, else at their own cell);
ignored points and points outside the grid are skipped (the outside ones counted); local counters give
a cell at most one visit and one occupied vote per frame.
"""

from __future__ import annotations

import numpy as np
import pytest

from stages.grid import counters as counters_module
from stages.grid._counter_kernels import END_VISIT, RAY_HIT, RAY_PASS, CounterBuffers
from stages.grid.counters import cast_counters, count_observations, counter_geometry, default_threads
from stages.grid.geometry import MAX_CELLS
from stages.model import GROUND, IGNORED, OBSTACLE, GridGeometry, PointMap


def _cloud(frames, points, classes, obs) -> PointMap:
    frames = np.asarray(frames, float)
    obs = np.asarray(obs, np.int32).reshape(-1, 2)
    return PointMap(np.arange(len(frames), dtype=float), frames, np.repeat(np.eye(3)[None], len(frames), axis=0),
                    np.asarray(points, float), np.asarray(classes, np.uint8), obs[:, 0].copy(), obs[:, 1].copy())


# one row of 5 cells (resolution 1, origin 0); the frame sits in cell 0
GEOMETRY = GridGeometry(0.0, 0.0, 1.0, 5, 1)
FRAME = [[0.5, 0.5, 0.0]]


def test_an_obstacle_ray_visits_its_cells_and_hits_its_end() -> None:
    cloud = _cloud(FRAME, [[3.5, 0.5, 0.2]], [OBSTACLE], [[0, 0]])
    counters, report = count_observations(cloud, GEOMETRY)
    assert counters.visit.tolist() == [[1, 1, 1, 1, 0]] and counters.occupied.tolist() == [[0, 0, 0, 1, 0]]
    assert report == {"rays": 1, "skipped_outside": 0, "grid": "5x1"}
    assert counters.visit.dtype == np.int32 and counters.occupied.dtype == np.int32
    assert counters.frame_xy.tolist() == [[0.5, 0.5]] and counters.geometry == GEOMETRY


@pytest.mark.parametrize(("ground_rays", "visit"), [(True, [[1, 1, 1, 0, 0]]), (False, [[0, 0, 1, 0, 0]])])
def test_a_ground_point_only_visits(ground_rays: bool, visit) -> None:
    cloud = _cloud(FRAME, [[2.5, 0.5, -0.1]], [GROUND], [[0, 0]])
    counters, report = count_observations(cloud, GEOMETRY, ground_rays=ground_rays)
    assert counters.visit.tolist() == visit and counters.occupied.tolist() == [[0, 0, 0, 0, 0]]
    assert report["rays"] == 1


def test_ignored_and_outside_points_are_skipped() -> None:
    # point 0 ignored (inside), point 1 an obstacle outside the grid, point 2 ignored and outside
    cloud = _cloud(FRAME, [[2.5, 0.5, 9.0], [7.5, 0.5, 0.2], [-3.0, 0.5, 9.0], [1.5, 0.5, 0.2]],
                   [IGNORED, OBSTACLE, IGNORED, OBSTACLE], [[0, 0], [0, 1], [0, 2], [0, 3]])
    counters, report = count_observations(cloud, GEOMETRY)
    assert report == {"rays": 1, "skipped_outside": 1, "grid": "5x1"}
    assert counters.visit.tolist() == [[1, 1, 0, 0, 0]] and counters.occupied.tolist() == [[0, 1, 0, 0, 0]]


@pytest.mark.parametrize(("local", "visit", "occupied"), [(True, [[1, 1, 1, 0, 0]], [[0, 1, 1, 0, 0]]),
                                                          (False, [[2, 2, 1, 0, 0]], [[0, 1, 1, 0, 0]])])
def test_local_counters_vote_once_per_frame(local: bool, visit, occupied) -> None:
    # two obstacles on one ray of one frame: cells 1 and 2. Local: cell 1 is occupied (occupied wins over
    # the far ray passing through) and every cell gets one visit; global: cells 0 and 1 get two visits
    cloud = _cloud(FRAME, [[1.5, 0.5, 0.2], [2.5, 0.5, 0.2]], [OBSTACLE, OBSTACLE], [[0, 0], [0, 1]])
    counters, _ = count_observations(cloud, GEOMETRY, local=local)
    assert counters.visit.tolist() == visit and counters.occupied.tolist() == occupied


def test_frames_add_up_and_batches_with_progress_change_nothing() -> None:
    # 45 frames, all in cell 0, each seeing the obstacle in cell 4 and frame f % 3 == 0 also a ground point
    n = 45
    obs = [[f, 0] for f in range(n)] + [[f, 1] for f in range(0, n, 3)]
    obs.sort()
    cloud = _cloud(FRAME * n, [[4.5, 0.5, 0.2], [2.5, 0.5, -0.1]], [OBSTACLE, GROUND], obs)
    calls = []
    with_progress, _ = count_observations(cloud, GEOMETRY, progress=lambda d, t, s: calls.append((d, t)))
    plain, report = count_observations(cloud, GEOMETRY)
    # local counters: the ground ray lies on the obstacle ray, so a frame visits each cell once
    assert plain.visit.tolist() == [[n] * 5] and plain.occupied.tolist() == [[0, 0, 0, 0, n]]
    assert report["rays"] == n + 15
    summed, _ = count_observations(cloud, GEOMETRY, local=False)
    assert summed.visit.tolist() == [[n + 15, n + 15, n + 15, n, n]] and summed.occupied.tolist() == [[0, 0, 0, 0, n]]
    assert np.array_equal(with_progress.visit, plain.visit) and np.array_equal(with_progress.occupied, plain.occupied)
    # 45 frames are cast in 45 // 20 = 2 batches, each reported
    assert calls == [(0, 2), (1, 2), (2, 2)]
    for threads in (1, 2, 3, 100):
        again, _ = count_observations(cloud, GEOMETRY, threads=threads)
        assert np.array_equal(again.visit, plain.visit) and np.array_equal(again.occupied, plain.occupied)


def test_a_grid_over_the_cell_limit_is_refused() -> None:
    cloud = _cloud(FRAME, [[3.5, 0.5, 0.2]], [OBSTACLE], [[0, 0]])
    huge = GridGeometry(0.0, 0.0, 1.0, MAX_CELLS + 1, 1)
    with pytest.raises(ValueError, match=rf"^grid of {MAX_CELLS + 1}x1 cells is too large \(max {MAX_CELLS}\); "):
        count_observations(cloud, huge)


def test_counter_geometry_covers_frames_and_used_points() -> None:
    # the ignored point at x = 50 and the unobserved point at y = -40 do not widen the grid
    cloud = _cloud([[0.2, 0.2, 0.0], [1.2, 3.7, 0.0]], [[4.6, 1.1, 0.2], [50.0, 0.0, 9.0], [0.0, -40.0, 0.2],
                                                         [-2.3, 0.4, -0.1]],
                   [OBSTACLE, IGNORED, OBSTACLE, GROUND], [[0, 0], [0, 1], [1, 3]])
    g = counter_geometry(cloud, resolution=0.5, padding=1.0)
    # x from -2.3 - 1 → -3.5 to 4.6 + 1 → 6.0; y from 0.2 - 1 → -1.0 to 3.7 + 1 → 5.0
    assert (g.origin_x, g.origin_y, g.resolution, g.width, g.height) == (-3.5, -1.0, 0.5, 19, 12)


def test_default_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CLOUDGRID_THREADS", "3")
    assert default_threads() == 3
    monkeypatch.setenv("CLOUDGRID_THREADS", "0")
    assert default_threads() == 1
    monkeypatch.delenv("CLOUDGRID_THREADS")
    monkeypatch.setattr(counters_module.numba.config, "NUMBA_NUM_THREADS", 5)
    assert default_threads() == 5


def _args(ends, kinds, origin=(0, 0)):
    return (np.array([origin]), np.array([0, len(ends)]), np.array(ends).reshape(-1, 2),
            np.array(kinds, np.uint8))


@pytest.mark.parametrize("end", [(-1, 0), (5, 0), (0, -1), (0, 2)])
def test_cast_counters_refuses_end_cells_outside(end) -> None:
    with pytest.raises(ValueError, match=r"^end_cells must lie inside the grid$"):
        cast_counters(*_args([end], [RAY_HIT]), width=5, height=2)


def test_cast_counters_checks_indptr() -> None:
    origin, _, ends, kinds = _args([(1, 0), (2, 1)], [RAY_HIT, RAY_HIT])
    for indptr in ([0, 1], [0, 2, 2], [0, 3]):
        with pytest.raises(ValueError, match=r"^indptr does not match origin_cells / end_cells$"):
            cast_counters(origin, np.array(indptr), ends, kinds, width=5, height=2)


def test_cast_counters_end_kinds_and_edges() -> None:
    # the corner cells (4, 1) and (0, 0) are inside; the origin may lie outside (its ray is clipped)
    visit, occupied = cast_counters(*_args([(4, 1), (4, 0), (2, 0)], [RAY_HIT, RAY_PASS, END_VISIT],
                                           origin=(-2, 0)), width=5, height=2, threads=0)
    assert occupied.tolist() == [[0, 0, 0, 0, 0], [0, 0, 0, 0, 1]]
    assert visit[0, 2] >= 1 and visit[1, 4] == 1 and visit.shape == (2, 5) and visit.dtype == np.int32
    visit2, occupied2 = cast_counters(*_args([(4, 1), (4, 0), (2, 0)], [RAY_HIT, RAY_PASS, END_VISIT],
                                             origin=(-2, 0)), width=5, height=2, threads=None)
    assert np.array_equal(visit, visit2) and np.array_equal(occupied, occupied2)


@pytest.mark.parametrize("local", [True, False])
def test_counter_buffers_keep_counts_past_16_bits(local: bool) -> None:
    buffers = CounterBuffers(3, 2, local, chunks=2)
    visit = np.array([[0, 1, 65535], [65536, 70000, 3 * 65536 + 7]])
    occupied = np.array([[0, 1, 2], [3, 4, 5]])
    buffers.set_counters(visit, occupied)
    got_visit, got_occupied = buffers.counters()
    assert got_visit.tolist() == visit.tolist() and got_occupied.tolist() == occupied.tolist()
    assert got_visit.dtype == np.int32 and got_occupied.dtype == np.int32
    # a cast adds to what is there: a ray from cell (0, 0) to the obstacle in (2, 0)
    buffers.cast(*_args([(2, 0)], [RAY_HIT]), 0, 1)
    got_visit, got_occupied = buffers.counters()
    assert got_visit.tolist() == [[1, 2, 65536], visit[1].tolist()]
    assert got_occupied.tolist() == [[0, 1, 3], [3, 4, 5]]
    buffers.clear()
    assert not buffers.counters()[0].any() and not buffers.counters()[1].any()


def test_counter_buffers_of_one_chunk_cast_into_chunk_zero() -> None:
    # the online mapper's buffers: one chunk, kept between keyframes; a cast and set_counters use chunk 0
    buffers = CounterBuffers(3, 1, True)
    buffers.cast(*_args([(2, 0)], [RAY_HIT]), 0, 1)
    buffers.cast(*_args([(1, 0)], [RAY_PASS]), 0, 1)
    visit, occupied = buffers.counters()
    assert visit.tolist() == [[2, 2, 1]] and occupied.tolist() == [[0, 0, 1]]
    buffers.set_counters(np.array([[70000, 0, 1]]), np.array([[1, 0, 0]]))
    assert buffers.counters()[0].tolist() == [[70000, 0, 1]] and buffers.counters()[1].tolist() == [[1, 0, 0]]

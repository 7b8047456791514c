"""The counters ray caster against an independent, deliberately naive reference."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from stages.grid import END_VISIT, RAY_HIT, RAY_PASS, auto_geometry, cast_counters, count_observations, fixed_geometry
from stages.model import GROUND, IGNORED, OBSTACLE, PointMap


def reference_line(x0: int, y0: int, x1: int, y1: int) -> list[tuple[int, int]]:
    """The source system's Bresenham (ORB_SLAM2 ``ros_mono_sub.cc``): swap for steep lines, draw from the
    left end, accumulate the slope error and step when it reaches 1/2."""
    steep = abs(y1 - y0) > abs(x1 - x0)
    if steep:
        x0, y0, x1, y1 = y0, x0, y1, x1
    if x0 > x1:
        x0, x1, y0, y1 = x1, x0, y1, y0
    dx, dy = x1 - x0, abs(y1 - y0)
    slope = Fraction(dy, dx) if dx else Fraction(0)  # exact: float sums would mis-step at ties
    error, y = Fraction(0), y0
    ystep = 1 if y0 < y1 else -1
    cells = []
    for x in range(x0, x1 + 1):
        cells.append((y, x) if steep else (x, y))
        error += slope
        if error >= Fraction(1, 2):
            y += ystep
            error -= 1
    return cells


def reference_counters(origins, rays_per_frame, width, height, local):
    """visit/occupied with Python dicts: rays_per_frame[f] = [(x1, y1, kind), ...]."""
    visit = np.zeros((height, width), np.int64)
    occupied = np.zeros((height, width), np.int64)
    for (x0, y0), rays in zip(origins, rays_per_frame, strict=True):
        seen: set = set()
        hit: set = set()
        for x1, y1, kind in rays:
            cells = [(x1, y1)] if kind == END_VISIT else reference_line(x0, y0, x1, y1)
            for x, y in cells:
                if 0 <= x < width and 0 <= y < height:
                    if not local:
                        visit[y, x] += 1
                    seen.add((x, y))
            if kind == RAY_HIT:
                if not local:
                    occupied[y1, x1] += 1
                hit.add((x1, y1))
        if local:
            for x, y in seen:
                visit[y, x] += 1
            for x, y in hit:
                occupied[y, x] += 1
    return visit, occupied


def _kernel_inputs(origins, rays_per_frame):
    indptr = np.concatenate([[0], np.cumsum([len(r) for r in rays_per_frame])])
    flat = [ray for rays in rays_per_frame for ray in rays]
    ends = np.array([(x, y) for x, y, _ in flat], np.int64).reshape(-1, 2)
    kinds = np.array([k for _, _, k in flat], np.uint8)
    return np.array(origins, np.int64), indptr, ends, kinds




@pytest.mark.parametrize("x1,y1", [(9, 3), (3, 9), (-7, 2), (2, -7), (-5, -5), (6, 0), (0, -6), (0, 0),
                                   (8, 4), (4, 8), (-8, 4), (7, -3)])
def test_single_ray_matches_reference_line(x1, y1):
    # a single global ray: the visited cells are exactly the reference Bresenham line
    w = h = 21
    x0, y0 = 10, 10
    origins, rays = [(x0, y0)], [[(x0 + x1, y0 + y1, RAY_HIT)]]
    visit, occupied = cast_counters(*_kernel_inputs(origins, rays), width=w, height=h, local=False, threads=1)
    expected = np.zeros((h, w), np.int64)
    for x, y in reference_line(x0, y0, x0 + x1, y0 + y1):
        expected[y, x] = 1
    assert np.array_equal(visit, expected)
    assert occupied.sum() == 1 and occupied[y0 + y1, x0 + x1] == 1
    # both ends are counted in visits (as the C++ node does)
    assert visit[y0, x0] == 1 and visit[y0 + y1, x0 + x1] == 1


@pytest.mark.parametrize("local", [False, True])
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_random_frames_match_reference(local, threads):
    rng = np.random.default_rng(7)
    w, h = 37, 23
    origins, rays_per_frame = [], []
    for _ in range(25):
        origins.append((int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5))))  # some outside the grid
        n = int(rng.integers(0, 40))
        rays_per_frame.append([(int(rng.integers(0, w)), int(rng.integers(0, h)),
                                int(rng.choice([RAY_HIT, RAY_HIT, RAY_PASS, END_VISIT]))) for _ in range(n)])
    visit, occupied = cast_counters(*_kernel_inputs(origins, rays_per_frame), width=w, height=h, local=local,
                                    threads=threads)
    ref_visit, ref_occupied = reference_counters(origins, rays_per_frame, w, h, local)
    assert np.array_equal(visit, ref_visit)
    assert np.array_equal(occupied, ref_occupied)
    assert (occupied <= visit).all()


def _collinear_cloud(local_points):
    """One keyframe at x=0.05 looking along +x; points on the same grid row (the report's Fig. 5)."""
    pts = np.array(local_points, float)
    n = len(pts)
    return PointMap(frame_time=np.array([0.0]), frame_position=np.array([[0.05, 0.05, 0.0]]),
                    frame_rotation=np.eye(3)[None], points=pts, point_class=np.full(n, OBSTACLE, np.uint8),
                    obs_frame=np.zeros(n, np.int32), obs_point=np.arange(n, dtype=np.int32))


def test_collinear_points_local_vs_global():
    # near obstacle A at cell 5, far obstacle B at cell 10, on one ray from the keyframe at cell 0.
    cloud = _collinear_cloud([[0.55, 0.05, 0.0], [1.05, 0.05, 0.0]])
    geom = fixed_geometry(0.0, 1.2, 0.0, 0.1, 0.1)
    glob, _ = count_observations(cloud, geom, local=False, threads=1)
    loc, _ = count_observations(cloud, geom, local=True, threads=1)
    a = (0, 5)
    # global counters: the ray to B passes A, so A has 2 visits and 1 hit → p_free 0.5 (A half "cleared")
    assert glob.visit[a] == 2 and glob.occupied[a] == 1
    # local counters: one vote per cell per keyframe, occupied wins → A is fully occupied
    assert loc.visit[a] == 1 and loc.occupied[a] == 1
    # the cells in front of A are free in both
    assert (glob.occupied[0, :5] == 0).all() and (loc.visit[0, :5] == 1).all()


def test_ground_points_visit_only_and_ignored_skipped():
    pts = np.array([[0.55, 0.05, 0.0], [0.85, 0.05, 0.0], [0.25, 0.05, 2.0]])
    cloud = _collinear_cloud(pts).replace(point_class=np.array([GROUND, OBSTACLE, IGNORED], np.uint8))
    geom = fixed_geometry(0.0, 1.2, 0.0, 0.1, 0.1)
    counters, report = count_observations(cloud, geom, local=False, ground_rays=True, threads=1)
    assert counters.occupied[0, 5] == 0 and counters.visit[0, 5] == 2  # ground ray end + obstacle ray
    assert counters.occupied[0, 8] == 1
    assert report["rays"] == 2  # the ignored point cast nothing
    no_ray, _ = count_observations(cloud, geom, local=False, ground_rays=False, threads=1)
    # without ground rays the ground point adds a visit at its own cell only
    assert no_ray.visit[0, 5] == 2 and no_ray.visit[0, 3] == 1


def test_points_outside_extent_are_skipped_and_counted():
    cloud = _collinear_cloud([[0.55, 0.05, 0.0], [5.0, 0.05, 0.0]])
    geom = fixed_geometry(0.0, 1.0, 0.0, 0.1, 0.1)
    counters, report = count_observations(cloud, geom, threads=1)
    assert report["skipped_outside"] == 1 and report["rays"] == 1
    assert counters.visit[0, 6:].sum() == 0


def test_geometry_keeps_aspect_ratio_and_covers_points():
    xy = np.array([[-3.0, 1.0], [7.2, 2.5]])
    g = auto_geometry(xy, 0.5, 1.0)
    assert g.width * g.resolution >= 10.2 + 2.0 - 1e-9 and g.height * g.resolution >= 1.5 + 2.0 - 1e-9
    assert g.width != g.height
    cells = g.cell_of(xy)
    assert g.inside(cells).all()
    fixed = fixed_geometry(-25, 29, -12, 48, 0.1)
    assert (fixed.width, fixed.height) == (540, 600)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("local", [False, True])
def test_counts_past_65535_carry_exactly(local, threads):
    # uint16 counts with an int32 overflow: 70,000 rays through one cell in one frame (global), or
    # 70,000 frames voting once each (local)
    n = 70_000
    if local:
        origins = np.tile([[0, 0]], (n, 1))
        indptr = np.arange(n + 1)
        ends = np.tile([[3, 0]], (n, 1))
    else:
        origins = np.array([[0, 0]])
        indptr = np.array([0, n])
        ends = np.tile([[3, 0]], (n, 1))
    visit, occupied = cast_counters(origins, indptr, ends, np.zeros(n, np.uint8), width=5, height=2, local=local,
                                    threads=threads)
    assert (visit[0, :4] == n).all() and visit[0, 4] == 0 and occupied[0, 3] == n


@pytest.mark.parametrize("threads", [1, 2])
def test_steep_counts_past_65535_carry_exactly(threads):
    # 70,000 steep rays through the same cells: more than a uint16 holds and more than one spill budget
    # (61,440 rays), so the counts past 65,535 come from the spills into `over`; on a grid of 70 columns
    n = 70_000
    origins = np.array([[1, 0], [0, 0]])
    ends = np.concatenate([np.tile([[1, 66]], (n, 1)), [[69, 1]]])  # n steep rays in frame 0, one shallow ray
    visit, occupied = cast_counters(origins, np.array([0, n, n + 1]), ends, np.zeros(n + 1, np.uint8), width=70,
                                    height=67, local=False, threads=threads)
    expected, expected_occupied = reference_counters([(1, 0)], [[(1, 66, RAY_HIT)]], 70, 67, False)
    shallow, shallow_occupied = reference_counters([(0, 0)], [[(69, 1, RAY_HIT)]], 70, 67, False)
    assert np.array_equal(visit, expected * n + shallow) and visit[0, 1] == n + 1
    assert np.array_equal(occupied, expected_occupied * n + shallow_occupied)

"""Band free space (issue 10): a ray clears a cell only where its 3D segment crosses the height band there.

Side view of every scene: x along the ray, z up, the floor at z = 0, cells of 0.1 m along x (y = 0.05),
the robot's band 0.1 … 1.2 m unless said otherwise.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.stages.grid import CountersParams, LogOddsParams, run_counters, run_logodds
from stages.grid import count_observations
from stages.grid.band import band_limits, count_observations_band, map_logodds_band
from stages.grid.slabs import (
    column_counters,
    column_logodds,
    count_observations_column,
    count_observations_slabs,
    map_logodds_slabs,
)
from stages.model import GROUND, IGNORED, OBSTACLE, GridGeometry, PointMap

RES = 0.1
ROW = 5  # the cells of y = 0.05
GEOMETRY = GridGeometry(-0.5, -0.5, RES, 120, 10)  # x from -0.5 to 11.5 m


def _cloud(frames: list[tuple[float, float]], points: list[tuple[float, float, int]],
           seen_by: list[list[int]]) -> PointMap:
    """Frames at (x, z), points at (x, z, class) on the line y = 0.05; ``seen_by[f]``: points of frame f."""
    obs_frame = np.array([f for f, pts in enumerate(seen_by) for _ in pts], np.int32)
    obs_point = np.array([p for pts in seen_by for p in pts], np.int32)
    return PointMap(np.arange(len(frames), dtype=float), np.array([[x, 0.05, z] for x, z in frames]),
                    np.repeat(np.eye(3)[None], len(frames), axis=0), np.array([[x, 0.05, z] for x, z, _ in points]),
                    np.array([c for _, _, c in points], np.uint8), obs_frame, obs_point)


def _cells(x_lo: float, x_hi: float) -> slice:
    """Columns of the cells whose centres lie in [x_lo, x_hi]."""
    return slice(int(np.ceil((x_lo - GEOMETRY.origin_x) / RES - 0.5)), int(np.floor((x_hi - GEOMETRY.origin_x) / RES
                                                                                    - 0.5)) + 1)


def _cell(x: float) -> int:
    return int(GEOMETRY.cell_of(np.array([[x, 0.05]]))[0, 0])


def _band(cloud, lo=0.1, hi=1.2, mode="band", **kw):
    if mode == "column":  # ten slabs: the (a) (b) (c) hold for the column rule too
        return count_observations_column(cloud, GEOMETRY, z_lo=lo, z_hi=hi, n_slabs=10, **kw)[0]
    return count_observations_band(cloud, GEOMETRY, z_lo=lo, z_hi=hi, **kw)[0]


MODES = pytest.mark.parametrize("mode", ["band", "column"])


@MODES
def test_a_table_the_robot_fits_under_stays_free_where_rays_passed_under_its_top(mode):
    # table top at 1.4 m (above the band: its points are ignored), x 2 … 3; the camera at 1.0 m sees a wall
    # at x = 5 under the top: the ray is at 0.6 … 0.8 m over the table, inside the band
    table = [(x, 1.4, IGNORED) for x in np.arange(2.05, 3.0, 0.1)]
    cloud = _cloud([(0.0, 1.0)], [(5.0, 0.5, OBSTACLE), *table], [[0, *range(1, 1 + len(table))]])
    counters = _band(cloud, mode=mode)
    under = _cells(2.0, 3.0)
    assert (counters.visit[ROW, under] == 1).all() and (counters.occupied[ROW, under] == 0).all()
    assert counters.occupied[ROW, _cell(5.0)] == 1
    # a band that stops below the ray (a robot of 0.5 m) clears nothing over the table
    low = _band(cloud, hi=0.5, mode=mode)
    assert (low.visit[ROW, under] == 0).all()


@MODES
def test_b_a_shelf_the_robot_does_not_fit_under_is_not_free(mode):
    # shelf top at 0.8 m (in the band), x 2 … 3. Frame 0 (camera at 1.0 m) sees the shelf top; frame 1
    # (1.6 m) looks over it at the floor at x = 10, its ray 1.28 … 1.12 m over the shelf: above a band
    # of 0.1 … 1.0 m
    shelf = [(x, 0.8, OBSTACLE) for x in np.arange(2.05, 3.0, 0.1)]
    cloud = _cloud([(0.0, 1.0), (0.0, 1.6)], [(10.0, 0.0, GROUND), *shelf],
                   [list(range(1, 1 + len(shelf))), [0]])
    cells = _cells(2.0, 3.0)
    band = _band(cloud, hi=1.0, mode=mode)
    assert (band.occupied[ROW, cells] == 1).all()
    assert (band.visit[ROW, cells] == band.occupied[ROW, cells]).all()  # p_free = 0: occupied
    footprint, _ = count_observations(cloud, GEOMETRY)
    assert (footprint.visit[ROW, cells] == 2).all()  # the over-the-shelf ray made it p_free = 0.5
    # the ray of frame 1 does clear the floor behind the shelf, once it is inside the band
    assert (band.visit[ROW, _cells(4.0, 9.0)] >= 1).all()


@MODES
def test_c_a_ray_over_a_box_clears_nothing_of_its_footprint_and_nothing_below_the_band(mode):
    # camera at 2.0 m looks down over a box (top 0.9 m, x 2 … 3) at the floor at x = 8: over the box the
    # ray is at 1.5 … 1.25 m, above the band; it enters the band at x = 3.2 and leaves it (below 0.1 m)
    # at x = 7.6
    cloud = _cloud([(0.0, 2.0)], [(8.0, 0.0, GROUND)], [[0]])
    band = _band(cloud, mode=mode)
    footprint, _ = count_observations(cloud, GEOMETRY)
    box = _cells(2.0, 3.0)
    assert (footprint.visit[ROW, box] == 1).all()
    assert (band.visit[ROW, box] == 0).all()
    assert (band.visit[ROW, :_cell(3.15)] == 0).all()  # above the band all the way from the camera
    assert (band.visit[ROW, _cells(3.35, 7.5)] == 1).all()
    assert (band.visit[ROW, _cells(7.75, 7.95)] == 0).all()  # below the band near the floor point
    assert band.visit[ROW, _cell(8.0)] == 1  # the end cell: a ground point, as before
    assert band.occupied.sum() == 0
    # log-odds: the same cells stay unknown over the box, and the floor behind it is free
    if mode == "column":
        logodds, observed, _ = map_logodds_slabs(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, n_slabs=10, z_max=20.0)
    else:
        logodds, observed, _ = map_logodds_band(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, z_max=20.0)
    assert not observed[ROW, box].any()
    assert observed[ROW, _cells(3.35, 7.5)].all() and (logodds[ROW, _cells(3.35, 7.5)] < 0).all()


def test_band_cells_are_the_footprint_cells_when_the_whole_ray_is_inside_the_band():
    rng = np.random.default_rng(3)
    points = [(x, z, OBSTACLE if z > 0.2 else GROUND) for x, z in zip(rng.uniform(0, 11, 200),
                                                                       rng.uniform(0.0, 1.0, 200), strict=True)]
    frames = [(x, 0.6) for x in rng.uniform(0, 11, 10)]
    cloud = _cloud(frames, points, [list(range(f * 20, f * 20 + 20)) for f in range(10)])
    for local in (True, False):
        footprint, _ = count_observations(cloud, GEOMETRY, local=local)
        band = count_observations_band(cloud, GEOMETRY, z_lo=-1.0, z_hi=2.0, local=local, threads=2)[0]
        np.testing.assert_array_equal(band.visit, footprint.visit)
        np.testing.assert_array_equal(band.occupied, footprint.occupied)


def test_band_limits_from_the_floor_or_the_obstacle_points():
    cloud = _cloud([(0.0, 1.0)], [(1.0, -1.5, GROUND), (2.0, -1.4, GROUND), (3.0, -1.0, OBSTACLE),
                                  (4.0, -0.6, OBSTACLE)], [[0, 1, 2, 3]])
    z_lo, z_hi, report = band_limits(cloud, min_obstacle_height=0.1, max_obstacle_height=1.2)
    assert (z_lo, z_hi) == pytest.approx((-1.35, -0.25)) and report["floor_height"] == pytest.approx(-1.45)
    assert band_limits(cloud, min_obstacle_height=None, max_obstacle_height=None)[:2] == (-1.0, -0.6)
    floorless = cloud.replace(point_class=np.full(4, IGNORED, np.uint8))
    with pytest.raises(ValueError, match="floor_height"):
        band_limits(floorless, min_obstacle_height=0.1, max_obstacle_height=1.2)


def test_stages_take_free_space_band_and_report_it():
    cloud = _cloud([(0.0, 2.0)], [(8.0, 0.0, GROUND), (9.0, 0.5, OBSTACLE)], [[0, 1]])
    params = {"resolution": RES, "free_space": "band", "min_obstacle_height": 0.1, "max_obstacle_height": 1.2,
              "height_reference": "map"}
    out = run_counters({"cloud": cloud}, CountersParams(**params))
    assert out["report"]["free_space"] == "band" and out["report"]["band_z"] == [0.1, 1.2]
    assert out["report"]["off_band_cells"] > 0
    default = run_counters({"cloud": cloud}, CountersParams(resolution=RES))
    assert default["counters"].visit.sum() > out["counters"].visit.sum()
    lo = run_logodds({"cloud": cloud}, LogOddsParams(**params, z_max=20.0))
    assert lo["report"]["free_space"] == "band"
    assert np.isfinite(lo["probability"].p_free).sum() < np.isfinite(
        run_logodds({"cloud": cloud}, LogOddsParams(resolution=RES, z_max=20.0))["probability"].p_free).sum()
    with pytest.raises(ValueError, match="max_obstacle_height"):
        CountersParams(free_space="band", min_obstacle_height=0.1)


# -- column free space: the band in slabs, a cell as free as its most occupied slab (OctoMap's projection)

def _island_scene():
    """An island filling 0 … 0.9 m at x 2 … 3: frame 0 (camera 1.0 m) sees its top (points at 0.88 m); frames
    1 … 3 (camera 1.2 m) look over it at a wall point at x = 6, z = 1.0: over the island their rays are at
    ≈ 1.13 … 1.1 m, inside a 0 … 1.2 m band, above the top."""
    top = [(x, 0.88, OBSTACLE) for x in np.arange(2.05, 3.0, 0.1)]
    frames = [(0.0, 1.0), (0.0, 1.2), (0.0, 1.2), (0.0, 1.2)]
    return _cloud(frames, [(6.0, 1.0, OBSTACLE), *top], [list(range(1, 1 + len(top))), [0], [0], [0]])


def test_a_ray_over_an_island_top_inside_the_band_does_not_clear_the_island():
    cloud = _island_scene()
    island = _cells(2.0, 3.0)
    band = count_observations_band(cloud, GEOMETRY, z_lo=0.0, z_hi=1.2)[0]
    # band free space: the three passes over the top outvote its one hit (p_free 0.75: free)
    assert (band.visit[ROW, island] == 4).all() and (band.occupied[ROW, island] == 1).all()
    column, report = count_observations_column(cloud, GEOMETRY, z_lo=0.0, z_hi=1.2, n_slabs=10)
    # column: the top's slab (0.84 … 0.96 m) was hit every time it was seen; the passes are in the slab above
    assert (column.occupied[ROW, island] == column.visit[ROW, island]).all() and (column.visit[ROW, island] >= 1).all()
    assert report["slabs"] == 10
    visit, occupied, _ = count_observations_slabs(cloud, GEOMETRY, z_lo=0.0, z_hi=1.2, n_slabs=10)
    assert (visit[7, ROW, island] == 1).all() and (occupied[7, ROW, island] == 1).all()
    assert (visit[9, ROW, island] == 3).all() and (occupied[9, ROW, island] == 0).all()
    # the floor between the camera and the island, and beyond it, only passed: free in both
    between = _cells(0.5, 1.5)
    assert (column.visit[ROW, between] > 0).all() and (column.occupied[ROW, between] == 0).all()
    # log-odds: the island is occupied with the column rule, free with band
    model = {"z_max": 20.0, "alpha": 0.05, "l_occ": 0.85, "l_free": -0.4}
    lb, ob, _ = map_logodds_band(cloud, GEOMETRY, z_lo=0.0, z_hi=1.2, **model)
    lc, oc, _ = map_logodds_slabs(cloud, GEOMETRY, z_lo=0.0, z_hi=1.2, n_slabs=10, **model)
    assert ob[ROW, island].all() and (lb[ROW, island] < 0).all()
    assert oc[ROW, island].all() and (lc[ROW, island] > 0).all()
    assert (lc[ROW, between] < 0).all()


def test_column_rule_occupied_if_any_slab_free_if_an_observed_slab_is_and_none_occupied():
    visit = np.array([[[0, 5, 4, 0]], [[6, 0, 4, 0]]])
    occupied = np.array([[[0, 0, 3, 0]], [[0, 0, 0, 0]]])
    v, o = column_counters(visit, occupied)
    np.testing.assert_array_equal(v, [[6, 5, 4, 0]])  # free slabs: the most visited; unvisited: 0 / 0
    np.testing.assert_array_equal(o, [[0, 0, 3, 0]])  # the cell with an occupied slab keeps its 3 / 4
    lo = np.array([[[0.0, -1.0, 2.0]], [[-3.0, 0.0, -3.0]]])
    seen = np.array([[[False, True, True]], [[True, False, True]]])
    value, known = column_logodds(lo, seen)
    np.testing.assert_array_equal(value, [[-3.0, -1.0, 2.0]])
    assert known.all()


def test_ground_end_ray_a_floor_point_at_the_foot_of_a_wall_does_not_clear_the_wall_cell():
    # a wall at x 5.0 … 5.1 (in band: points at 0.5 m seen by frame 0); frame 1 sees a floor point at
    # x = 5.02, z = 0.0, in the wall's cell
    cloud = _cloud([(0.0, 1.0), (0.0, 1.0)], [(5.05, 0.5, OBSTACLE), (5.02, 0.0, GROUND)], [[0], [1]])
    wall = _cell(5.05)
    visit_end = count_observations_column(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, n_slabs=10)[0]
    ray_end = count_observations_column(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, n_slabs=10, ground_end=False)[0]
    assert (visit_end.visit[ROW, wall], visit_end.occupied[ROW, wall]) == (1, 1)  # the wall's slab is occupied
    band = count_observations_band(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2)[0]
    assert (band.visit[ROW, wall], band.occupied[ROW, wall]) == (2, 1)  # band: the floor point halves it
    banded_ray = count_observations_column(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, n_slabs=1, ground_end=False)[0]
    assert (banded_ray.visit[ROW, wall], banded_ray.occupied[ROW, wall]) == (1, 1)  # its ray is below the band
    assert (ray_end.visit[ROW, wall], ray_end.occupied[ROW, wall]) == (1, 1)
    # the ray still clears the cells where it crosses the band
    assert (ray_end.visit[ROW, _cells(1.0, 4.0)] >= 1).all()


@pytest.mark.parametrize("n_slabs", [1, 3])
def test_one_slab_is_band_free_space_and_the_stages_take_column(n_slabs):
    rng = np.random.default_rng(5)
    points = [(x, z, OBSTACLE if z > 0.1 else GROUND) for x, z in zip(rng.uniform(0, 11, 150),
                                                                       rng.uniform(0.0, 1.4, 150), strict=True)]
    cloud = _cloud([(x, z) for x, z in zip(rng.uniform(0, 11, 6), rng.uniform(0.3, 2.0, 6), strict=True)], points,
                   [list(range(f * 25, f * 25 + 25)) for f in range(6)])
    if n_slabs == 1:
        band = count_observations_band(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2)[0]
        one = count_observations_column(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, n_slabs=1)[0]
        np.testing.assert_array_equal(one.visit, band.visit)
        np.testing.assert_array_equal(one.occupied, band.occupied)
        lb, ob, _ = map_logodds_band(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, z_max=20.0)
        lo, oo, _ = map_logodds_slabs(cloud, GEOMETRY, z_lo=0.1, z_hi=1.2, n_slabs=1, z_max=20.0)
        np.testing.assert_array_equal(oo, ob)
        np.testing.assert_array_equal(lo, lb)
        return
    params = {"resolution": 0.1, "free_space": "column", "band_slabs": n_slabs, "min_obstacle_height": 0.1,
              "max_obstacle_height": 1.2, "height_reference": "map"}
    out = run_counters({"cloud": cloud}, CountersParams(**params))
    assert out["report"]["free_space"] == "column" and out["report"]["slabs"] == n_slabs
    lo = run_logodds({"cloud": cloud}, LogOddsParams(**params, z_max=20.0))
    assert lo["report"]["free_space"] == "column" and lo["report"]["slabs"] == n_slabs
    with pytest.raises(ValueError, match="partitions"):
        CountersParams(**params, partitions=2)



def test_too_many_slab_cells_is_refused_naming_band_slabs():
    cloud = _cloud([(0.0, 1.0)], [(5.0, 0.5, OBSTACLE)], [[0]])
    big = GridGeometry(-0.5, -0.5, RES, 3000, 3000)  # 9 M cells x 10 slabs
    with pytest.raises(ValueError, match="band_slabs"):
        count_observations_slabs(cloud, big, z_lo=0.1, z_hi=1.2, n_slabs=10)
    with pytest.raises(ValueError, match="band_slabs"):
        map_logodds_slabs(cloud, big, z_lo=0.1, z_hi=1.2, n_slabs=10)

def test_ground_means_near_the_floor_a_table_top_in_the_band_stays_an_obstacle():
    from pipeline.stages.classify import SlopeParams, run_slope

    g = np.stack(np.meshgrid(np.arange(0, 1, 0.05), np.arange(0, 1, 0.05)), -1).reshape(-1, 2)
    floor = np.column_stack([g, np.full(len(g), 0.03)])  # a floor patch just above a low band's bottom
    table = np.column_stack([g + 2.0, np.full(len(g), 0.75)])  # a table top at 0.75 m
    points = np.vstack([floor, table])
    n = len(points)
    cloud = PointMap(np.zeros(1), np.array([[0.0, 0.0, 1.0]]), np.eye(3)[None], points,
                     np.full(n, OBSTACLE, np.uint8), np.zeros(n, np.int32), np.arange(n, dtype=np.int32))
    old = run_slope({"cloud": cloud}, SlopeParams(radius=0.12))["cloud"].point_class
    assert (old == GROUND).all()  # the source system's rule: every horizontal point is ground
    out = run_slope({"cloud": cloud}, SlopeParams(radius=0.12, ground_tolerance=0.05))
    classes = out["cloud"].point_class
    assert (classes[:len(floor)] == GROUND).all() and (classes[len(floor):] == OBSTACLE).all()
    assert out["report"]["horizontal_kept_obstacle"] == len(table)


def test_orbslam_max_range_default_is_derived_from_the_keyframe_spacing_and_reported(tmp_path):
    from stages.io.orbslam import default_max_range, load_trajectory_and_cloud

    positions = np.column_stack([np.arange(20) * 0.1, np.zeros(20), np.zeros(20)])
    assert default_max_range(positions, np.array([[0.0, 0, 0], [50, 0, 0]])) == pytest.approx(1.0)
    assert default_max_range(positions, np.array([[0.0, 0, 0], [0.5, 0, 0]])) == pytest.approx(0.5)  # the diagonal
    with pytest.raises(ValueError, match="max_range"):
        default_max_range(positions[:1], np.zeros((0, 3)))
    traj = tmp_path / "traj.txt"
    traj.write_text("".join(f"{i} {x} 0 0 0 0 0 1\n" for i, x in enumerate(positions[:, 0])))
    cloud = tmp_path / "cloud.xyz"
    cloud.write_text("".join(f"{x} 0 {z}\n" for x in np.arange(0, 3, 0.1) for z in (0.5, 5.0)))  # ahead (+z)
    _, report = load_trajectory_and_cloud(traj, cloud, trajectory_format="tum")
    assert report["max_range"] == pytest.approx(1.0) and report["max_range_rule"].startswith("10 x")
    near, _ = load_trajectory_and_cloud(traj, cloud, trajectory_format="tum")
    far, given = load_trajectory_and_cloud(traj, cloud, trajectory_format="tum", max_range=30.0)
    assert given["max_range_rule"] == "given" and far.n_observations > near.n_observations
    import stages.io.orbslam as orbslam_io

    monkey = pytest.MonkeyPatch()
    monkey.setattr(orbslam_io, "MANY_OBSERVATIONS", 10)
    with pytest.warns(UserWarning, match="lower 'max_range'"):
        load_trajectory_and_cloud(traj, cloud, trajectory_format="tum", max_range=30.0)
    monkey.undo()

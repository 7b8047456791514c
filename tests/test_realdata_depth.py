"""Real depth cameras and lasers (../shared/data): 7-Scenes both ways, every CARMEN log, single RGB-D frames.

Skipped, with the reason, when the data folder is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

import pipeline
from stages.io.carmen import read_carmen
from stages.io.images import read_depth_image, read_intrinsics
from stages.io.rgbd import list_sequence
from stages.model import FREE, GROUND, OBSTACLE, OCCUPIED, UNKNOWN
from stages.transform.depth import depth_to_points, load_rgbd

pytestmark = pytest.mark.realdata
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def run_config(name: str, tmp_path: Path, *overrides: str):
    return pipeline.run(CONFIGS / f"{name}.yaml", overrides=list(overrides), output_dir=tmp_path / name,
                        cache_dir=tmp_path / "cache")


def cells_at(ternary, xy: np.ndarray) -> np.ndarray:
    cells = ternary.geometry.cell_of(xy)
    inside = ternary.geometry.inside(cells)
    return ternary.cells[cells[inside, 1], cells[inside, 0]]


@pytest.fixture(scope="module")
def kitchen(shared_data, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kitchen")
    return (run_config("7scenes_redkitchen", tmp, "load.rgbd.stride=4"),
            run_config("7scenes_scan", tmp, "load.rgbd.stride=4"))


def test_7scenes_points_map_floor_free_and_counters_occupied(kitchen):
    points, _ = kitchen
    load = points.records[0].report
    assert load["frames"] == 50 and load["fps"] > 0 and points.records[1].report["fps"] > 0
    assert -1.6 < load["floor_height"] < -1.4  # the floor ≈ 1.45 m below the cameras
    ternary = points.last("ternary")
    free, occupied = (ternary.cells == FREE).sum(), (ternary.cells == OCCUPIED).sum()
    assert free > 1500 and occupied > 1000  # ≥ 3.75 m² free floor, ≥ 2.5 m² counters and walls
    # the camera walks over free floor: nothing under its path is an obstacle
    under = cells_at(ternary, points.last("probability").frame_xy)
    # (the camera looks ahead and down: the floor right under it is often out of view, hence unknown)
    assert (under != OCCUPIED).mean() > 0.97 and (under == FREE).mean() > 0.5
    # counter and wall points land on occupied cells; floor points on free ones, except where the floor
    # meets a counter or wall (there, the obstacle's cell wins)
    cloud, g = points.last("cloud"), ternary.geometry
    obstacles = cells_at(ternary, cloud.points[cloud.point_class == OBSTACLE, :2])
    assert (obstacles == OCCUPIED).mean() > 0.9
    obstacle_cells = np.zeros(g.shape, bool)
    cells = g.cell_of(cloud.points[cloud.point_class == OBSTACLE, :2])
    cells = cells[g.inside(cells)]
    obstacle_cells[cells[:, 1], cells[:, 0]] = True
    near = ndimage.binary_dilation(obstacle_cells, iterations=2)
    floor = g.cell_of(cloud.points[cloud.point_class == GROUND, :2])
    floor = floor[g.inside(floor)]
    open_floor = floor[~near[floor[:, 1], floor[:, 0]]]
    assert len(open_floor) > 5000
    assert (ternary.cells[open_floor[:, 1], open_floor[:, 0]] == FREE).mean() > 0.95


def test_7scenes_scan_map_agrees_with_the_points_map(kitchen):
    points, scan = kitchen
    assert scan.records[1].report["fps"] > 0 and scan.records[2].report["fps"] > 0
    a, b = points.last("ternary"), scan.last("ternary")
    assert a.geometry == b.geometry  # both configs share one fixed extent
    occupied = b.cells == OCCUPIED
    assert occupied.sum() > 150
    # the scan's obstacles are the points map's obstacles (within 15 cm), not floor
    near = ndimage.binary_dilation(a.cells == OCCUPIED, iterations=3)
    assert (near[occupied]).mean() > 0.75
    assert ((a.cells == FREE) & (b.cells == FREE)).sum() > 0.5 * (b.cells == FREE).sum()


def test_intel_map_is_crisp(shared_data, tmp_path):
    result = run_config("carmen_intel", tmp_path)
    ternary = result.last("ternary")
    report = result.records[1].report
    assert report["frames"] == 910 and report["fps"] > 100
    free, occupied = ternary.cells == FREE, ternary.cells == OCCUPIED
    # walls are thin (at most 2 cells to free space for nearly every wall cell) and few
    near_free = ndimage.binary_dilation(free, structure=np.ones((3, 3)), iterations=2)
    assert (near_free[occupied]).mean() > 0.93
    assert occupied.sum() < 0.08 * (free.sum() + occupied.sum())
    # and continuous: the occupied cells form long walls, not specks
    labels, n = ndimage.label(occupied, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())[1:]
    assert sizes[sizes >= 20].sum() > 0.7 * occupied.sum()
    # the robot drove on free space
    under = cells_at(ternary, result.last("probability").frame_xy)
    assert (under == FREE).mean() > 0.97
    assert (tmp_path / "carmen_intel" / "map.yaml").is_file()


def test_every_carmen_log_reads(shared_data):
    logs = sorted((shared_data / "carmen").glob("*.log.gz"))
    assert len(logs) >= 10
    for log in logs:
        scans, report = read_carmen(log, stride=5)
        assert scans.n_beams in (180, 181, 360, 361), log.name
        assert report["no_return"] > 0 and report["invalid"] == 0, log.name  # every log has max-range codes
        assert report["max_range"] in (pytest.approx(50.1, abs=0.2), pytest.approx(80.2, abs=0.1),
                                       pytest.approx(32.1, abs=0.1)), log.name
        assert np.isfinite(scans.sensor_position).all()


def test_carmen_config_maps_another_log(shared_data, tmp_path):
    log = shared_data / "carmen" / "fhw-corrected.log.gz"
    result = run_config("carmen_intel", tmp_path, f"load.carmen.path={log}")
    ternary = result.last("ternary")
    assert result.records[0].report["scans"] == 488
    under = cells_at(ternary, result.last("probability").frame_xy)
    assert (under == FREE).mean() > 0.95 and (ternary.cells == OCCUPIED).sum() > 5000


def test_tum_single_frame_decodes(shared_data):
    folder = shared_data / "rgbd_frames" / "single"
    depth = read_depth_image(folder / "TUM_depth.png")
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    fx, fy, cx, cy = read_intrinsics(folder / "camera_primesense.json")
    assert (fx, fy, cx, cy) == (525.0, 525.0, 319.5, 239.5)
    points, invalid, truncated = depth_to_points(depth, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=5000.0,
                                                 depth_trunc=10.0)
    assert len(points) + invalid + truncated == depth.size
    assert len(points) > 0.5 * depth.size
    assert 0.5 < np.median(points[:, 2]) < 5.0  # a room, in metres after depth / 5000


def test_slambook_frames_as_generic_layout(shared_data):
    folder = shared_data / "rgbd_frames" / "slambook2_5frames"
    seq = list_sequence("generic", folder / "pose.txt", depth_dir="depth")
    assert [Path(p).name for p in seq.depth_paths] == ["1.pgm", "2.pgm", "3.pgm", "4.pgm", "5.pgm"]
    cloud, depth, report = load_rgbd(seq, fx=518.0, fy=519.0, cx=325.5, cy=253.5, depth_scale=1000.0,
                                     pixel_stride=4, voxel_size=0.05, keep_depth=True)
    assert report["frames"] == 5 and cloud.n_points > 1000 and np.isfinite(cloud.points).all()
    assert depth.depth.shape == (5, 480, 640)
    assert np.bincount(cloud.obs_frame, minlength=5).min() > 100  # every frame adds points
    assert UNKNOWN == -1  # (the ternary constants are the OccupancyGrid values)

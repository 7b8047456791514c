"""load.rgbd: depth → points against a hand-computed pinhole projection, layouts, TUM association, errors."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

import pipeline
from pipeline.errors import ConfigError, InputFileError
from pipeline.stages.load.rgbd import RgbdParams
from stages.classify.height import height_band_classes
from stages.io.images import read_depth_image, read_intrinsics
from stages.io.rgbd import list_sequence, list_tum
from stages.io.trajectory import associate_timestamps
from stages.model import FREE, GROUND, IGNORED, OBSTACLE, OCCUPIED
from stages.transform.depth import clean_depth, depth_to_points, load_rgbd
from stages.transform.floor import estimate_floor_height
from stages.transform.frames import map_basis

FX, FY, CX, CY = 50.0, 40.0, 3.5, 2.0


def test_depth_to_points_is_the_pinhole_back_projection():
    depth = np.array([[1000, 0, 1500, 2000, 65535, 1200, 800, 900],
                      [1100, 1300, 0, 1400, 1600, 5000, 1700, 1000],
                      [1000, 1000, 1000, 1000, 1000, 1000, 1000, 1000],
                      [2500, 2400, 2300, 2200, 2100, 2000, 1900, 1800],
                      [0, 0, 0, 0, 0, 0, 0, 3000]], np.uint16)
    pts, invalid, truncated = depth_to_points(depth, fx=FX, fy=FY, cx=CX, cy=CY, depth_scale=1000.0, depth_trunc=4.0)
    expected = []
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            z = depth[v, u] / 1000.0
            if depth[v, u] in (0, 65535) or z > 4.0:
                continue
            expected.append(((u - CX) * z / FX, (v - CY) * z / FY, z))
    expected = np.array(sorted(expected))
    got = np.array(sorted(map(tuple, pts)))
    assert got.shape == expected.shape
    assert np.allclose(got, expected, atol=1e-9)
    assert invalid == 10  # nine zeros and the 65535 marker
    assert truncated == 1  # 5000 mm > 4 m


def test_depth_to_points_applies_the_camera_pose():
    depth = np.full((5, 8), 2000, np.uint16)
    angle = math.radians(30)
    pose = np.eye(4)
    pose[:3, :3] = [[math.cos(angle), 0, math.sin(angle)], [0, 1, 0], [-math.sin(angle), 0, math.cos(angle)]]
    pose[:3, 3] = [1.0, -2.0, 0.5]
    local, _, _ = depth_to_points(depth, fx=FX, fy=FY, cx=CX, cy=CY, depth_scale=1000.0, depth_trunc=5.0)
    world, _, _ = depth_to_points(depth, fx=FX, fy=FY, cx=CX, cy=CY, depth_scale=1000.0, depth_trunc=5.0,
                                  camera_to_map=pose)
    assert np.allclose(np.sort(world, axis=0), np.sort(local @ pose[:3, :3].T + pose[:3, 3], axis=0))


def test_float_depth_invalid_values_are_dropped_and_counted():
    depth = np.array([[1.0, np.nan, np.inf, -1.0], [0.0, 2.0, 7.0, 3.0]], np.float32)
    pts, invalid, truncated = depth_to_points(depth, fx=1.0, fy=1.0, cx=1.5, cy=0.5, depth_scale=1.0, depth_trunc=5.0)
    assert invalid == 4 and truncated == 1
    assert sorted(np.round(pts[:, 2], 6)) == [1.0, 2.0, 3.0]
    assert np.isfinite(pts).all()
    assert (clean_depth(depth) == np.array([[1, 0, 0, 0], [0, 2, 7, 3]], np.float32)).all()


def test_pixel_stride_and_voxel_down_sampling():
    depth = np.full((40, 60), 1000, np.uint16)
    full, _, _ = depth_to_points(depth, fx=FX, fy=FY, cx=30, cy=20, depth_scale=1000.0, depth_trunc=4.0)
    strided, _, _ = depth_to_points(depth, fx=FX, fy=FY, cx=30, cy=20, depth_scale=1000.0, depth_trunc=4.0,
                                    pixel_stride=3)
    voxel, _, _ = depth_to_points(depth, fx=FX, fy=FY, cx=30, cy=20, depth_scale=1000.0, depth_trunc=4.0,
                                  voxel_size=0.2)
    assert len(full) == 2400 and len(strided) == 14 * 20
    assert 0 < len(voxel) < 100  # a 1.2 m × 0.95 m wall on 20 cm voxels
    # strided points are a subset of the full grid of points
    assert {tuple(p) for p in np.round(strided, 9)} <= {tuple(p) for p in np.round(full, 9)}


def test_gravity_basis_makes_up_plus_z():
    g = np.array([-0.00887, 0.90443, 0.42654])  # 7-Scenes redkitchen
    g /= np.linalg.norm(g)
    basis = map_basis(gravity_down=g)
    assert np.allclose(basis @ basis.T, np.eye(3)) and np.isclose(np.linalg.det(basis), 1.0)
    assert np.allclose(basis @ -g, [0, 0, 1])
    assert abs(basis[0] @ [1.0, 0.0, 0.0]) > 0.99  # map x stays (nearly) world x
    assert np.allclose(map_basis(up="-y") @ [0.0, -1.0, 0.0], [0, 0, 1])


def test_floor_height_and_band():
    rng = np.random.default_rng(0)
    z = np.concatenate([rng.normal(-1.5, 0.005, 3000), rng.uniform(-1.4, 0.5, 20000), [-3.0, -2.9]])
    assert abs(estimate_floor_height(z) - (-1.5)) < 0.01  # the two outliers below are too few
    classes = height_band_classes(np.array([-0.1, 0.099, 0.1, 1.2, 1.21, np.nan]), min_obstacle_height=0.1,
                                  max_obstacle_height=1.2)
    assert classes.tolist() == [GROUND, GROUND, OBSTACLE, OBSTACLE, IGNORED, IGNORED]


def test_tum_association_picks_nearest_and_rejects_gaps():
    reference = np.array([10.00, 10.01, 10.02, 10.03, 10.50])
    query = np.array([10.004, 10.006, 10.029, 10.2, 10.49, 9.0])
    assert associate_timestamps(query, reference, 0.02).tolist() == [0, 1, 3, -1, 4, -1]
    assert associate_timestamps(query, reference, 0.5).tolist() == [0, 1, 3, 3, 4, -1]


# -- synthetic sequences on disk ----------------------------------------------------------------------


def room_depth(height: float = 1.5, wall: float = 3.0, w: int = 64, h: int = 48, f: float = 40.0) -> np.ndarray:
    """Depth (mm) of a level camera ``height`` above a floor, facing a wall ``wall`` metres ahead."""
    v, u = np.mgrid[0:h, 0:w].astype(float)
    cy = (h - 1) / 2
    ray_y = (v - cy) / f
    with np.errstate(divide="ignore"):
        t_floor = np.where(ray_y > 0, height / ray_y, np.inf)
    return np.rint(np.minimum(wall, t_floor) * 1000).astype(np.uint16)


def write_7scenes(folder: Path, poses: list[np.ndarray], depth: np.ndarray) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, pose in enumerate(poses):
        cv2.imwrite(str(folder / f"frame-{k:06d}.depth.png"), depth)
        np.savetxt(folder / f"frame-{k:06d}.pose.txt", pose)
    return folder / "frame-000000.pose.txt"


def camera_pose(x: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = [x, 0.0, z]  # world = camera convention, y down: the cameras are level
    return pose


def test_seven_scenes_pipeline_maps_wall_occupied_and_floor_free(tmp_path):
    anchor = write_7scenes(tmp_path / "seq", [camera_pose(x, 0.0) for x in (-0.2, 0.0, 0.2)], room_depth())
    config = {
        "output_dir": str(tmp_path / "out"), "cache_dir": str(tmp_path / "cache"),
        "stages": [
            {"stage": "load.rgbd", "params": {"layout": "7scenes", "path": str(anchor), "fx": 40.0, "fy": 40.0,
                                              "cx": 31.5, "cy": 23.5, "gravity": [0.0, 1.0, 0.0],
                                              "min_obstacle_height": 0.1, "max_obstacle_height": 1.2}},
            {"stage": "grid.logodds", "params": {"resolution": 0.1, "z_max": 5.0, "alpha": 0.1}},
            {"stage": "post.threshold", "params": {"free_thresh": 0.75, "occupied_thresh": 0.25}},
        ],
    }
    result = pipeline.run(config)
    report = result.records[0].report
    assert abs(report["floor_height"] - (-1.5)) < 0.02
    assert report["ground"] > 0 and report["obstacle"] > 0 and report["ignored"] > 0
    assert report["fps"] > 0
    ternary = result.last("ternary")
    g = ternary.geometry
    # map y = world z (forward); the wall is 3 m ahead, the floor in front of it is free
    wall = g.cell_of(np.array([[0.0, 3.02]]))[0]
    floor = g.cell_of(np.array([[0.0, 2.0]]))[0]
    assert ternary.cells[wall[1], wall[0]] == OCCUPIED
    assert ternary.cells[floor[1], floor[0]] == FREE
    rows = ternary.cells[:, wall[0]]
    assert (rows[wall[1] + 2:] != FREE).all()  # nothing behind the wall is seen free


def test_frames_fingerprint_follows_the_depth_images(tmp_path):
    """The cache key follows the content of the frames the stage reads (declared by its ``reads``)."""
    from pipeline.cache import key_material
    from pipeline.registry import get_stage

    spec = get_stage("load.rgbd")
    anchor = write_7scenes(tmp_path, [camera_pose(0, 0), camera_pose(0.1, 0)], room_depth())
    params = RgbdParams(layout="7scenes", path=str(anchor))
    before = key_material(spec, params, {})
    assert [name for name, _ in before["reads"]][:2] == ["frame-000000.depth.png", "frame-000001.depth.png"]
    cv2.imwrite(str(tmp_path / "frame-000001.depth.png"), room_depth(wall=2.5))
    after = key_material(spec, params, {})
    assert after["reads"] != before["reads"] and after["params"] == before["params"]
    strided = key_material(spec, RgbdParams(layout="7scenes", path=str(anchor), stride=2), {})
    assert len(strided["reads"]) < len(after["reads"])


def test_tum_layout_associates_poses(tmp_path):
    (tmp_path / "depth").mkdir()
    stamps = [1.000, 1.033, 1.066, 1.300]
    lines = ["# depth maps", "# timestamp filename"]
    for t in stamps:
        name = f"depth/{t:.6f}.png"
        cv2.imwrite(str(tmp_path / name), np.full((6, 8), 5000, np.uint16))
        lines.append(f"{t:.6f} {name}")
    (tmp_path / "depth.txt").write_text("\n".join(lines) + "\n")
    gt = tmp_path / "groundtruth.txt"
    gt.write_text("# timestamp tx ty tz qx qy qz qw\n"
                  "0.995 0 0 0 0 0 0 1\n1.030 1 0 0 0 0 0 1\n1.040 2 0 0 0 0 0 1\n1.075 3 0 0 0 0 0 1\n")
    seq = list_tum(gt, tolerance=0.02)
    assert [Path(p).name for p in seq.depth_paths] == ["1.000000.png", "1.033000.png", "1.066000.png"]
    assert seq.positions[:, 0].tolist() == [0.0, 1.0, 3.0]  # 1.066 is nearer 1.075 than 1.040
    assert seq.unmatched == 1  # 1.300 has no pose within 20 ms
    cloud, _, report = load_rgbd(seq, fx=5.0, fy=5.0, cx=3.5, cy=2.5, depth_scale=5000.0)
    assert np.allclose(cloud.points[:, 2], 1.0)  # 5000 / 5000 = 1 m, identity rotations (up +z not applied)


def test_generic_layout_pairs_by_order_and_checks_counts(tmp_path):
    (tmp_path / "depth").mkdir()
    for k in (1, 2, 10):
        cv2.imwrite(str(tmp_path / "depth" / f"{k}.png"), np.full((4, 4), 1000 * k, np.uint16))
    traj = tmp_path / "pose.txt"
    traj.write_text("0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n2 0 0 0 0 0 1\n")
    seq = list_sequence("generic", traj)
    assert [Path(p).name for p in seq.depth_paths] == ["1.png", "2.png", "10.png"]  # numeric order
    assert seq.positions[:, 0].tolist() == [0.0, 1.0, 2.0]
    traj.write_text("0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    with pytest.raises(InputFileError, match="2 poses for 3 depth images"):
        list_sequence("generic", traj)


# -- errors -------------------------------------------------------------------------------------------


def test_unreadable_and_mismatched_depth_images_name_the_file(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(InputFileError, match=rf"^{bad}: cannot read the depth image"):
        read_depth_image(bad)
    colour = tmp_path / "colour.png"
    cv2.imwrite(str(colour), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputFileError, match=rf"^{colour}: depth image has 3 channels"):
        read_depth_image(colour)
    grey8 = tmp_path / "grey8.png"
    cv2.imwrite(str(grey8), np.zeros((4, 4), np.uint8))
    with pytest.raises(InputFileError, match=rf"^{grey8}: depth image is uint8"):
        read_depth_image(grey8)
    anchor = write_7scenes(tmp_path / "seq", [camera_pose(0, 0), camera_pose(0, 1)], room_depth())
    small = tmp_path / "seq" / "frame-000001.depth.png"
    cv2.imwrite(str(small), np.full((10, 10), 1000, np.uint16))
    with pytest.raises(InputFileError, match=rf"^{small}: depth image is 10x10, expected 64x48"):
        load_rgbd(list_sequence("7scenes", anchor), fx=40, fy=40, cx=32, cy=24, depth_scale=1000.0)


def test_malformed_pose_files_give_file_and_line(tmp_path):
    anchor = write_7scenes(tmp_path, [camera_pose(0, 0), camera_pose(0, 1)], room_depth())
    pose = tmp_path / "frame-000001.pose.txt"
    pose.write_text("1 0 0 0\n0 1 0 0\n0 0 1\n0 0 0 1\n")
    with pytest.raises(InputFileError, match=rf"^{pose}:3: expected 4 columns"):
        list_sequence("7scenes", anchor)
    pose.write_text("1 0 0 0\n0 1 0 nan\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(InputFileError, match=rf"^{pose}:2: non-finite"):
        list_sequence("7scenes", anchor)
    pose.write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(InputFileError, match=rf"^{pose}:1: rotation part"):
        list_sequence("7scenes", anchor)
    pose.unlink()
    with pytest.raises(InputFileError, match=rf"^{pose}: pose file missing for depth image frame-000001"):
        list_sequence("7scenes", anchor)


def test_intrinsics_files(tmp_path):
    json_file = tmp_path / "cam.json"
    json_file.write_text('{"width": 640, "height": 480, "intrinsic_matrix": [525, 0, 0, 0, 526, 0, 319.5, 239.5, 1]}')
    assert read_intrinsics(json_file) == (525.0, 526.0, 319.5, 239.5)
    text = tmp_path / "K.txt"
    text.write_text("585 0 320\n0 585 240\n0 0 1\n")
    assert read_intrinsics(text) == (585.0, 585.0, 320.0, 240.0)
    text.write_text("585 0 320\n0 585\n")
    with pytest.raises(InputFileError, match="expected a 3x3 camera matrix"):
        read_intrinsics(text)


@pytest.mark.parametrize("params,message", [
    ({"fx": 500.0}, "give all of fx, fy, cx, cy or none (missing fy, cx, cy)"),
    ({"layout": "generic"}, "layout 'generic' needs the intrinsics"),
    ({"min_obstacle_height": 0.1}, "give both 'min_obstacle_height' and 'max_obstacle_height'"),
    ({"min_obstacle_height": 1.0, "max_obstacle_height": 0.5},
     "'min_obstacle_height' (1.0) must be < 'max_obstacle_height' (0.5)"),
    ({"gravity": [0.0, 0.0, 0.0]}, "'gravity' must be a finite non-zero vector"),
    ({"gravity": [0.0, 1.0, 0.0], "up": "+z"}, "leave 'up' at auto"),
    ({"depth_dir": "d"}, "'depth_dir' is only used by layout 'generic'"),
    ({"floor_height": -1.0, "height_reference": "sensor", "min_obstacle_height": 0.1, "max_obstacle_height": 1.0},
     "'floor_height' is only used with height_reference 'floor'"),
    ({"stride": 0}, "param 'stride'"),
    ({"depth_trunc": -1.0}, "param 'depth_trunc'"),
])
def test_bad_params_are_config_errors(tmp_path, params, message):
    anchor = write_7scenes(tmp_path, [camera_pose(0, 0)], room_depth())
    config = {"stages": [{"stage": "load.rgbd", "params": {"layout": "7scenes", "path": str(anchor), **params}}]}
    with pytest.raises(ConfigError) as err:
        pipeline.load_config(config)
    assert message in str(err.value)
    assert "stage 1 'load.rgbd'" in str(err.value)

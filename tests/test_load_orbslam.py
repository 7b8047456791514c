"""Tests for ``stages/load.py``: ORB-SLAM dumps, frustum visibility, point cloud files, and the CLI on them."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import InputFileError
from stages import synthetic
from stages.io.orbslam import load_orbslam_dump, load_trajectory_and_cloud
from stages.io.pointcloud import read_point_cloud
from stages.io.trajectory import match_timestamps
from stages.transform.visibility import frustum_visibility

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
S = np.sqrt(0.5)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def pairs(cloud) -> list[tuple[int, int]]:
    return list(zip(cloud.obs_frame.tolist(), cloud.obs_point.tolist(), strict=True))


# --------------------------------------------------------------------------------------------------
# match_timestamps


def test_match_timestamps_nearest_within_tolerance():
    reference = np.array([3.0, 1.0, 2.0])  # unsorted on purpose: indices refer to this order
    query = np.array([1.0, 1.00005, 0.99995, 2.00009, 1.6, 2.4, 3.0, 0.5, 9.0, 2.99991])
    got = match_timestamps(query, reference, 1e-4)
    np.testing.assert_array_equal(got, [1, 1, 1, 2, -1, -1, 0, -1, -1, 0])
    # the same queries with a wide tolerance: nearest wins
    np.testing.assert_array_equal(match_timestamps(query, reference, 1.0), [1, 1, 1, 2, 2, 2, 0, 1, -1, 0])


def test_match_timestamps_just_beyond_tolerance():
    reference = np.array([10.0, 20.0])
    tol = 1e-3
    got = match_timestamps(np.array([10.0 + 0.5 * tol, 10.0 + 1.5 * tol, 20.0 - 0.5 * tol, 20.0 - 1.5 * tol]),
                           reference, tol)
    np.testing.assert_array_equal(got, [0, -1, 1, -1])


def test_match_timestamps_single_reference():
    np.testing.assert_array_equal(match_timestamps(np.array([4.0, 4.00001, 5.0, -1.0]), np.array([4.0]), 1e-4),
                                  [0, 0, -1, -1])


# --------------------------------------------------------------------------------------------------
# load_orbslam_dump on a hand-written dump

TRAJ = """# timestamp tx ty tz qx qy qz qw
1.0 0 0 0 0 0 0 1
2.0 1 0 0 0 0 0 1

3.0 2 0 0 0 0 0 1
"""
POINTS = """# x y z t_1 .. t_k
0 0 5 1.0 2.0
1 0 5 3.0 2.5
2 0 5 2.0 2.0 1.00005
3 0 5 9.0
4 0 5
5 0 5 3.0002
"""


@pytest.fixture
def hand_dump(tmp_path):
    return write(tmp_path / "kf.txt", TRAJ), write(tmp_path / "pts.txt", POINTS)


def test_load_orbslam_dump_hand_case(hand_dump):
    cloud, report = load_orbslam_dump(*hand_dump)
    # point 1: 2.5 is a culled keyframe; point 2: 2.0 twice → once, 1.00005 → keyframe 0;
    # point 3: only a culled keyframe; point 4: none; point 5: 3.0002 is beyond the 1e-4 tolerance
    assert pairs(cloud) == [(0, 0), (0, 2), (1, 0), (1, 2), (2, 1)]
    assert report == {"keyframes": 3, "map_points": 6, "observations": 5, "culled_observations": 3,
                      "unobserved_points": 3}
    assert cloud.obs_frame.dtype == np.int32 and cloud.obs_point.dtype == np.int32
    np.testing.assert_array_equal(cloud.frame_time, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(cloud.frame_position[:, 0], [0, 1, 2])
    np.testing.assert_array_equal(cloud.points[:, 0], [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(cloud.frame_indptr(), [0, 2, 4, 5])
    assert cloud.up == "-y" and cloud.units == "slam"


def test_load_orbslam_dump_tolerance(hand_dump):
    cloud, report = load_orbslam_dump(*hand_dump, timestamp_tolerance=1e-3)
    assert (2, 5) in pairs(cloud)  # 3.0002 now matches keyframe 2
    assert report["culled_observations"] == 2
    cloud, report = load_orbslam_dump(*hand_dump, timestamp_tolerance=0.0)
    assert (0, 2) not in pairs(cloud)  # 1.00005 no longer matches keyframe 1.0
    assert report["culled_observations"] == 4


def test_load_orbslam_dump_errors_name_the_file(tmp_path, hand_dump):
    traj, pts = hand_dump
    bad = write(tmp_path / "bad.txt", TRAJ.replace("2.0 1 0 0", "2.0 1 nan 0"))
    with pytest.raises(InputFileError, match="^" + re.escape(f"{bad}:3: ")):
        load_orbslam_dump(bad, pts)
    with pytest.raises(InputFileError, match="^" + re.escape(f"{tmp_path / 'missing.txt'}: ")):
        load_orbslam_dump(traj, tmp_path / "missing.txt")


def test_synthetic_round_trip(tmp_path):
    dump = synthetic.make_room_dump(n_keyframes=12, n_points=800, seed=1)
    traj, pts = synthetic.write_orbslam_dump(dump, tmp_path)
    cloud, report = load_orbslam_dump(traj, pts)
    assert dump.obs_frame.size > 100  # the fixture is not trivially empty
    np.testing.assert_array_equal(cloud.obs_frame, dump.obs_frame)
    np.testing.assert_array_equal(cloud.obs_point, dump.obs_point)
    assert report["culled_observations"] == 0
    assert report["observations"] == dump.obs_frame.size
    np.testing.assert_allclose(cloud.points, dump.points, atol=6e-7, rtol=0)  # %.6f
    np.testing.assert_allclose(cloud.frame_position, dump.positions, atol=6e-8, rtol=0)  # %.7f
    np.testing.assert_allclose(cloud.frame_time, dump.times, atol=6e-7, rtol=0)
    np.testing.assert_allclose(cloud.frame_rotation, dump.rotations, atol=1e-6, rtol=0)


# --------------------------------------------------------------------------------------------------
# frustum visibility and point cloud files

# camera 0 at the origin, identity rotation (looking along +z, x right, y down); fov 90° x 70°
FRUSTUM_POINTS = np.array([
    [0.0, 0.0, 5.0],  # 0 straight ahead: seen
    [0.0, 0.0, -5.0],  # 1 behind
    [6.0, 0.0, 5.0],  # 2 outside the horizontal FOV (|x| > tan 45° z)
    [-4.0, 0.0, 5.0],  # 3 inside the horizontal FOV: seen
    [0.0, 4.0, 5.0],  # 4 outside the vertical FOV (|y| > tan 35° z = 3.5)
    [0.0, -3.0, 5.0],  # 5 inside the vertical FOV: seen
    [0.0, 0.0, 11.0],  # 6 beyond max_range
    [0.0, 0.0, 0.05],  # 7 nearer than min_range
    [105.0, 0.0, 0.0],  # 8 in front of camera 1 (looking along world +x)
    [95.0, 0.0, 0.0],  # 9 behind camera 1
    [100.0, 0.0, 5.0],  # 10 to the left of camera 1 (its camera -x): outside its FOV
])
# camera 1 at (100, 0, 0) turned +90° about y: camera z → world +x, camera x → world -z
R_Y90 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
FRUSTUM_KW = dict(fov_x_deg=90.0, fov_y_deg=70.0, min_range=0.1, max_range=10.0)
EXPECTED_FRUSTUM = [(0, 0), (0, 3), (0, 5), (1, 8)]
FRUSTUM_TUM = f"0.0 0 0 0 0 0 0 1\n1.0 100 0 0 0 {S} 0 {S}\n"


def test_frustum_visibility():
    positions = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])
    rotations = np.stack([np.eye(3), R_Y90])
    obs_frame, obs_point = frustum_visibility(FRUSTUM_POINTS, positions, rotations, **FRUSTUM_KW)
    assert list(zip(obs_frame.tolist(), obs_point.tolist(), strict=True)) == EXPECTED_FRUSTUM
    assert obs_frame.dtype == np.int32


def test_frustum_visibility_sees_nothing():
    obs_frame, obs_point = frustum_visibility(FRUSTUM_POINTS[[1, 9]], np.zeros((1, 3)), np.eye(3)[None],
                                              **FRUSTUM_KW)
    assert obs_frame.size == obs_point.size == 0


@pytest.mark.parametrize("suffix", [".ply", ".xyz", ".pcd"])
def test_load_trajectory_and_cloud_open3d_files(tmp_path, suffix):
    import open3d as o3d

    cloud_path = tmp_path / f"cloud{suffix}"
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(FRUSTUM_POINTS))
    assert o3d.io.write_point_cloud(str(cloud_path), pcd)
    traj = write(tmp_path / "traj.txt", FRUSTUM_TUM)
    cloud, report = load_trajectory_and_cloud(traj, cloud_path, **FRUSTUM_KW)
    np.testing.assert_allclose(cloud.points, FRUSTUM_POINTS, atol=1e-6)
    assert pairs(cloud) == EXPECTED_FRUSTUM
    assert report == {"keyframes": 2, "map_points": len(FRUSTUM_POINTS), "observations": 4,
                      "unobserved_points": len(FRUSTUM_POINTS) - 4, "max_range": 10.0, "max_range_rule": "given"}


def test_load_trajectory_and_cloud_vertex_only_obj(tmp_path):
    # ORB-SLAM3 map dumps are OBJ files with only 'v x y z' lines (no faces)
    obj = write(tmp_path / "map_pts.obj", "".join(f"v {x:g} {y:g} {z:g}\n" for x, y, z in FRUSTUM_POINTS))
    np.testing.assert_array_equal(read_point_cloud(obj), FRUSTUM_POINTS)
    traj = write(tmp_path / "traj.txt", FRUSTUM_TUM)
    cloud, _ = load_trajectory_and_cloud(traj, obj, **FRUSTUM_KW)
    assert pairs(cloud) == EXPECTED_FRUSTUM


def test_read_point_cloud_errors(tmp_path):
    with pytest.raises(InputFileError, match="^" + re.escape(f"{tmp_path / 'none.ply'}: file not found")):
        read_point_cloud(tmp_path / "none.ply")
    las = write(tmp_path / "cloud.las", "x")
    with pytest.raises(InputFileError, match="^" + re.escape(f"{las}: unsupported point cloud format")):
        read_point_cloud(las)


# --------------------------------------------------------------------------------------------------
# CLI


def write_config(tmp_path: Path, traj: Path, pts: Path) -> Path:
    return write(tmp_path / "pipeline.yaml", f"""\
output_dir: {tmp_path / 'out'}
stages:
  - stage: load.orbslam
    params: {{trajectory: {traj}, map_points: {pts}}}
  - stage: transform.ground_frame
    params: {{up: "-y"}}
  - stage: grid.counters
    params: {{resolution: 0.1, extent: auto, padding: 0.5}}
  - stage: post.probability
  - stage: post.threshold
  - stage: export.map_server
    params: {{path: map.yaml}}
""")


def test_cli_malformed_trajectory_fails_cleanly(tmp_path, capsys):
    traj, pts = synthetic.write_orbslam_dump(
        synthetic.make_room_dump(n_keyframes=6, n_points=200, seed=2), tmp_path / "dump")
    lines = traj.read_text().splitlines()
    fields = lines[2].split()
    fields[2] = "nan"
    lines[2] = " ".join(fields)
    traj.write_text("\n".join(lines) + "\n")
    cfg = write_config(tmp_path, traj, pts)
    code = main(["run", str(cfg), "--cache-dir", str(tmp_path / "c")])
    assert code != 0
    err = capsys.readouterr().err
    assert f"{traj}:3:" in err
    assert "non-finite" in err
    out = tmp_path / "out"
    assert not out.exists() or not any(out.rglob("*")), sorted(out.rglob("*"))


def test_cli_valid_dump_writes_map(tmp_path, capsys):
    traj, pts = synthetic.write_orbslam_dump(
        synthetic.make_room_dump(n_keyframes=12, n_points=800, seed=1), tmp_path / "dump")
    cfg = write_config(tmp_path, traj, pts)
    code = main(["run", str(cfg), "--cache-dir", str(tmp_path / "c")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    out = tmp_path / "out"
    assert sorted(p.name for p in out.iterdir()) == ["map.pgm", "map.yaml"]
    assert "image: map.pgm" in (out / "map.yaml").read_text()
    pgm = (out / "map.pgm").read_bytes()
    assert pgm.startswith(b"P5\n")
    body = np.frombuffer(pgm[-1000:], np.uint8)
    assert set(np.unique(body).tolist()) <= {0, 205, 254}


# --------------------------------------------------------------------------------------------------
# real data (../shared/data)

needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real data folder {DATA} is absent")


@pytest.mark.realdata
@needs_data
def test_real_kitti00_dump():
    folder = DATA / "orbslam2_seed" / "kitti00"
    cloud, report = load_orbslam_dump(folder / "kitti_00_key_frame_trajectory.txt",
                                      folder / "kitti_00_map_pts_and_keyframes.txt")
    assert report["keyframes"] == cloud.n_frames == 1439
    assert report["map_points"] == cloud.n_points == 84053
    assert report["observations"] == cloud.n_observations > 400_000
    assert report["culled_observations"] >= 0
    assert 0 <= report["unobserved_points"] < report["map_points"]
    assert np.all(np.diff(cloud.obs_frame) >= 0)
    assert cloud.obs_frame.max() < cloud.n_frames and cloud.obs_point.max() < cloud.n_points


@pytest.mark.realdata
@needs_data
def test_real_orbslam3_trajectory_and_obj_cloud():
    run = DATA / "orbslam3_kitti00_mono" / "run_a"
    cloud, report = load_trajectory_and_cloud(run / "kitti_key_frame_trajectory.txt",
                                              run / "kitti_map_pts_out.obj", max_range=0.5)
    assert report["keyframes"] == 1729
    assert report["map_points"] > 100_000
    assert report["observations"] > 0
    assert cloud.obs_frame.max() < cloud.n_frames

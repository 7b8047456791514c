"""load.scans: folders of 3D scans (PCD, PLY, XYZ, KITTI .bin) with TUM, KITTI, 4x4-matrix (Hilti) and
named-column pose files, per-scan filters and ground removal, and the real Hilti scans (../shared/data,
skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.errors import StageError
from pipeline.runner import run
from pipeline.stages.load.scans import ScansParams
from stages.errors import InputFileError
from stages.io.scan_poses import read_matrix_poses, read_poses
from stages.io.scans import match_scans, read_scan_file, scan_file_indices
from stages.model import GROUND, IGNORED, OBSTACLE
from stages.transform.lidar import ScanMapBuilder, build_scan_map, load_scan_sequence

ROOT = Path(__file__).resolve().parents[1]
T0 = 1630577758.5


def room_scan(rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """A scan of a 6 x 4 x 2.5 m room around a sensor 1 m above its floor (sensor frame, float32-exact)."""
    u = rng.uniform(-1, 1, (n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    half = np.array([3.0, 2.0, 1.25])
    centre = np.array([0.5, 0.0, 0.25])  # the room's centre, seen from the sensor
    t = np.min(np.where(u > 0, (centre + half) / np.where(u == 0, 1, u), (centre - half) / np.where(u == 0, 1, u)),
               axis=1)
    pts = u * t[:, None]
    pts[::50] = [0.0, 0.0, 0.05]  # points on the rig itself (0.05 m away)
    return pts.astype(np.float32).astype(np.float64)


@pytest.fixture(scope="module")
def sequence():
    """Five scans, their sensor → world poses and timestamps."""
    rng = np.random.default_rng(0)
    scans = [room_scan(rng) for _ in range(5)]
    yaw = np.linspace(0, 0.6, 5)
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("z", yaw[:, None]).as_matrix()
    poses[:, :3, 3] = np.c_[np.linspace(0, 1, 5), np.linspace(0, 0.5, 5), np.full(5, 1.0)]
    return scans, poses, T0 + 0.1 * np.arange(5)


def write_scans(folder: Path, scans, suffix: str, names) -> None:
    import open3d as o3d

    folder.mkdir(parents=True, exist_ok=True)
    for pts, name in zip(scans, names, strict=True):
        path = folder / f"{name}{suffix}"
        if suffix == ".bin":
            rec = np.c_[pts, np.ones(len(pts))].astype("<f4")
            path.write_bytes(rec.tobytes())
        else:
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            o3d.io.write_point_cloud(str(path), pcd, write_ascii=suffix == ".xyz")


def write_tum(path: Path, poses, times) -> None:
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    rows = np.c_[times, poses[:, :3, 3], q]
    path.write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(" ".join(repr(float(v)) for v in r)
                                                                    for r in rows) + "\n")


def write_hilti(path: Path, poses, times) -> None:
    lines = []
    for pose, t in zip(poses, times, strict=True):
        for r in range(3):
            lines.append(",".join(repr(float(v)) for v in pose[r]) + ",")
        lines.append(f"0,0,0,{float(t)!r},")
    path.write_text("\n".join(lines) + "\n")


def direct(scans, poses, times, **options):
    return build_scan_map(((t, p, T) for t, p, T in zip(times, scans, poses, strict=True)), total=len(scans),
                          **options)


OPTIONS = {"min_range": 0.2, "max_range": 20.0, "voxel_size": 0.1}


@pytest.mark.parametrize("suffix", [".pcd", ".ply", ".xyz", ".bin"])
def test_scan_formats_with_timestamp_names_and_tum(tmp_path, sequence, suffix):
    scans, poses, times = sequence
    names = [f"{t:.6f}" for t in times]
    write_scans(tmp_path / "scans", scans, suffix, names)
    write_tum(tmp_path / "poses.txt", poses, times)
    cloud, report = load_scan_sequence(tmp_path / "scans", tmp_path / "poses.txt", **OPTIONS)
    expected, _ = direct(scans, poses, times, **OPTIONS)
    assert report["match"] == "timestamp" and report["pose_format"] == "tum" and report["scans"] == 5
    assert report["out_of_range"] == 5 * 80  # the rig's own points
    assert np.allclose(cloud.points, expected.points, atol=1e-6)
    assert np.array_equal(cloud.obs_frame, expected.obs_frame)
    assert np.allclose(cloud.frame_time, times)


def test_hilti_matrix_layout_by_index_and_sensor_to_body(tmp_path, sequence):
    scans, poses, times = sequence
    write_scans(tmp_path / "scans", scans, ".pcd", [f"full{k}" for k in range(5)])
    mount = np.eye(4)
    mount[:3, :3] = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix()
    mount[:3, 3] = [0.2, 0.0, 0.5]
    body = poses @ np.linalg.inv(mount)  # the file holds the body's poses, the scans are the sensor's
    write_hilti(tmp_path / "alidarPose.csv", np.concatenate([body, body[:2]]), np.r_[times, times[:2] + 1])
    cloud, report = load_scan_sequence(tmp_path / "scans", tmp_path / "alidarPose.csv", sensor_to_body=mount,
                                       **OPTIONS)
    expected, _ = direct(scans, poses, times, **OPTIONS)
    assert report["pose_format"] == "matrix" and report["match"] == "index"
    assert np.allclose(cloud.frame_time, times)  # the timestamps of the 4th rows
    assert np.allclose(cloud.frame_position, poses[:, :3, 3]) and np.allclose(cloud.points, expected.points)


def test_kitti_poses_with_times_and_bin_indices(tmp_path, sequence):
    scans, poses, times = sequence
    write_scans(tmp_path / "velodyne", scans, ".bin", [f"{k:06d}" for k in range(5)])
    (tmp_path / "poses.txt").write_text("\n".join(" ".join(repr(float(v)) for v in p[:3].reshape(-1))
                                                  for p in poses) + "\n")
    (tmp_path / "times.txt").write_text("\n".join(repr(float(t - T0)) for t in times) + "\n")
    cloud, report = load_scan_sequence(tmp_path / "velodyne", tmp_path / "poses.txt",
                                       times_path=tmp_path / "times.txt", **OPTIONS)
    assert report["pose_format"] == "kitti" and report["match"] == "index"  # 000003.bin is an index
    assert np.allclose(cloud.frame_time, times - T0)
    assert np.allclose(cloud.points, direct(scans, poses, times, **OPTIONS)[0].points)
    with pytest.raises(InputFileError, match="needs file names that are timestamps .*, got '000000.bin'"):
        load_scan_sequence(tmp_path / "velodyne", tmp_path / "poses.txt", match="timestamp")
    with pytest.raises(ValueError, match="needs poses with timestamps"):
        match_scans([Path("1630577758.5.pcd")], None, 5, match="timestamp")


def test_odometry_export_columns(tmp_path, sequence):
    scans, poses, times = sequence
    write_scans(tmp_path / "scans", scans, ".pcd", [str(int(round(t * 1e9))) for t in times])  # nanoseconds
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    header = ("%time,field.header.seq,field.header.stamp,field.header.frame_id,field.child_frame_id,"
              "field.pose.pose.position.x,field.pose.pose.position.y,field.pose.pose.position.z,"
              "field.pose.pose.orientation.x,field.pose.pose.orientation.y,field.pose.pose.orientation.z,"
              "field.pose.pose.orientation.w,field.twist.twist.linear.x")
    rows = [f"{int(round((t + 0.003) * 1e9))},{k},{int(round(t * 1e9))},odom,base_link,"
            + ",".join(repr(float(v)) for v in (*p[:3, 3], *qq)) + ",0.0"
            for k, (t, p, qq) in enumerate(zip(times, poses, q, strict=True))]
    (tmp_path / "odom.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    cloud, report = load_scan_sequence(tmp_path / "scans", tmp_path / "odom.csv", timestamp_tolerance=0.001,
                                       **OPTIONS)
    assert report["pose_format"] == "columns" and report["match"] == "timestamp"  # header.stamp, not %time
    assert np.allclose(cloud.frame_position, poses[:, :3, 3])
    # EuRoC names, and columns named by hand
    (tmp_path / "euroc.csv").write_text("#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], "
                                        "q_RS_x [], q_RS_y [], q_RS_z []\n" + "\n".join(
                                            f"{int(round(t * 1e9))}," + ",".join(repr(float(v)) for v in (
                                                *p[:3, 3], qq[3], *qq[:3]))
                                            for t, p, qq in zip(times, poses, q, strict=True)) + "\n")
    t_e, pos_e, _, fmt = read_poses(tmp_path / "euroc.csv")
    assert fmt == "columns" and np.allclose(t_e, times) and np.allclose(pos_e, poses[:, :3, 3])
    t_m, _, _, _ = read_poses(tmp_path / "odom.csv", columns={"t": "%time"})
    assert np.allclose(t_m, times + 0.003)


def test_ground_removal_ransac_and_band(sequence):
    scans, poses, times = sequence
    ransac, report = direct(scans, poses, times, ground="ransac", ground_distance=0.05, min_obstacle_height=0.1,
                            max_obstacle_height=1.5, **OPTIONS)
    floor = ransac.points[:, 2] < 0.05  # the floor is z = 0 (the sensor is 1 m up)
    assert (ransac.point_class[floor] == GROUND).all() and report["scans_without_ground"] == 0
    assert (ransac.point_class[ransac.points[:, 2] > 1.6] == IGNORED).all()
    middle = (ransac.points[:, 2] > 0.2) & (ransac.points[:, 2] < 1.4)
    assert (ransac.point_class[middle] == OBSTACLE).all()
    band, report = direct(scans, poses, times, ground="band", min_obstacle_height=0.1, max_obstacle_height=1.5,
                          height_reference="sensor", **OPTIONS)
    heights = band.points[:, 2] - 1.0
    assert (band.point_class[heights < 0.1] == GROUND).all() and (band.point_class[heights > 1.5] == IGNORED).all()
    with pytest.raises(ValueError, match="needs floor_height"):
        ScanMapBuilder(ground="band", min_obstacle_height=0.1, max_obstacle_height=1.5)


def test_floor_is_estimated_for_the_band(tmp_path, sequence):
    scans, poses, times = sequence
    write_scans(tmp_path / "scans", scans, ".bin", [f"{k:06d}" for k in range(5)])
    write_tum(tmp_path / "poses.txt", poses, np.arange(5.0))
    cloud, report = load_scan_sequence(tmp_path / "scans", tmp_path / "poses.txt", ground="band",
                                       min_obstacle_height=0.1, max_obstacle_height=1.5, **OPTIONS)
    assert report["floor_height"] == pytest.approx(0.0, abs=0.03)


def test_errors_name_the_file(tmp_path, sequence):
    scans, poses, times = sequence
    with pytest.raises(InputFileError, match="not a folder of scans"):
        load_scan_sequence(tmp_path / "missing", tmp_path / "poses.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match="no scan files matching"):
        load_scan_sequence(tmp_path / "empty", tmp_path / "poses.txt")
    (tmp_path / "bad.bin").write_bytes(b"\0" * 20)
    with pytest.raises(InputFileError, match="not a whole number of KITTI records"):
        read_scan_file(tmp_path / "bad.bin")
    (tmp_path / "poses.csv").write_text("1,0,0,0,\n0,1,0,0,\n0,0,1,0,\n0,0,0,\n")
    with pytest.raises(InputFileError, match=r"poses.csv:4: expected 4 numbers, found 3"):
        read_matrix_poses(tmp_path / "poses.csv")
    (tmp_path / "poses.csv").write_text("1,0,0,0,\n0,2,0,0,\n0,0,1,0,\n0,0,0,1,\n")
    with pytest.raises(InputFileError, match=r"poses.csv:1: rotation part of the pose is not a rotation"):
        read_matrix_poses(tmp_path / "poses.csv")
    paths = [Path(f"full{k}.pcd") for k in (0, 1, 7)]
    assert scan_file_indices(paths).tolist() == [0, 1, 7]
    with pytest.raises(InputFileError, match="full7.pcd: scan index 7 but the pose file has only 5 poses"):
        match_scans(paths, None, 5, match="index")
    with pytest.raises(InputFileError, match="match 'timestamp' needs file names that are timestamps"):
        match_scans(paths, np.arange(5.0), 5, match="timestamp")
    (tmp_path / "cols.csv").write_text("t,x,y,z,qx,qy,qz\n0,0,0,0,0,0,0\n")
    with pytest.raises(InputFileError, match="no column for 'qw' among t, x, y, z, qx, qy, qz; name it with "
                                             "pose_columns"):
        read_poses(tmp_path / "cols.csv")
    (tmp_path / "cols.csv").write_text("t,x,tx,y,z,qx,qy,qz,qw\n")
    with pytest.raises(InputFileError, match="several columns could be 'x': x, tx"):
        read_poses(tmp_path / "cols.csv")


# -- the stage ---------------------------------------------------------------------------------------------

BAD_PARAMS = [
    ({"glob": ""}, "glob"),
    ({"pose_format": "csv"}, "pose_format"),
    ({"pose_format": "tum", "kitti_times": "POSES"}, "'kitti_times' only applies to pose_format 'kitti'"),
    ({"pose_format": "tum", "pose_columns": {"t": "time"}}, "'pose_columns' only applies to pose_format 'columns'"),
    ({"pose_columns": {"time": "t"}}, "unknown roles time"),
    ({"pose_columns": {"t": " "}}, "names no column for t"),
    ({"match": "name"}, "match"),
    ({"timestamp_tolerance": -1.0}, "timestamp_tolerance"),
    ({"match": "index", "timestamp_tolerance": 0.1}, "'timestamp_tolerance' does not apply to match 'index'"),
    ({"sensor_to_body": {"rpy": [0, 0, 0], "quaternion": [0, 0, 0, 1]}}, "not both"),
    ({"sensor_to_body": {"rpy": [0, 0]}}, "rpy"),
    ({"sensor_to_body": {"quaternion": [0, 0, 0, 0]}}, "not all 0"),
    ({"sensor_to_body": {"xyz": [0, float("inf"), 0]}}, "finite"),
    ({"sensor_to_body": {"translation": [0, 0, 0]}}, "translation"),
    ({"stride": 0}, "stride"),
    ({"min_range": -0.5}, "min_range"),
    ({"max_range": 0.0}, "max_range"),
    ({"min_range": 5.0, "max_range": 5.0}, "must be < 'max_range'"),
    ({"voxel_size": -1.0}, "voxel_size"),
    ({"ground": "plane"}, "ground"),
    ({"ground": "band"}, "ground 'band' needs the band"),
    ({"ground": "none", "min_obstacle_height": 0.1, "max_obstacle_height": 1.0}, "ground is 'none'"),
    ({"ground": "ransac", "ground_distance": 2.0}, "ground_distance"),
    ({"ground": "ransac", "ground_max_tilt_deg": 0.0}, "ground_max_tilt_deg"),
    ({"ground": "ransac", "ground_iterations": 1}, "ground_iterations"),
    ({"ground_distance": 0.1}, "only apply to ground 'ransac'"),
    ({"ground": "band", "min_obstacle_height": 1.0, "max_obstacle_height": 0.5}, "must be < 'max_obstacle_height'"),
    ({"height_reference": "sensor"}, "only apply with the height band"),
]


@pytest.mark.parametrize(("change", "message"), BAD_PARAMS)
def test_bad_params_are_refused(tmp_path, change, message):
    params = {"path": str(tmp_path), "poses": str(tmp_path / "poses.txt"), **change}
    if params.get("kitti_times") == "POSES":
        params["kitti_times"] = params["poses"]
    with pytest.raises(ValueError, match=message):
        ScansParams(**params)


def test_stage_through_the_runner_reads_declared_files(tmp_path, sequence):
    scans, poses, times = sequence
    write_scans(tmp_path / "scans", scans, ".pcd", [f"{t:.6f}" for t in times])
    write_tum(tmp_path / "poses.txt", poses, times)
    config = {"output_dir": str(tmp_path / "out"), "cache_dir": str(tmp_path / "cache"), "stages": [
        {"stage": "load.scans", "params": {"path": str(tmp_path / "scans"), "poses": str(tmp_path / "poses.txt"),
                                           "min_range": 0.2, "max_range": 20.0, "voxel_size": 0.1,
                                           "ground": "ransac", "min_obstacle_height": 0.1,
                                           "max_obstacle_height": 1.5}},
        {"stage": "grid.logodds", "params": {"resolution": 0.1, "z_max": 20.0}},
        {"stage": "post.threshold"}]}
    first = run(config, echo=None)
    assert first["load.scans"]["report"]["scans"] == 5
    cells = first.last("ternary").cells
    assert (cells == 0).sum() > 500 and (cells == 100).sum() > 100
    assert run(config, echo=None).records[0].status == "cached"
    write_scans(tmp_path / "scans", [s[::-1] for s in scans[:1]], ".pcd", [f"{times[0]:.6f}"])  # same size
    assert run(config, echo=None).records[0].status == "computed"  # the cache follows the scan files
    far = {**config, "stages": [{**config["stages"][0], "params": {**config["stages"][0]["params"],
                                                                    "max_range": 0.3}}, *config["stages"][1:]]}
    with pytest.raises(StageError, match="stage 'load.scans': no points left in 5 scans"):
        run(far, use_cache=False, echo=None)


@pytest.mark.realdata
def test_hilti_maps(shared_data, tmp_path):
    result = run(ROOT / "configs" / "lidar_hilti.yaml", output_dir=tmp_path, use_cache=False, echo=None)
    report = result["load.scans"]["report"]
    assert report["scans"] == 20 and report["pose_format"] == "matrix" and report["scans_without_ground"] == 0
    assert report["ground"] > 100_000 and report["obstacle"] > 50_000
    cloud = result["load.scans"]["cloud"]
    assert np.allclose(cloud.frame_time[:2], [1630577758.569490, 1630577759.068947])
    cells = result.last("ternary").cells
    assert (cells == 0).sum() > 150_000 and (cells == 100).sum() > 3_000


def test_binary_pcd_is_read_as_open3d_reads_it(tmp_path):
    """The NumPy fast path of binary PCDs (any field order, other fields) gives Open3D's points; ASCII and
    compressed PCDs go through Open3D."""
    import open3d as o3d

    rng = np.random.default_rng(1)
    dtype = np.dtype([("intensity", "<f4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<u4"), ("ring", "<u2")])
    rec = np.zeros(50, dtype)
    rec["x"], rec["y"], rec["z"] = rng.normal(size=(3, 50))
    rec["x"][3] = np.nan
    header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS intensity x y z t ring\nSIZE 4 4 4 4 4 2\nTYPE F F F F U U\n"
              "COUNT 1 1 1 1 1 1\nWIDTH 50\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 50\nDATA binary\n")
    (tmp_path / "a.pcd").write_bytes(header.encode() + rec.tobytes())
    ours = read_scan_file(tmp_path / "a.pcd")
    theirs = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "a.pcd"), remove_nan_points=False,
                                                remove_infinite_points=False).points)
    assert ours.shape == (50, 3) and np.array_equal(ours, theirs, equal_nan=True)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.c_[rec["x"], rec["y"], rec["z"]][4:]))
    for name, options in (("ascii.pcd", {"write_ascii": True}), ("packed.pcd", {"compressed": True})):
        o3d.io.write_point_cloud(str(tmp_path / name), pcd, **options)
        assert np.allclose(read_scan_file(tmp_path / name), np.asarray(pcd.points), atol=1e-6)

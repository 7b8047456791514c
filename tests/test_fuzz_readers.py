"""Issue 14: property-based tests of every reader with Hypothesis. A valid seed file is mutated (cut, bit
flips, inserted or deleted bytes, a number replaced by nan / inf / 1e308 / garbage, a line doubled or
dropped); the reader must either return data meeting its invariants (finite, shapes consistent, links
valid) or raise the project's own error (:class:`~stages.errors.InputFileError` naming the file, or a
:class:`~pipeline.errors.ConfigError` naming the config). Any other exception fails the test.

Examples are bounded (``max_examples``) and each has a deadline, so the suite stays fast; ``bench/fuzz.py``
runs >= 1000 mutations per reader through the CLI.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stages.errors import InputFileError

sys.path.insert(0, str(Path(__file__).parent))
from hardening_data import (
    CONFIG_SEED,
    OPS,
    carmen_text,
    cloud_seeds,
    kitti_text,
    map_seeds,
    mutate,
    orb_texts,
    tum_text,
)

#: bounded: 30 examples per reader, each within 10 s (a hang fails), no example database written to the repo
FUZZ = settings(max_examples=30, deadline=10_000, suppress_health_check=[HealthCheck.too_slow], derandomize=True,
                database=None)

ops = st.lists(st.tuples(st.sampled_from(OPS), st.integers(0, 1 << 20), st.binary(min_size=1, max_size=6),
                         st.integers(0, 255)), min_size=1, max_size=3)

_DIR = Path(tempfile.mkdtemp(prefix="cloudgrid-fuzz-"))
_ORB_TRAJ, _ORB_POINTS = orb_texts(_DIR)


def _write(name: str, data: bytes) -> Path:
    path = _DIR / name
    path.write_bytes(data)
    return path


def _own_error(exc: InputFileError, path: Path) -> None:
    """The project's error, naming the file (and its line where a line is to blame)."""
    assert str(exc).startswith(str(exc.path)), exc
    assert Path(exc.path).name == path.name, exc
    assert "\n" not in str(exc)


def _finite_poses(positions: np.ndarray, rotations: np.ndarray) -> None:
    n = len(positions)
    assert positions.shape == (n, 3) and rotations.shape == (n, 3, 3) and n >= 1
    assert np.isfinite(positions).all() and np.isfinite(rotations).all()
    eye = np.einsum("nij,nkj->nik", rotations, rotations)
    assert np.allclose(eye, np.eye(3), atol=1e-3)


@FUZZ
@given(ops)
def test_orb_dump(mutation):
    from stages.io.orbslam import load_orbslam_dump, read_orbslam_map_points

    traj = _write("kf.txt", _ORB_TRAJ)
    path = _write("points.txt", mutate(_ORB_POINTS, mutation))
    try:
        points, obs_point, obs_time, lines = read_orbslam_map_points(path)
        cloud, report = load_orbslam_dump(traj, path)
    except InputFileError as exc:
        _own_error(exc, path)
        return
    assert points.shape[1] == 3 and np.isfinite(points).all() and np.isfinite(obs_time).all()
    assert obs_point.shape == obs_time.shape and ((obs_point >= 0) & (obs_point < len(points))).all()
    assert (np.diff(lines) > 0).all()
    assert ((cloud.obs_frame >= 0) & (cloud.obs_frame < cloud.n_frames)).all()
    assert ((cloud.obs_point >= 0) & (cloud.obs_point < cloud.n_points)).all()
    assert report["observations"] + report["culled_observations"] <= len(obs_time)


@FUZZ
@given(ops, st.sampled_from(["tum", "kitti"]))
def test_trajectories(mutation, fmt):
    from stages.io.trajectory import read_kitti_trajectory, read_tum_trajectory

    seed = tum_text() if fmt == "tum" else kitti_text()
    path = _write(f"traj_{fmt}.txt", mutate(seed, mutation))
    try:
        times, positions, rotations = (read_tum_trajectory if fmt == "tum" else read_kitti_trajectory)(path)
    except InputFileError as exc:
        _own_error(exc, path)
        return
    assert times.shape == (len(positions),) and np.isfinite(times).all()
    _finite_poses(positions, rotations)


@FUZZ
@given(ops, st.sampled_from(["FLASER", "RLASER", "ROBOTLASER1"]))
def test_carmen(mutation, laser):
    from stages.io.carmen import read_carmen

    path = _write(f"log_{laser}.log", mutate(carmen_text(laser), mutation))
    try:
        scans, report = read_carmen(path, laser=laser)
    except InputFileError as exc:
        _own_error(exc, path)
        return
    s = scans.n_scans
    assert s >= 1 and scans.ranges.shape[0] == s and report["scans"] == s
    assert np.isfinite(scans.sensor_position).all() and np.isfinite(scans.sensor_rotation).all()
    assert np.isfinite(scans.angle_min) and np.isfinite(scans.angle_increment) and scans.angle_increment != 0
    r = scans.ranges
    assert not (r[np.isfinite(r)] < 0).any()


def _binary_pcd_seeds() -> dict[str, bytes]:
    """Binary and binary_compressed PCD seeds (with colours): Open3D's reader of those trusts the header's
    sizes, which ``stages.io.pcd`` checks first (a mutated ASCII header crashed it)."""
    import open3d as o3d

    rng = np.random.default_rng(4)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rng.random((40, 3))))
    cloud.colors = o3d.utility.Vector3dVector(rng.random((40, 3)))
    seeds = {}
    for kind, compressed in (("bpcd", False), ("cpcd", True)):
        path = _DIR / f"seed_{kind}.pcd"
        o3d.io.write_point_cloud(str(path), cloud, write_ascii=False, compressed=compressed)
        seeds[kind] = path.read_bytes()
    return seeds


_CLOUDS = {**cloud_seeds(_DIR), **_binary_pcd_seeds()}
_SUFFIX = {"ply": ".ply", "bply": ".ply", "pcd": ".pcd", "bpcd": ".pcd", "cpcd": ".pcd", "xyz": ".xyz",
           "obj": ".obj"}


@FUZZ
@given(ops, st.sampled_from(sorted(_CLOUDS)))
def test_point_clouds(mutation, kind):
    from stages.io.pointcloud import read_point_cloud

    path = _write(f"cloud_{kind}{_SUFFIX[kind]}", mutate(_CLOUDS[kind], mutation))
    try:
        points = read_point_cloud(path)
    except InputFileError as exc:
        _own_error(exc, path)
        return
    assert points.ndim == 2 and points.shape[1] == 3 and len(points) >= 1 and np.isfinite(points).all()


_MAP_YAML, _MAP_PGM = map_seeds()


@FUZZ
@given(ops, st.sampled_from(["yaml", "pgm"]))
def test_map_server(mutation, part):
    from stages.io.map_reader import read_map_server

    yaml_path = _write("map.yaml", mutate(_MAP_YAML, mutation) if part == "yaml" else _MAP_YAML)
    _write("map.pgm", mutate(_MAP_PGM, mutation) if part == "pgm" else _MAP_PGM)
    try:
        grid = read_map_server(yaml_path)
    except InputFileError as exc:
        assert Path(exc.path).name in ("map.yaml", "map.pgm"), exc
        # the first line names the file; PyYAML's reader errors (a NUL byte) span two lines in
        # stages/io/map_yaml.py (the Nav2 reader's, reported), which the CLI prints as two error lines
        assert str(exc).startswith(exc.path)
        return
    g = grid.geometry
    assert grid.cells.shape == (g.height, g.width) and g.width >= 1 and g.height >= 1
    assert np.isfinite([g.origin_x, g.origin_y, g.resolution]).all() and g.resolution > 0
    assert set(np.unique(grid.cells).tolist()) <= {-1, 0, 100} or grid.cells.dtype != np.int8


@FUZZ
@given(ops)
def test_config_yaml(mutation):
    from pipeline.config import load_config
    from pipeline.errors import ConfigError

    path = _write("config.yaml", mutate(CONFIG_SEED, mutation))
    try:
        cfg = load_config(path, check_files=False)
    except ConfigError as exc:
        assert str(exc).startswith(str(path)) or "\n" in str(exc), exc
        return
    assert len(cfg.stages) >= 1 and cfg.output_dir.is_absolute()


@pytest.fixture(scope="module")
def bag_seed() -> bytes:
    pytest.importorskip("rosbags")
    import importlib.util

    spec = importlib.util.spec_from_file_location("_rosbag_tests", Path(__file__).with_name("test_rosbag.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    path = _DIR / "seed.bag"
    with module.BagWriter(path, "ros1") as w:
        for k in range(5):
            t = 10.0 + 0.1 * k
            w.write_tf(t, [("odom", "base_link", np.eye(4)), ("base_link", "laser", np.eye(4))])
            w.write("/scan", "sensor_msgs/msg/LaserScan", t,
                    w.laser_scan(t, "laser", np.full(90, 2.0), -1.5, 3.0 / 89, 0.1, 10.0))
    return path.read_bytes()


@settings(max_examples=25, deadline=10_000, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture],
          derandomize=True, database=None)
@given(mutation=ops)
def test_rosbag(bag_seed, mutation):
    from stages.io.rosbag import read_bag

    path = _write("fuzz.bag", mutate(bag_seed, mutation))
    try:
        result = read_bag(path)
    except InputFileError as exc:
        assert "\n" not in str(exc) and "fuzz.bag" in str(exc), exc
        return
    assert result is not None

"""A trajectory + cloud pair whose cloud is in another frame (ORB-SLAM3 run A): detected, and the similarity
estimated (stages/transform/align_cloud.py, load.orbslam's ``cloud_frame``)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from stages.io.orbslam import load_trajectory_and_cloud
from stages.transform.align_cloud import (
    OFFSET_LIMIT,
    VIEW_LIMIT,
    cloud_in_view,
    cloud_offset,
    fit_cloud_to_trajectory,
    place_cloud,
)

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
TURN_Y = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # +90° about y


def _streets(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Keyframes along a winding street path every 0.25, and wall points 0.75 beside it (ORB axes: y down)."""
    rng = np.random.default_rng(seed)
    corners = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 12.0], [8.0, 12.0], [8.0, 4.0], [14.0, 4.0], [14.0, 20.0]])
    legs = [np.linspace(a, b, int(np.linalg.norm(b - a) / 0.25), endpoint=False) for a, b in zip(corners[:-1],
                                                                                              corners[1:],
                                                                                              strict=True)]
    path = np.concatenate(legs)
    normal = np.gradient(path, axis=0)[:, ::-1] * [1, -1]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    walls = np.concatenate([path + 0.75 * normal, path - 0.75 * normal]) + rng.normal(0, 0.08, (2 * len(path), 2))
    positions = np.c_[path[:, 0], np.zeros(len(path)), path[:, 1]]
    cloud = np.c_[walls[:, 0], rng.normal(0, 0.25, len(walls)), walls[:, 1]]
    return positions, cloud


def _still(n: int) -> np.ndarray:
    return np.tile(np.eye(3), (n, 1, 1))


def _heading(positions: np.ndarray) -> np.ndarray:
    """Camera→world rotations looking along the path (camera z), y down (world +y), x = y × z."""
    forward = np.gradient(positions, axis=0)
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    down = np.tile([0.0, 1.0, 0.0], (len(positions), 1))
    return np.stack([np.cross(down, forward), down, forward], axis=2)


def test_a_cloud_turned_scaled_and_shifted_is_detected_and_put_back():
    positions, cloud = _streets()
    moved = 2.5 * cloud @ TURN_Y.T + [30.0, 0.0, -12.0]  # another run's frame: turned, 2.5 x larger, elsewhere
    assert cloud_offset(cloud, positions) < 5 < OFFSET_LIMIT < cloud_offset(moved, positions)
    with pytest.warns(UserWarning, match="cloud_frame"):
        placed, report = place_cloud(moved, positions, _heading(positions), up="-y", cloud_frame="auto")
    assert report["cloud_frame"] == "estimated" and report["cloud_offset"] > OFFSET_LIMIT
    assert report["cloud_in_view"] < VIEW_LIMIT < cloud_in_view(cloud, positions, _heading(positions))
    assert report["cloud_offset_after"] < 5
    assert report["cloud_scale"] == pytest.approx(1 / 2.5, rel=0.03)
    assert abs(abs(report["cloud_yaw_deg"]) - 90) < 2
    ground_error = np.linalg.norm((placed - cloud)[:, [0, 2]], axis=1)
    assert np.median(ground_error) < 0.35  # under half the street's half width


def test_a_tilted_cloud_is_levelled_on_the_road_under_the_keyframes():
    """The other run's world is tilted by 3° against this one: the road under the path (0.3 below the
    cameras, y down) comes out level again."""
    from scipy.spatial.transform import Rotation

    positions, walls = _streets(4)
    rng = np.random.default_rng(4)
    road = positions[np.repeat(np.arange(len(positions)), 12)] + np.c_[rng.uniform(-0.2, 0.2, 12 * len(positions)),
                                                                       np.full(12 * len(positions), 0.3),
                                                                       rng.uniform(-0.2, 0.2, 12 * len(positions))]
    cloud = np.concatenate([walls, road])
    tilt = Rotation.from_euler("x", 3.0, degrees=True).as_matrix()
    moved = 2.0 * cloud @ (tilt @ TURN_Y).T + [40.0, 1.0, 10.0]
    placed, report = place_cloud(moved, positions, _heading(positions), up="-y", cloud_frame="estimate")
    assert report["cloud_tilt_deg"] == pytest.approx(3.0, abs=0.5)
    drop = placed[len(walls):, 1] - positions[np.repeat(np.arange(len(positions)), 12), 1]
    assert np.std(drop) < 0.05  # tilted by 3° over a 20-unit extent it would spread by about ±0.5


def test_a_cloud_in_its_trajectory_frame_is_left_alone():
    positions, cloud = _streets(1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        placed, report = place_cloud(cloud, positions, _heading(positions), up="-y", cloud_frame="auto")
    assert np.array_equal(placed, cloud)
    assert report["cloud_frame"] == "trajectory" and report["cloud_offset"] < 5


def test_a_far_cloud_the_cameras_look_at_is_left_alone():
    """Far from every keyframe (like the TUM fr3 dump: 37 spacings) but in front of them: in its frame."""
    positions = np.c_[np.arange(20) * 0.25, np.zeros(20), np.zeros(20)]
    rotations = _heading(positions)
    rng = np.random.default_rng(5)
    cloud = np.c_[rng.uniform(15, 20, 500), rng.uniform(-2, 2, 500), rng.uniform(-4, 4, 500)]
    assert cloud_offset(cloud, positions) > OFFSET_LIMIT
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        placed, report = place_cloud(cloud, positions, rotations, up="-y", cloud_frame="auto")
    assert np.array_equal(placed, cloud) and report["cloud_frame"] == "trajectory"
    assert report["cloud_in_view"] > 0.9


def test_cloud_frame_trajectory_never_moves_the_cloud_and_estimate_always_fits():
    positions, cloud = _streets(2)
    far = cloud + [100.0, 0.0, 0.0]
    placed, report = place_cloud(far, positions, _still(len(positions)), up="-y", cloud_frame="trajectory")
    assert np.array_equal(placed, far) and report["cloud_frame"] == "trajectory"
    fitted, report = place_cloud(cloud, positions, _still(len(positions)), up="-y", cloud_frame="estimate")
    assert report["cloud_frame"] == "estimated"
    assert np.median(np.linalg.norm((fitted - cloud)[:, [0, 2]], axis=1)) < 0.35
    with pytest.raises(ValueError, match="cloud_frame"):
        place_cloud(cloud, positions, _still(len(positions)), up="-y", cloud_frame="guess")


def test_the_fit_refuses_a_trajectory_standing_still():
    with pytest.raises(ValueError, match="three keyframes"):
        fit_cloud_to_trajectory(np.ones((10, 3)), np.zeros((5, 3)), _still(5), up="-y")


def test_the_loader_sees_the_points_once_the_cloud_is_placed(tmp_path):
    positions, cloud = _streets(3)
    moved = 0.4 * cloud @ TURN_Y.T + [-30.0, 0.0, 50.0]
    traj = tmp_path / "traj.txt"
    from scipy.spatial.transform import Rotation

    quats = Rotation.from_matrix(_heading(positions)).as_quat()  # x y z w, as TUM
    traj.write_text("".join(f"{k * 0.1:.1f} {x} {y} {z} {' '.join(map(str, q))}\n"
                            for k, ((x, y, z), q) in enumerate(zip(positions, quats, strict=True))))
    obj = tmp_path / "map.obj"
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in moved))
    _, trusted = load_trajectory_and_cloud(traj, obj, max_range=2.5)
    placed_map, placed = load_trajectory_and_cloud(traj, obj, max_range=2.5, cloud_frame="estimate")
    assert "cloud_frame" not in trusted and placed["cloud_frame"] == "estimated"
    assert trusted["unobserved_points"] > 0.8 * len(cloud)
    assert placed["unobserved_points"] < 0.3 * len(cloud)
    assert np.median(np.linalg.norm((placed_map.points - cloud)[:, [0, 2]], axis=1)) < 0.35


@pytest.mark.realdata
@pytest.mark.parametrize("folder,trajectory,points", [
    ("orbslam2_seed/tum_fr3", "tum_key_frame_trajectory.txt", "tum_map_pts_and_keyframes.txt"),
    ("orbslam2_euroc_v101", "FrameTrajectory_TUM_Format.txt", "MapPoints.txt"),  # every frame: a tiny spacing
])
def test_auto_leaves_the_shared_clouds_that_belong_to_their_trajectory(shared_data, folder, trajectory, points):
    """Both lie over 20 spacings from their keyframes, but in front of them: left in their frame."""
    from stages.io.trajectory import read_trajectory

    _, positions, rotations = read_trajectory(shared_data / folder / trajectory)
    rows = (shared_data / folder / points).read_text().splitlines()
    cloud = np.array([row.split()[:3] for row in rows if row.strip()], dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        placed, report = place_cloud(cloud, positions, rotations, up="-y", cloud_frame="auto")
    assert report["cloud_offset"] > OFFSET_LIMIT and report["cloud_in_view"] > VIEW_LIMIT
    assert report["cloud_frame"] == "trajectory" and np.array_equal(placed, cloud)


@pytest.mark.realdata
def test_run_a_with_the_defaults(shared_data, tmp_path):
    """configs/orbslam3_run_a.yaml (defaults but the paths): the OBJ is put into the trajectory's frame; the
    placed cloud lies along the KITTI 00 ground-truth path. Runs the whole pipeline (≈ 10 s): real data."""
    import pipeline
    from stages.model import FREE, OCCUPIED, UNKNOWN
    from stages.transform.similarity import umeyama

    with pytest.warns(UserWarning, match="not in its trajectory's frame"):
        result = pipeline.run(CONFIGS / "orbslam3_run_a.yaml", output_dir=tmp_path / "out",
                              cache_dir=tmp_path / "cache")
    report = next(r.report for r in result.records if r.name == "load.orbslam")
    assert report["cloud_frame"] == "estimated" and report["cloud_offset"] > 80
    assert report["cloud_offset_after"] < 4.5  # the ORB-SLAM2/3 files that belong together: 2.7 ... 3.7
    assert 1.0 < report["cloud_tilt_deg"] < 4.0  # the road under the keyframes was 2.1° off level
    ternary = result.last("ternary")
    cells = ternary.geometry.cell_of(ternary.frame_xy)
    on = ternary.cells[cells[:, 1], cells[:, 0]]
    assert np.mean(on == UNKNOWN) < 0.06  # before the placement: 64 % of the keyframes saw no point
    # classify.floor_band: the road under the car is ground, found 0.080 units under the cameras (KITTI's
    # 1.65 m at the trajectory's 17.9 m/unit: 0.092); keyframes on free cells 90.7 % (one similarity: 79.6 %;
    # every point an obstacle: 38.9 %; the fork's other run, whose files belong together, 98.0 %:
    # docs/configuration.md, run A)
    band = next(r.report for r in result.records if r.name == "classify.floor_band")
    assert 0.075 < band["camera_height"] < 0.095 and band["camera_height_rule"].startswith("most frequent")
    # the placement refined stretch by stretch (the other run's drift): most of its 57 stretches moved
    assert report["cloud_refine_stretches"] == 57 and report["cloud_refine_stretch_shift_median"] > 1.0
    assert report["cloud_refine_stretch_score_after"] > report["cloud_refine_stretch_score_before"] + 0.1
    assert np.mean(on == FREE) > 0.88 and np.mean(on == OCCUPIED) < 0.07  # one similarity: 0.796 and 0.159
    # the placed cloud, through the trajectory's similarity to the KITTI ground truth, lines the true streets
    rows = np.loadtxt(shared_data / "trajectories" / "kitti_gt_poses" / "00.txt")
    truth_t, truth = rows[:, 0], rows[:, 1:].reshape(-1, 3, 4)[:, :, 3]
    trajectory = np.loadtxt(shared_data / "orbslam3_kitti00_mono" / "run_a" / "kitti_key_frame_trajectory.txt")
    match = np.searchsorted(truth_t, trajectory[:, 0] - 1e-4)
    scale, rotation, shift = umeyama(trajectory[:, 1:4], truth[match])
    from scipy.spatial import cKDTree

    cloud = result["load.orbslam"]["cloud"]
    metric = scale * cloud.points @ rotation.T + shift
    distance, _ = cKDTree(truth[:, [0, 2]]).query(metric[:, [0, 2]])
    assert np.mean(distance < 30.0) > 0.9  # the OBJ as saved: 22 %

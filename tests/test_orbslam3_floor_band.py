"""``classify.floor_band``: the band in camera heights above the floor found under the cameras (issue 10,
"ground means near the floor" without a metric scale; stages/classify/floor_band.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.stages.classify import FloorBandParams, run_floor_band
from stages.classify.floor_band import (
    MIN_FLOOR_POINTS,
    camera_height,
    floor_band_classes,
    footprint_points,
    lone_points,
    point_drops,
)
from stages.model import GROUND, IGNORED, OBSTACLE, PointMap

CAMERA = 1.65  # KITTI's camera above the road, m


def _street(scale: float = 1.0, seed: int = 0) -> tuple[PointMap, dict]:
    """A car driving along x over a road (z = 0), cameras 1.65 up, every point seen by the three nearest
    cameras; ``scale`` shrinks the whole scene (a monocular map's arbitrary units). Returns the cloud and the
    index ranges of its parts."""
    rng = np.random.default_rng(seed)
    cams = np.c_[np.arange(40) * 1.0, np.zeros(40), np.full(40, CAMERA)]
    road = np.c_[rng.uniform(0, 39, 1500), rng.uniform(-4, 4, 1500), rng.normal(0, 0.05, 1500)]
    car = np.c_[rng.uniform(10, 14, 300), rng.uniform(5, 6.5, 300), rng.uniform(0.9, 1.5, 300)]  # parked
    facade = np.c_[rng.uniform(0, 39, 3000), np.full(3000, 9.0), rng.uniform(0, 12, 3000)]  # 12 m up
    lone = np.array([[25.0, 2.0, 1.0]])  # one bad triangulation beside the path
    points = np.concatenate([road, car, facade, lone])
    parts = {"road": slice(0, 1500), "car": slice(1500, 1800), "facade": slice(1800, 4800), "lone": 4800}
    nearest = np.argsort(np.abs(points[:, None, 0] - cams[None, :, 0]), axis=1)[:, :3]
    obs_point = np.repeat(np.arange(len(points)), 3)
    obs_frame = nearest.ravel()
    order = np.lexsort((obs_point, obs_frame))
    cloud = PointMap(np.arange(40.0), cams * scale, np.tile(np.eye(3), (40, 1, 1)), points * scale,
                     np.full(len(points), OBSTACLE, np.uint8), obs_frame[order].astype(np.int32),
                     obs_point[order].astype(np.int32), units="slam")
    return cloud, parts


def test_the_camera_height_is_the_floor_under_the_cameras_whatever_the_scale():
    for scale in (1.0, 1 / 18):  # metres, and KITTI's ORB-SLAM units (~18 m each)
        cloud, _ = _street(scale)
        height, share = camera_height(point_drops(cloud))
        assert height == pytest.approx(CAMERA * scale, rel=0.05)
        assert share > 0.5  # the road is most of what lies below the cameras


def test_the_band_is_in_camera_heights_so_it_classifies_the_same_at_any_scale():
    classes = {}
    for scale in (1.0, 1 / 18):
        cloud, parts = _street(scale)
        out = run_floor_band({"cloud": cloud}, FloorBandParams())
        classes[scale] = out["cloud"].point_class
        report = out["report"]
        assert report["camera_height"] == pytest.approx(CAMERA * scale, rel=0.05)
        assert report["ground_below"] == pytest.approx(0.5 * report["camera_height"], rel=1e-4)
        assert report["obstacle_up_to"] == pytest.approx(2.0 * report["camera_height"], rel=1e-4)
    cls = classes[1.0]
    assert np.array_equal(cls, classes[1 / 18])
    assert np.mean(cls[parts["road"]] == GROUND) > 0.99
    assert np.mean(cls[parts["car"]] == OBSTACLE) > 0.95  # 0.9 … 1.5 m: in the band (0.83 … 3.3 m)
    facade, height = cls[parts["facade"]], _street()[0].points[parts["facade"], 2]
    band = (height >= report["ground_below"] * 18) & (height <= report["obstacle_up_to"] * 18)  # the 1/18 run's
    assert np.all(facade[height > report["obstacle_up_to"] * 18] == IGNORED)
    assert np.all(facade[height < report["ground_below"] * 18] == GROUND)  # the foot of the wall
    assert np.mean(facade[band] == OBSTACLE) > 0.95
    assert cls[parts["lone"]] == IGNORED and out["report"]["lone"] >= 1


def test_the_band_bounds():
    """Below ground_below x height: ground; from it to obstacle_up_to x height inclusive: obstacle."""
    drops = 2.0 - np.array([0.0, 0.999, 1.0, 4.0, 4.001])  # heights above the floor, camera 2 up
    assert floor_band_classes(drops, 2.0).tolist() == [GROUND, GROUND, OBSTACLE, OBSTACLE, IGNORED]
    assert floor_band_classes(drops, 2.0, ground_below=0.0, obstacle_up_to=1.0).tolist() == [
        OBSTACLE, OBSTACLE, OBSTACLE, IGNORED, IGNORED]
    with pytest.raises(ValueError, match="ground_below"):
        floor_band_classes(drops, 2.0, ground_below=2.0, obstacle_up_to=2.0)
    with pytest.raises(ValueError, match="camera height"):
        floor_band_classes(drops, 0.0)


def test_a_given_camera_height_is_used_and_metres_need_the_scale():
    cloud, parts = _street(1 / 18)
    out = run_floor_band({"cloud": cloud}, FloorBandParams(camera_height=0.05))
    assert out["report"]["camera_height"] == 0.05 and out["report"]["camera_height_rule"] == "given"
    assert out["report"]["floor_share"] is None
    with pytest.raises(ValueError, match="scale"):
        run_floor_band({"cloud": cloud}, FloorBandParams(camera_height=1.65, length_units="m"))
    metric = run_floor_band({"cloud": cloud.replace(scale=18.0)},
                            FloorBandParams(camera_height=1.65, length_units="m"))
    assert metric["report"]["camera_height"] == pytest.approx(1.65 / 18, rel=1e-5)
    with pytest.raises(ValidationError, match="ground_below"):
        FloorBandParams(ground_below=2.0, obstacle_up_to=1.5)


def test_no_floor_below_the_cameras_is_an_error_naming_camera_height():
    with pytest.raises(ValueError, match=f"only {MIN_FLOOR_POINTS - 1} of the {MIN_FLOOR_POINTS + 499} observed "
                                         f"points \\({MIN_FLOOR_POINTS + 500} points\\).*camera_height"):
        camera_height(np.r_[np.full(MIN_FLOOR_POINTS - 1, 1.0), -np.ones(500), np.nan])
    floor = np.random.default_rng(2).normal(1.0, 0.02, MIN_FLOOR_POINTS)
    assert camera_height(np.r_[floor, -np.ones(500), np.nan])[0] == pytest.approx(1.0, rel=0.05)  # just enough


def test_a_point_another_stage_ignored_stays_ignored():
    cloud, parts = _street()
    classes = cloud.point_class.copy()
    classes[parts["car"]] = IGNORED
    out = run_floor_band({"cloud": cloud.replace(point_class=classes)}, FloorBandParams())
    assert np.all(out["cloud"].point_class[parts["car"]] == IGNORED)


def test_lone_points_need_a_neighbour_and_footprint_points_lie_near_the_path():
    points = np.array([[0.0, 0, 1], [0.3, 0, 1], [5.0, 0, 1], [5.2, 0, 1], [9.0, 0, 1]])
    classes = np.array([OBSTACLE, OBSTACLE, OBSTACLE, GROUND, OBSTACLE], np.uint8)
    assert lone_points(points, classes, 0.5).tolist() == [False, False, True, False, True]  # ground is no company
    assert not lone_points(points, classes, 0.0).any()
    cams = np.array([[5.0, 0.4, 3.0]])  # 3 up: the footprint test is in the ground plane
    assert footprint_points(points, classes, cams, 0.5).tolist() == [False, False, True, False, False]
    assert not footprint_points(points, classes, cams, 0.0).any()


def test_footprint_radius_is_off_by_default():
    cloud, parts = _street()
    points = cloud.points.copy()
    points[parts["lone"]] = [20.3, 0.0, 1.0]  # beside the path, 0.3 m from a camera's ground position
    points = np.vstack([points, [20.35, 0.05, 1.1]])  # with a neighbour: not lone
    cloud = PointMap(cloud.frame_time, cloud.frame_position, cloud.frame_rotation, points,
                     np.full(len(points), OBSTACLE, np.uint8), np.r_[cloud.obs_frame, 20].astype(np.int32),
                     np.r_[cloud.obs_point, len(points) - 1].astype(np.int32))
    default = run_floor_band({"cloud": cloud}, FloorBandParams())
    assert default["cloud"].point_class[parts["lone"]] == OBSTACLE and default["report"]["footprint"] == 0
    cleared = run_floor_band({"cloud": cloud}, FloorBandParams(footprint_radius=0.5))  # 0.8 m
    assert cleared["cloud"].point_class[parts["lone"]] == IGNORED and cleared["report"]["footprint"] >= 2


@pytest.mark.parametrize("height", [1.3, 0.5])
def test_the_synthetic_building_gives_back_its_camera_height(height):
    """The demo's sparse feature map (load.synthetic's generator, no depth frames): the floor's features
    are the densest layer below the cameras, so the camera height comes back. The first case takes 2–4 s:
    importing the generator's modules (shared with tests/test_scene.py in a whole run); the maps take 0.1 s."""
    from stages.synthetic.generate import generate

    cloud = generate(seed=0, frames=20, keyframes=10, make_scans=False, make_depth=False,
                     camera_height=height).cloud
    found, _ = camera_height(point_drops(cloud))
    assert found == pytest.approx(height, rel=0.05)

"""Depth → laser scan (depthimage_to_laserscan rows, height band). The CARMEN reader is in test_carmen.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pipeline
from pipeline.errors import ConfigError
from stages.model import DepthFrames
from stages.transform.depth_scan import depth_to_scans
from stages.transform.scan import (
    CAMERA_TO_LASER,
    depth_image_scan_geometry,
    depth_rows_to_ranges,
    points_to_band_ranges,
    scan_endpoints,
)

W, H, FX, CX, CY = 64, 48, 40.0, 31.5, 23.5


def wall_depth(distance_mm: int, w: int = W, h: int = H) -> np.ndarray:
    """A flat wall facing the camera: the same z-depth in every pixel."""
    return np.full((h, w), distance_mm, np.uint16)


def test_wall_at_known_distance_gives_its_ranges():
    d = 2.345
    ranges, angle_min, inc = depth_rows_to_ranges(wall_depth(2345), fx=FX, cx=CX, cy=CY, depth_scale=1000.0,
                                                  range_min=0.1, range_max=10.0)
    assert ranges.shape == (W,)
    assert angle_min == pytest.approx(-math.atan2(W - 1 - CX, FX))
    assert angle_min + inc * (W - 1) == pytest.approx(math.atan2(CX, FX))
    _, _, column_bin = depth_image_scan_geometry(W, FX, CX)
    filled = np.unique(column_bin)
    assert len(filled) >= W - 3  # the ROS node's truncation leaves at most a few beams without a column
    # a column's range is hypot(x, z) of its wall point (r cos(column angle) = d); a beam keeps the
    # nearest of its columns
    for b in filled:
        columns = np.flatnonzero(column_bin == b)
        assert ranges[b] == pytest.approx(min(math.hypot((u - CX) * d / FX, d) for u in columns), abs=1e-6)
        th = -math.atan((columns[np.argmin(np.abs(columns - CX))] - CX) / FX)
        assert ranges[b] * math.cos(th) == pytest.approx(d, abs=1e-6)
    # and with the beam's own angle the error is the angular quantisation only
    angles = angle_min + inc * filled
    assert np.allclose(ranges[filled] * np.cos(angles), d, atol=d * inc * 0.6)
    assert np.isnan(np.delete(ranges, filled)).all()


def test_range_limits_no_return_and_invalid_columns():
    depth = wall_depth(8000)
    depth[:, :10] = 0  # no depth at all in the right-most... left-most ten columns
    depth[:, 10:20] = 300  # closer than range_min
    ranges, _, _ = depth_rows_to_ranges(depth, fx=FX, cx=CX, cy=CY, depth_scale=1000.0, range_min=0.45,
                                        range_max=6.0)
    _, _, column_bin = depth_image_scan_geometry(W, FX, CX)
    far_bins = np.unique(column_bin[25:])
    assert np.isposinf(ranges[far_bins]).all()  # the wall beyond range_max: no return within range
    assert np.isnan(ranges[np.unique(column_bin[:10])]).all()  # invalid depth: no information
    assert np.isnan(ranges[np.unique(column_bin[12:18])]).all()  # too close: dropped, as the ROS node
    ros, _, _ = depth_rows_to_ranges(depth, fx=FX, cx=CX, cy=CY, depth_scale=1000.0, range_min=0.45,
                                     range_max=6.0, far_as_no_return=False)
    assert np.isnan(ros).all()


def test_scan_height_takes_the_nearest_row():
    depth = wall_depth(3000)
    depth[CY.__int__() - 3, 40] = 1000  # inside the 8 rows around cy
    depth[0, 41] = 500  # far outside them
    one, _, _ = depth_rows_to_ranges(depth, fx=FX, cx=CX, cy=CY, depth_scale=1000.0, scan_height=1)
    eight, _, _ = depth_rows_to_ranges(depth, fx=FX, cx=CX, cy=CY, depth_scale=1000.0, scan_height=8)
    _, _, column_bin = depth_image_scan_geometry(W, FX, CX)
    b40, b41 = column_bin[40], column_bin[41]
    assert one[b40] == pytest.approx(math.hypot((40 - CX) * 3 / FX, 3), abs=1e-6)
    assert eight[b40] == pytest.approx(math.hypot((40 - CX) * 1 / FX, 1), abs=1e-6)
    assert eight[b41] == pytest.approx(math.hypot((41 - CX) * 3 / FX, 3), abs=1e-6)
    with pytest.raises(ValueError, match="leaves the 48-row image"):
        depth_rows_to_ranges(depth, fx=FX, cx=CX, cy=CY, depth_scale=1000.0, scan_height=60)


def frames(depth: np.ndarray, rotation: np.ndarray, position=(0.0, 0.0, 1.0)) -> DepthFrames:
    n = 1
    return DepthFrames(np.zeros(n), np.array([position], float), rotation[None], depth[None], 1000.0, FX, FX, CX, CY)


# camera looking along map +x, level: camera z = map x, camera x = map -y, camera y = map -z
LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def test_scan_endpoints_lie_on_the_wall():
    scans, report = depth_to_scans(frames(wall_depth(2000), LEVEL), method="rows", range_min=0.1, range_max=5.0)
    assert report["scans"] == 1 and report["beams"] == W
    assert np.allclose(scans.sensor_rotation[0], LEVEL @ CAMERA_TO_LASER)
    assert np.allclose(scans.sensor_rotation[0], np.eye(3))  # the level laser frame is the map frame here
    ends = scan_endpoints(scans)[0]
    ok = np.isfinite(scans.ranges[0])
    assert np.allclose(ends[ok, 0], 2.0, atol=2.0 * scans.angle_increment * 0.6)  # the wall plane x = 2 m
    assert np.allclose(ends[ok, 2], 1.0)  # in the sensor's plane
    assert ends[ok, 1].max() > 1.0 and ends[ok, 1].min() < -1.0  # beams fan out to both sides


def floor_and_wall_depth(height: float = 1.0, wall: float = 3.0) -> np.ndarray:
    v, _ = np.mgrid[0:H, 0:W].astype(float)
    ray_y = (v - CY) / FX
    with np.errstate(divide="ignore"):
        t_floor = np.where(ray_y > 0, height / ray_y, np.inf)
    return np.rint(np.minimum(wall, t_floor) * 1000).astype(np.uint16)


def test_height_band_keeps_negative_heights_and_skips_the_floor():
    depth = floor_and_wall_depth()
    # the band straddles the sensor: heights below 0 are kept, not silently dropped (pointcloud_to_laserscan)
    scans, report = depth_to_scans(frames(depth, LEVEL), method="band", min_obstacle_height=-0.5,
                                   max_obstacle_height=0.5,
                                   height_reference="sensor", range_min=0.1, range_max=8.0, pixel_stride=1)
    r = scans.ranges[0]
    assert report["returns"] >= 0.9 * len(r)
    assert np.allclose(r[np.isfinite(r)] * np.cos(scans.angles()[np.isfinite(r)]), 3.0, atol=0.05)
    assert np.allclose(scans.sensor_rotation[0], np.eye(3))
    # a band reaching the floor (1 m below the sensor) sees the floor first, nearer than the wall
    low, _ = depth_to_scans(frames(depth, LEVEL), method="band", min_obstacle_height=-1.5, max_obstacle_height=0.5,
                            height_reference="sensor", range_min=0.1, range_max=8.0, pixel_stride=1)
    assert np.nanmedian(low.ranges[0]) < 2.5
    # a band above everything: empty beams are unknown (NaN) unless asked to be no-returns
    empty, _ = depth_to_scans(frames(depth, LEVEL), method="band", min_obstacle_height=2.0,
                              max_obstacle_height=3.0, pixel_stride=1)
    assert np.isnan(empty.ranges).all()
    cleared, _ = depth_to_scans(frames(depth, LEVEL), method="band", min_obstacle_height=2.0,
                                max_obstacle_height=3.0, pixel_stride=1,
                                empty_as_no_return=True)
    assert np.isposinf(cleared.ranges).all()


def test_band_ranges_bin_by_angle():
    pts = np.array([[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 5.0]])
    r = points_to_band_ranges(pts, pts[:, 2], np.zeros(2), 0.0, min_obstacle_height=-0.1, max_obstacle_height=0.1,
                              angle_min=-math.pi / 2, angle_max=math.pi / 2, angle_increment=math.pi / 4,
                              range_min=0.0, range_max=10.0)
    assert r.shape == (5,)
    assert r[2] == 2.0 and r[4] == 1.0  # nearest at 0 rad; the one at +90°
    assert np.isnan(r[[0, 1, 3]]).all()  # the point at 45° is above the band


def test_depth_to_scan_params_are_checked():
    config = {"stages": [{"stage": "load.rgbd", "params": {"path": __file__}},
                         {"stage": "transform.depth_to_scan", "params": {"method": "band",
                          "min_obstacle_height": 0.1}}]}
    with pytest.raises(ConfigError, match="give both 'min_obstacle_height' and 'max_obstacle_height'"):
        pipeline.load_config(config)
    config["stages"][1]["params"] = {"min_obstacle_height": 0.1, "max_obstacle_height": 0.5}
    with pytest.raises(ConfigError, match="min_obstacle_height, max_obstacle_height only apply to method 'band'"):
        pipeline.load_config(config)

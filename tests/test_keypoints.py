"""load.rgbd_keypoints: ORB keypoints of a tiny RGB-D sequence of a textured plane at a known depth.

The sequence is written in the 7-Scenes layout: a plane 2 m in front of a camera that moves 0.1 m to the
right per frame, textured with grey squares at known places. The colour camera has other intrinsics than
the depth camera (as in 7-Scenes), so the lifted points only land on the squares' corners when colour
pixels are mapped to depth pixels through both cameras' intrinsics.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import pipeline
from pipeline.config import load_config
from pipeline.errors import CloudgridError, ConfigError
from stages.transform.keypoints import color_to_depth_pixels, lift_pixels, match_tracks, sample_depth

DEPTH = (400.0, 400.0, 159.5, 119.5)  # fx fy cx cy of the depth camera, 320 x 240
COLOR = (360.0, 360.0, 160.0, 120.0)  # the colour camera: wider, another centre
PLANE_Z = 2.0  # m
STEP = 0.1  # m to the right per frame


def squares(seed: int = 0) -> np.ndarray:
    """Grey squares on the plane: x0 y0 x1 y1 (world metres) and their grey level."""
    rng = np.random.default_rng(seed)
    out = []
    for gx in np.arange(-1.0, 1.4, 0.22):
        for gy in np.arange(-0.7, 0.7, 0.22):
            size = rng.uniform(0.06, 0.12)
            x0, y0 = gx + rng.uniform(0, 0.08), gy + rng.uniform(0, 0.08)
            out.append((x0, y0, x0 + size, y0 + size, rng.uniform(120, 255)))
    return np.array(out)


def render_color(camera_x: float, texture: np.ndarray, supersample: int = 4) -> np.ndarray:
    """The colour camera's view of the plane (BGR), anti-aliased by supersampling."""
    fx, fy, cx, cy = COLOR
    h, w = 240 * supersample, 320 * supersample
    v, u = np.mgrid[0:h, 0:w]
    x = camera_x + ((u + 0.5) / supersample - 0.5 - cx) * PLANE_Z / fx
    y = ((v + 0.5) / supersample - 0.5 - cy) * PLANE_Z / fy
    image = np.full((h, w), 30.0)
    for x0, y0, x1, y1, grey in texture:
        image[(x >= x0) & (x < x1) & (y >= y0) & (y < y1)] = grey
    small = cv2.resize(image, (320, 240), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(np.clip(small, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


@pytest.fixture(scope="module")
def plane_sequence(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("plane") / "frames"
    folder.mkdir()
    texture = squares()
    for k in range(4):
        stem = folder / f"frame-{k:06d}"
        cv2.imwrite(f"{stem}.depth.png", np.full((240, 320), int(PLANE_Z * 1000), np.uint16))
        cv2.imwrite(f"{stem}.color.png", render_color(k * STEP, texture))
        pose = np.eye(4)
        pose[0, 3] = k * STEP
        np.savetxt(f"{stem}.pose.txt", pose)
    return folder


def config(folder: Path, **params) -> dict:
    fx, fy, cx, cy = DEPTH
    cfx, cfy, ccx, ccy = COLOR
    base = {"layout": "7scenes", "path": str(folder), "fx": fx, "fy": fy, "cx": cx, "cy": cy, "color_fx": cfx,
            "color_fy": cfy, "color_cx": ccx, "color_cy": ccy, "nfeatures": 500, "fast_threshold": 10}
    return {"output_dir": str(folder.parent / "out"),
            "stages": [{"stage": "load.rgbd_keypoints", "params": {**base, **params}}]}


def corner_distance(world_xy: np.ndarray, texture: np.ndarray) -> np.ndarray:
    corners = np.concatenate([texture[:, [0, 1]], texture[:, [2, 1]], texture[:, [0, 3]], texture[:, [2, 3]]])
    return np.linalg.norm(world_xy[:, None, :] - corners[None], axis=2).min(axis=1)


def test_keypoints_of_a_plane_are_lifted_to_its_depth_at_the_squares_corners(plane_sequence, tmp_path):
    result = pipeline.run(config(plane_sequence), cache_dir=tmp_path / "cache")
    cloud = result["load.rgbd_keypoints"]["cloud"]
    report = result["load.rgbd_keypoints"]["report"]
    assert cloud.up == "+z" and cloud.n_frames == 4 and cloud.n_points > 30
    # 7-Scenes' world is y down: map = (x, z, -y), so the plane z = 2 m is the map's y = 2 m
    assert np.allclose(cloud.points[:, 1], PLANE_Z, atol=1e-6)
    world_xy = np.stack([cloud.points[:, 0], -cloud.points[:, 2]], axis=1)
    distance = corner_distance(world_xy, squares())  # ORB finds the squares' corners (1 px = 5.6 mm here)
    assert np.median(distance) < 0.015 and np.percentile(distance, 90) < 0.03
    # tracks: the same corner seen from several frames is one point with several observations
    per_point = np.bincount(cloud.obs_point, minlength=cloud.n_points)
    assert per_point.min() >= 2 and (per_point >= 3).mean() > 0.5
    assert report["observations"] == cloud.n_observations and report["matches"] > cloud.n_points
    assert np.array_equal(np.unique(cloud.obs_frame), np.arange(4))
    assert np.allclose(cloud.frame_position[:, 0], STEP * np.arange(4))


def test_colour_pixels_are_mapped_through_both_intrinsics(plane_sequence, tmp_path):
    # treating colour pixels as depth pixels (equal intrinsics) puts the points off the corners
    wrong = pipeline.run(config(plane_sequence, color_fx=DEPTH[0], color_fy=DEPTH[1], color_cx=DEPTH[2],
                                color_cy=DEPTH[3]), cache_dir=tmp_path / "cache")
    cloud = wrong["load.rgbd_keypoints"]["cloud"]
    world_xy = np.stack([cloud.points[:, 0], -cloud.points[:, 2]], axis=1)
    assert np.median(corner_distance(world_xy, squares())) > 0.025
    uv = color_to_depth_pixels(np.array([COLOR[2:], [340.0, 120.0]]), color=COLOR, depth=DEPTH)
    assert np.allclose(uv[0], DEPTH[2:]) and np.isclose(uv[1, 0], DEPTH[2] + 180.0 * 400 / 360)


def test_the_height_band_and_min_observations(plane_sequence, tmp_path):
    # map z is -world y: the squares' rows from y = -0.7 m (map z = 0.7) to 0.7 m (map z = -0.7)
    result = pipeline.run(config(plane_sequence, min_obstacle_height=-0.2, max_obstacle_height=0.3,
                          height_reference="map",
                                 min_observations=4), cache_dir=tmp_path / "cache")
    cloud = result["load.rgbd_keypoints"]["cloud"]
    report = result["load.rgbd_keypoints"]["report"]
    z = cloud.points[:, 2]
    assert set(np.unique(cloud.point_class[z < -0.2])) <= {1} and set(np.unique(cloud.point_class[z > 0.3])) <= {2}
    assert (cloud.point_class[(z >= -0.2) & (z <= 0.3)] == 0).all()
    assert report["ground"] + report["obstacle"] + report["ignored"] == cloud.n_points
    assert (np.bincount(cloud.obs_point) == 4).all()  # seen by every frame, or dropped


def test_sample_depth_rejects_edges_and_holes():
    depth = np.full((9, 9), 2.0)
    depth[:, 6:] = 3.0  # a depth step at u = 6
    depth[0:2, 0:2] = 0.0  # a hole
    z = sample_depth(depth, np.array([[3.0, 4.0], [5.6, 4.0], [0.2, 0.3], [1.4, 1.4], [-3.0, 4.0]]),
                     window=1, max_depth_step=0.1)
    assert z[0] == 2.0 and np.isnan(z[1])  # on the step: ambiguous, dropped
    assert np.isnan(z[2]) and z[3] == 2.0  # 4 of 9 valid: dropped; 5 of 9 ... the median of the valid
    assert np.isnan(z[4])  # outside the image
    pts = lift_pixels(np.array([[DEPTH[2] + 40.0, DEPTH[3]]]), np.array([2.0]), fx=DEPTH[0], fy=DEPTH[1],
                      cx=DEPTH[2], cy=DEPTH[3], rotation=np.eye(3), position=np.array([1.0, 0, 0]))
    assert np.allclose(pts, [[1.2, 0.0, 2.0]])


def test_match_tracks_chains_matches_and_rejects_far_ones():
    rng = np.random.default_rng(0)
    desc = rng.integers(0, 256, (3, 32), dtype=np.uint8)
    frame_of = np.array([0, 0, 1, 1, 2])
    descriptors = np.stack([desc[0], desc[1], desc[0], desc[1], desc[0]])
    points = np.array([[0, 0, 2.0], [1, 0, 2.0], [0.01, 0, 2.0], [1.5, 0, 2.0], [0.0, 0.02, 2.0]])
    track, matches = match_tracks(frame_of, points, descriptors, match_frames=1, merge_distance=0.05)
    assert track[0] == track[2] == track[4]  # 0 ↔ 1 ↔ 2 chained
    assert track[1] != track[3]  # same descriptor, 0.5 m apart: not one point
    assert matches == 2


def test_bad_input_is_reported_in_one_line(plane_sequence, tmp_path):
    with pytest.raises(ConfigError, match="give all of color_fx, color_fy, color_cx, color_cy or none"):
        load_config(config(plane_sequence, color_cx=None, color_cy=None))
    with pytest.raises(ConfigError, match="'min_obstacle_height' and 'max_obstacle_height'"):
        load_config(config(plane_sequence, min_obstacle_height=0.1))
    broken = tmp_path / "broken" / "frames"
    broken.mkdir(parents=True)
    for name in ("depth.png", "pose.txt"):
        src = plane_sequence / f"frame-000000.{name}"
        (broken / src.name).write_bytes(src.read_bytes())
    with pytest.raises(CloudgridError) as err:
        pipeline.run(config(broken), cache_dir=tmp_path / "cache")
    message = str(err.value)
    assert "frame-000000.color.jpg" in message and "colour image missing" in message and "\n" not in message
    (broken / "frame-000000.color.png").write_bytes(b"not an image")
    with pytest.raises(CloudgridError, match="frame-000000.color.png: cannot read the colour image"):
        pipeline.run(config(broken), cache_dir=tmp_path / "cache")

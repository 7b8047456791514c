"""Classification and clean-up on small synthetic clouds with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from stages.classify.height import height_band_classes, point_heights
from stages.classify.slope import slope_angles, slope_classes
from stages.filter.points import crop, remove_outliers, voxel_downsample
from stages.grid import count_observations, fixed_geometry
from stages.model import FREE, GROUND, IGNORED, OBSTACLE, OCCUPIED, UNKNOWN, PointMap
from stages.post import canny_boundary, evidence_boundary, smooth_counters
from stages.transform.floor import align_floor, find_floor
from stages.transform.frames import rotation_between


def _cloud(points: np.ndarray, frame_positions=None, obs=None) -> PointMap:
    points = np.asarray(points, float)
    frames = np.zeros((1, 3)) if frame_positions is None else np.asarray(frame_positions, float)
    if obs is None:
        obs_frame = np.zeros(len(points), np.int32)
        obs_point = np.arange(len(points), dtype=np.int32)
    else:
        obs_frame, obs_point = (np.asarray(a, np.int32) for a in obs)
    return PointMap(np.arange(len(frames), dtype=float), frames, np.tile(np.eye(3), (len(frames), 1, 1)), points,
                    np.full(len(points), OBSTACLE, np.uint8), obs_frame, obs_point)


def _plane(rng, n, normal, extent=2.0, noise=0.002):
    """n points on the plane through the origin with the given normal."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    uv = rng.uniform(-extent, extent, (n, 2))
    return uv[:, :1] * a + uv[:, 1:] * b + rng.normal(0, noise, (n, 1)) * normal


@pytest.mark.parametrize("search", ["hybrid", "knn"])
def test_slope_of_a_30_degree_ramp(search):
    rng = np.random.default_rng(0)
    tilt = np.radians(30)
    ramp = _plane(rng, 4000, [np.sin(tilt), 0.0, np.cos(tilt)])
    theta = slope_angles(ramp, radius=0.3 if search == "hybrid" else None, max_nn=30)
    assert abs(np.nanmedian(theta) - 30.0) < 2.0
    assert np.mean(np.abs(theta - 30.0) < 2.0) > 0.9
    # the source's test: normal_thresh 75° makes only surfaces within 15° of level horizontal
    cls = slope_classes(theta, np.full(len(ramp), OBSTACLE, np.uint8), normal_thresh_deg=75.0)
    assert np.mean(cls == OBSTACLE) > 0.9
    cls = slope_classes(theta, np.full(len(ramp), OBSTACLE, np.uint8), normal_thresh_deg=45.0)
    assert np.mean(cls == GROUND) > 0.9


def test_floor_box_and_ceiling_classes():
    rng = np.random.default_rng(1)
    floor = np.c_[rng.uniform(-3, 3, (3000, 2)), rng.normal(0, 0.005, 3000)]
    ceiling = np.c_[rng.uniform(-3, 3, (3000, 2)), 2.6 + rng.normal(0, 0.005, 3000)]
    # a box 0.8 m tall: its four vertical sides and its lid
    sides = []
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1)):
        p = np.c_[rng.uniform(-0.5, 0.5, 500), rng.uniform(-0.5, 0.5, 500), rng.uniform(0.05, 0.8, 500)]
        p[:, axis] = 0.5 * sign
        sides.append(p)
    box = np.vstack(sides)
    points = np.vstack([floor, box, ceiling])
    heights = point_heights(_cloud(points), "floor")
    cls = height_band_classes(heights, min_obstacle_height=0.03, max_obstacle_height=2.0)
    n_floor, n_box = len(floor), len(box)
    assert np.mean(cls[:n_floor] == GROUND) > 0.99
    assert np.all(cls[n_floor:n_floor + n_box] == OBSTACLE)
    assert np.all(cls[n_floor + n_box:] == IGNORED)
    # the slope test agrees on the floor (horizontal) and the box sides (vertical)
    theta = slope_angles(points, radius=0.2, max_nn=30)
    slope_cls = slope_classes(theta, np.full(len(points), OBSTACLE, np.uint8), normal_thresh_deg=75.0)
    assert np.mean(slope_cls[:n_floor] == GROUND) > 0.95
    assert np.mean(slope_cls[n_floor:n_floor + n_box] == OBSTACLE) > 0.8


def test_sensor_reference_heights_use_the_observing_frames():
    points = np.array([[1.0, 0, 0.1], [2.0, 0, 0.1]])
    frames = np.array([[0, 0, 1.5], [0, 0, 0.5]])
    cloud = _cloud(points, frames, obs=([0, 1, 1], [0, 0, 1]))
    h = point_heights(cloud, "sensor")
    assert np.allclose(h, [0.1 - 1.0, 0.1 - 0.5])  # point 0 seen from both (mean 1.0), point 1 from frame 1


def test_voxel_filter_never_adds_points_and_keeps_links():
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 1, (2000, 3))
    obs_frame = rng.integers(0, 5, 6000)
    obs_point = rng.integers(0, 2000, 6000)
    cloud = _cloud(points, np.zeros((5, 3)), obs=(obs_frame, obs_point))
    cloud = cloud.merge_points(np.arange(2000), points, cloud.point_class)  # dedupes the random links
    for size in (0.05, 0.2, 0.5, 2.0):
        out, report = voxel_downsample(cloud, size)
        assert out.n_points <= cloud.n_points and report["points_after"] == out.n_points
        assert out.obs_point.max() < out.n_points and out.obs_frame.max() < out.n_frames
        # union of observers: every (frame, voxel) pair comes from some (frame, member point)
        voxel_of = np.floor((points - (points.min(0) - size)) / size).astype(int)
        expected = {(int(f), tuple(voxel_of[p])) for f, p in zip(cloud.obs_frame, cloud.obs_point, strict=True)}
        out_voxel = np.floor((out.points - (points.min(0) - size)) / size).astype(int)
        got = {(int(f), tuple(out_voxel[p])) for f, p in zip(out.obs_frame, out.obs_point, strict=True)}
        assert got == expected
        assert len(set(zip(out.obs_frame.tolist(), out.obs_point.tolist(), strict=True))) == out.n_observations


def test_voxel_merge_keeps_obstacle_class():
    cloud = _cloud([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [5, 5, 5]])
    cloud = cloud.replace(point_class=np.array([GROUND, OBSTACLE, GROUND], np.uint8))
    out, _ = voxel_downsample(cloud, 0.1)
    assert out.n_points == 2
    merged = np.argmin(np.linalg.norm(out.points - 0.015, axis=1))
    assert out.point_class[merged] == OBSTACLE and out.point_class[1 - merged] == GROUND


def test_crop_and_outliers_remap_links():
    rng = np.random.default_rng(3)
    blob = rng.normal(0, 0.05, (500, 3))
    points = np.vstack([blob, [[10.0, 10.0, 10.0]]])  # one far outlier
    cloud = _cloud(points)
    kept, report = remove_outliers(cloud, method="both", nb_neighbors=10, std_ratio=2.0, nb_points=3, radius=0.3)
    assert report["points_after"] < 501 and not np.any(np.all(kept.points == 10.0, axis=1))
    assert np.array_equal(kept.points[kept.obs_point], kept.points)  # one observation each, in order
    boxed, _ = crop(cloud, x_min=0.0, z_max=0.02)
    assert np.all(boxed.points[:, 0] >= 0) and np.all(boxed.points[:, 2] <= 0.02)
    assert boxed.n_observations == boxed.n_points


def _tilted_room(tilt_deg, floor_z, rng):
    floor = np.c_[rng.uniform(-4, 4, (4000, 2)), rng.normal(0, 0.003, 4000)]
    wall = np.c_[rng.uniform(-4, 4, 1500), np.full(1500, 4.0), rng.uniform(0, 2.5, 1500)]
    table = np.c_[rng.uniform(-1, 0, (600, 2)), np.full(600, 0.75)]  # a higher, smaller plane
    points = np.vstack([floor, wall, table])
    points[:, 2] += floor_z
    rot = rotation_between([0, 0, 1], [np.sin(np.radians(tilt_deg)), 0, np.cos(np.radians(tilt_deg))])
    frames = np.array([[0, 0, floor_z + 1.2], [1, 1, floor_z + 1.2]]) @ rot.T
    return _cloud(points @ rot.T, frames), rot


def test_align_floor_recovers_a_10_degree_tilt():
    rng = np.random.default_rng(4)
    cloud, rot = _tilted_room(10.0, floor_z=-1.3, rng=rng)
    aligned, report = align_floor(cloud, method="ransac", up="+z", distance_threshold=0.01)
    assert abs(report["tilt_corrected_deg"] - 10.0) < 1.0
    n_floor = 4000
    assert abs(np.median(aligned.points[:n_floor, 2])) < 0.02  # floor at height 0 within 2 cm
    assert np.degrees(np.arccos(np.abs(slope_normal(aligned.points[:n_floor])))) < 1.0
    assert report["inlier_ratio"] > 0.6
    assert aligned.up == "+z" and np.all(aligned.frame_position[:, 2] > 1.0)  # sensors above the floor


def slope_normal(points):
    centred = points - points.mean(0)
    return np.linalg.svd(centred, full_matrices=False)[2][-1][2]


def test_align_floor_with_gravity_and_fallback():
    rng = np.random.default_rng(5)
    cloud, rot = _tilted_room(10.0, floor_z=0.4, rng=rng)
    gravity = -(rot @ [0, 0, 1.0])
    aligned, report = align_floor(cloud, method="gravity", gravity=np.asarray(gravity))
    assert abs(np.median(aligned.points[:4000, 2])) < 0.02
    assert abs(slope_normal(aligned.points[:4000])) > np.cos(np.radians(0.5))
    walls_only = cloud.select_points(np.arange(4000, 5500))
    with pytest.raises(Exception, match="no plausible floor"):
        align_floor(walls_only, method="ransac", up="+z")
    fallback, report = align_floor(walls_only, method="ransac", up="+z", on_failure="axis")
    assert report["fallback"] == "axis" and np.allclose(fallback.points, walls_only.points)


def test_find_floor_prefers_the_lowest_plane():
    rng = np.random.default_rng(6)
    cloud, _ = _tilted_room(0.0, floor_z=0.0, rng=rng)
    floor = find_floor(cloud.points, distance_threshold=0.01, below=1.2)
    assert floor is not None and abs(floor["height"]) < 0.01


def test_gaussian_on_summed_local_counters_equals_summing_smoothed_locals():
    rng = np.random.default_rng(7)
    geom = fixed_geometry(0, 4, 0, 3, 0.1)
    points = np.c_[rng.uniform(0.2, 3.8, (300, 2)), np.zeros(300)]
    frames = np.c_[rng.uniform(1, 3, (6, 2)), np.zeros(6)]
    obs = (np.repeat(np.arange(6), 50), np.arange(300))
    cloud = _cloud(points, frames, obs=obs)
    total, _ = count_observations(cloud, geom, local=True, threads=1)
    v_sum = np.zeros(geom.shape)
    o_sum = np.zeros(geom.shape)
    for f in range(6):  # the source system's way: smooth each keyframe's local counters, then add
        single = cloud.replace(obs_frame=cloud.obs_frame[cloud.obs_frame == f],
                               obs_point=cloud.obs_point[cloud.obs_frame == f])
        local, _ = count_observations(single, geom, local=True, threads=1)
        v, o = smooth_counters(local.visit, local.occupied, kernel_size=5, sigma=1.0)
        v_sum += v
        o_sum += o
    v_all, o_all = smooth_counters(total.visit, total.occupied, kernel_size=5, sigma=1.0)
    assert np.allclose(v_all, v_sum, atol=1e-4) and np.allclose(o_all, o_sum, atol=1e-4)
    # a true 2-D kernel: a single hit spreads along both axes
    one = np.zeros((9, 9), np.int32)
    one[4, 4] = 1
    v, _ = smooth_counters(one, one, kernel_size=3)
    assert v[4, 3] > 0 and v[3, 4] > 0 and np.isclose(v.sum(), 1.0)


def test_boundaries():
    cells = np.full((20, 30), UNKNOWN, np.int8)
    cells[5:15, 5:25] = FREE
    cells[5:15, 24] = OCCUPIED  # a wall on the right side of the free area
    edges = canny_boundary(cells, low=350.0)
    # free|occupied and free|unknown steps are both found (the latter through hysteresis)
    assert edges[5:15, 22:26].any(axis=1).all()
    assert edges[3:7, 10].any() and edges[13:17, 10].any()
    evidence = np.zeros(cells.shape, bool)
    evidence[4, 8:12] = True  # hits only near the top border, around x = 8..11
    mask = evidence_boundary(cells, evidence, radius=2)
    assert mask[5, 8:12].all()  # the top border next to the hits is closed
    assert not mask[14].any()  # the bottom border, with no evidence near, stays open
    assert not mask[6:14, 6:23].any()  # never inside the map

"""The placed cloud refined stretch by stretch (stages/transform/align_stretch.py; load.orbslam's cloud_refine):
another run's drift shifts a street off the path along one stretch; the refinement puts it back there and
leaves the stretches that were right alone."""

from __future__ import annotations

import numpy as np
import pytest

from stages.transform.align_stretch import refine_by_stretch

H = 0.08  # camera height above the road, map units (KITTI's 1.65 m at about 20 m a unit)


def _street(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keyframes every 0.1 along an L-shaped drive (z-up map frame, cameras H above the road), and a street
    around it: kerbs and parked cars 0.2 to either side (0.5 … 2 H above the road), the road under the
    path (0 … 0.15 to either side), facades 0.6 away. Returns (path, points, street_side) where
    street_side is +1/-1 for the kerb points and 0 otherwise."""
    rng = np.random.default_rng(seed)
    leg1 = np.c_[np.arange(0, 12, 0.1), np.zeros(120)]
    leg2 = np.c_[np.full(120, 12.0), np.arange(0.1, 12.1, 0.1)]
    xy = np.concatenate([leg1, leg2])
    path = np.c_[xy, np.full(len(xy), H)]
    forward = np.gradient(xy, axis=0)
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    normal = np.c_[-forward[:, 1], forward[:, 0]]
    parts, sides = [], []
    for offset, low, high, n in ((0.2, 0.5 * H, 2.0 * H, 6), (-0.2, 0.5 * H, 2.0 * H, 6), (0.6, 0.5 * H, 1.9 * H, 4),
                                 (-0.6, 0.5 * H, 1.9 * H, 4)):
        k = rng.integers(0, len(xy), n * len(xy))
        along = rng.uniform(-0.05, 0.05, len(k))[:, None] * forward[k]
        across = (offset + rng.normal(0, 0.02, len(k)))[:, None] * normal[k]
        parts.append(np.c_[xy[k] + along + across, rng.uniform(low, high, len(k))])
        sides.append(np.full(len(k), np.sign(offset) if abs(offset) < 0.5 else 0))
    k = rng.integers(0, len(xy), 10 * len(xy))
    road = xy[k] + rng.uniform(-0.05, 0.05, len(k))[:, None] * forward[k] + \
        rng.uniform(-0.15, 0.15, len(k))[:, None] * normal[k]
    parts.append(np.c_[road, rng.normal(0, 0.004, len(k))])
    sides.append(np.zeros(len(k)))
    return path, np.concatenate(parts), np.concatenate(sides)


def _in_corridor(points: np.ndarray, path: np.ndarray, radius: float) -> float:
    """Share of the points 0.5 … 2 H above the road that lie within ``radius`` of the path (ground plane)."""
    from scipy.spatial import cKDTree

    obstacle = (points[:, 2] >= 0.5 * H) & (points[:, 2] <= 2 * H)
    distance, _ = cKDTree(path[:, :2]).query(points[obstacle, :2])
    return float(np.mean(distance < radius))


def test_a_stretch_shifted_sideways_is_put_back_and_the_rest_left_alone():
    path, points, _ = _street()
    drift = np.zeros_like(points)
    second_leg = points[:, 1] > 1.0  # along the second leg (x = 12), the street moved 0.2 (2.5 H) to +x
    drift[second_leg, 0] = 0.2
    moved = points + drift
    assert _in_corridor(moved, path, H) > 0.1 > 0.01 > _in_corridor(points, path, H)
    refined, report = refine_by_stretch(moved, path, H)
    assert _in_corridor(refined, path, H) < 0.01  # the kerb off the path again
    correction = refined - moved
    first_leg = points[:, 0] < 10.0
    assert np.all(correction[:, 2] == 0)  # in the ground plane only
    assert np.median(np.abs(correction[first_leg, :2])) == 0  # the right stretches stay where they were
    far_in = second_leg & (points[:, 1] > 3.0)
    assert np.median(correction[far_in, 0]) == pytest.approx(-0.2, abs=H / 2)  # a cell is H / 2
    assert report["stretches"] == 7 and report["stretch_shift_max"] == pytest.approx(2.5, abs=0.5)
    assert report["stretch_score_after"] > report["stretch_score_before"]


def test_a_street_that_fits_is_not_moved_and_the_camera_height_is_found():
    path, points, _ = _street(1)
    refined, report = refine_by_stretch(points, path)
    assert report["camera_height"] == pytest.approx(H, rel=0.1)
    assert np.array_equal(refined, points)
    assert report["stretch_shift_max"] == 0


def test_a_shift_along_a_straight_street_is_not_determined_so_none_is_made():
    """The price for a shift's length: moved along its own street, a stretch fits as well: it stays."""
    path, points, _ = _street(2)
    moved = points.copy()
    first_leg = points[:, 0] < 8.0
    moved[first_leg, 0] += 0.15
    refined, _ = refine_by_stretch(moved, path, H)
    middle = first_leg & (points[:, 0] > 3.0)
    assert np.median(np.abs(refined[middle, :2] - moved[middle, :2])) == 0


def test_few_points_no_shift_and_a_bad_height_refused():
    path, points, _ = _street(3)
    refined, report = refine_by_stretch(points[:20] + [0.0, 0.2, 0.0], path, H)
    assert np.array_equal(refined, points[:20] + [0.0, 0.2, 0.0]) and report["stretch_shift_max"] == 0
    with pytest.raises(ValueError, match="camera height"):
        refine_by_stretch(points, path, -1.0)


def _world(path: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map-frame scene in ORB axes (y down): keyframe positions, camera→world rotations looking along the
    path, and the points."""
    from stages.transform.frames import up_axis_basis

    basis = up_axis_basis("-y")  # ORB world = map @ basis
    world_path = path @ basis
    look = np.gradient(world_path, axis=0)
    look /= np.linalg.norm(look, axis=1, keepdims=True)
    down = np.tile([0.0, 1.0, 0.0], (len(look), 1))
    return world_path, np.stack([np.cross(down, look), down, look], axis=2), points @ basis


def test_place_cloud_refines_an_estimated_placement_only_when_asked():
    """place_cloud: with refine the report carries cloud_refine_*, without it the one similarity."""
    from stages.transform.align_cloud import place_cloud

    world_path, rotations, world_points = _world(*_street(4)[:2])
    _, plain = place_cloud(world_points, world_path, rotations, up="-y", cloud_frame="estimate", refine=False)
    _, refined = place_cloud(world_points, world_path, rotations, up="-y", cloud_frame="estimate")
    assert not any(key.startswith("cloud_refine") for key in plain)
    assert refined["cloud_refine_stretches"] == 7 and refined["cloud_refine_camera_height"] > 0


def test_a_scene_with_no_floor_under_the_cameras_is_placed_but_not_refined():
    """Kerbs and facades only, no road: the similarity is estimated, the refinement says why it was not made,
    and the cloud is the one similarity's. The camera height found from the kerbs is tiny (0.002): the raster
    of half that would have 10,774² cells (many GB), which MAX_CELLS refuses."""
    from stages.transform.align_cloud import place_cloud

    path, points, _ = _street(5)
    world_path, rotations, world_points = _world(path, points[points[:, 2] > 0.3 * H])
    plain, _ = place_cloud(world_points, world_path, rotations, up="-y", cloud_frame="estimate", refine=False)
    placed, report = place_cloud(world_points, world_path, rotations, up="-y", cloud_frame="estimate")
    assert report["cloud_refine_skipped"].startswith("not refined stretch by stretch: the path spans")
    assert np.array_equal(placed, plain)


def test_no_floor_under_the_cameras_is_refused_without_floor_bands_hint():
    """A path with no point below it: refine_by_stretch refuses with the floor's reason, and the hint of
    classify.floor_band ("give 'camera_height'", a param of that stage) is not passed on to load.orbslam's
    report, where no such param exists."""
    path, points, _ = _street(6)
    with pytest.raises(ValueError, match="no floor to measure the camera height on") as error:
        refine_by_stretch(points[points[:, 2] > path[0, 2]], path)
    assert "give 'camera_height'" not in str(error.value)

"""The slope stage's rules pinned on scenes small enough to state every angle by hand (issue 16).

``stages/classify/slope.py``: a point's slope angle is the angle between its Open3D normal (exact solver,
KD-tree search: ``max_nn`` nearest neighbours, or hybrid within ``radius``) and ``up``, folded to
[0°, 90°]; fewer than 3 points give NaN; ``slope_classes`` turns horizontal obstacle points (``theta <
90° - normal_thresh_deg``, optionally at most ``ground_tolerance`` high) into ground; the per-frame
variant sums each frame's angles and counts its votes; frames with fewer than ``min_points`` points
abstain. Fast direct tests (each well under a second), so that the mutation run (docs/mutation.md)
stays short.
"""

from __future__ import annotations

import numpy as np
import pytest

from stages.classify.slope import mean_slope_angles, per_frame_slope_angles, slope_angles, slope_classes
from stages.model import GROUND, OBSTACLE, PointMap


def _patch(rows: int, cols: int) -> np.ndarray:
    """A unit-spaced ``rows`` x ``cols`` patch of floor at z = 0."""
    return np.array([[x, y, 0.0] for x in range(rows) for y in range(cols)])


# -- slope_angles ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 1, 2])
def test_fewer_than_three_points_have_no_angle(n: int) -> None:
    # rule: all NaN for < 3 points, one float64 per point
    got = slope_angles(_patch(1, n))
    assert got.shape == (n,) and got.dtype == np.float64 and np.isnan(got).all()


def test_three_points_are_enough_for_a_plane() -> None:
    # 3 points span a plane: a floor triangle is horizontal, not NaN
    assert slope_angles(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), max_nn=3).tolist() == [0.0] * 3


def test_the_search_takes_max_nn_neighbours_or_the_radius() -> None:
    # a 4 x 5 floor (20 points) and one point 10 above its centre: the 20 nearest neighbours of every floor
    # point are the floor (normal up, 0°); with 21 the high point joins and the smallest spread is along x
    # (normal (1, 0, 0), 90°); a hybrid search within 2.5 never reaches the high point
    cloud = np.vstack([_patch(4, 5), [[1.5, 2.0, 10.0]]])
    assert slope_angles(cloud)[:20].tolist() == [0.0] * 20  # the default max_nn is 20
    assert slope_angles(cloud, max_nn=20)[:20].tolist() == [0.0] * 20
    assert slope_angles(cloud, max_nn=21)[:20].round(6).tolist() == [90.0] * 20
    assert slope_angles(cloud, radius=2.5, max_nn=30)[:20].tolist() == [0.0] * 20


def test_up_need_not_be_unit_length() -> None:
    # a 30° ramp: 30° against up = (0, 0, 2) as against (0, 0, 1); folded, also against (0, 0, -1)
    ramp = np.array([[x, y, x * np.tan(np.radians(30.0))] for x in range(3) for y in range(3)])
    for up in [(0.0, 0.0, 1.0), (0.0, 0.0, 2.0), (0.0, 0.0, -1.0)]:
        np.testing.assert_allclose(slope_angles(ramp, up=up, max_nn=4), 30.0, atol=1e-9)


def test_a_plane_facing_a_slanted_up_is_exactly_horizontal() -> None:
    # the plane x + y + z = 0 faces up = (1, 1, 1): |normal . up| rounds to 1 + 2e-16 for some points, which
    # the clip to [0, 1] keeps at 1 (0°, not NaN from arccos); the others are within 1e-6° of 0
    plane = np.array([[i, j, -(i + j)] for i in range(3) for j in range(3)], np.float64)
    np.testing.assert_allclose(slope_angles(plane, up=(1.0, 1.0, 1.0), max_nn=4), 0.0, atol=1e-5)


def test_a_point_without_neighbours_stays_vertical() -> None:
    # rule (docstring): Open3D's exact solver gives a point with fewer than 3 neighbours the normal (1, 0, 0),
    # 90° for up = +z, so slope_classes never makes it ground (the fast solver would give (0, 0, 1), 0°)
    cloud = np.vstack([_patch(2, 2), [[10.0, 10.0, 10.0]]])
    assert slope_angles(cloud, radius=1.5, max_nn=10).tolist() == [0.0, 0.0, 0.0, 0.0, 90.0]


def test_up_is_normalised_in_float64_whatever_its_dtype() -> None:
    # a float32 up gives the angles of the same numbers in float64 (a float32 norm was ~1e-6° off)
    ramp = np.array([[x, y, x * np.tan(np.radians(30.0))] for x in range(3) for y in range(3)])
    up = np.array([0.0, 0.6, 0.8], np.float32)
    expected = slope_angles(ramp, up=up.astype(np.float64), max_nn=4)
    assert slope_angles(ramp, up=up, max_nn=4).tolist() == expected.tolist()


# -- slope_classes --------------------------------------------------------------------------------------


@pytest.mark.parametrize("heights", [None, np.array([0.0])])
def test_ground_tolerance_needs_one_height_per_point(heights) -> None:
    with pytest.raises(ValueError, match=r"^ground_tolerance needs the points' heights above the floor$"):
        slope_classes(np.array([0.0, 0.0]), np.array([OBSTACLE, OBSTACLE], np.uint8), normal_thresh_deg=75.0,
                      heights=heights, ground_tolerance=0.05)


def test_ground_tolerance_only_narrows_the_horizontal_test() -> None:
    # rule: ground needs both theta < 90 - normal_thresh_deg and height <= ground_tolerance; a low wall stays
    theta = np.array([0.0, 80.0, 0.0, 80.0])
    heights = np.array([0.0, 0.0, 1.0, 1.0])
    got = slope_classes(theta, np.full(4, OBSTACLE, np.uint8), normal_thresh_deg=75.0, heights=heights,
                        ground_tolerance=0.5)
    assert got.tolist() == [GROUND, OBSTACLE, OBSTACLE, OBSTACLE]


# -- per_frame_slope_angles, mean_slope_angles ----------------------------------------------------------


def _scene() -> tuple[PointMap, list[tuple[int, int, str]]]:
    """A 3 x 3 floor (points 0-8, z = 0) and a 3 x 3 wall 10 away (points 9-17, plane y = 10); 5 frames."""
    floor = _patch(3, 3)
    wall = np.array([[x, 10.0, z] for x in range(3) for z in range(3)])
    frames = [list(range(9)),        # frame 0: the floor
              [13, 14],              # frame 1: 2 wall points, fewer than min_points = 3: abstains
              list(range(9, 18)),    # frame 2: the wall
              [9, 10, 12],           # frame 3: 3 wall points (not on a line), exactly min_points: votes
              list(range(18))]       # frame 4: both; within radius 1.5 neither surface sees the other
    obs_frame = np.repeat(np.arange(5, dtype=np.int32), [len(f) for f in frames])
    obs_point = np.concatenate(frames).astype(np.int32)
    cloud = PointMap(np.zeros(5), np.zeros((5, 3)), np.repeat(np.eye(3)[None], 5, 0), np.vstack([floor, wall]),
                     np.zeros(18, np.uint8), obs_frame, obs_point)
    return cloud, []


def test_per_frame_angles_sum_each_voting_frame() -> None:
    cloud, seen = _scene()
    theta_sum, votes = per_frame_slope_angles(cloud, radius=1.5, max_nn=30, min_points=3,
                                              progress=lambda d, t, s: seen.append((d, t, s)))
    # floor: frames 0 and 4 (0° each); wall: frames 2 and 4 (90° each), points 9, 10, 12 also frame 3
    wall_votes = [3, 3, 2, 3, 2, 2, 2, 2, 2]
    assert votes.dtype == np.int64 and votes.tolist() == [2] * 9 + wall_votes
    assert theta_sum.dtype == np.float64
    np.testing.assert_allclose(theta_sum, [0.0] * 9 + [90.0 * v for v in wall_votes], atol=1e-9)
    # the progress callback is told before the first frame and after each of the 5
    assert seen == [(done, 5, "normals per keyframe") for done in range(6)]
    np.testing.assert_allclose(mean_slope_angles(theta_sum, votes), [0.0] * 9 + [90.0] * 9, atol=1e-9)


def test_per_frame_angles_skip_nan_angles() -> None:
    # min_points = 2 lets frame 1 (2 points) through: slope_angles gives NaN there, which is not a vote
    cloud, _ = _scene()
    theta_sum, votes = per_frame_slope_angles(cloud.select_points(np.arange(9, 18)), radius=1.5, max_nn=30,
                                              min_points=2)
    assert np.isfinite(theta_sum).all() and votes.tolist() == [3, 3, 2, 3, 2, 2, 2, 2, 2]


def test_per_frame_search_and_default_min_points() -> None:
    # one frame of the 4 x 5 floor and the point above it (21 points), one of 10 floor points: with max_nn = 21
    # the first frame's floor points see the high point (90°, as slope_angles); the default min_points is
    # 10, so the second frame (exactly 10) votes, 0° (its 10 points are all floor)
    points = np.vstack([_patch(4, 5), [[1.5, 2.0, 10.0]]])
    obs_frame = np.repeat(np.arange(2, dtype=np.int32), [21, 10])
    obs_point = np.r_[np.arange(21), np.arange(10)].astype(np.int32)
    cloud = PointMap(np.zeros(2), np.zeros((2, 3)), np.repeat(np.eye(3)[None], 2, 0), points,
                     np.zeros(21, np.uint8), obs_frame, obs_point)
    theta_sum, votes = per_frame_slope_angles(cloud, radius=None, max_nn=21)
    assert votes.tolist() == [2] * 10 + [1] * 11
    np.testing.assert_allclose(theta_sum[:20], [90.0] * 20, atol=1e-6)


@pytest.mark.parametrize(("theta_sum", "votes", "mean"), [
    # rule: mean = sum / votes; NaN where no frame voted
    (30.0, 2, 15.0), (45.0, 1, 45.0), (270.0, 3, 90.0), (0.0, 0, np.nan), (0.0, 2, 0.0)])
def test_mean_slope_angles(theta_sum: float, votes: int, mean: float) -> None:
    got = mean_slope_angles(np.array([theta_sum]), np.array([votes]))
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, [mean])

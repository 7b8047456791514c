"""Boundary tables: every comparison that decides a cell's or a point's class, at exactly representable values.

Each table pins one documented rule at its edge (0.25, 0.5, 0.75 and the counts around them are exact in
binary floating point, so the expected class follows from the rule alone, with no rounding to argue
about). A flipped comparison (``<`` for ``<=``) or a changed denominator moves a row. See docs/mutation.md
for which mutant each table kills.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stages.classify.height import class_counts, height_band_classes, reference_heights
from stages.classify.slope import slope_classes
from stages.filter.points import crop, voxel_downsample
from stages.grid.beams import scan_beam_lengths
from stages.model import FREE, GROUND, IGNORED, OBSTACLE, OCCUPIED, UNKNOWN, LaserScans, PointMap
from stages.post.probability import free_probability, ternary_from_p_free
from stages.transform.scan import depth_rows_to_ranges, yaw_rotations

NAN = float("nan")


# -- p_free = 1 - occupied / visit -----------------------------------------------------------------
# Rule (post.probability, docs/stages.md): p_free = 1 - occupied / visit where visit > visit_thresh.
# The denominator is visit itself: one hit in one visit is p_free 0 (certainly occupied), not 0.5.
@pytest.mark.parametrize("visit,occupied,p_free", [
    (1, 1, 0.0),    # hit once in one visit: occupied for sure ("/ (visit + 1)" would give 0.5)
    (1, 0, 1.0),    # crossed once, never hit: free
    (2, 1, 0.5),    # the common sparse-map case
    (4, 1, 0.75),
    (4, 3, 0.25),
    (4, 4, 0.0),
    (8, 2, 0.75),
])
def test_p_free_is_one_minus_occupied_over_visit(visit, occupied, p_free):
    got = free_probability(np.array([[visit]]), np.array([[occupied]]))
    assert got.dtype == np.float32 and got[0, 0] == p_free


# Rule: cells with visit <= visit_thresh stay unknown (NaN); visit > visit_thresh are known.
@pytest.mark.parametrize("visit,visit_thresh,known", [
    (0, 0, False),  # never visited: unknown (and no 0/0)
    (1, 0, True),
    (4, 4, False),  # exactly at the threshold: still unknown
    (5, 4, True),
    (3, 4, False),
])
def test_visit_threshold_is_strict(visit, visit_thresh, known):
    with np.errstate(all="raise"):  # a known cell must never divide by zero
        got = free_probability(np.array([[visit]]), np.array([[0]]), visit_thresh=visit_thresh)
    assert bool(np.isfinite(got[0, 0])) is known


# -- post.threshold: free where p >= free_thresh, occupied where p < occupied_thresh ----------------
# Rule (post.threshold): p_free >= free_thresh → free; p_free < occupied_thresh → occupied; else unknown.
@pytest.mark.parametrize("p,free_thresh,occupied_thresh,cls", [
    (0.75, 0.75, 0.25, FREE),      # exactly at free_thresh: free (>=)
    (0.5, 0.75, 0.25, UNKNOWN),
    (0.25, 0.75, 0.25, UNKNOWN),   # exactly at occupied_thresh: not occupied (<)
    (0.0, 0.75, 0.25, OCCUPIED),
    (0.5, 0.55, 0.5, UNKNOWN),     # the defaults: 2 visits, 1 hit is unknown, not occupied
    (0.25, 0.55, 0.5, OCCUPIED),
    (0.75, 0.55, 0.5, FREE),
    (0.5, 0.5, 0.25, FREE),
    (1.0, 1.0, 0.5, FREE),         # free_thresh 1 still admits p_free 1
    (NAN, 0.75, 0.25, UNKNOWN),    # unknown stays unknown
])
def test_ternary_threshold_edges(p, free_thresh, occupied_thresh, cls):
    got = ternary_from_p_free(np.array([[p]], np.float32), free_thresh=free_thresh, occupied_thresh=occupied_thresh)
    assert got[0, 0] == cls


@pytest.mark.parametrize("free_thresh,occupied_thresh,ok", [
    (0.75, 0.25, True), (0.5, 0.5, False), (0.25, 0.75, False), (1.0, 0.0, True), (1.25, 0.5, False),
    (0.75, -0.25, False),
])
def test_ternary_threshold_order(free_thresh, occupied_thresh, ok):
    # Rule: 0 <= occupied_thresh < free_thresh <= 1
    if ok:
        ternary_from_p_free(np.zeros((1, 1), np.float32), free_thresh=free_thresh, occupied_thresh=occupied_thresh)
    else:
        with pytest.raises(ValueError, match="occupied_thresh < free_thresh"):
            ternary_from_p_free(np.zeros((1, 1), np.float32), free_thresh=free_thresh,
                                occupied_thresh=occupied_thresh)


def test_counters_to_classes_end_to_end_at_the_edges():
    """The two rules together on the counts a sparse map is made of (defaults 0.55 / 0.50)."""
    visit = np.array([[1, 2, 4, 4, 0, 3]])
    occupied = np.array([[1, 1, 1, 2, 0, 0]])
    cells = ternary_from_p_free(free_probability(visit, occupied))
    assert cells.tolist() == [[OCCUPIED, UNKNOWN, FREE, UNKNOWN, UNKNOWN, FREE]]


# -- the height band ----------------------------------------------------------------------------------
# Rule (classify.height, PLAN "one height band"): below min → GROUND, [min, max] inclusive → OBSTACLE,
# above max or NaN → IGNORED.
@pytest.mark.parametrize("height,cls", [
    (0.0, GROUND),
    (0.25, OBSTACLE),   # exactly on the lower edge: in the band
    (0.5, OBSTACLE),
    (0.75, OBSTACLE),   # exactly on the upper edge: in the band
    (1.0, IGNORED),
    (-0.25, GROUND),
    (NAN, IGNORED),
])
def test_height_band_edges_are_inclusive(height, cls):
    got = height_band_classes(np.array([height]), min_obstacle_height=0.25, max_obstacle_height=0.75)
    assert got[0] == cls


def test_height_band_needs_min_below_max():
    with pytest.raises(ValueError, match="must be < max_obstacle_height"):
        height_band_classes(np.array([0.5]), min_obstacle_height=0.5, max_obstacle_height=0.5)


# -- the slope angle ------------------------------------------------------------------------------------
# Rule (classify.slope): an obstacle point is horizontal (→ ground) when theta < 90° - normal_thresh_deg.
@pytest.mark.parametrize("theta,cls", [
    (0.25, GROUND),
    (0.5, OBSTACLE),    # exactly at 90 - 89.5 = 0.5°: not horizontal (strict <)
    (0.75, OBSTACLE),
    (NAN, OBSTACLE),    # no normal: unchanged
])
def test_slope_threshold_is_strict(theta, cls):
    got = slope_classes(np.array([theta]), np.array([OBSTACLE], np.uint8), normal_thresh_deg=89.5)
    assert got[0] == cls


@pytest.mark.parametrize("height,cls", [(0.25, GROUND), (0.5, GROUND), (0.75, OBSTACLE)])
def test_slope_ground_tolerance_is_inclusive(height, cls):
    # Rule: with ground_tolerance, a horizontal point becomes ground only if height <= ground_tolerance
    got = slope_classes(np.array([0.0]), np.array([OBSTACLE], np.uint8), normal_thresh_deg=75.0,
                        heights=np.array([height]), ground_tolerance=0.5)
    assert got[0] == cls


def test_slope_leaves_other_classes():
    got = slope_classes(np.array([0.0, 0.0]), np.array([GROUND, IGNORED], np.uint8), normal_thresh_deg=75.0)
    assert got.tolist() == [GROUND, IGNORED]


# -- laser range limits ----------------------------------------------------------------------------------
def _scan(ranges: list[float], range_min: float = 0.25) -> LaserScans:
    r = np.array([ranges], np.float32)
    return LaserScans(np.zeros(1), np.zeros((1, 3)), yaw_rotations(np.zeros(1)), r, 0.0, 0.1, range_min, 10.0)


# Rule (grid.logodds / scan_beam_lengths): a finite range in [range_min, z_max) is a return; +inf and
# ranges >= z_max clear min(range, clear_range) without a return; NaN and ranges below range_min are skipped.
@pytest.mark.parametrize("r,length,hit", [
    (0.125, NAN, False),    # below range_min: skipped
    (0.25, 0.25, True),     # exactly range_min: a return
    (0.5, 0.5, True),
    (0.75, 0.5, False),     # exactly z_max: not a return; cleared for clear_range
    (1.0, 0.5, False),
    (math.inf, 0.5, False),  # no return: cleared for clear_range
    (NAN, NAN, False),
])
def test_scan_range_limits(r, length, hit):
    got_length, got_hit = scan_beam_lengths(_scan([r]), z_max=0.75, clear_range=0.5)
    assert bool(got_hit[0, 0]) is hit
    assert (np.isnan(got_length[0, 0]) if math.isnan(length) else got_length[0, 0] == length)


@pytest.mark.parametrize("r,clear_range,length", [(0.75, 1.0, 0.75), (2.0, 1.0, 1.0), (2.0, 0.0, NAN)])
def test_clear_range_caps_the_cleared_length(r, clear_range, length):
    # Rule: readings >= z_max clear min(range, clear_range); clear_range 0 clears nothing
    got, _ = scan_beam_lengths(_scan([r]), z_max=0.75, clear_range=clear_range)
    assert (np.isnan(got[0, 0]) if math.isnan(length) else got[0, 0] == length)


# -- depth → scan range limits -------------------------------------------------------------------------
# Rule (transform.depth_to_scan, depthimage_to_laserscan): each beam keeps the minimum range within
# [range_min, range_max] (inclusive); readings only beyond range_max make a no return (+inf) when
# far_as_no_return; nothing valid → NaN.
@pytest.mark.parametrize("depth_m,expected", [
    (0.125, NAN),       # only below range_min: nothing valid
    (0.25, 0.25),       # exactly range_min: kept
    (0.5, 0.5),
    (0.75, 0.75),       # exactly range_max: kept
    (1.0, math.inf),    # only beyond range_max: a no return
])
def test_depth_scan_range_limits_are_inclusive(depth_m, expected):
    depth = np.full((3, 3), depth_m * 1000.0, np.float32)  # the centre column has x = 0: range = depth
    ranges, _, _ = depth_rows_to_ranges(depth, fx=1.0, cx=1.0, cy=1.0, depth_scale=1000.0, range_min=0.25,
                                        range_max=0.75)
    got = ranges[1]
    assert (np.isnan(got) if math.isnan(expected) else got == np.float32(expected))


# -- crop and voxel bounds -------------------------------------------------------------------------------
def _cloud(points: np.ndarray) -> PointMap:
    n = len(points)
    return PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.asarray(points, np.float64),
                    np.zeros(n, np.uint8), np.zeros(n, np.int32), np.arange(n, dtype=np.int32))


# Rule (filter.crop): keep x_min <= x <= x_max, likewise y and z (inclusive bounds).
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("value,kept", [(0.0, False), (0.25, True), (0.5, True), (0.75, True), (1.0, False)])
def test_crop_bounds_are_inclusive(axis, value, kept):
    point = np.full(3, 0.5)
    point[axis] = value
    out, _ = crop(_cloud(point[None]), x_min=0.25, x_max=0.75, y_min=0.25, y_max=0.75, z_min=0.25, z_max=0.75)
    assert (len(out.points) == 1) is kept


@pytest.mark.parametrize("voxel_size,ok", [(0.25, True), (0.0, False), (-0.25, False)])
def test_voxel_size_must_be_positive(voxel_size, ok):
    cloud = _cloud(np.array([[0.0, 0.0, 0.0], [0.125, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    if not ok:
        with pytest.raises(ValueError, match="voxel_size must be > 0"):
            voxel_downsample(cloud, voxel_size)
        return
    out, _ = voxel_downsample(cloud, voxel_size)
    # 0 and 0.125 share the voxel [0, 0.25); 0.5 is two voxels on: two points remain
    assert len(out.points) == 2


# -- what the mutation run (docs/mutation.md) found untested --------------------------------------------
def test_p_free_is_clipped_to_zero_one_for_inconsistent_counts():
    # Rule (free_probability): p_free lies in [0, 1]; smoothed counters can hold occupied > visit or a
    # slightly negative occupied from float rounding, which must not give p_free < 0 or > 1.
    got = free_probability(np.array([[2.0, 2.0, 4.0]]), np.array([[3.0, -0.5, 1.0]]))
    assert got.tolist() == [[0.0, 1.0, 0.75]]


def test_p_free_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match=r"visit \(1, 2\) and occupied \(2, 1\) differ in shape"):
        free_probability(np.zeros((1, 2)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match=r"visit_thresh must be >= 0 \(got -1\)"):
        free_probability(np.zeros((1, 1)), np.zeros((1, 1)), visit_thresh=-1)


def test_classes_have_the_documented_dtypes():
    # ternary cells are int8 (nav_msgs/OccupancyGrid values), point classes uint8
    assert ternary_from_p_free(np.array([[0.75]], np.float32)).dtype == np.int8
    assert height_band_classes(np.array([0.5]), min_obstacle_height=0.25, max_obstacle_height=0.75).dtype == np.uint8


def test_height_reference_must_be_floor_or_sensor():
    from stages.classify.height import point_heights

    cloud = _cloud(np.array([[0.0, 0.0, 0.5]]))
    with pytest.raises(ValueError, match=r"height_reference must be 'floor' or 'sensor' \(got 'roof'\)"):
        point_heights(cloud, "roof")


@pytest.mark.parametrize("reference,expected", [("floor", [0.75, 1.0]), ("sensor", [-0.25, 0.0]), ("map", [0.5, 0.75])])
def test_reference_heights(reference, expected):
    # Rule: floor → z - floor_height; sensor → z - sensor_z; map → z
    got = reference_heights(np.array([0.5, 0.75]), height_reference=reference, floor_height=-0.25,
                            sensor_z=np.array([0.75, 0.75]))
    assert got.tolist() == expected


def test_reference_heights_names_a_bad_reference():
    with pytest.raises(ValueError, match=r"height_reference must be 'floor', 'sensor' or 'map' \(got 'roof'\)"):
        reference_heights(np.array([0.5]), height_reference="roof")


def test_class_counts():
    # four of each kind would hide a flipped comparison (== for !=), so the counts differ from the rest's
    assert class_counts(np.array([OBSTACLE, GROUND, GROUND] + [IGNORED] * 4, np.uint8)) == {
        "obstacle": 1, "ground": 2, "ignored": 4}

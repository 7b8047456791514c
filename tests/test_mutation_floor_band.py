"""The boundaries of ``stages.classify.floor_band`` (issue 16: the rules that decide a point's class, at
exactly representable values), written against its mutation run (docs/mutation.md)."""

from __future__ import annotations

import numpy as np
import pytest

from stages.classify.floor_band import (
    MIN_FLOOR_POINTS,
    camera_height,
    floor_band_classes,
    footprint_points,
    lone_points,
)
from stages.model import GROUND, IGNORED, OBSTACLE


def _floor_drops() -> np.ndarray:
    # 16 bins over 0 … 2.0 (the 99th percentile: 30 points at 2.0): bins of 0.125, the floor's bin
    # [1.0, 1.125) has the centre 1.0625 = 17/16; 10 and 20 points at exactly 1.0625 ± 25 % of it
    # (0.796875 and 1.328125, both exact in binary) sit on the edge of the floor share, 5 at 1.4 outside it.
    # Smoothed over the 5 bins centred on each, the floor's bin is the one maximum (630, its neighbours 610
    # and 625); a window off centre by one bin would peak one bin higher (635).
    return np.r_[np.full(600, 1.05), np.full(10, 0.796875), np.full(20, 1.328125), np.full(5, 1.4), np.full(30, 2.0)]


def test_camera_height_is_the_centre_of_the_mode_and_its_share_includes_the_25_percent_edge():
    # documented: the mode of a histogram smoothed over 5 bins; the share counts the drops within 25 %
    # of the height, the edge included: 630 of 665 (600 without the edge)
    height, share = camera_height(_floor_drops(), bins=16)
    assert height == 1.0625
    assert share == 630 / 665


def test_a_drop_of_zero_is_not_below_the_cameras():
    # points at the cameras' own height (drop 0) are not floor candidates: 49 below + 100 at 0 is too few
    drops = np.r_[np.full(MIN_FLOOR_POINTS - 1, 1.0), np.zeros(100), [np.nan]]
    with pytest.raises(ValueError, match=r"only 49 of the 149 observed points \(150 points\).*give 'camera_height'$"):
        camera_height(drops)
    assert camera_height(np.r_[np.full(MIN_FLOOR_POINTS, 1.0), np.zeros(100)])[0] > 0


# (drop, class) for a camera 2.0 above the floor, ground_below 0.25 (0.5 up), obstacle_up_to 1.5 (3.0 up)
BAND_EDGES = [
    (2.0, GROUND),     # on the floor
    (1.5 + 2**-20, GROUND),  # just below 0.5 up
    (1.5, OBSTACLE),   # exactly 0.5 up: the lower edge is an obstacle (below it: ground)
    (-1.0, OBSTACLE),  # exactly 3.0 up: the upper edge is inclusive
    (-1.0 - 2**-20, IGNORED),  # just above the band
    (np.nan, IGNORED),  # unobserved
]


def test_floor_band_edges():
    drops = np.array([d for d, _ in BAND_EDGES])
    cls = floor_band_classes(drops, 2.0, ground_below=0.25, obstacle_up_to=1.5)
    assert cls.dtype == np.uint8 and cls.tolist() == [c for _, c in BAND_EDGES]


def test_a_single_obstacle_point_is_lone_and_found_on_the_footprint():
    points = np.array([[0.2, 0.0, 1.0], [3.0, 0.0, 0.0]])
    classes = np.array([OBSTACLE, GROUND], np.uint8)
    assert lone_points(points, classes, 0.5).tolist() == [True, False]
    assert footprint_points(points, classes, np.zeros((1, 3)), 0.5).tolist() == [True, False]
    # a radius of 0 finds none, and no camera positions find none
    assert not lone_points(points, classes, 0.0).any()
    assert not footprint_points(points, classes, np.zeros((0, 3)), 0.5).any()

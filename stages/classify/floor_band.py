"""A height band measured in camera heights above the floor found under the cameras.

A monocular map has no metric scale, so a band in metres (or in SLAM units, tuned per run) does not
carry over from one run to the next. The camera's own height above the floor it moves on does: it is
found from the data (:func:`camera_height`, the most frequent drop of the points below their observing
cameras: the road under a car, the floor under a robot), and the band is given as fractions of it
(:func:`floor_band_classes`). :func:`lone_points` and :func:`footprint_points` are the two optional
clean-ups of the obstacle points, scaled the same way.
"""

from __future__ import annotations

import numpy as np

from ..model import GROUND, IGNORED, OBSTACLE, PointMap

#: fewer observed points below their cameras than this: no floor to find
MIN_FLOOR_POINTS = 50


def point_drops(cloud: PointMap) -> np.ndarray:
    """How far each point lies below the mean height of the cameras that observe it.

    Parameters
    ----------
    cloud : PointMap
        In the z-up ground frame.

    Returns
    -------
    (P,) float64
        Observing cameras' mean z minus the point's z, map units (positive below the cameras; NaN for
        an unobserved point).

    Examples
    --------
    >>> from stages.model import PointMap
    >>> cloud = PointMap(np.zeros(2), np.array([[0.0, 0, 1.5], [1.0, 0, 1.7]]), np.tile(np.eye(3), (2, 1, 1)),
    ...                  np.array([[2.0, 0, 0.1], [3.0, 0, 2.0]]), np.zeros(2, np.uint8),
    ...                  np.array([0, 1, 1], np.int32), np.array([0, 0, 1], np.int32))
    >>> point_drops(cloud).round(3).tolist()
    [1.5, -0.3]
    """
    return cloud.observer_mean(cloud.frame_position[:, 2]) - cloud.points[:, 2]


def camera_height(drops: np.ndarray, *, bins: int = 100) -> tuple[float, float]:
    """The cameras' height above the floor: the most frequent drop of the points below them.

    A camera that moves over a floor (a car's over the road, a robot's over a room's floor) sees that
    floor as the densest layer of points below it: the mode of the drops (a histogram of ``bins`` bins
    from 0 to the 99th percentile, smoothed over 5 bins). Walls, cars and trees spread their points
    over every height; the floor stacks them at one.

    Parameters
    ----------
    drops : (P,) float
        :func:`point_drops` (NaN and the points above the cameras are left out).
    bins : int
        Histogram bins.

    Returns
    -------
    height : float
        Map units.
    floor_share : float
        Share of the points below the cameras within 25 % of ``height`` of it (how clear the floor is).

    Raises
    ------
    ValueError
        When fewer than :data:`MIN_FLOOR_POINTS` observed points lie below the cameras.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> drops = np.r_[rng.normal(1.3, 0.02, 500), rng.uniform(-1.0, 1.3, 500)]  # floor 1.3 below + walls
    >>> height, share = camera_height(drops)
    >>> round(height, 1), share > 0.5
    (1.3, True)
    """
    drops = np.asarray(drops, np.float64)
    observed = np.isfinite(drops)
    below = drops[observed & (drops > 0)]
    if below.size < MIN_FLOOR_POINTS:
        raise ValueError(f"only {below.size} of the {int(observed.sum())} observed points ({drops.size} points) lie "
                         f"below the cameras (need {MIN_FLOOR_POINTS}): no floor to measure the camera height on; "
                         "give 'camera_height'")
    counts, edges = np.histogram(below, bins=bins, range=(0.0, float(np.percentile(below, 99))))
    smooth = np.convolve(counts, np.ones(5) / 5, mode="same")
    peak = int(np.argmax(smooth))
    height = float((edges[peak] + edges[peak + 1]) / 2)
    share = float(np.mean(np.abs(below - height) <= 0.25 * height))
    return height, share


def floor_band_classes(drops: np.ndarray, height: float, *, ground_below: float = 0.5,
                       obstacle_up_to: float = 2.0) -> np.ndarray:
    """Classify points by their height above the floor, in camera heights.

    A point's height above the floor is ``height - drop`` (the floor lies ``height`` below its observing
    cameras). Below ``ground_below × height`` → GROUND, up to ``obstacle_up_to × height`` (inclusive) →
    OBSTACLE, above it and unobserved (NaN) → IGNORED.

    Parameters
    ----------
    drops : (P,) float
        :func:`point_drops`.
    height : float
        Camera height above the floor (:func:`camera_height`), map units; > 0.
    ground_below, obstacle_up_to : float
        The band's bounds, in camera heights above the floor; ``0 <= ground_below < obstacle_up_to``.

    Returns
    -------
    (P,) uint8
        OBSTACLE, GROUND or IGNORED.

    Raises
    ------
    ValueError
        When ``height <= 0`` or the bounds are out of order.

    Examples
    --------
    Camera 1.6 above the floor: a floor point, a box 1 up, a point 4 up (above the band), an unobserved one:

    >>> floor_band_classes(np.array([1.6, 0.6, -2.4, np.nan]), 1.6)
    array([1, 0, 2, 2], dtype=uint8)
    """
    if not height > 0:
        raise ValueError(f"camera height must be > 0 (got {height})")
    if not 0 <= ground_below < obstacle_up_to:
        raise ValueError(f"need 0 <= ground_below ({ground_below}) < obstacle_up_to ({obstacle_up_to})")
    above = height - np.asarray(drops, np.float64)
    cls = np.full(above.shape, IGNORED, np.uint8)
    with np.errstate(invalid="ignore"):
        cls[above < ground_below * height] = GROUND
        cls[(above >= ground_below * height) & (above <= obstacle_up_to * height)] = OBSTACLE
    return cls


def lone_points(points: np.ndarray, classes: np.ndarray, radius: float) -> np.ndarray:
    """The obstacle points with no other obstacle point within ``radius`` (3D).

    A lone feature in a sparse monocular map is most often a bad triangulation; with visibility
    estimated from the keyframes' frustums, every keyframe behind it would count it as a hit.

    Parameters
    ----------
    points : (P, 3) float
    classes : (P,) uint8
    radius : float
        Map units; 0 finds none.

    Returns
    -------
    (P,) bool

    Examples
    --------
    >>> pts = np.array([[0.0, 0, 0], [0.1, 0, 0], [5.0, 0, 0], [9.0, 0, 0]])
    >>> lone_points(pts, np.array([0, 0, 0, 1], np.uint8), 0.5).tolist()
    [False, False, True, False]
    """
    lone = np.zeros(len(points), dtype=bool)
    obstacle = np.flatnonzero(classes == OBSTACLE)
    if radius <= 0 or obstacle.size == 0:
        return lone
    from scipy.spatial import cKDTree

    neighbours = cKDTree(points[obstacle]).query_ball_point(points[obstacle], radius, return_length=True)
    lone[obstacle[neighbours < 2]] = True  # each point finds itself
    return lone


def footprint_points(points: np.ndarray, classes: np.ndarray, frame_position: np.ndarray, radius: float
                     ) -> np.ndarray:
    """The obstacle points within ``radius`` of a camera's position in the ground plane.

    Where the vehicle carrying the camera was, nothing stood (at that time).

    Parameters
    ----------
    points : (P, 3) float
    classes : (P,) uint8
    frame_position : (F, 3) float
    radius : float
        Map units; 0 finds none.

    Returns
    -------
    (P,) bool

    Examples
    --------
    >>> pts = np.array([[0.2, 0, 1.0], [2.0, 0, 1.0]])
    >>> footprint_points(pts, np.zeros(2, np.uint8), np.zeros((1, 3)), 0.5).tolist()
    [True, False]
    """
    found = np.zeros(len(points), dtype=bool)
    obstacle = np.flatnonzero(classes == OBSTACLE)
    if radius <= 0 or obstacle.size == 0 or len(frame_position) == 0:
        return found
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(frame_position[:, :2]).query(points[obstacle, :2], distance_upper_bound=radius)
    found[obstacle[distance < radius]] = True
    return found

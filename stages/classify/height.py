"""The height band: points below it are ground, in it obstacles, above it ignored.

One rule serves every stage with a band (``classify.height``, ``load.rgbd``, ``load.rgbd_keypoints``
and the band method of ``transform.depth_to_scan``): :func:`height_band_classes`.
"""

from __future__ import annotations

import numpy as np

from ..model import GROUND, IGNORED, OBSTACLE, PointMap


def height_band_classes(height: np.ndarray, *, min_obstacle_height: float, max_obstacle_height: float
                        ) -> np.ndarray:
    """Classify heights by the robot's height band.

    Below ``min_obstacle_height`` → GROUND (free-floor evidence), from ``min_obstacle_height`` to
    ``max_obstacle_height`` (inclusive) → OBSTACLE, above ``max_obstacle_height`` and NaN (unobserved
    points) → IGNORED.

    Parameters
    ----------
    height : (N,) float
        Heights, in map units (metres for metric data), above the floor or relative to the sensor.
    min_obstacle_height, max_obstacle_height : float
        The band, in the heights' units; ``min_obstacle_height < max_obstacle_height``.

    Returns
    -------
    (N,) uint8
        :data:`~stages.model.OBSTACLE`, :data:`~stages.model.GROUND` or :data:`~stages.model.IGNORED`.

    Raises
    ------
    ValueError
        When ``min_obstacle_height >= max_obstacle_height``.

    Examples
    --------
    >>> height_band_classes(np.array([-0.1, 0.5, 2.5, np.nan]), min_obstacle_height=0.05,
    ...                     max_obstacle_height=2.0)
    array([1, 0, 2, 2], dtype=uint8)
    """
    if not min_obstacle_height < max_obstacle_height:
        raise ValueError(f"min_obstacle_height ({min_obstacle_height}) must be < max_obstacle_height "
                         f"({max_obstacle_height})")
    height = np.asarray(height)
    cls = np.full(height.shape, IGNORED, np.uint8)
    with np.errstate(invalid="ignore"):
        cls[height < min_obstacle_height] = GROUND
        cls[(height >= min_obstacle_height) & (height <= max_obstacle_height)] = OBSTACLE
    return cls


def point_heights(cloud: PointMap, height_reference: str) -> np.ndarray:
    """Heights of a z-up cloud's points, above the floor or relative to their observers.

    Parameters
    ----------
    cloud : PointMap
        In the z-up ground frame (after ``transform.ground_frame`` or ``transform.align_floor``).
    height_reference : {"floor", "sensor"}
        ``"floor"``: the point's z (the floor is z = 0); ``"sensor"``: z minus the mean z of the sensors
        of the frames that observe the point (NaN for an unobserved point).

    Returns
    -------
    (P,) float64
        Heights, in map units.

    Examples
    --------
    >>> from stages.model import PointMap
    >>> cloud = PointMap(np.zeros(1), np.array([[0.0, 0.0, 1.5]]), np.eye(3)[None],
    ...                  np.array([[1.0, 0.0, 0.25]]), np.zeros(1, np.uint8), np.zeros(1, np.int32),
    ...                  np.zeros(1, np.int32))
    >>> point_heights(cloud, "floor"), point_heights(cloud, "sensor")
    (array([0.25]), array([-1.25]))
    """
    if height_reference == "floor":
        return cloud.points[:, 2].copy()
    if height_reference == "sensor":
        return cloud.points[:, 2] - cloud.observer_mean(cloud.frame_position[:, 2])
    raise ValueError(f"height_reference must be 'floor' or 'sensor' (got {height_reference!r})")


def reference_heights(z: np.ndarray, *, height_reference: str, floor_height: float | None = None,
                      sensor_z: np.ndarray | float | None = None) -> np.ndarray:
    """Heights of map z values above the floor, relative to the sensor, or the map z itself.

    Parameters
    ----------
    z : (N,) float
        Map z of the points, metres.
    height_reference : {"floor", "sensor", "map"}
        ``"floor"``: ``z - floor_height``; ``"sensor"``: ``z - sensor_z``; ``"map"``: ``z``.
    floor_height : float, optional
        Map z of the floor, metres (``"floor"``).
    sensor_z : (N,) float or float, optional
        Map z of the sensor that observed each point, metres (``"sensor"``).

    Returns
    -------
    (N,) float64
        Heights, metres.

    Examples
    --------
    >>> reference_heights(np.array([0.5, 1.0]), height_reference="floor", floor_height=-1.0)
    array([1.5, 2. ])
    """
    if height_reference == "floor":
        return z - floor_height
    if height_reference == "sensor":
        return z - sensor_z
    if height_reference == "map":
        return z
    raise ValueError(f"height_reference must be 'floor', 'sensor' or 'map' (got {height_reference!r})")


def class_counts(classes: np.ndarray) -> dict:
    """Count the points of each class.

    Parameters
    ----------
    classes : (N,) uint8
        Point classes.

    Returns
    -------
    dict
        ``obstacle``, ``ground`` and ``ignored``: numbers of points.

    Examples
    --------
    >>> class_counts(np.array([0, 1, 1, 2], np.uint8))
    {'obstacle': 1, 'ground': 2, 'ignored': 1}
    """
    return {"obstacle": int((classes == OBSTACLE).sum()), "ground": int((classes == GROUND).sum()),
            "ignored": int((classes == IGNORED).sum())}

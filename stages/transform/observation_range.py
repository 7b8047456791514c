"""How far a frame sees: the distances of a cloud's observations, a default ``max_range`` from them, and
the cut that drops the farther observations (a monocular map's scale is arbitrary, so a fixed default
in its units means nothing: the data give it).

Lengths given in metres are turned into map units with :func:`lengths_in_map_units`, which refuses when
the map's metric scale is unknown.
"""

from __future__ import annotations

import numpy as np

from ..model import PointMap

#: a high percentile of the keyframe-to-point distances (``load.orbslam``'s ``range_percentile`` is 100 by
#: default: on KITTI 00 a cut at the 95th or the 99th percentile leaves less of the driven path free)
DEFAULT_PERCENTILE = 95.0


def metres_per_unit(cloud: PointMap) -> float | None:
    """The cloud's metric scale: 1 for metric data (units ``m``), else its ``scale`` (None: unknown).

    Parameters
    ----------
    cloud : PointMap

    Returns
    -------
    float or None

    Examples
    --------
    >>> cloud = PointMap(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, np.uint8),
    ...                  np.zeros(0, np.int32), np.zeros(0, np.int32), units="slam")
    >>> metres_per_unit(cloud), metres_per_unit(cloud.replace(scale=16.0)), metres_per_unit(cloud.replace(units="m"))
    (None, 16.0, 1.0)
    """
    return 1.0 if cloud.units == "m" else cloud.scale


def observation_distances(cloud: PointMap) -> np.ndarray:
    """The distance from the observing frame to the point, for every observation.

    Parameters
    ----------
    cloud : PointMap

    Returns
    -------
    (E,) float64
        In the cloud's units.

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[3.0, 4, 0], [0, 0, 1]]),
    ...                  np.zeros(2, np.uint8), np.array([0, 0], np.int32), np.array([0, 1], np.int32))
    >>> observation_distances(cloud).tolist()
    [5.0, 1.0]
    """
    with np.errstate(over="ignore", invalid="ignore"):  # a point at 1e308 is inf away; the grid refuses it later
        return np.linalg.norm(cloud.points[cloud.obs_point] - cloud.frame_position[cloud.obs_frame], axis=1)


def percentile_range(cloud: PointMap, percentile: float = DEFAULT_PERCENTILE, *,
                     distances: np.ndarray | None = None) -> float:
    """The default ``max_range`` of a cloud with observations: a high percentile of their distances.

    Parameters
    ----------
    cloud : PointMap
        With at least one observation.
    percentile : float
        In (0, 100].
    distances : np.ndarray, optional
        The cloud's :func:`observation_distances`, when already computed.

    Returns
    -------
    float
        In the cloud's units (NumPy's linear interpolation between observations).

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.c_[np.arange(1.0, 21), np.zeros((20, 2))],
    ...                  np.zeros(20, np.uint8), np.zeros(20, np.int32), np.arange(20, dtype=np.int32))
    >>> percentile_range(cloud)          # distances 1 ... 20
    19.05
    """
    if not 0 < percentile <= 100:
        raise ValueError(f"percentile must be in (0, 100] (got {percentile})")
    if cloud.n_observations == 0:
        raise ValueError("the cloud has no observations: cannot derive max_range; give 'max_range'")
    distances = observation_distances(cloud) if distances is None else distances
    far = ~np.isfinite(distances)  # a point near 1e308: its percentile would be inf or NaN, and no grid holds it
    if far.any():
        point = cloud.points[cloud.obs_point[np.argmax(far)]]
        raise ValueError(f"{int(far.sum())} observation(s) lie at no finite distance from their frame (a map "
                         f"point at ({', '.join(f'{v:.6g}' for v in point)})): no grid can hold it")
    if percentile == 100:  # the default: np.percentile's value at 100 is the largest distance, without its sort
        return float(distances.max())
    return float(np.percentile(distances, percentile))


def limit_range(cloud: PointMap, max_range: float, *, distances: np.ndarray | None = None) -> tuple[PointMap, int]:
    """The cloud without the observations farther than ``max_range`` from their frame.

    Points keep their place (a point left without observers casts no ray).

    Parameters
    ----------
    cloud : PointMap
    max_range : float
        In the cloud's units, > 0.
    distances : np.ndarray, optional
        The cloud's :func:`observation_distances`, when already computed.

    Returns
    -------
    cloud : PointMap
    dropped : int
        Observations removed.

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[3.0, 4, 0], [0, 0, 1]]),
    ...                  np.zeros(2, np.uint8), np.array([0, 0], np.int32), np.array([0, 1], np.int32))
    >>> near, dropped = limit_range(cloud, 2.0)
    >>> near.obs_point.tolist(), dropped, near.n_points
    ([1], 1, 2)
    """
    if not max_range > 0:
        raise ValueError(f"max_range must be > 0 (got {max_range})")
    keep = (observation_distances(cloud) if distances is None else distances) <= max_range
    dropped = int((~keep).sum())
    if dropped == 0:
        return cloud, 0
    return cloud.replace(obs_frame=cloud.obs_frame[keep], obs_point=cloud.obs_point[keep]), dropped


def lengths_in_map_units(lengths: dict[str, float | None], *, units: str, metres_per_unit: float | None,
                         context: str = "") -> dict[str, float | None]:
    """Params with a metric meaning, in the map's units.

    Parameters
    ----------
    lengths : dict
        Param name → value (None passes through).
    units : {"map", "m"}
        What the values are in: ``map``, the map's own units (returned as they are); ``m``, metres,
        divided by ``metres_per_unit``.
    metres_per_unit : float or None
        The map's metric scale (:func:`metres_per_unit`, or a grid's ``geometry.metres_per_unit``); None: unknown.
    context : str
        How to get a scale, for the error message.

    Returns
    -------
    dict

    Raises
    ------
    ValueError
        ``units="m"`` on a map whose scale is unknown (a monocular map in SLAM units): metres are never
        used as SLAM units silently.

    Examples
    --------
    >>> lengths_in_map_units({"robot_radius": 0.3}, units="m", metres_per_unit=15.0)
    {'robot_radius': 0.02}
    >>> lengths_in_map_units({"robot_radius": 0.3}, units="map", metres_per_unit=None)
    {'robot_radius': 0.3}
    """
    if units == "map":
        return dict(lengths)
    if units != "m":
        raise ValueError(f"unknown length units {units!r} (expected 'map' or 'm')")
    if metres_per_unit is None or not metres_per_unit > 0:
        names = ", ".join(f"'{k}'" for k in lengths)
        raise ValueError(f"{names} given in metres (length_units: m), but the map's metric scale is unknown (a "
                         f"monocular map in SLAM units){context}; or give them in map units (length_units: map)")
    return {k: None if v is None else v / metres_per_unit for k, v in lengths.items()}

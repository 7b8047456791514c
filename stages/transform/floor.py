"""The floor: its plane (Open3D RANSAC), a cloud levelled on it, or its height from a height histogram."""

from __future__ import annotations

import numpy as np

from ..model import PointMap
from .frames import apply_rigid, basis_from_up, rotation_between, up_axis_basis


def find_floor(points: np.ndarray, *, up: tuple[float, float, float] = (0.0, 0.0, 1.0),
               distance_threshold: float = 0.02, max_tilt_deg: float = 20.0, min_inlier_ratio: float = 0.05,
               below: float | None = None,
               attempts: int = 6, num_iterations: int = 1000, seed: int = 0) -> dict | None:
    """Find the floor: the lowest plausible plane among Open3D RANSAC planes (``segment_plane``).

    Planes are peeled off one after another (at most ``attempts``); a plane is plausible when its
    normal is within ``max_tilt_deg`` of ``up``, it holds at least ``min_inlier_ratio`` of all points
    and, when ``below`` is given, it lies below that height along ``up`` (the sensors are above the
    floor). Of the plausible planes the lowest wins (a table top is a smaller, higher plane).

    Parameters
    ----------
    points : (N, 3) float
        The cloud, in map units.
    up : (3,) float
        The up direction the tilt is measured from.
    distance_threshold : float
        RANSAC inlier distance to the plane, map units.
    max_tilt_deg : float
        Largest angle between a plausible floor's normal and ``up``, degrees.
    min_inlier_ratio : float
        Smallest share of all points a plausible floor holds.
    below : float, optional
        A plausible floor lies below this height along ``up`` (map units).
    attempts : int
        Planes peeled off at most.
    num_iterations : int
        RANSAC iterations per plane.
    seed : int
        Open3D's random seed (results are reproducible).

    Returns
    -------
    dict or None
        ``normal`` (unit, pointing up), ``offset`` (plane ``normal · p + offset = 0``), ``height`` (the
        plane's height along ``normal``), ``inlier_ratio``, ``tilt_deg`` (angle from ``up``),
        ``inliers`` (indices); None if no plane is plausible.

    Examples
    --------
    A 4 × 4 table top at 0.7 is the first (largest) plane, but the 3 × 3 floor at −1 is lower and wins:

    >>> table = np.array([[x, y, 0.7] for x in range(4) for y in range(4)])
    >>> floor = np.array([[x, y, -1.0] for x in range(3) for y in range(3)])
    >>> plane = find_floor(np.vstack([table, floor]), min_inlier_ratio=0.2)
    >>> round(float(plane["height"]), 6), (plane["normal"].round(6) + 0.0).tolist(), plane["inliers"].tolist()
    (-1.0, [0.0, 0.0, 1.0], [16, 17, 18, 19, 20, 21, 22, 23, 24])
    """
    import open3d as o3d

    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    n_total = len(points)
    if n_total < 3:
        return None
    o3d.utility.random.seed(seed)
    remaining = np.arange(n_total)
    best = None
    for _ in range(attempts):
        if remaining.size < max(3, int(min_inlier_ratio * n_total)):
            break
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[remaining]))
        plane, inliers = pcd.segment_plane(distance_threshold, 3, num_iterations)
        inliers = remaining[np.asarray(inliers, np.int64)]
        normal, offset = np.asarray(plane[:3], np.float64), float(plane[3])
        scale = np.linalg.norm(normal)
        normal, offset = normal / scale, offset / scale
        if normal @ up < 0:
            normal, offset = -normal, -offset
        tilt = float(np.degrees(np.arccos(np.clip(normal @ up, -1.0, 1.0))))
        ratio = inliers.size / n_total
        height = -offset
        plausible = tilt <= max_tilt_deg and ratio >= min_inlier_ratio and (below is None or height < below)
        if plausible and (best is None or height < best["height"]):
            best = {"normal": normal, "offset": offset, "height": height, "inlier_ratio": ratio,
                    "tilt_deg": tilt, "inliers": inliers}
        remaining = np.setdiff1d(remaining, inliers, assume_unique=True)
    return best


def _level_basis(cloud: PointMap, method: str, up: str | None, gravity: np.ndarray | None) -> np.ndarray:
    """Return the basis that turns the cloud's up (its axis, or −gravity) into +z."""
    if method == "gravity":
        if gravity is None:
            raise ValueError("method 'gravity' needs 'gravity' (the world's gravity vector, pointing down)")
        g = np.asarray(gravity, np.float64)
        return basis_from_up(-g / np.linalg.norm(g))
    if method not in ("ransac", "axis"):
        raise ValueError(f"method must be 'ransac', 'gravity' or 'axis' (got {method!r})")
    return up_axis_basis(cloud.up if up is None else up)


def align_floor(cloud: PointMap, *, method: str = "ransac", up: str | None = None,
                gravity: np.ndarray | None = None, find_height: bool = True, distance_threshold: float = 0.02,
                max_tilt_deg: float = 20.0, min_inlier_ratio: float = 0.05, num_iterations: int = 1000,
                seed: int = 0, on_failure: str = "error") -> tuple[PointMap, dict]:
    """Rotate and translate ``cloud`` so that up is +z and the floor is at z = 0.

    Parameters
    ----------
    cloud : PointMap
        Any cloud with at least 3 points.
    method : {"ransac", "gravity", "axis"}
        ``ransac``: level the cloud on the floor plane found by :func:`find_floor` (checked against the
        up axis); ``gravity``: up = −``gravity``; ``axis``: up = the axis ``up``.
    up : str, optional
        The up axis (``axis``) or the hint the RANSAC tilt is checked against; default: the cloud's.
    gravity : (3,) float, optional
        ``gravity`` method: the world's gravity vector, pointing down.
    find_height : bool
        ``gravity`` / ``axis``: also find the floor height with RANSAC (a level plane, within 5°).
    distance_threshold, max_tilt_deg, min_inlier_ratio, num_iterations, seed
        As :func:`find_floor` (map units, degrees).
    on_failure : {"error", "axis"}
        No plausible floor: raise ValueError, or keep the up axis alone (floor height 0).

    Returns
    -------
    cloud : PointMap
        Levelled (``up="+z"``), floor at z = 0 when one was found.
    report : dict
        ``method``; with a floor: ``plane`` (its ``a b c d`` in the input frame), ``inlier_ratio``,
        ``tilt_corrected_deg``, ``floor_height`` (map units); without one: ``fallback``.

    Examples
    --------
    The floor at z = −1 moves to 0, and the table and the sensor with it:

    >>> table = np.array([[x, y, 0.7] for x in range(4) for y in range(4)])
    >>> points = np.vstack([table, [[x, y, -1.0] for x in range(3) for y in range(3)]])
    >>> cloud = PointMap(np.zeros(1), np.array([[0.0, 0, 1.5]]), np.eye(3)[None], points,
    ...                  np.zeros(len(points), np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> levelled, report = align_floor(cloud, min_inlier_ratio=0.2)
    >>> float(report["floor_height"]), levelled.points[0].round(6).tolist(), levelled.frame_position.round(6).tolist()
    (-1.0, [0.0, 0.0, 1.7], [[0.0, 0.0, 2.5]])
    """
    if on_failure not in ("error", "axis"):
        raise ValueError(f"on_failure must be 'error' or 'axis' (got {on_failure!r})")
    basis = _level_basis(cloud, method, up, gravity)
    levelled = apply_rigid(cloud, basis, np.zeros(3))
    report: dict = {"method": method}
    if not (method == "ransac" or find_height):
        return levelled.replace(up="+z"), report
    sensors_z = float(np.median(levelled.frame_position[:, 2])) if cloud.n_frames else None
    # gravity / axis already give the orientation: the floor found for the height must be level
    max_tilt = max_tilt_deg if method == "ransac" else 5.0
    floor = find_floor(levelled.points, distance_threshold=distance_threshold, max_tilt_deg=max_tilt,
                       min_inlier_ratio=min_inlier_ratio, below=sensors_z, num_iterations=num_iterations,
                       seed=seed)
    if floor is None:
        if on_failure == "error":
            raise ValueError(f"no plausible floor plane: none within {max_tilt}° of up holding "
                             f">= {min_inlier_ratio:.0%} of the points below the sensors; set "
                             "on_failure: axis to keep the up axis alone, or use method: gravity")
        report.update(fallback="axis", floor_height=0.0)
        return levelled.replace(up="+z"), report
    # only the RANSAC method trusts the plane's orientation; gravity/axis take its height only
    ransac = method == "ransac"
    rotation = rotation_between(floor["normal"], [0.0, 0.0, 1.0]) if ransac else np.eye(3)
    height = floor["height"] if ransac else float(np.median(levelled.points[floor["inliers"], 2]))
    aligned = apply_rigid(levelled, rotation, np.array([0.0, 0.0, -height]))
    normal_in = basis.T @ floor["normal"]
    report.update(plane=[round(float(v), 6) for v in (*normal_in, floor["offset"])],
                  inlier_ratio=round(floor["inlier_ratio"], 4),
                  tilt_corrected_deg=round(floor["tilt_deg"] if ransac else 0.0, 3),
                  floor_height=round(height, 4))
    return aligned.replace(up="+z"), report


def estimate_floor_height(z: np.ndarray, *, bin_size: float = 0.02, min_share: float = 0.01) -> float:
    """Height of the floor from the heights of the points.

    The floor is the lowest ``bin_size`` height level holding at least ``min_share`` of the points
    (isolated noise below the floor holds far less), refined to the median height of the points within
    one bin of it.

    Parameters
    ----------
    z : (N,) float
        Heights along the map's up axis, metres (non-finite values are skipped).
    bin_size : float
        Height of a level, metres.
    min_share : float
        Smallest share of the points a floor level holds.

    Returns
    -------
    float
        The floor's height, metres.

    Raises
    ------
    ValueError
        When no level is dense enough (give the floor height explicitly then).

    Examples
    --------
    >>> round(estimate_floor_height(np.r_[np.full(50, -1.5), np.linspace(-1.4, 1.0, 50), -3.0]), 6)
    -1.5
    """
    z = np.asarray(z, np.float64)
    z = z[np.isfinite(z)]
    if z.size == 0:
        raise ValueError("no points to find the floor height from")
    lo = np.floor(z.min() / bin_size) * bin_size
    counts = np.bincount(((z - lo) / bin_size).astype(np.int64))
    dense = np.flatnonzero(counts >= max(1.0, min_share * z.size))
    if dense.size == 0:
        raise ValueError(f"no height level of {bin_size} m holds {min_share:.0%} of the points")
    centre = lo + (dense[0] + 0.5) * bin_size
    near = z[np.abs(z - centre) <= bin_size]
    return float(np.median(near))

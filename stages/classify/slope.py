"""Surface slope: obstacle points on horizontal surfaces (floor, table tops) become ground.

Normals come from Open3D (``estimate_normals``, KD-tree search) on the whole map or within each
frame's visible points.
"""

from __future__ import annotations

import numpy as np

from ..model import GROUND, OBSTACLE, PointMap
from ..progress import ProgressCallback, tracked


def _search_param(radius: float | None, max_nn: int):
    import open3d as o3d

    if radius is None:
        return o3d.geometry.KDTreeSearchParamKNN(max_nn)
    return o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn)


def slope_angles(points: np.ndarray, *, up: tuple[float, float, float] = (0.0, 0.0, 1.0),
                 radius: float | None = None, max_nn: int = 20) -> np.ndarray:
    """Angle between each point's surface normal and ``up``, folded to [0°, 90°].

    Normals come from Open3D ``estimate_normals`` with a KD-tree search: hybrid (``radius``, at most
    ``max_nn`` neighbours) or, with ``radius=None``, the ``max_nn`` nearest neighbours. A normal's sign
    is arbitrary, so the angle is folded: 0° is a horizontal surface (floor, table top), 90° a vertical
    one (wall).

    Parameters
    ----------
    points : (N, 3) float
        Point positions, in map units.
    up : (3,) float
        The up direction (need not be unit length).
    radius : float, optional
        Hybrid search radius, in map units; None: k-nearest-neighbour search.
    max_nn : int
        Neighbours (hybrid: at most; knn: exactly).

    Returns
    -------
    (N,) float64
        Angles, degrees in [0, 90]; all NaN for < 3 points, and NaN where a normal is not finite or not
        unit length. A point with fewer than 3 neighbours gets no NaN: Open3D's exact solver gives it
        (1, 0, 0), 90° for ``up`` = +z, so :func:`slope_classes` leaves it an obstacle.

    Examples
    --------
    A 3x3 patch of floor is horizontal (0°), the same patch stood up as a wall vertical (90°):

    >>> floor = np.array([[x, y, 0.0] for x in range(3) for y in range(3)])
    >>> slope_angles(floor, max_nn=4).round(1).tolist()
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    >>> slope_angles(floor[:, [0, 2, 1]], max_nn=4).round(1).tolist()
    [90.0, 90.0, 90.0, 90.0, 90.0, 90.0, 90.0, 90.0, 90.0]
    """
    import open3d as o3d

    points = np.asarray(points, np.float64)
    if len(points) < 3:
        return np.full(len(points), np.nan)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(_search_param(radius, max_nn), fast_normal_computation=False)
    normals = np.asarray(pcd.normals)
    up = np.asarray(up, np.float64)
    up = up / np.linalg.norm(up)
    cos = np.abs(normals @ up)
    theta = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    theta[~np.isfinite(normals).all(axis=1) | (np.linalg.norm(normals, axis=1) < 0.5)] = np.nan
    return theta


def slope_classes(theta: np.ndarray, classes: np.ndarray, *, normal_thresh_deg: float,
                  heights: np.ndarray | None = None, ground_tolerance: float | None = None) -> np.ndarray:
    """Turn obstacle points on horizontal surfaces near the floor into ground.

    An obstacle point is horizontal when ``theta < 90° - normal_thresh_deg`` (the source system's
    test); other classes, and points with a NaN angle, stay as they are. With ``ground_tolerance``, a
    horizontal point becomes ground only if its height above the floor is at most ``ground_tolerance``:
    a table top inside the band stays an obstacle (a point above the band was already ignored).

    Parameters
    ----------
    theta : (N,) float
        Slope angles, degrees (:func:`slope_angles`).
    classes : (N,) uint8
        The points' classes.
    normal_thresh_deg : float
        Degrees; 75 makes anything within 15° of horizontal ground.
    heights : (N,) float, optional
        Heights above the floor (needed with ``ground_tolerance``).
    ground_tolerance : float, optional
        Highest height of a ground point (None: any height, the source system's rule).

    Returns
    -------
    (N,) uint8
        The new classes (a copy).

    Examples
    --------
    >>> slope_classes(np.array([5.0, 80.0, 5.0, np.nan]), np.array([0, 0, 2, 0], np.uint8),
    ...               normal_thresh_deg=75.0)
    array([1, 0, 2, 0], dtype=uint8)
    >>> slope_classes(np.array([5.0, 5.0]), np.array([0, 0], np.uint8), normal_thresh_deg=75.0,
    ...               heights=np.array([0.02, 0.75]), ground_tolerance=0.05)
    array([1, 0], dtype=uint8)
    """
    out = classes.copy()
    with np.errstate(invalid="ignore"):
        horizontal = theta < 90.0 - normal_thresh_deg
        if ground_tolerance is not None:
            if heights is None or len(heights) != len(theta):
                raise ValueError("ground_tolerance needs the points' heights above the floor")
            horizontal &= heights <= ground_tolerance
    out[horizontal & (classes == OBSTACLE)] = GROUND
    return out


def per_frame_slope_angles(cloud: PointMap, *, radius: float | None, max_nn: int, min_points: int = 10,
                           progress: ProgressCallback | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Slope angles estimated within each frame's visible points, as each frame would see them.

    Parameters
    ----------
    cloud : PointMap
        z-up cloud with its observation links.
    radius, max_nn
        The normals' search, as :func:`slope_angles` (map units).
    min_points : int
        Frames seeing fewer points abstain.
    progress : ProgressCallback, optional
        Told after each frame.

    Returns
    -------
    theta_sum : (P,) float64
        Per point, the sum of the angles (degrees) the frames that observe it found.
    votes : (P,) int64
        Per point, how many frames found an angle.

    Examples
    --------
    Two frames both see the same 3x3 wall (90° each); a third sees only 2 of its points and abstains:

    >>> from stages.model import PointMap
    >>> wall = np.array([[x, 0.0, z] for x in range(3) for z in range(3)])
    >>> obs_frame = np.repeat(np.arange(3, dtype=np.int32), [9, 9, 2])
    >>> obs_point = np.r_[np.arange(9), np.arange(9), [0, 1]].astype(np.int32)
    >>> cloud = PointMap(np.zeros(3), np.zeros((3, 3)), np.repeat(np.eye(3)[None], 3, 0), wall,
    ...                  np.zeros(9, np.uint8), obs_frame, obs_point)
    >>> theta_sum, votes = per_frame_slope_angles(cloud, radius=None, max_nn=4, min_points=3)
    >>> theta_sum.round(1).tolist()[:2], votes.tolist()
    ([180.0, 180.0], [2, 2, 2, 2, 2, 2, 2, 2, 2])
    """
    indptr = cloud.frame_indptr()
    theta_sum = np.zeros(cloud.n_points)
    votes = np.zeros(cloud.n_points, np.int64)
    for f in tracked(range(cloud.n_frames), total=cloud.n_frames, description="normals per keyframe",
                     progress=progress):
        idx = cloud.obs_point[indptr[f]:indptr[f + 1]]
        if idx.size < min_points:
            continue
        theta = slope_angles(cloud.points[idx], radius=radius, max_nn=max_nn)
        ok = np.isfinite(theta)
        np.add.at(theta_sum, idx[ok], theta[ok])
        np.add.at(votes, idx[ok], 1)
    return theta_sum, votes


def mean_slope_angles(theta_sum: np.ndarray, votes: np.ndarray) -> np.ndarray:
    """Mean of the per-frame angles of :func:`per_frame_slope_angles`.

    Parameters
    ----------
    theta_sum : (P,) float
        Sums of angles, degrees.
    votes : (P,) int
        Number of angles summed.

    Returns
    -------
    (P,) float64
        Mean angle, degrees; NaN where no frame voted.

    Examples
    --------
    >>> mean_slope_angles(np.array([30.0, 0.0]), np.array([2, 0]))
    array([15., nan])
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(votes > 0, theta_sum / np.maximum(votes, 1), np.nan)

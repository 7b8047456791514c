"""Open3D voxel down-sampling, crop boxes and outlier removal on a PointMap, keeping its links."""

from __future__ import annotations

import numpy as np

from ..model import PointMap


def _o3d_cloud(points: np.ndarray):
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, np.float64)))


def _counts(before: PointMap, after: PointMap) -> dict:
    return {"points_before": before.n_points, "points_after": after.n_points}


def voxel_downsample(cloud: PointMap, voxel_size: float) -> tuple[PointMap, dict]:
    """Merge the points of each voxel into their centroid (Open3D ``voxel_down_sample_and_trace``).

    A merged point is observed by the union of its members' observers; its class is the lowest class
    code among its members (an obstacle member keeps the voxel an obstacle).

    Parameters
    ----------
    cloud : PointMap
        The cloud to thin out.
    voxel_size : float
        Edge of the voxel cubes, in the cloud's units; > 0.

    Returns
    -------
    cloud : PointMap
        One point per occupied voxel.
    report : dict
        ``points_before``, ``points_after``.

    Examples
    --------
    Two points share the voxel [0, 1)²: they merge into their centroid, with the lower class (0, obstacle);
    the third point is alone in its voxel:

    >>> from stages.model import PointMap
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None],
    ...                  np.array([[0.1, 0.1, 0.0], [0.2, 0.2, 0.0], [1.5, 0.5, 0.0]]), np.array([0, 2, 2], np.uint8),
    ...                  np.zeros(3, np.int32), np.arange(3, dtype=np.int32))
    >>> down, report = voxel_downsample(cloud, 1.0)
    >>> sorted(zip(down.points.round(2).tolist(), down.point_class.tolist())), report
    ([([0.15, 0.15, 0.0], 0), ([1.5, 0.5, 0.0], 2)], {'points_before': 3, 'points_after': 2})
    """
    if voxel_size <= 0:
        raise ValueError(f"voxel_size must be > 0 (got {voxel_size})")
    if cloud.n_points == 0:
        return cloud, {"points_before": 0, "points_after": 0}
    pcd = _o3d_cloud(cloud.points)
    lo, hi = pcd.get_min_bound() - voxel_size, pcd.get_max_bound() + voxel_size
    if np.max(hi - lo) / voxel_size > 2**31 - 1:  # Open3D's voxel index is a 32-bit int
        raise ValueError(f"voxel_size {voxel_size} is too small for a cloud {np.max(hi - lo):.3g} units across")
    down, _, members = pcd.voxel_down_sample_and_trace(voxel_size, lo, hi, False)
    old_to_new = np.full(cloud.n_points, -1, np.int64)
    lengths = np.array([len(m) for m in members], np.int64)  # one entry per voxel, not per point
    flat = np.concatenate([np.asarray(m, np.int64) for m in members]) if members else np.zeros(0, np.int64)
    voxel_of_member = np.repeat(np.arange(len(members)), lengths)
    old_to_new[flat] = voxel_of_member
    merged_class = np.full(len(members), 255, np.int64)
    np.minimum.at(merged_class, voxel_of_member, cloud.point_class[flat].astype(np.int64))
    out = cloud.merge_points(old_to_new, np.asarray(down.points), merged_class.astype(np.uint8))
    return out, _counts(cloud, out)


def crop(cloud: PointMap, *, x_min: float = -np.inf, x_max: float = np.inf, y_min: float = -np.inf,
         y_max: float = np.inf, z_min: float = -np.inf, z_max: float = np.inf) -> tuple[PointMap, dict]:
    """Keep the points inside an axis-aligned box of the (z-up) map frame.

    Parameters
    ----------
    cloud : PointMap
        In the z-up ground frame.
    x_min, x_max, y_min, y_max, z_min, z_max : float
        The box, inclusive, in map units (unbounded by default).

    Returns
    -------
    cloud : PointMap
        The points inside the box, with their observations.
    report : dict
        ``points_before``, ``points_after``.

    Examples
    --------
    The bounds are inclusive:

    >>> from stages.model import PointMap
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None],
    ...                  np.array([[0.25, 0.0, 0.0], [0.75, 0.0, 0.0], [1.0, 0.0, 0.0]]), np.zeros(3, np.uint8),
    ...                  np.zeros(3, np.int32), np.arange(3, dtype=np.int32))
    >>> kept, report = crop(cloud, x_min=0.25, x_max=0.75)
    >>> kept.points[:, 0].tolist(), report
    ([0.25, 0.75], {'points_before': 3, 'points_after': 2})
    """
    p = cloud.points
    keep = ((p[:, 0] >= x_min) & (p[:, 0] <= x_max) & (p[:, 1] >= y_min) & (p[:, 1] <= y_max)
            & (p[:, 2] >= z_min) & (p[:, 2] <= z_max))
    out = cloud.select_points(keep)
    return out, _counts(cloud, out)


def remove_outliers(cloud: PointMap, *, method: str = "statistical", nb_neighbors: int = 20,
                    std_ratio: float = 2.0, nb_points: int = 5, radius: float = 0.5) -> tuple[PointMap, dict]:
    """Drop isolated points with Open3D.

    Parameters
    ----------
    cloud : PointMap
        The cloud to clean.
    method : {"statistical", "radius", "both"}
        ``statistical``: drop a point whose mean distance to its ``nb_neighbors`` nearest neighbours
        exceeds the cloud's mean by more than ``std_ratio`` standard deviations. ``radius``: drop a point
        with fewer than ``nb_points`` neighbours within ``radius``. ``both``: statistical, then radius.
    nb_neighbors : int
        Statistical: neighbours of the mean distance.
    std_ratio : float
        Statistical: allowed standard deviations above the mean.
    nb_points : int
        Radius: neighbours needed.
    radius : float
        Radius: search radius, in map units.

    Returns
    -------
    cloud : PointMap
        The points kept, with their observations.
    report : dict
        ``points_before``, ``points_after``.

    Examples
    --------
    With ``radius`` 0.5 and 2 neighbours needed, the three close points stay and the far one goes:

    >>> from stages.model import PointMap
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None],
    ...                  np.array([[0.0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [5, 5, 5]]), np.zeros(4, np.uint8),
    ...                  np.zeros(4, np.int32), np.arange(4, dtype=np.int32))
    >>> kept, report = remove_outliers(cloud, method="radius", nb_points=2, radius=0.5)
    >>> kept.points.tolist(), report
    ([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]], {'points_before': 4, 'points_after': 3})
    """
    if method not in ("statistical", "radius", "both"):
        raise ValueError(f"method must be 'statistical', 'radius' or 'both' (got {method!r})")
    keep = np.arange(cloud.n_points)
    if cloud.n_points == 0:
        return cloud, {"points_before": 0, "points_after": 0}
    if method in ("statistical", "both"):
        _, idx = _o3d_cloud(cloud.points[keep]).remove_statistical_outlier(nb_neighbors, std_ratio)
        keep = keep[np.asarray(idx, np.int64)]
    if method in ("radius", "both") and keep.size:
        _, idx = _o3d_cloud(cloud.points[keep]).remove_radius_outlier(nb_points, radius)
        keep = keep[np.asarray(idx, np.int64)]
    out = cloud.select_points(keep)
    return out, _counts(cloud, out)

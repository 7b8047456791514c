"""``classify.*`` stages: label points as obstacle, ground (free floor evidence) or ignored.

Classes (:mod:`stages.types`): ``OBSTACLE`` adds occupied evidence; ``GROUND`` only adds visits
(a floor point is evidence of free space); ``IGNORED`` is not used by the grid (ceilings, overhangs
above the robot). The grid stages read the class of every point.

Plain functions: :func:`height_classes`, :func:`slope_angles`, :func:`slope_classes`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import model_validator

from pipeline.errors import StageError
from pipeline.progress import track
from pipeline.registry import StageParams, param, stage

from .types import GROUND, IGNORED, OBSTACLE, PointMap


def height_classes(height: np.ndarray, *, min_obstacle_height: float, max_obstacle_height: float) -> np.ndarray:
    """Classes from heights: below ``min_obstacle_height`` ground, above ``max_obstacle_height`` ignored,
    in between (inclusive) obstacle. NaN heights (unobserved points) are ignored.

    >>> height_classes(np.array([-0.1, 0.5, 2.5]), min_obstacle_height=0.05, max_obstacle_height=2.0)
    array([1, 0, 2], dtype=uint8)
    """
    if not min_obstacle_height < max_obstacle_height:
        raise ValueError(f"min_obstacle_height ({min_obstacle_height}) must be < max_obstacle_height "
                         f"({max_obstacle_height})")
    cls = np.full(height.shape, IGNORED, np.uint8)
    with np.errstate(invalid="ignore"):
        cls[height < min_obstacle_height] = GROUND
        cls[(height >= min_obstacle_height) & (height <= max_obstacle_height)] = OBSTACLE
    return cls


def point_heights(cloud: PointMap, reference: str) -> np.ndarray:
    """Heights (z, map units) of a z-up cloud's points above the floor (z = 0) or relative to the
    sensors that observe them (the mean height of the observing frames' sensors)."""
    if reference == "floor":
        return cloud.points[:, 2].copy()
    if reference == "sensor":
        return cloud.points[:, 2] - cloud.observer_mean(cloud.frame_position[:, 2])
    raise ValueError(f"reference must be 'floor' or 'sensor' (got {reference!r})")


def _search_param(radius: float | None, max_nn: int):
    import open3d as o3d

    if radius is None:
        return o3d.geometry.KDTreeSearchParamKNN(max_nn)
    return o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn)


def slope_angles(points: np.ndarray, *, up: tuple[float, float, float] = (0.0, 0.0, 1.0), radius: float | None = None,
                 max_nn: int = 20) -> np.ndarray:
    """Angle θ (degrees, in [0, 90]) between each point's surface normal and ``up``.

    Normals come from Open3D ``estimate_normals`` with a KD-tree search: hybrid (``radius`` in the
    cloud's units, at most ``max_nn`` neighbours) or, with ``radius=None``, the ``max_nn`` nearest
    neighbours. A normal's sign is arbitrary, so θ is folded to [0°, 90°]: 0° is a horizontal surface
    (floor, table top), 90° a vertical one (wall). Points with too few neighbours get NaN.
    """
    import open3d as o3d

    points = np.asarray(points, np.float64)
    if len(points) < 3:
        return np.full(len(points), np.nan)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(_search_param(radius, max_nn), fast_normal_computation=False)
    normals = np.asarray(pcd.normals)
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    cos = np.abs(normals @ up)
    theta = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    theta[~np.isfinite(normals).all(axis=1) | (np.linalg.norm(normals, axis=1) < 0.5)] = np.nan
    return theta


def slope_classes(theta: np.ndarray, classes: np.ndarray, *, normal_thresh_deg: float) -> np.ndarray:
    """Obstacle points whose normal is within ``90° - normal_thresh_deg`` of up become ground
    (the source system's test: horizontal if θ < 90° − normal_thresh_deg). Other classes stay."""
    out = classes.copy()
    with np.errstate(invalid="ignore"):
        horizontal = theta < 90.0 - normal_thresh_deg
    out[horizontal & (classes == OBSTACLE)] = GROUND
    return out


def per_frame_slope_angles(cloud: PointMap, *, radius: float | None, max_nn: int, min_points: int = 10,
                           progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Slope angles estimated within each frame's visible points, as each frame would see them.

    Returns ``(theta_sum, votes)`` per point: the sum of the angles (degrees) the frames that observe it
    found, and how many frames found one (frames seeing fewer than ``min_points`` points abstain).
    """
    indptr = cloud.frame_indptr()
    theta_sum = np.zeros(cloud.n_points)
    votes = np.zeros(cloud.n_points, np.int64)
    for f in track(range(cloud.n_frames), total=cloud.n_frames, description="normals per keyframe",
                   enabled=progress):
        idx = cloud.obs_point[indptr[f]:indptr[f + 1]]
        if idx.size < min_points:
            continue
        theta = slope_angles(cloud.points[idx], radius=radius, max_nn=max_nn)
        ok = np.isfinite(theta)
        np.add.at(theta_sum, idx[ok], theta[ok])
        np.add.at(votes, idx[ok], 1)
    return theta_sum, votes


class HeightParams(StageParams):
    reference: Literal["floor", "sensor"] = param(
        "floor", description="heights above the floor (z = 0, after transform.align_floor), or relative "
                             "to the observing sensors (the source system's camera-frame test)")
    min_obstacle_height: float = param(0.05, unit="units",
                                       description="below: ground (adds visits only); sensor reference: "
                                                   "negative, e.g. -1.5 m for a camera 1.6 m up")
    max_obstacle_height: float = param(2.0, unit="units",
                                       description="above: ignored (ceilings, overhangs above the robot)")

    @model_validator(mode="after")
    def _ordered(self) -> HeightParams:
        if self.min_obstacle_height >= self.max_obstacle_height:
            raise ValueError(f"'min_obstacle_height' ({self.min_obstacle_height}) must be < "
                             f"'max_obstacle_height' ({self.max_obstacle_height})")
        return self


def _need_ground_frame(name: str, cloud: PointMap) -> None:
    if cloud.up != "+z":
        raise StageError(name, f"cloud is not in the z-up ground frame (up is {cloud.up!r}); add "
                               "transform.ground_frame or transform.align_floor before it")
    if cloud.n_points == 0:
        raise StageError(name, "cloud has no points (empty cloud)")


def _class_report(classes: np.ndarray) -> dict:
    return {"obstacle": int((classes == OBSTACLE).sum()), "ground": int((classes == GROUND).sum()),
            "ignored": int((classes == IGNORED).sum())}


@stage("classify.height", version=1, params=HeightParams, inputs=("cloud",), outputs=("cloud",),
       description="Height band: below min → ground (visits only), between → obstacle, above max → ignored")
def run_height(inputs: dict, params: HeightParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    _need_ground_frame("classify.height", cloud)
    classes = height_classes(point_heights(cloud, params.reference),
                             min_obstacle_height=params.min_obstacle_height,
                             max_obstacle_height=params.max_obstacle_height)
    # a point another stage already ignored stays ignored
    classes[cloud.point_class == IGNORED] = IGNORED
    return {"cloud": cloud.replace(point_class=classes), "report": _class_report(classes)}


class SlopeParams(StageParams):
    normal_thresh_deg: float = param(75.0, unit="deg", gt=0, lt=90,
                                     description="horizontal (→ ground) if the normal is within 90° - this of up")
    search: Literal["hybrid", "knn"] = param("hybrid", description="Open3D KD-tree search for the normals")
    radius: float = param(0.25, unit="units", gt=0, description="hybrid search radius")
    max_nn: int = param(20, ge=3, le=1000, description="neighbours (hybrid: at most; knn: exactly)")
    scope: Literal["map", "keyframe"] = param(
        "map", description="normals on the whole map, or within each keyframe's visible points (mean angle)")


@stage("classify.slope", version=1, params=SlopeParams, inputs=("cloud",), outputs=("cloud",),
       description="Open3D normals (KD-tree); obstacle points on horizontal surfaces become ground")
def run_slope(inputs: dict, params: SlopeParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    _need_ground_frame("classify.slope", cloud)
    radius = params.radius if params.search == "hybrid" else None
    if params.scope == "map":
        theta = slope_angles(cloud.points, radius=radius, max_nn=params.max_nn)
    else:
        theta_sum, votes = per_frame_slope_angles(cloud, radius=radius, max_nn=params.max_nn, progress=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            theta = np.where(votes > 0, theta_sum / np.maximum(votes, 1), np.nan)
    classes = slope_classes(theta, cloud.point_class, normal_thresh_deg=params.normal_thresh_deg)
    report = _class_report(classes)
    report["to_ground"] = int(((classes == GROUND) & (cloud.point_class == OBSTACLE)).sum())
    return {"cloud": cloud.replace(point_class=classes), "report": report}

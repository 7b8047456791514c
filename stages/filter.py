"""``filter.*`` stages: Open3D voxel down-sampling, crop boxes and outlier removal on a PointMap.

Every filter keeps the links between points and the frames observing them correct: a removed point
takes its observations with it, and points merged into one voxel are observed by the union of their
observers.

Plain functions: :func:`voxel_downsample`, :func:`crop`, :func:`remove_outliers`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import model_validator

from pipeline.errors import StageError
from pipeline.registry import StageParams, param, stage

from .types import PointMap


def _o3d_cloud(points: np.ndarray):
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, np.float64)))


def voxel_downsample(cloud: PointMap, voxel_size: float) -> tuple[PointMap, dict]:
    """Merge the points of each ``voxel_size`` cube into their centroid (Open3D
    ``voxel_down_sample_and_trace``).

    A merged point is observed by the union of its members' observers; its class is the lowest class
    code among its members (an obstacle member keeps the voxel an obstacle).

    Parameters
    ----------
    voxel_size : float
        Edge of the voxel cubes, in the cloud's units.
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
    return out, {"points_before": cloud.n_points, "points_after": out.n_points}


def crop(cloud: PointMap, *, x_min: float = -np.inf, x_max: float = np.inf, y_min: float = -np.inf,
         y_max: float = np.inf, z_min: float = -np.inf, z_max: float = np.inf) -> tuple[PointMap, dict]:
    """Keep the points inside an axis-aligned box of the (z-up) map frame; bounds in map units."""
    p = cloud.points
    keep = ((p[:, 0] >= x_min) & (p[:, 0] <= x_max) & (p[:, 1] >= y_min) & (p[:, 1] <= y_max)
            & (p[:, 2] >= z_min) & (p[:, 2] <= z_max))
    out = cloud.select_points(keep)
    return out, {"points_before": cloud.n_points, "points_after": out.n_points}


def remove_outliers(cloud: PointMap, *, method: str = "statistical", nb_neighbors: int = 20,
                    std_ratio: float = 2.0, nb_points: int = 5, radius: float = 0.5) -> tuple[PointMap, dict]:
    """Drop isolated points with Open3D.

    ``statistical``: a point whose mean distance to its ``nb_neighbors`` nearest neighbours exceeds the
    cloud's mean by more than ``std_ratio`` standard deviations. ``radius``: a point with fewer than
    ``nb_points`` neighbours within ``radius`` (map units). ``both``: statistical, then radius.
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
    return out, {"points_before": cloud.n_points, "points_after": out.n_points}


def _need_points(name: str, cloud: PointMap) -> None:
    if cloud.n_points == 0:
        raise StageError(name, "cloud has no points (empty cloud)")


class VoxelParams(StageParams):
    voxel_size: float = param(0.05, unit="units", gt=0, description="voxel edge; points in one voxel merge")


@stage("filter.voxel", version=1, params=VoxelParams, inputs=("cloud",), outputs=("cloud",),
       description="Open3D voxel down-sampling; a merged point keeps the union of its observers")
def run_voxel(inputs: dict, params: VoxelParams) -> dict:
    _need_points("filter.voxel", inputs["cloud"])
    cloud, report = voxel_downsample(inputs["cloud"], params.voxel_size)
    return {"cloud": cloud, "report": report}


class CropParams(StageParams):
    x_min: float | None = param(None, unit="units", allow_inf_nan=False, description="keep x >= x_min (map frame)")
    x_max: float | None = param(None, unit="units", allow_inf_nan=False, description="keep x <= x_max")
    y_min: float | None = param(None, unit="units", allow_inf_nan=False, description="keep y >= y_min")
    y_max: float | None = param(None, unit="units", allow_inf_nan=False, description="keep y <= y_max")
    z_min: float | None = param(None, unit="units", allow_inf_nan=False, description="keep height z >= z_min")
    z_max: float | None = param(None, unit="units", allow_inf_nan=False, description="keep height z <= z_max")

    @model_validator(mode="after")
    def _ordered(self) -> CropParams:
        for axis in "xyz":
            lo, hi = getattr(self, f"{axis}_min"), getattr(self, f"{axis}_max")
            if lo is not None and hi is not None and lo >= hi:
                raise ValueError(f"'{axis}_min' ({lo}) must be < '{axis}_max' ({hi})")
        if all(getattr(self, f"{a}_{b}") is None for a in "xyz" for b in ("min", "max")):
            raise ValueError("give at least one bound (x_min ... z_max)")
        return self


@stage("filter.crop", version=1, params=CropParams, inputs=("cloud",), outputs=("cloud",),
       description="Keep the points inside a box of the ground frame (x, y) and a height range (z)")
def run_crop(inputs: dict, params: CropParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    if cloud.up != "+z":
        raise StageError("filter.crop", f"cloud is not in the z-up ground frame (up is {cloud.up!r}); "
                                        "add transform.ground_frame or transform.align_floor before it")
    bounds = {k: v for k, v in params.model_dump().items() if v is not None}
    out, report = crop(cloud, **bounds)
    if out.n_points == 0:
        raise StageError("filter.crop", f"no point lies inside the crop box {bounds}")
    return {"cloud": out, "report": report}


class OutlierParams(StageParams):
    method: Literal["statistical", "radius", "both"] = param("statistical", description="Open3D filter(s)")
    nb_neighbors: int = param(20, ge=1, le=1000, description="statistical: neighbours for the mean distance")
    std_ratio: float = param(2.0, gt=0, description="statistical: allowed standard deviations above the mean")
    nb_points: int = param(5, ge=1, le=10000, description="radius: neighbours needed within radius")
    radius: float = param(0.5, unit="units", gt=0, description="radius: search radius")


@stage("filter.outliers", version=1, params=OutlierParams, inputs=("cloud",), outputs=("cloud",),
       description="Open3D statistical and/or radius outlier removal")
def run_outliers(inputs: dict, params: OutlierParams) -> dict:
    _need_points("filter.outliers", inputs["cloud"])
    cloud, report = remove_outliers(inputs["cloud"], **params.model_dump())
    if cloud.n_points == 0:
        raise StageError("filter.outliers", f"removed every point (method {params.method!r}); loosen "
                                            "std_ratio, nb_points or radius")
    return {"cloud": cloud, "report": report}

"""``filter.*`` stages: Open3D voxel down-sampling, crop boxes and outlier removal on a cloud, keeping the
links between points and the frames observing them. The algorithms are in :mod:`stages.filter`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pydantic import model_validator

from pipeline.params import StageParams, param
from pipeline.registry import stage

if TYPE_CHECKING:
    from stages.model import PointMap

# the library functions are imported inside the run wrappers: listing or validating stages loads none of them


def _need_points(cloud: PointMap) -> None:
    if cloud.n_points == 0:
        raise ValueError("cloud has no points (empty cloud)")


class VoxelParams(StageParams):
    voxel_size: float = param(0.05, unit="units", gt=0, description="voxel edge; points in one voxel merge")


@stage("filter.voxel", version=1, params=VoxelParams, inputs=("cloud",), outputs=("cloud",),
       description="Open3D voxel down-sampling; a merged point keeps the union of its observers")
def run_voxel(inputs: dict, params: VoxelParams) -> dict:
    from stages.filter.points import voxel_downsample

    _need_points(inputs["cloud"])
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
    from stages.filter.points import crop

    cloud: PointMap = inputs["cloud"]
    if cloud.up != "+z":
        raise ValueError(f"cloud is not in the z-up ground frame (up is {cloud.up!r}); "
                         "add transform.ground_frame or transform.align_floor before it")
    bounds = {k: v for k, v in params.model_dump().items() if v is not None}
    out, report = crop(cloud, **bounds)
    if out.n_points == 0:
        raise ValueError(f"no point lies inside the crop box {bounds}")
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
    from stages.filter.points import remove_outliers

    _need_points(inputs["cloud"])
    cloud, report = remove_outliers(inputs["cloud"], **params.model_dump())
    if cloud.n_points == 0:
        raise ValueError(f"removed every point (method {params.method!r}); loosen std_ratio, nb_points or radius")
    return {"cloud": cloud, "report": report}

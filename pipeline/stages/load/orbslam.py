"""``load.orbslam``: ORB-SLAM keyframes with their map points (observations from the dump, or estimated
from the keyframes' frustums for a plain point cloud).

The readers are :func:`stages.io.orbslam.load_orbslam_dump` and
:func:`stages.io.orbslam.load_trajectory_and_cloud`.
"""

from __future__ import annotations

from typing import Literal

from pydantic import model_validator

from pipeline.params import InputPath, StageParams, param
from pipeline.progress import progress_callback
from pipeline.registry import stage
from stages.io.orbslam import load_orbslam_dump, load_trajectory_and_cloud

#: a world axis (no "auto": the loader states its up axis)
WorldAxis = Literal["+x", "-x", "+y", "-y", "+z", "-z"]


class OrbslamParams(StageParams):
    trajectory: InputPath = param(description="keyframe trajectory (TUM: t tx ty tz qx qy qz qw, or KITTI 3x4)")
    map_points: InputPath | None = param(
        None, description="ORB-SLAM2 dump 'x y z t_1 .. t_k' (observing keyframe timestamps)")
    cloud: InputPath | None = param(
        None, description="point cloud (PLY/PCD/XYZ/OBJ) when no observations exist; visibility is "
                          "then estimated from each keyframe's frustum")
    trajectory_format: Literal["auto", "tum", "kitti"] = param("auto", description="trajectory file format")
    kitti_times: InputPath | None = param(None, description="KITTI times.txt giving each pose's timestamp")
    timestamp_tolerance: float = param(1e-4, unit="s", ge=0,
                                       description="max |t_obs - t_keyframe| to match an observation")
    up: WorldAxis = param("-y", description="world axis pointing up (ORB-SLAM: -y, camera y points down)")
    units: Literal["slam", "m"] = param("slam", description="'slam' for arbitrary monocular scale, 'm' if metric")
    fov_x_deg: float = param(90.0, unit="deg", gt=0, lt=180, description="horizontal field of view (cloud only)")
    fov_y_deg: float = param(70.0, unit="deg", gt=0, lt=180, description="vertical field of view (cloud only)")
    min_range: float = param(0.1, unit="units", ge=0, description="nearest visible distance (cloud only)")
    max_range: float | None = param(None, unit="units", gt=0,
                                    description="farthest visible distance (cloud only; default: 10 x the median "
                                                "keyframe spacing, at most the cloud's diagonal)")

    @model_validator(mode="after")
    def _one_source(self) -> OrbslamParams:
        if (self.map_points is None) == (self.cloud is None):
            raise ValueError("give exactly one of 'map_points' (ORB-SLAM dump with observations) "
                             "or 'cloud' (point cloud, visibility estimated)")
        if self.max_range is not None and self.min_range >= self.max_range:
            raise ValueError(f"'min_range' ({self.min_range}) must be < 'max_range' ({self.max_range})")
        return self


@stage("load.orbslam", version=2, params=OrbslamParams, outputs=("cloud",),
       description="ORB-SLAM keyframes + map points (with observations, or a cloud and frustum visibility)")
def run_orbslam(inputs: dict, params: OrbslamParams) -> dict:
    if params.map_points is not None:
        cloud, report = load_orbslam_dump(params.trajectory, params.map_points,
                                          trajectory_format=params.trajectory_format,
                                          times_path=params.kitti_times,
                                          timestamp_tolerance=params.timestamp_tolerance,
                                          up=params.up, units=params.units)
    else:
        with progress_callback() as progress:
            cloud, report = load_trajectory_and_cloud(
                params.trajectory, params.cloud, trajectory_format=params.trajectory_format,
                times_path=params.kitti_times, up=params.up, units=params.units, fov_x_deg=params.fov_x_deg,
                fov_y_deg=params.fov_y_deg, min_range=params.min_range, max_range=params.max_range,
                progress=progress)
    return {"cloud": cloud, "report": report}

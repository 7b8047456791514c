"""``load.orbslam``: ORB-SLAM keyframes with their map points (observations from the dump, or estimated
from the keyframes' frustums for a plain point cloud).

The readers are :func:`stages.io.orbslam.load_orbslam_dump` and
:func:`stages.io.orbslam.load_trajectory_and_cloud`; the range cut and the metric lengths are
:mod:`stages.transform.observation_range`.
"""

from __future__ import annotations

import warnings
from typing import Literal

from pydantic import model_validator

from pipeline.params import InputPath, StageParams, param
from pipeline.progress import progress_callback
from pipeline.registry import stage

# the readers (Open3D for a cloud) are imported inside the run wrapper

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
    scale: float | None = param(None, unit="m/unit", gt=0, allow_inf_nan=False,
                                description="metres per SLAM unit, when known (units: slam): the scale travels "
                                            "with the cloud, so later params given in metres are converted")
    length_units: Literal["map", "m"] = param(
        "map", description="units of min_range and max_range: map (the dump's own units) or m (metres; needs "
                           "units: m or a 'scale')")
    cloud_frame: Literal["auto", "trajectory", "estimate"] = param(
        "auto", description="cloud only: 'trajectory' trusts that the cloud is in the trajectory's frame; 'auto' "
                            "checks it (not: the median point over 20 keyframe spacings from every keyframe and "
                            "under 20 % of the points in view of their nearest keyframes) and then estimates the "
                            "similarity that puts the path into the cloud's streets, with a warning; 'estimate' "
                            "always estimates it")
    cloud_refine: Literal["stretch", "none"] = param(
        "stretch", description="cloud only, when its similarity was estimated: 'stretch' also shifts the cloud "
                               "stretch by stretch of keyframes (60) so that the path runs on its road and through "
                               "no obstacle (another run's drift); 'none': the one similarity")
    fov_x_deg: float = param(90.0, unit="deg", gt=0, lt=180, description="horizontal field of view (cloud only)")
    fov_y_deg: float = param(70.0, unit="deg", gt=0, lt=180, description="vertical field of view (cloud only)")
    min_range: float = param(0.1, unit="units", ge=0, description="nearest visible distance (cloud only)")
    max_range: float | None = param(
        None, unit="units", gt=0,
        description="farthest observation kept / visible distance (default: dump: the range_percentile of the "
                    "keyframe-to-point distances; cloud: 10 x the median keyframe spacing, at most the cloud's "
                    "diagonal); the report prints the value in effect")
    range_percentile: float = param(
        100.0, gt=0, le=100, description="dump only: max_range defaults to this percentile of the keyframe-to-point "
                                         "distances (100: every observation kept; 95 drops the farthest 5 %)")

    @model_validator(mode="after")
    def _one_source(self) -> OrbslamParams:
        if (self.map_points is None) == (self.cloud is None):
            raise ValueError("give exactly one of 'map_points' (ORB-SLAM dump with observations) "
                             "or 'cloud' (point cloud, visibility estimated)")
        if self.max_range is not None and self.min_range >= self.max_range:
            raise ValueError(f"'min_range' ({self.min_range}) must be < 'max_range' ({self.max_range})")
        if self.scale is not None and self.units == "m":
            raise ValueError(f"'scale' ({self.scale}) is for a SLAM-unit map; with units 'm' the map is metric")
        if self.length_units == "m" and self.units == "slam" and self.scale is None:
            raise ValueError("length_units 'm' on a SLAM-unit map needs its metric 'scale' (metres per SLAM unit), "
                             "or give min_range/max_range in map units (length_units: map)")
        return self


def _metres_per_unit(params: OrbslamParams) -> float | None:
    return 1.0 if params.units == "m" else params.scale


def _load_dump(params: OrbslamParams, max_range: float | None) -> tuple:
    """The dump, with the observations beyond ``max_range`` (default: ``range_percentile``) dropped."""
    from stages.io.orbslam import load_orbslam_dump
    from stages.transform.observation_range import limit_range, observation_distances, percentile_range

    cloud, report = load_orbslam_dump(params.trajectory, params.map_points, trajectory_format=params.trajectory_format,
                                      times_path=params.kitti_times, timestamp_tolerance=params.timestamp_tolerance,
                                      up=params.up, units=params.units)
    rule, distances = "given", None
    if max_range is None and cloud.n_observations:
        distances = observation_distances(cloud)  # once, for the percentile and the cut
        max_range = percentile_range(cloud, params.range_percentile, distances=distances)
        rule = f"percentile {params.range_percentile:g} of keyframe-point distances"
    dropped = 0
    if max_range is not None:
        cloud, dropped = limit_range(cloud, max_range, distances=distances)
    report.update({"max_range": None if max_range is None else round(float(max_range), 6),
                   "max_range_rule": rule, "far_observations": dropped})
    return cloud, report



def _warn_if_many(cloud, report: dict) -> None:
    from stages.io.orbslam import MANY_OBSERVATIONS

    if cloud.n_observations > MANY_OBSERVATIONS:
        warnings.warn(f"load.orbslam: {cloud.n_observations / 1e6:.1f} M observations to ray-cast (max_range "
                      f"{report['max_range']:.4g} map units): grid.counters will be slow and memory-hungry; "
                      "lower 'max_range' (or thin the cloud)", stacklevel=2)


@stage("load.orbslam", version=5, params=OrbslamParams, outputs=("cloud",),
       description="ORB-SLAM keyframes + map points (with observations, or a cloud and frustum visibility)")
def run_orbslam(inputs: dict, params: OrbslamParams) -> dict:
    from stages.transform.observation_range import lengths_in_map_units

    scale = _metres_per_unit(params)
    lengths = lengths_in_map_units({"min_range": params.min_range, "max_range": params.max_range},
                                   units=params.length_units, metres_per_unit=scale)
    if params.map_points is not None:
        cloud, report = _load_dump(params, lengths["max_range"])
        if report["max_range"] is not None:
            _warn_if_many(cloud, report)
    else:
        from stages.io.orbslam import load_trajectory_and_cloud

        with progress_callback() as progress:  # the reader warns itself beyond MANY_OBSERVATIONS
            cloud, report = load_trajectory_and_cloud(
                params.trajectory, params.cloud, trajectory_format=params.trajectory_format,
                times_path=params.kitti_times, up=params.up, units=params.units, fov_x_deg=params.fov_x_deg,
                fov_y_deg=params.fov_y_deg, min_range=lengths["min_range"], max_range=lengths["max_range"],
                progress=progress, cloud_frame=params.cloud_frame, cloud_refine=params.cloud_refine == "stretch")
    if params.units == "slam" and scale is not None:
        cloud = cloud.replace(scale=scale)
    report["metres_per_unit"] = "unknown" if scale is None else round(scale, 6)
    return {"cloud": cloud, "report": report}

"""``transform.*`` stages: put a cloud into the z-up map frame whose x-y plane is the ground, and turn depth
frames into laser scans or a cloud. The algorithms are in :mod:`stages.transform`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pydantic import model_validator

from pipeline.params import HeightBandParams, InputPath, StageParams, UpAxis, Vector3, param
from pipeline.progress import progress_callback
from pipeline.registry import stage

if TYPE_CHECKING:
    from stages.model import DepthFrames, PointMap

# NumPy and the library functions are imported inside the run wrappers: validating loads neither

# the library functions are imported inside the run wrappers: listing or validating stages loads none of them

# -- transform.ground_frame ------------------------------------------------------------------------------


class GroundFrameParams(StageParams):
    up: UpAxis = param("auto", description="world axis pointing up; 'auto' takes the loader's (ORB-SLAM: -y)")
    scale: float = param(1.0, gt=0, description="factor applied to all coordinates (monocular scale → m)")
    units: Literal["keep", "m", "slam"] = param("keep", description="units after scaling ('keep' = loader's)")


@stage("transform.ground_frame", version=1, params=GroundFrameParams, inputs=("cloud",), outputs=("cloud",),
       description="Rotate a fixed up axis to +z (map x = world x) and scale; the ground is then x-y")
def run_ground_frame(inputs: dict, params: GroundFrameParams) -> dict:
    import numpy as np

    from stages.transform.frames import to_ground_frame

    cloud: PointMap = inputs["cloud"]
    if cloud.up == "+z" and params.up == "auto" and params.scale == 1.0:
        return {"cloud": cloud}
    if not (np.isfinite(cloud.frame_position).all() and np.isfinite(cloud.frame_rotation).all()):
        raise ValueError("cloud has non-finite poses")
    out = to_ground_frame(cloud, up=None if params.up == "auto" else params.up, scale=params.scale)
    if params.units != "keep":
        out = out.replace(units=params.units)
    return {"cloud": out}


# -- transform.align_floor -------------------------------------------------------------------------------


class AlignFloorParams(StageParams):
    method: Literal["ransac", "gravity", "axis"] = param(
        "ransac", description="ransac: find the floor plane; gravity: up = -gravity; axis: the loader's up axis")
    up: UpAxis = param("auto", description="up axis (axis method) or the hint RANSAC checks tilt against; "
                                           "auto = loader's")
    gravity: Vector3 | None = param(None, description="gravity (world frame, pointing down)")
    gravity_file: InputPath | None = param(None, description="file with the gravity vector "
                                                             "(7-Scenes' gravity-direction.txt)")
    find_height: bool = param(True, description="gravity/axis: also find the floor height with RANSAC")
    distance_threshold: float = param(0.02, unit="units", gt=0, description="RANSAC inlier distance to the plane")
    max_tilt_deg: float = param(20.0, unit="deg", gt=0, le=90, description="plausible floor: tilt from the up hint")
    min_inlier_ratio: float = param(0.05, gt=0, le=1, description="plausible floor: share of all points on it")
    num_iterations: int = param(1000, ge=10, le=1_000_000, description="RANSAC iterations per plane")
    seed: int = param(0, ge=0, description="RANSAC random seed (results are reproducible)")
    on_failure: Literal["error", "axis"] = param(
        "error", description="no plausible floor: stop with an error, or fall back to the up axis alone")

    @model_validator(mode="after")
    def _gravity_given(self) -> AlignFloorParams:
        if self.method == "gravity" and (self.gravity is None) == (self.gravity_file is None):
            raise ValueError("method 'gravity' needs exactly one of 'gravity' or 'gravity_file'")
        if self.method != "gravity" and (self.gravity is not None or self.gravity_file is not None):
            raise ValueError(f"'gravity'/'gravity_file' given but method is {self.method!r} (use method: gravity)")
        if self.gravity is not None and not sum(c * c for c in self.gravity) > 0:  # |gravity| > 0, NaN refused
            raise ValueError("'gravity' must be a non-zero vector")
        return self


@stage("transform.align_floor", version=1, params=AlignFloorParams, inputs=("cloud",), outputs=("cloud",),
       description="Level the map on its floor (Open3D RANSAC plane, or a gravity vector): up = +z, floor z = 0")
def run_align_floor(inputs: dict, params: AlignFloorParams) -> dict:
    import numpy as np

    from stages.io.trajectory import read_gravity_down
    from stages.transform.floor import align_floor

    cloud: PointMap = inputs["cloud"]
    if cloud.n_points < 3:
        raise ValueError("cloud has fewer than 3 points (empty cloud?)")
    gravity = None
    if params.gravity is not None:
        gravity = np.asarray(params.gravity, np.float64)
    elif params.gravity_file is not None:
        gravity = read_gravity_down(params.gravity_file)
    aligned, report = align_floor(
        cloud, method=params.method, up=None if params.up == "auto" else params.up, gravity=gravity,
        find_height=params.find_height, distance_threshold=params.distance_threshold,
        max_tilt_deg=params.max_tilt_deg, min_inlier_ratio=params.min_inlier_ratio,
        num_iterations=params.num_iterations, seed=params.seed, on_failure=params.on_failure)
    return {"cloud": aligned, "report": report}


# -- transform.align_trajectory --------------------------------------------------------------------------


class AlignTrajectoryParams(StageParams):
    trajectory: InputPath = param(description="ground-truth trajectory: TUM, KITTI 3x4 rows, or KITTI rows "
                                              "with a leading timestamp (13 numbers)")
    format: Literal["auto", "tum", "kitti"] = param("auto", description="trajectory format (auto: by columns)")
    times: InputPath | None = param(None, description="KITTI times.txt: one timestamp per pose (12-column "
                                                      "files without it are matched by row index)")
    tolerance: float = param(0.02, unit="s", ge=0, description="max |t_frame - t_pose| to match a frame")
    estimate_scale: bool = param(True, description="estimate the scale (monocular SLAM); false: rigid only")
    up: UpAxis = param("auto", description="up axis of the ground-truth world (auto: keep the cloud's; "
                                           "KITTI/ORB: -y)")
    units: Literal["m", "slam", "keep"] = param("m", description="units of the ground truth")


@stage("transform.align_trajectory", version=1, params=AlignTrajectoryParams, inputs=("cloud",),
       outputs=("cloud",),
       description="Similarity (Umeyama: scale, rotation, translation) from the frames to ground-truth poses "
                   "matched by timestamp; maps the whole cloud into the ground-truth frame")
def run_align_trajectory(inputs: dict, params: AlignTrajectoryParams) -> dict:
    import numpy as np

    from stages.transform.similarity import align_to_trajectory, read_ground_truth

    cloud: PointMap = inputs["cloud"]
    if cloud.n_frames < 3:
        raise ValueError(f"the cloud has {cloud.n_frames} frames (need 3)")
    if not np.isfinite(cloud.frame_position).all():
        raise ValueError("cloud has non-finite frame positions")
    gt_times, gt_positions = read_ground_truth(params.trajectory, params.format, params.times)
    aligned, report = align_to_trajectory(cloud, gt_times, gt_positions, tolerance=params.tolerance,
                                          estimate_scale=params.estimate_scale)
    if params.up != "auto":
        aligned = aligned.replace(up=params.up)
    if params.units != "keep":
        aligned = aligned.replace(units=params.units)
    return {"cloud": aligned, "report": report}


# -- transform.depth_to_scan -----------------------------------------------------------------------------

#: params only the band method reads
_BAND_ONLY = ("min_obstacle_height", "max_obstacle_height", "floor_height", "angle_min", "angle_max",
              "angle_increment", "height_reference", "pixel_stride", "empty_as_no_return")


class DepthToScanParams(HeightBandParams):
    method: Literal["rows", "band"] = param(
        "rows", description="rows: depthimage_to_laserscan (rows around cy); band: pointcloud_to_laserscan-style "
                            "height band, level scan")
    scan_height: int = param(1, ge=1, le=10000, description="rows: image rows used, centred on cy")
    range_min: float = param(0.45, unit="m", ge=0, description="shorter ranges are dropped")
    range_max: float = param(10.0, unit="m", gt=0, description="longer ranges are dropped")
    far_as_no_return: bool = param(True, description="a beam with readings only beyond range_max is a no "
                                                     "return (+inf, clears free space); false: NaN as the ROS node")
    min_obstacle_height: float | None = param(None, unit="m", description="band: lowest height kept (required; "
                                                                          "may be < 0)")
    max_obstacle_height: float | None = param(None, unit="m", description="band: highest height kept (required)")
    height_reference: Literal["sensor", "floor", "map"] = param(
        "sensor", description="band: heights relative to the camera, above the floor, or the map z")
    floor_height: float | None = param(None, unit="m", allow_inf_nan=False,
                                       description="band, floor: map z of the floor (default: estimated)")
    pixel_stride: int = param(2, ge=1, le=64, description="band: every n-th pixel is back-projected")
    angle_min: float | None = param(None, unit="rad", description="band: first beam (default: camera FOV)")
    angle_max: float | None = param(None, unit="rad", description="band: last beam")
    angle_increment: float | None = param(None, unit="rad", gt=0, description="band: beam spacing")
    empty_as_no_return: bool = param(False, description="band: beams with no band point are no returns (+inf)")

    @model_validator(mode="after")
    def _check(self) -> DepthToScanParams:
        if self.range_min >= self.range_max:
            raise ValueError(f"'range_min' ({self.range_min}) must be < 'range_max' ({self.range_max})")
        if self.method == "band":
            if not self.has_band:
                raise ValueError("method 'band' needs both 'min_obstacle_height' and 'max_obstacle_height' (no "
                                 "silent default: heights at or below 0 are kept)")
            if (self.angle_min is None) != (self.angle_max is None):
                raise ValueError("give both 'angle_min' and 'angle_max', or neither")
            if self.angle_min is not None and self.angle_min >= self.angle_max:
                raise ValueError(f"'angle_min' ({self.angle_min}) must be < 'angle_max' ({self.angle_max})")
            if "scan_height" in self.model_fields_set:
                raise ValueError("'scan_height' only applies to method 'rows'")
        else:
            set_band = [k for k in _BAND_ONLY if k in self.model_fields_set]
            if set_band:
                raise ValueError(f"{', '.join(set_band)} only apply to method 'band' (method is 'rows')")
        return self


@stage("transform.depth_to_scan", version=1, params=DepthToScanParams, inputs=("depth",), outputs=("scans",),
       description="Depth images → laser scans (depthimage_to_laserscan rows, or a height band)")
def run_depth_to_scan(inputs: dict, params: DepthToScanParams) -> dict:
    from stages.transform.depth_scan import depth_to_scans

    frames: DepthFrames = inputs["depth"]
    with progress_callback() as progress:
        scans, report = depth_to_scans(
            frames, method=params.method, scan_height=params.scan_height, range_min=params.range_min,
            range_max=params.range_max, far_as_no_return=params.far_as_no_return,
            min_obstacle_height=params.min_obstacle_height, max_obstacle_height=params.max_obstacle_height,
            height_reference=params.height_reference, floor_height=params.floor_height,
            pixel_stride=params.pixel_stride, angle_min=params.angle_min, angle_max=params.angle_max,
            angle_increment=params.angle_increment, empty_as_no_return=params.empty_as_no_return,
            progress=progress)
    return {"scans": scans, "report": report}


# -- transform.depth_to_cloud ----------------------------------------------------------------------------


class DepthToCloudParams(HeightBandParams):
    pixel_stride: int = param(4, ge=1, le=64, description="every n-th pixel along both image axes (median: one "
                                                          "point per n × n block)")
    pixel_reduce: Literal["sample", "median"] = param(
        "sample", description="sample: the strided pixels; median: each block's median valid depth, at the block's "
                              "centre (the axial noise of a flat surface drops about n-fold)")
    depth_trunc: float = param(6.0, unit="m", gt=0, description="deeper pixels are dropped")


@stage("transform.depth_to_cloud", version=1, params=DepthToCloudParams, inputs=("depth",), outputs=("cloud",),
       description="Depth frames → a classified 3D cloud, one cloud frame per depth frame (for grid.logodds)")
def run_depth_to_cloud(inputs: dict, params: DepthToCloudParams) -> dict:
    from stages.transform.depth_cloud import depth_frames_to_cloud

    with progress_callback() as progress:
        cloud, report = depth_frames_to_cloud(
            inputs["depth"], pixel_stride=params.pixel_stride, pixel_reduce=params.pixel_reduce,
            depth_trunc=params.depth_trunc, min_obstacle_height=params.min_obstacle_height,
            max_obstacle_height=params.max_obstacle_height, height_reference=params.height_reference,
            floor_height=params.floor_height, progress=progress)
    if cloud.n_points == 0:
        raise ValueError(f"no valid depth in {report['frames']} frames (all pixels invalid or beyond depth_trunc "
                         f"{params.depth_trunc} m)")
    return {"cloud": cloud, "report": report}

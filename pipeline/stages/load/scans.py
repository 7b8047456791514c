"""``load.scans``: a folder of 3D lidar scans (PCD, PLY, XYZ, KITTI ``.bin``) with a pose file → a cloud.

The scan and pose formats are :mod:`stages.io.scans`; the per-scan range limits, voxel grid and ground
removal are :mod:`stages.transform.lidar`, which reads the scans one at a time. The params shared with
``load.rosbag`` (the per-scan filters, a rigid transform) are declared here. The stage declares the scan
files it reads (``reads``), so the cache follows them even though ``path`` names a folder.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

from pydantic import BeforeValidator, model_validator

from pipeline.params import HeightBandParams, InputLocation, InputPath, StageParams, Vector3, param
from pipeline.progress import progress_callback
from pipeline.registry import stage

if TYPE_CHECKING:
    import numpy as np  # (validating loads no NumPy)

# the readers are imported where they are used: listing or validating stages loads none of them


def _as_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


#: a quaternion param ``[qx, qy, qz, qw]`` (YAML list)
Quaternion = Annotated[tuple[float, float, float, float], BeforeValidator(_as_tuple)]


class RigidTransform(StageParams):
    """A rigid transform: a translation and a rotation (roll-pitch-yaw or a quaternion; neither: none)."""

    xyz: Vector3 = param((0.0, 0.0, 0.0), unit="m", description="translation x, y, z")
    rpy: Vector3 | None = param(None, unit="rad", description="roll, pitch, yaw about fixed x, y, z (ROS / URDF)")
    quaternion: Quaternion | None = param(None, description="rotation qx, qy, qz, qw (instead of rpy)")

    @model_validator(mode="after")
    def _check_rotation(self) -> RigidTransform:
        from stages.io.ros_tf import rigid_matrix

        try:
            rigid_matrix(self.xyz, rpy=self.rpy, quaternion=self.quaternion)
        except ValueError as exc:
            raise ValueError(str(exc)) from None
        return self

    def matrix(self) -> np.ndarray:
        """The 4×4 matrix."""
        from stages.io.ros_tf import rigid_matrix

        return rigid_matrix(self.xyz, rpy=self.rpy, quaternion=self.quaternion)


class LidarFilterParams(HeightBandParams):
    """The per-scan filters of 3D scans: range limits, voxel grid, ground removal, the height band."""

    min_range: float = param(0.0, unit="m", ge=0, description="nearer points (sensor frame) are dropped")
    max_range: float | None = param(None, unit="m", gt=0, description="farther points are dropped (default: none)")
    voxel_size: float = param(0.05, unit="m", ge=0, description="per-scan Open3D voxel down-sampling (0 = off)")
    ground: Literal["none", "ransac", "band"] = param(
        "none", description="ground points: none; ransac: each scan's floor plane (Open3D segment_plane), heights "
                            "above it for the band; band: the height band alone")
    ground_distance: float = param(0.05, unit="m", gt=0, le=1.0, description="ransac: inlier distance to the plane")
    ground_max_tilt_deg: float = param(10.0, unit="deg", gt=0, lt=90, description="ransac: largest floor tilt")
    ground_iterations: int = param(200, ge=10, le=100_000, description="ransac: iterations per plane")
    seed: int = param(0, ge=0, description="ransac: random seed (reproducible)")

    #: the params only ground 'ransac' reads
    ransac_only: ClassVar[tuple[str, ...]] = ("ground_distance", "ground_max_tilt_deg", "ground_iterations", "seed")

    @model_validator(mode="after")
    def _check_filters(self) -> LidarFilterParams:
        if self.max_range is not None and self.min_range >= self.max_range:
            raise ValueError(f"'min_range' ({self.min_range}) must be < 'max_range' ({self.max_range})")
        if self.ground == "band" and not self.has_band:
            raise ValueError("ground 'band' needs the band: 'min_obstacle_height' and 'max_obstacle_height'")
        if self.ground == "none" and self.has_band:
            raise ValueError("the height band is given but ground is 'none': set ground 'band' (or 'ransac')")
        set_ransac = [k for k in self.ransac_only if k in self.model_fields_set]
        if set_ransac and self.ground != "ransac":
            raise ValueError(f"{', '.join(set_ransac)} only apply to ground 'ransac' (ground is {self.ground!r})")
        band_set = [k for k in ("height_reference", "floor_height") if k in self.model_fields_set]
        if band_set and not self.has_band:
            raise ValueError(f"{', '.join(band_set)} only apply with the height band (min/max_obstacle_height)")
        return self

    def filter_options(self) -> dict:
        """The :class:`stages.transform.lidar.ScanMapBuilder` keyword arguments."""
        return {"min_range": self.min_range, "max_range": self.max_range, "voxel_size": self.voxel_size,
                "ground": self.ground, "ground_distance": self.ground_distance,
                "ground_max_tilt_deg": self.ground_max_tilt_deg, "ground_iterations": self.ground_iterations,
                "seed": self.seed, "min_obstacle_height": self.min_obstacle_height,
                "max_obstacle_height": self.max_obstacle_height, "height_reference": self.height_reference,
                "floor_height": self.floor_height}


class ScansParams(LidarFilterParams):
    path: InputLocation = param(description="the folder of scans (.pcd, .ply, .xyz, KITTI .bin)")
    glob: str = param("*", min_length=1, description="file name pattern of the scans in the folder (e.g. '*.pcd')")
    poses: InputPath = param(description="the pose file: TUM, KITTI 3x4, CSV of 4x4 matrices (Hilti), or a CSV "
                                         "with named columns (an Odometry export)")
    pose_format: Literal["auto", "tum", "kitti", "matrix", "columns"] = param(
        "auto", description="format of 'poses' (auto: from its first line)")
    kitti_times: InputPath | None = param(None, description="kitti: times.txt, one timestamp per pose")
    pose_columns: dict[str, str] | None = param(
        None, description="columns: column name per role t, x, y, z, qx, qy, qz, qw (default: detected)")
    match: Literal["auto", "timestamp", "index"] = param(
        "auto", description="scan → pose: by the timestamp in the file name, or by index (the number in the "
                            "name, else the file order); auto: timestamp when the names are timestamps")
    timestamp_tolerance: float = param(0.05, unit="s", ge=0, description="timestamp: largest |t_scan - t_pose|")
    sensor_to_body: RigidTransform | None = param(
        None, description="the sensor's mount on the body the poses describe: {xyz, rpy | quaternion}")
    stride: int = param(1, ge=1, le=100_000, description="use every n-th scan")

    @model_validator(mode="after")
    def _check_poses(self) -> ScansParams:
        if self.kitti_times is not None and self.pose_format not in ("auto", "kitti"):
            raise ValueError(f"'kitti_times' only applies to pose_format 'kitti' (got {self.pose_format!r})")
        if self.pose_columns is not None:
            if self.pose_format not in ("auto", "columns"):
                raise ValueError(f"'pose_columns' only applies to pose_format 'columns' (got {self.pose_format!r})")
            from stages.io.scan_poses import POSE_ROLES

            unknown = sorted(set(self.pose_columns) - set(POSE_ROLES))
            if unknown:
                raise ValueError(f"'pose_columns' has unknown roles {', '.join(unknown)} (roles: "
                                 f"{', '.join(POSE_ROLES)})")
            empty = [k for k, v in self.pose_columns.items() if not v.strip()]
            if empty:
                raise ValueError(f"'pose_columns' names no column for {', '.join(empty)}")
        if "timestamp_tolerance" in self.model_fields_set and self.match == "index":
            raise ValueError("'timestamp_tolerance' does not apply to match 'index'")
        return self


def scans_reads(params: ScansParams) -> list[str]:
    """The scan files, in the order they are read (none when the folder cannot be listed: the stage says why)."""
    from stages.io.scans import list_scan_files

    try:
        return [str(p) for p in list_scan_files(params.path, params.glob)[::params.stride]]
    except (OSError, ValueError):
        return []


@stage("load.scans", version=1, params=ScansParams, outputs=("cloud",), reads=scans_reads,
       description="3D lidar scans (PCD/PLY/XYZ/KITTI bin) + poses → a cloud, scan by scan: range limits, "
                   "voxel grid, ground (RANSAC plane or height band)")
def run_scans(inputs: dict, params: ScansParams) -> dict:
    from stages.transform.lidar import load_scan_sequence

    mount = None if params.sensor_to_body is None else params.sensor_to_body.matrix()
    with progress_callback() as progress:
        cloud, report = load_scan_sequence(
            params.path, params.poses, pattern=params.glob, pose_format=params.pose_format,
            times_path=params.kitti_times, pose_columns=params.pose_columns, match=params.match,
            timestamp_tolerance=params.timestamp_tolerance, sensor_to_body=mount, stride=params.stride,
            progress=progress, **params.filter_options())
    if cloud.n_points == 0:
        raise ValueError(f"no points left in {report['scans']} scans (all beyond the range limits?)")
    return {"cloud": cloud, "report": report}

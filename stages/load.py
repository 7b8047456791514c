"""``load.*`` stages: read sensor data into a :class:`~stages.types.PointMap`.

Plain functions (no pipeline needed): :func:`load_orbslam_dump`, :func:`load_trajectory_and_cloud`,
:func:`frustum_visibility`, :func:`read_point_cloud`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import model_validator

from pipeline.errors import InputFileError
from pipeline.progress import track
from pipeline.registry import InputPath, StageParams, param, stage

from . import synthetic
from .formats import (
    read_kitti_trajectory,
    read_obj_vertices,
    read_orbslam_map_points,
    read_tum_trajectory,
    sniff_trajectory_format,
)
from .types import OBSTACLE, PointMap, sort_observations

UpAxis = Literal["+x", "-x", "+y", "-y", "+z", "-z"]


def read_trajectory(path: str | Path, fmt: str = "auto", times_path: str | Path | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a TUM or KITTI trajectory: ``(timestamps, positions (N,3), rotations (N,3,3))``, camera→world."""
    if fmt == "auto":
        fmt = sniff_trajectory_format(path)
    if fmt == "tum":
        times, positions, rotations = read_tum_trajectory(path)
    elif fmt == "kitti":
        times, positions, rotations = read_kitti_trajectory(path, times_path)
    else:
        raise ValueError(f"unknown trajectory format {fmt!r} (expected 'auto', 'tum' or 'kitti')")
    return times, positions, rotations


def match_timestamps(query: np.ndarray, reference: np.ndarray, tolerance: float) -> np.ndarray:
    """Index into ``reference`` of the nearest timestamp to each ``query``, or -1 when farther than
    ``tolerance`` (same unit as the timestamps)."""
    order = np.argsort(reference)
    ref_sorted = reference[order]
    pos = np.clip(np.searchsorted(ref_sorted, query), 1, max(len(ref_sorted) - 1, 1))
    left = ref_sorted[pos - 1]
    right = ref_sorted[np.minimum(pos, len(ref_sorted) - 1)]
    pick_right = np.abs(right - query) < np.abs(query - left)
    nearest = np.where(pick_right, pos, pos - 1)
    nearest = np.minimum(nearest, len(ref_sorted) - 1)
    ok = np.abs(ref_sorted[nearest] - query) <= tolerance
    return np.where(ok, order[nearest], -1)


def load_orbslam_dump(trajectory: str | Path, map_points: str | Path, *, trajectory_format: str = "auto",
                      times_path: str | Path | None = None, timestamp_tolerance: float = 1e-4,
                      up: str = "-y", units: str = "slam") -> tuple[PointMap, dict]:
    """Load an ORB-SLAM2 keyframe trajectory and its map points with observing-keyframe timestamps.

    Observations whose timestamp matches no keyframe (culled keyframes) are skipped and counted.

    Returns
    -------
    cloud : PointMap
        In the SLAM world frame (``up`` as given; ORB-SLAM: ``"-y"``).
    report : dict
        ``keyframes``, ``map_points``, ``observations``, ``culled_observations`` (skipped),
        ``unobserved_points`` (points left with no observer).
    """
    times, positions, rotations = read_trajectory(trajectory, trajectory_format, times_path)
    points, obs_point, obs_time, _ = read_orbslam_map_points(map_points)
    obs_frame = match_timestamps(obs_time, times, timestamp_tolerance)
    culled = obs_frame < 0
    obs_frame, obs_point = sort_observations(obs_frame[~culled], obs_point[~culled])
    # a point listed twice for one keyframe is one observation
    if obs_frame.size:
        keep = np.ones(obs_frame.size, dtype=bool)
        keep[1:] = (obs_frame[1:] != obs_frame[:-1]) | (obs_point[1:] != obs_point[:-1])
        obs_frame, obs_point = obs_frame[keep], obs_point[keep]
    observed = np.zeros(len(points), dtype=bool)
    observed[obs_point] = True
    cloud = PointMap(times, positions, rotations, points, np.full(len(points), OBSTACLE, np.uint8),
                     obs_frame, obs_point, up=up, units=units)
    report = {
        "keyframes": int(len(times)),
        "map_points": int(len(points)),
        "observations": int(obs_frame.size),
        "culled_observations": int(culled.sum()),
        "unobserved_points": int((~observed).sum()),
    }
    return cloud, report


def read_point_cloud(path: str | Path) -> np.ndarray:
    """Points (N, 3) of a PLY / PCD / XYZ / PTS file (through Open3D) or the vertices of an OBJ file."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "file not found")
    suffix = path.suffix.lower()
    if suffix == ".obj":
        points = read_obj_vertices(path)
    elif suffix in (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts"):
        points = np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64)
    else:
        raise InputFileError(path, f"unsupported point cloud format {suffix!r} "
                                   "(expected .ply, .pcd, .xyz, .xyzn, .xyzrgb, .pts or .obj)")
    if points.size == 0:
        raise InputFileError(path, "no points could be read (empty or malformed point cloud)")
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        raise InputFileError(path, f"{int((~finite).sum())} points have non-finite coordinates")
    return points


def frustum_visibility(points: np.ndarray, positions: np.ndarray, rotations: np.ndarray, *,
                       fov_x_deg: float, fov_y_deg: float, min_range: float, max_range: float,
                       progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Which points each camera would see: inside its frustum and between ``min_range`` and ``max_range``.

    Cameras look along their +z axis with x right and y down (ORB-SLAM, KITTI, TUM convention).
    Occlusion is not modelled. Candidate points come from an Open3D KD-tree radius search.

    Parameters
    ----------
    points : (P, 3) float
    positions : (F, 3) float
        Camera centres, same units as ``points``.
    rotations : (F, 3, 3) float
        Camera→world rotations.
    fov_x_deg, fov_y_deg : float
        Full horizontal and vertical field of view, in degrees.
    min_range, max_range : float
        Distance limits from the camera centre, in the cloud's units.

    Returns
    -------
    obs_frame, obs_point : (E,) int32
        Observation links, sorted by frame.
    """
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, np.float64)))
    tree = o3d.geometry.KDTreeFlann(pcd)
    tan_x = np.tan(np.radians(fov_x_deg) / 2)
    tan_y = np.tan(np.radians(fov_y_deg) / 2)
    frames, pts = [], []
    for f in track(range(len(positions)), total=len(positions), description="frustum visibility",
                   enabled=progress):
        _, idx, _ = tree.search_radius_vector_3d(positions[f], max_range)
        idx = np.asarray(idx, dtype=np.int64)
        if idx.size == 0:
            continue
        cam = (points[idx] - positions[f]) @ rotations[f]  # world → camera: R^T (p - c)
        z = cam[:, 2]
        seen = (z > 0) & (np.abs(cam[:, 0]) <= tan_x * z) & (np.abs(cam[:, 1]) <= tan_y * z)
        seen &= np.einsum("ij,ij->i", cam, cam) >= min_range * min_range
        frames.append(np.full(int(seen.sum()), f, np.int64))
        pts.append(idx[seen])
    if not frames:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    return sort_observations(np.concatenate(frames), np.concatenate(pts))


# --------------------------------------------------------------------------------------------------
# load.orbslam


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
    up: UpAxis = param("-y", description="world axis pointing up (ORB-SLAM: -y, camera y points down)")
    units: Literal["slam", "m"] = param("slam", description="'slam' for arbitrary monocular scale, 'm' if metric")
    fov_x_deg: float = param(90.0, unit="deg", gt=0, lt=180, description="horizontal field of view (cloud only)")
    fov_y_deg: float = param(70.0, unit="deg", gt=0, lt=180, description="vertical field of view (cloud only)")
    min_range: float = param(0.1, unit="units", ge=0, description="nearest visible distance (cloud only)")
    max_range: float = param(30.0, unit="units", gt=0, description="farthest visible distance (cloud only)")

    @model_validator(mode="after")
    def _one_source(self) -> OrbslamParams:
        if (self.map_points is None) == (self.cloud is None):
            raise ValueError("give exactly one of 'map_points' (ORB-SLAM dump with observations) "
                             "or 'cloud' (point cloud, visibility estimated)")
        if self.min_range >= self.max_range:
            raise ValueError(f"'min_range' ({self.min_range}) must be < 'max_range' ({self.max_range})")
        return self


def load_trajectory_and_cloud(trajectory: str | Path, cloud: str | Path, *, trajectory_format: str = "auto",
                              times_path: str | Path | None = None, up: str = "-y", units: str = "slam",
                              fov_x_deg: float = 90.0, fov_y_deg: float = 70.0, min_range: float = 0.1,
                              max_range: float = 30.0, progress: bool = False) -> tuple[PointMap, dict]:
    """A plain trajectory plus a point cloud without observations; visibility from camera frustums."""
    times, positions, rotations = read_trajectory(trajectory, trajectory_format, times_path)
    points = read_point_cloud(cloud)
    obs_frame, obs_point = frustum_visibility(points, positions, rotations, fov_x_deg=fov_x_deg,
                                              fov_y_deg=fov_y_deg, min_range=min_range,
                                              max_range=max_range, progress=progress)
    observed = np.zeros(len(points), dtype=bool)
    observed[obs_point] = True
    cloud_map = PointMap(times, positions, rotations, points, np.full(len(points), OBSTACLE, np.uint8),
                         obs_frame, obs_point, up=up, units=units)
    return cloud_map, {"keyframes": int(len(times)), "map_points": int(len(points)),
                       "observations": int(obs_frame.size), "unobserved_points": int((~observed).sum())}


@stage("load.orbslam", version=1, params=OrbslamParams, outputs=("cloud",),
       description="ORB-SLAM keyframes + map points (with observations, or a cloud and frustum visibility)")
def run_orbslam(inputs: dict, params: OrbslamParams) -> dict:
    if params.map_points is not None:
        cloud, report = load_orbslam_dump(params.trajectory, params.map_points,
                                          trajectory_format=params.trajectory_format,
                                          times_path=params.kitti_times,
                                          timestamp_tolerance=params.timestamp_tolerance,
                                          up=params.up, units=params.units)
    else:
        cloud, report = load_trajectory_and_cloud(
            params.trajectory, params.cloud, trajectory_format=params.trajectory_format,
            times_path=params.kitti_times, up=params.up, units=params.units, fov_x_deg=params.fov_x_deg,
            fov_y_deg=params.fov_y_deg, min_range=params.min_range, max_range=params.max_range,
            progress=True)
    return {"cloud": cloud, "report": report}


# --------------------------------------------------------------------------------------------------
# load.synthetic_room


class SyntheticRoomParams(StageParams):
    seed: int = param(0, ge=0, description="random seed (the scene is deterministic given the seed)")
    room_x: float = param(10.0, unit="m", gt=1, description="room size along x")
    room_y: float = param(6.0, unit="m", gt=1, description="room size along y (ground plane)")
    keyframes: int = param(60, ge=3, le=10000, description="keyframes on the loop")
    points: int = param(6000, ge=10, le=10_000_000, description="map points sampled on the walls and boxes")
    noise: float = param(0.01, unit="m", ge=0, description="std-dev of map point position noise")
    max_range: float = param(8.0, unit="m", gt=0, description="farthest point a keyframe observes")


@stage("load.synthetic_room", version=1, params=SyntheticRoomParams, outputs=("cloud",),
       description="A generated ORB-style dump: a room with boxes and a keyframe loop (no data needed)")
def run_synthetic_room(inputs: dict, params: SyntheticRoomParams) -> dict:
    dump = synthetic.make_room_dump(seed=params.seed, room_x=params.room_x, room_y=params.room_y,
                                    n_keyframes=params.keyframes, n_points=params.points,
                                    noise=params.noise, max_range=params.max_range)
    cloud = PointMap(dump.times, dump.positions, dump.rotations, dump.points,
                     np.full(len(dump.points), OBSTACLE, np.uint8), dump.obs_frame, dump.obs_point,
                     up="-y", units="m")
    return {"cloud": cloud, "report": {"keyframes": cloud.n_frames, "map_points": cloud.n_points,
                                       "observations": cloud.n_observations}}

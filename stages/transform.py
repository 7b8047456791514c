"""``transform.*`` stages: put a cloud into the z-up map frame whose x-y plane is the ground.

Plain functions: :func:`up_axis_basis`, :func:`to_ground_frame`, :func:`find_floor`, :func:`align_floor`,
:func:`umeyama`, :func:`align_to_trajectory`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import model_validator

from pipeline.errors import StageError
from pipeline.registry import InputPath, StageParams, Vector3, param, stage

from .formats import read_gravity_down
from .types import PointMap

_AXES = {"x": 0, "y": 1, "z": 2}


def up_axis_basis(up: str) -> np.ndarray:
    """Rotation ``A`` (3×3) with ``map = A @ world`` for a world whose up axis is ``up`` (``"-y"``...).

    The map frame is right-handed with z up and, when up is ±y or ±z, **map x = world x**; then
    map y = up × x. For up = ±x, map x = world y.

    >>> up_axis_basis("-y") @ np.array([1.0, 2.0, 3.0])   # ORB-SLAM: map (x, y, z) = (x, z, -y)
    array([ 1.,  3., -2.])
    """
    if len(up) != 2 or up[0] not in "+-" or up[1] not in _AXES:
        raise ValueError(f"up must be one of +x, -x, +y, -y, +z, -z (got {up!r})")
    z_axis = np.zeros(3)
    z_axis[_AXES[up[1]]] = 1.0 if up[0] == "+" else -1.0
    x_axis = np.array([0.0, 1.0, 0.0]) if up[1] == "x" else np.array([1.0, 0.0, 0.0])
    y_axis = np.cross(z_axis, x_axis)
    return np.stack([x_axis, y_axis, z_axis])  # rows: map axes in world coordinates


def to_ground_frame(cloud: PointMap, *, up: str | None = None, scale: float = 1.0) -> PointMap:
    """Rotate ``cloud`` so that ``up`` (default: the cloud's own) becomes +z, then scale it.

    Parameters
    ----------
    up : str, optional
        The world axis pointing up (``"-y"`` for ORB-SLAM).
    scale : float
        Multiplies every coordinate: a monocular map's arbitrary unit → metres, for example.
    """
    if scale <= 0 or not np.isfinite(scale):
        raise ValueError(f"scale must be a positive number (got {scale!r})")
    basis = up_axis_basis(up or cloud.up) * scale
    rot = basis / scale
    return cloud.replace(points=cloud.points @ basis.T, frame_position=cloud.frame_position @ basis.T,
                         frame_rotation=np.einsum("ij,njk->nik", rot, cloud.frame_rotation), up="+z")


class GroundFrameParams(StageParams):
    up: Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"] = param(
        "auto", description="world axis pointing up; 'auto' takes the loader's (ORB-SLAM: -y)")
    scale: float = param(1.0, gt=0, description="factor applied to all coordinates (monocular scale → m)")
    units: Literal["keep", "m", "slam"] = param("keep", description="units after scaling ('keep' = loader's)")


@stage("transform.ground_frame", version=1, params=GroundFrameParams, inputs=("cloud",), outputs=("cloud",),
       description="Rotate a fixed up axis to +z (map x = world x) and scale; the ground is then x-y")
def run_ground_frame(inputs: dict, params: GroundFrameParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    if cloud.up == "+z" and params.up == "auto" and params.scale == 1.0:
        return {"cloud": cloud}
    if not (np.isfinite(cloud.frame_position).all() and np.isfinite(cloud.frame_rotation).all()):
        raise StageError("transform.ground_frame", "cloud has non-finite poses")
    out = to_ground_frame(cloud, up=None if params.up == "auto" else params.up, scale=params.scale)
    if params.units != "keep":
        out = out.replace(units=params.units)
    return {"cloud": out}


# --------------------------------------------------------------------------------------------------
# transform.align_floor


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3×3) taking unit vector ``a`` onto unit vector ``b`` (Rodrigues)."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-12:  # opposite: half a turn about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def basis_from_up(up: np.ndarray) -> np.ndarray:
    """Rotation ``A`` with ``map = A @ world`` whose z is ``up`` and whose x is world x made horizontal
    (world y if world x is nearly vertical)."""
    z = np.asarray(up, np.float64) / np.linalg.norm(up)
    x = np.array([1.0, 0.0, 0.0])
    if abs(x @ z) > 0.9:
        x = np.array([0.0, 1.0, 0.0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def find_floor(points: np.ndarray, *, up: tuple[float, float, float] = (0.0, 0.0, 1.0),
               distance_threshold: float = 0.02, max_tilt_deg: float = 20.0, min_inlier_ratio: float = 0.05,
               below: float | None = None,
               attempts: int = 6, num_iterations: int = 1000, seed: int = 0) -> dict | None:
    """Find the floor: the lowest plausible plane among Open3D RANSAC planes (``segment_plane``).

    Planes are peeled off one after another (at most ``attempts``); a plane is plausible when its
    normal is within ``max_tilt_deg`` of ``up``, it holds at least ``min_inlier_ratio`` of all points
    and, when ``below`` is given, it lies below that height along ``up`` (the sensors are above the
    floor). Of the plausible planes the lowest wins (a table top is a smaller, higher plane).

    Returns
    -------
    dict or None
        ``normal`` (unit, pointing up), ``offset`` (plane ``normal · p + offset = 0``), ``height`` (the
        plane's height along ``normal``), ``inlier_ratio``, ``tilt_deg`` (angle from ``up``),
        ``inliers`` (indices); None if no plane is plausible.
    """
    import open3d as o3d

    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    n_total = len(points)
    if n_total < 3:
        return None
    o3d.utility.random.seed(seed)
    remaining = np.arange(n_total)
    best = None
    for _ in range(attempts):
        if remaining.size < max(3, int(min_inlier_ratio * n_total)):
            break
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[remaining]))
        plane, inliers = pcd.segment_plane(distance_threshold, 3, num_iterations)
        inliers = remaining[np.asarray(inliers, np.int64)]
        normal, offset = np.asarray(plane[:3], np.float64), float(plane[3])
        scale = np.linalg.norm(normal)
        normal, offset = normal / scale, offset / scale
        if normal @ up < 0:
            normal, offset = -normal, -offset
        tilt = float(np.degrees(np.arccos(np.clip(normal @ up, -1.0, 1.0))))
        ratio = inliers.size / n_total
        height = -offset
        plausible = tilt <= max_tilt_deg and ratio >= min_inlier_ratio and (below is None or height < below)
        if plausible and (best is None or height < best["height"]):
            best = {"normal": normal, "offset": offset, "height": height, "inlier_ratio": ratio,
                    "tilt_deg": tilt, "inliers": inliers}
        remaining = np.setdiff1d(remaining, inliers, assume_unique=True)
    return best


def apply_rigid(cloud: PointMap, rotation: np.ndarray, translation: np.ndarray) -> PointMap:
    """``p ↦ R p + t`` on points and sensor positions; sensor rotations become ``R · R_frame``."""
    return cloud.replace(points=cloud.points @ rotation.T + translation,
                         frame_position=cloud.frame_position @ rotation.T + translation,
                         frame_rotation=np.einsum("ij,njk->nik", rotation, cloud.frame_rotation))


class AlignFloorParams(StageParams):
    method: Literal["ransac", "gravity", "axis"] = param(
        "ransac", description="ransac: find the floor plane; gravity: up = -gravity; axis: the loader's up axis")
    up: Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"] = param(
        "auto", description="up axis (axis method) or the hint RANSAC checks tilt against; auto = loader's")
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
        if self.gravity is not None and not np.linalg.norm(self.gravity) > 0:
            raise ValueError("'gravity' must be a non-zero vector")
        return self


def align_floor(cloud: PointMap, params: AlignFloorParams) -> tuple[PointMap, dict]:
    """Rotate and translate ``cloud`` so that up is +z and the floor is at z = 0 (see AlignFloorParams)."""
    hint = cloud.up if params.up == "auto" else params.up
    if params.method == "gravity":
        if params.gravity is not None:
            g = np.asarray(params.gravity, np.float64)
        else:
            g = read_gravity_down(params.gravity_file)
        basis = basis_from_up(-g / np.linalg.norm(g))
    else:
        basis = up_axis_basis(hint)
    levelled = apply_rigid(cloud, basis, np.zeros(3))
    sensors_z = float(np.median(levelled.frame_position[:, 2])) if cloud.n_frames else None
    report: dict = {"method": params.method}
    if params.method == "ransac" or params.find_height:
        # gravity / axis already give the orientation: the floor found for the height must be level
        max_tilt = params.max_tilt_deg if params.method == "ransac" else 5.0
        floor = find_floor(levelled.points, distance_threshold=params.distance_threshold, max_tilt_deg=max_tilt,
                           min_inlier_ratio=params.min_inlier_ratio, below=sensors_z,
                           num_iterations=params.num_iterations, seed=params.seed)
        if floor is None:
            if params.on_failure == "error":
                raise StageError("transform.align_floor",
                                 f"no plausible floor plane: none within {max_tilt}° of up holding "
                                 f">= {params.min_inlier_ratio:.0%} of the points below the sensors; set "
                                 "on_failure: axis to keep the up axis alone, or use method: gravity")
            report.update(fallback="axis", floor_height=0.0)
            return levelled.replace(up="+z"), report
        # only the RANSAC method trusts the plane's orientation; gravity/axis take its height only
        rotation = rotation_between(floor["normal"], [0.0, 0.0, 1.0]) if params.method == "ransac" else np.eye(3)
        height = floor["height"] if params.method == "ransac" else float(np.median(
            levelled.points[floor["inliers"], 2]))
        aligned = apply_rigid(levelled, rotation, np.array([0.0, 0.0, -height]))
        normal_in = basis.T @ floor["normal"]
        report.update(plane=[round(float(v), 6) for v in (*normal_in, floor["offset"])],
                      inlier_ratio=round(floor["inlier_ratio"], 4),
                      tilt_corrected_deg=round(floor["tilt_deg"] if params.method == "ransac" else 0.0, 3),
                      floor_height=round(height, 4))
        return aligned.replace(up="+z"), report
    return levelled.replace(up="+z"), report


@stage("transform.align_floor", version=1, params=AlignFloorParams, inputs=("cloud",), outputs=("cloud",),
       description="Level the map on its floor (Open3D RANSAC plane, or a gravity vector): up = +z, floor z = 0")
def run_align_floor(inputs: dict, params: AlignFloorParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    if cloud.n_points < 3:
        raise StageError("transform.align_floor", "cloud has fewer than 3 points (empty cloud?)")
    aligned, report = align_floor(cloud, params)
    return {"cloud": aligned, "report": report}


# --------------------------------------------------------------------------------------------------
# transform.align_trajectory


def umeyama(source: np.ndarray, target: np.ndarray, *, with_scale: bool = True
            ) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``target ≈ s R source + t`` of least squared error (Umeyama 1991), in any dimension.

    Parameters
    ----------
    source, target : (N, D) float
        Matched points (N ≥ D + 1, not all on one line), e.g. estimated and ground-truth positions.
    with_scale : bool
        Estimate the scale ``s`` (monocular SLAM); ``False`` fixes ``s = 1`` (a rigid transform).

    Returns
    -------
    scale : float
    rotation : (D, D) float64
        A proper rotation (determinant +1).
    translation : (D,) float64
        In the target's units.

    >>> s, R, t = umeyama(np.array([[0., 0], [1, 0], [0, 1]]), np.array([[1., 1], [1, 3], [-1, 1]]))
    >>> round(s, 6), np.round(R, 6).tolist(), np.round(t, 6).tolist()
    (2.0, [[0.0, -1.0], [1.0, 0.0]], [1.0, 1.0])
    """
    src = np.asarray(source, np.float64)
    dst = np.asarray(target, np.float64)
    if src.ndim != 2 or src.shape != dst.shape:
        raise ValueError(f"source and target must be matched (N, D) arrays (got {src.shape} and {dst.shape})")
    n, dim = src.shape
    if n < dim + 1:
        raise ValueError(f"a {dim}D similarity needs at least {dim + 1} matched points (got {n})")
    mu_src, mu_dst = src.mean(axis=0), dst.mean(axis=0)
    x, y = src - mu_src, dst - mu_dst
    var_src = float((x * x).sum() / n)
    if var_src <= 1e-18 * max(1.0, float(np.abs(src).max())) ** 2:
        raise ValueError("the source points all coincide: no rotation or scale can be estimated")
    u, d, vt = np.linalg.svd(y.T @ x / n)
    if d[0] <= 0 or (d > 1e-9 * d[0]).sum() < dim - 1:
        raise ValueError("the matched points are degenerate (all on one line): the rotation is not determined")
    sign = np.ones(dim)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[-1] = -1.0
    rotation = (u * sign) @ vt
    scale = float((d * sign).sum() / var_src) if with_scale else 1.0
    translation = mu_dst - scale * rotation @ mu_src
    return scale, rotation, translation


def apply_similarity(cloud: PointMap, scale: float, rotation: np.ndarray, translation: np.ndarray) -> PointMap:
    """``p ↦ s R p + t`` on points and sensor positions; sensor rotations become ``R · R_frame``."""
    return cloud.replace(points=scale * cloud.points @ rotation.T + translation,
                         frame_position=scale * cloud.frame_position @ rotation.T + translation,
                         frame_rotation=np.einsum("ij,njk->nik", rotation, cloud.frame_rotation))


def read_ground_truth(path: str, fmt: str = "auto", times_path: str | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps ``(N,)`` and camera positions ``(N, 3)`` of a ground-truth trajectory: TUM (8 columns)
    or KITTI (12 columns with times from ``times_path``, or 13 with a leading timestamp, as
    ``kitti_gt_poses/00.txt`` ships), through :func:`stages.load.read_trajectory`."""
    from .load import read_trajectory

    times, positions, _ = read_trajectory(path, fmt, times_path)
    return times, positions


def align_to_trajectory(cloud: PointMap, gt_times: np.ndarray, gt_positions: np.ndarray, *,
                        tolerance: float = 0.02, estimate_scale: bool = True
                        ) -> tuple[PointMap, dict]:
    """Map ``cloud`` into a ground-truth frame by the similarity between its frames and the poses.

    Each frame is matched to the ground-truth pose nearest in time (within ``tolerance``, the
    timestamps' unit, seconds); :func:`umeyama` on the matched camera centres gives ``s, R, t``,
    which is applied to every point and frame.

    Returns
    -------
    cloud : PointMap
        In the ground-truth frame and its units (metres for KITTI / TUM ground truth).
    report : dict
        ``matched`` frames, ``unmatched`` frames, ``scale`` (ground-truth units per cloud unit),
        ``rotation_deg`` (angle of R), ``ate_rmse`` (root-mean-square distance between the aligned and
        the ground-truth positions, ground-truth units: the absolute trajectory error) and ``ate_max``.
    """
    from .load import match_timestamps

    index = match_timestamps(np.asarray(cloud.frame_time, np.float64), np.asarray(gt_times, np.float64),
                             tolerance)
    ok = index >= 0
    if ok.sum() < 3:
        raise ValueError(f"only {int(ok.sum())} of {cloud.n_frames} frames match a ground-truth timestamp "
                         f"within {tolerance} s (need 3): check 'tolerance', 'times' and that both "
                         "trajectories are of one sequence")
    src, dst = cloud.frame_position[ok], gt_positions[index[ok]]
    scale, rotation, translation = umeyama(src, dst, with_scale=estimate_scale)
    residual = np.linalg.norm(scale * src @ rotation.T + translation - dst, axis=1)
    angle = float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0))))
    report = {"matched": int(ok.sum()), "unmatched": int((~ok).sum()), "scale": round(scale, 6),
              "rotation_deg": round(angle, 3), "ate_rmse": round(float(np.sqrt(np.mean(residual ** 2))), 6),
              "ate_max": round(float(residual.max()), 6)}
    return apply_similarity(cloud, scale, rotation, translation), report


class AlignTrajectoryParams(StageParams):
    trajectory: InputPath = param(description="ground-truth trajectory: TUM, KITTI 3x4 rows, or KITTI rows "
                                              "with a leading timestamp (13 numbers)")
    format: Literal["auto", "tum", "kitti"] = param("auto", description="trajectory format (auto: by columns)")
    times: InputPath | None = param(None, description="KITTI times.txt: one timestamp per pose (12-column "
                                                      "files without it are matched by row index)")
    tolerance: float = param(0.02, unit="s", ge=0, description="max |t_frame - t_pose| to match a frame")
    estimate_scale: bool = param(True, description="estimate the scale (monocular SLAM); false: rigid only")
    up: Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"] = param(
        "auto", description="up axis of the ground-truth world (auto: keep the cloud's; KITTI/ORB: -y)")
    units: Literal["m", "slam", "keep"] = param("m", description="units of the ground truth")


@stage("transform.align_trajectory", version=1, params=AlignTrajectoryParams, inputs=("cloud",),
       outputs=("cloud",),
       description="Similarity (Umeyama: scale, rotation, translation) from the frames to ground-truth poses "
                   "matched by timestamp; maps the whole cloud into the ground-truth frame")
def run_align_trajectory(inputs: dict, params: AlignTrajectoryParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    if cloud.n_frames < 3:
        raise StageError("transform.align_trajectory", f"the cloud has {cloud.n_frames} frames (need 3)")
    if not np.isfinite(cloud.frame_position).all():
        raise StageError("transform.align_trajectory", "cloud has non-finite frame positions")
    gt_times, gt_positions = read_ground_truth(params.trajectory, params.format, params.times)
    try:
        aligned, report = align_to_trajectory(cloud, gt_times, gt_positions, tolerance=params.tolerance,
                                              estimate_scale=params.estimate_scale)
    except ValueError as exc:
        raise StageError("transform.align_trajectory", str(exc)) from None
    if params.up != "auto":
        aligned = aligned.replace(up=params.up)
    if params.units != "keep":
        aligned = aligned.replace(units=params.units)
    return {"cloud": aligned, "report": report}

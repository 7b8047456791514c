"""ORB-SLAM map dumps: keyframe trajectories with their map points and observations, or with a plain
point cloud whose observations are estimated from the keyframes' frustums.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..model import OBSTACLE, PointMap, sort_observations
from ..progress import ProgressCallback
from ..transform.visibility import frustum_visibility
from .pointcloud import read_point_cloud
from .text import parse_plain_table, read_bytes, refuse_cut_tail
from .trajectory import match_timestamps, read_trajectory


def read_orbslam_map_points(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    r"""Read an ORB-SLAM2 dump: ``x y z t_1 ... t_k`` per map point (timestamps of observing keyframes).

    Parameters
    ----------
    path : str or Path
        The dump (plain or gzip).

    Returns
    -------
    points : (P, 3) float64
        Map point positions, SLAM units.
    obs_point : (E,) int64
        Index of the point of each observation.
    obs_time : (E,) float64
        Keyframe timestamp of each observation.
    line_numbers : (P,) int64
        The 1-based line of each point.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "map_points.txt"
    >>> _ = path.write_text("1 2 3 10.0 11.0\n4 5 6 11.0\n")
    >>> points, obs_point, obs_time, lines = read_orbslam_map_points(path)
    >>> points.tolist(), obs_point.tolist(), obs_time.tolist(), lines.tolist()
    ([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [0, 0, 1], [10.0, 11.0, 11.0], [1, 2])
    """
    data = read_bytes(path)
    values, counts, lines = parse_plain_table(data, path)
    if lines.size:
        refuse_cut_tail(data, path, int(lines[-1]))
    if counts.size == 0:
        raise InputFileError(path, "no map points found (empty file?)")
    short = np.flatnonzero(counts < 3)
    if short.size:
        k = short[0]
        raise InputFileError(path, f"expected 'x y z t_1 ... t_k', found {counts[k]} numbers", int(lines[k]))
    if not data.endswith(b"\n"):  # a cut just after a whole timestamp leaves a valid line: only the newline tells
        raise InputFileError(path, "the file ends without a newline: a map point dump ends every line with one, "
                                   "so it looks truncated (if it is complete, end it with a newline)",
                             int(lines[-1]))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    xyz_index = starts[:, None] + np.arange(3)
    points = values[xyz_index]
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise InputFileError(path, "non-finite map point position (NaN or inf)", int(lines[k]))
    n_obs = counts - 3
    obs_point = np.repeat(np.arange(len(counts)), n_obs)
    is_xyz = np.zeros(values.size, dtype=bool)
    is_xyz[xyz_index.ravel()] = True
    obs_time = values[~is_xyz]
    if not np.isfinite(obs_time).all():
        k = int(obs_point[np.flatnonzero(~np.isfinite(obs_time))[0]])
        raise InputFileError(path, "non-finite keyframe timestamp", int(lines[k]))
    return points, obs_point, obs_time, lines


def load_orbslam_dump(trajectory: str | Path, map_points: str | Path, *, trajectory_format: str = "auto",
                      times_path: str | Path | None = None, timestamp_tolerance: float = 1e-4,
                      up: str = "-y", units: str = "slam") -> tuple[PointMap, dict]:
    r"""Load an ORB-SLAM2 keyframe trajectory and its map points with observing-keyframe timestamps.

    Observations whose timestamp matches no keyframe (culled keyframes) are skipped and counted.

    Parameters
    ----------
    trajectory : str or Path
        Keyframe trajectory, TUM or KITTI (:func:`~stages.io.trajectory.read_trajectory`).
    map_points : str or Path
        The dump (:func:`read_orbslam_map_points`).
    trajectory_format : {"auto", "tum", "kitti"}
        The trajectory's format.
    times_path : str or Path, optional
        KITTI ``times.txt``.
    timestamp_tolerance : float
        Largest ``|t_obs - t_keyframe|`` of a match, seconds.
    up : str
        The world axis pointing up (ORB-SLAM: ``"-y"``).
    units : {"slam", "m"}
        ``"slam"`` for an arbitrary monocular scale, ``"m"`` if metric.

    Returns
    -------
    cloud : PointMap
        In the SLAM world frame (``up`` as given); every point an OBSTACLE.
    report : dict
        ``keyframes``, ``map_points``, ``observations``, ``culled_observations`` (skipped),
        ``unobserved_points`` (points left with no observer).

    Examples
    --------
    >>> import tempfile; folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "kf.txt").write_text("10.0 0 0 0 0 0 0 1\n11.0 1 0 0 0 0 0 1\n")
    >>> _ = (folder / "mp.txt").write_text("1 2 3 10.0 11.0\n4 5 6 11.0 12.0\n")  # 12.0: a culled keyframe
    >>> cloud, report = load_orbslam_dump(folder / "kf.txt", folder / "mp.txt")
    >>> cloud.n_frames, report["observations"], report["culled_observations"]
    (2, 3, 1)
    """
    times, positions, rotations = read_trajectory(trajectory, trajectory_format, times_path)
    points, obs_point, obs_time, lines = read_orbslam_map_points(map_points)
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


def load_trajectory_and_cloud(trajectory: str | Path, cloud: str | Path, *, trajectory_format: str = "auto",
                              times_path: str | Path | None = None, up: str = "-y", units: str = "slam",
                              fov_x_deg: float = 90.0, fov_y_deg: float = 70.0, min_range: float = 0.1,
                              max_range: float | None = None, progress: ProgressCallback | None = None,
                              cloud_frame: str = "trajectory", cloud_refine: bool = True) -> tuple[PointMap, dict]:
    r"""Load a plain trajectory plus a point cloud without observations; visibility from camera frustums.

    Parameters
    ----------
    trajectory : str or Path
        Keyframe trajectory, TUM or KITTI.
    cloud : str or Path
        Point cloud file (:func:`~stages.io.pointcloud.read_point_cloud`).
    trajectory_format, times_path, up, units
        As :func:`load_orbslam_dump`.
    fov_x_deg, fov_y_deg : float
        Full field of view of the cameras, degrees.
    min_range, max_range : float
        Visible distances from a camera, the cloud's units. ``max_range`` None: :func:`default_max_range`.
    progress : callable, optional
        ``progress(done, total, description)`` over the keyframes.
    cloud_frame : {"trajectory", "auto", "estimate"}
        Whether the cloud is in the trajectory's frame, or its similarity to it is estimated (``auto``:
        when it is detectably off): :func:`~stages.transform.align_cloud.place_cloud`.
    cloud_refine : bool
        An estimated placement is also refined stretch by stretch (``place_cloud``'s ``refine``).

    Returns
    -------
    cloud : PointMap
        In the SLAM world frame; every point an OBSTACLE.
    report : dict
        ``keyframes``, ``map_points``, ``observations``, ``unobserved_points``, and ``max_range`` (the
        value in effect) with ``max_range_rule``; ``cloud_offset`` and ``cloud_frame`` (and the fit's
        numbers when estimated) unless ``cloud_frame`` is ``trajectory``.

    Warns
    -----
    UserWarning
        When more than :data:`MANY_OBSERVATIONS` observations come out (naming ``max_range``).

    Examples
    --------
    >>> import tempfile; folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "kf.txt").write_text("10.0 0 0 0 0 0 0 1\n11.0 1 0 0 0 0 0 1\n")
    >>> _ = (folder / "cloud.obj").write_text("v 0 0 2\nv 0.5 0 3\nv 0 0 -2\n")  # the last one behind the cameras
    >>> cloud, report = load_trajectory_and_cloud(folder / "kf.txt", folder / "cloud.obj", max_range=10.0)
    >>> report["observations"], report["unobserved_points"]
    (4, 1)
    """
    times, positions, rotations = read_trajectory(trajectory, trajectory_format, times_path)
    points = read_point_cloud(cloud)
    placed = {}
    if cloud_frame != "trajectory":
        from ..transform.align_cloud import place_cloud

        points, placed = place_cloud(points, positions, rotations, up=up, cloud_frame=cloud_frame, fov_y_deg=fov_y_deg,
                                     refine=cloud_refine)
    rule = "given"
    if max_range is None:
        max_range, rule = default_max_range(positions, points), "10 x median keyframe spacing"
    if not min_range < max_range:
        raise ValueError(f"max_range ({max_range:.4g}) must be > min_range ({min_range})")
    obs_frame, obs_point = frustum_visibility(points, positions, rotations, fov_x_deg=fov_x_deg,
                                              fov_y_deg=fov_y_deg, min_range=min_range,
                                              max_range=max_range, progress=progress)
    observed = np.zeros(len(points), dtype=bool)
    observed[obs_point] = True
    cloud_map = PointMap(times, positions, rotations, points, np.full(len(points), OBSTACLE, np.uint8),
                         obs_frame, obs_point, up=up, units=units)
    if obs_frame.size > MANY_OBSERVATIONS:
        warnings.warn(f"{obs_frame.size / 1e6:.1f} M observations from frustum visibility (max_range "
                      f"{max_range:.4g}): ray casting them is slow and memory-hungry; lower 'max_range'",
                      stacklevel=2)
    return cloud_map, {"keyframes": int(len(times)), "map_points": int(len(points)),
                       "observations": int(obs_frame.size), "unobserved_points": int((~observed).sum()),
                       "max_range": round(float(max_range), 6), "max_range_rule": rule, **placed}


#: more observations than this get a warning naming ``max_range``
MANY_OBSERVATIONS = 20_000_000


def default_max_range(positions: np.ndarray, points: np.ndarray) -> float:
    """Farthest visible distance for a trajectory + cloud without observations, from the data.

    Ten times the median distance between consecutive keyframes (keyframes are spawned when the view has
    changed enough, so their spacing tracks the scene's scale whatever the monocular scale is), and at
    most the diagonal of the cloud's bounding box.

    Parameters
    ----------
    positions : (F, 3) float
        Keyframe positions.
    points : (P, 3) float
        The cloud.

    Returns
    -------
    float
        In the cloud's units.

    Examples
    --------
    >>> default_max_range(np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]), np.array([[0.0, 0, 0], [30, 0, 0]]))
    1.0
    """
    steps = np.linalg.norm(np.diff(np.asarray(positions, np.float64), axis=0), axis=1)
    steps = steps[steps > 0]
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else np.inf
    if steps.size == 0:
        if not np.isfinite(diagonal) or diagonal <= 0:
            raise ValueError("cannot derive max_range (one keyframe position, empty cloud); give 'max_range'")
        return diagonal
    return float(min(10.0 * np.median(steps), diagonal))

"""Similarity transforms: a cloud mapped into the frame (and units) of a ground-truth trajectory.

The rotation angle of the report is written out (``arccos((tr R - 1) / 2)``) rather than taken from
``scipy.spatial.transform.Rotation.magnitude``, which differs in the last bits.
"""

from __future__ import annotations

import numpy as np

from ..io.trajectory import match_timestamps, read_trajectory
from ..model import PointMap


def umeyama(source: np.ndarray, target: np.ndarray, *, with_scale: bool = True
            ) -> tuple[float, np.ndarray, np.ndarray]:
    """Fit the similarity ``target ≈ s R source + t`` of least squared error (Umeyama 1991), any dimension.

    Parameters
    ----------
    source, target : (N, D) float
        Matched points (N ≥ D, not all on one line: three suffice in 3D), e.g. estimated and ground-truth positions.
    with_scale : bool
        Estimate the scale ``s`` (monocular SLAM); ``False`` fixes ``s = 1`` (a rigid transform).

    Returns
    -------
    scale : float
        Target units per source unit.
    rotation : (D, D) float64
        A proper rotation (determinant +1).
    translation : (D,) float64
        In the target's units.

    Examples
    --------
    >>> s, R, t = umeyama(np.array([[0., 0], [1, 0], [0, 1]]), np.array([[1., 1], [1, 3], [-1, 1]]))
    >>> round(s, 6), np.round(R, 6).tolist(), np.round(t, 6).tolist()
    (2.0, [[0.0, -1.0], [1.0, 0.0]], [1.0, 1.0])
    """
    src = np.asarray(source, np.float64)
    dst = np.asarray(target, np.float64)
    if src.ndim != 2 or src.shape != dst.shape:
        raise ValueError(f"source and target must be matched (N, D) arrays (got {src.shape} and {dst.shape})")
    n, dim = src.shape
    if n < dim:  # D points not on one line fix a D-dimensional similarity; the rank test below checks the line
        raise ValueError(f"a {dim}D similarity needs at least {dim} matched points (got {n})")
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
    """Move and scale a cloud: ``p ↦ s R p + t``.

    Parameters
    ----------
    cloud : PointMap
        Any cloud.
    scale : float
        ``s``.
    rotation : (3, 3) float
        ``R``.
    translation : (3,) float
        ``t``, in the new units.

    Returns
    -------
    PointMap
        Points and sensor positions mapped; sensor rotations become ``R · R_frame``.

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.0, 2.0, 3.0]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> quarter = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    >>> moved = apply_similarity(cloud, 2.0, quarter, np.array([10.0, 0, 0]))
    >>> moved.points.tolist(), moved.frame_position.tolist()
    ([[6.0, 2.0, 6.0]], [[10.0, 0.0, 0.0]])
    """
    return cloud.replace(points=scale * cloud.points @ rotation.T + translation,
                         frame_position=scale * cloud.frame_position @ rotation.T + translation,
                         frame_rotation=np.einsum("ij,njk->nik", rotation, cloud.frame_rotation),
                         scale=None if cloud.scale is None else cloud.scale / scale)  # metres per (new) unit


def read_ground_truth(path: str, fmt: str = "auto", times_path: str | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    r"""Timestamps and camera positions of a ground-truth trajectory.

    Parameters
    ----------
    path : str
        TUM (8 columns) or KITTI (12 columns with times from ``times_path``, or 13 with a leading
        timestamp, as ``kitti_gt_poses/00.txt`` ships), through :func:`stages.io.trajectory.read_trajectory`.
    fmt : {"auto", "tum", "kitti"}
        The format (auto: by the number of columns).
    times_path : str, optional
        KITTI ``times.txt``: one timestamp per pose.

    Returns
    -------
    times : (N,) float64
        Seconds (or the row index).
    positions : (N, 3) float64
        Camera centres, in the trajectory's units.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "groundtruth.txt"
    ...     _ = path.write_text("# timestamp tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n2.0 1 0.5 0 0 0 0 1\n")
    ...     times, positions = read_ground_truth(str(path))
    >>> times.tolist(), positions.tolist()
    ([1.0, 2.0], [[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]])
    """
    times, positions, _ = read_trajectory(path, fmt, times_path)
    return times, positions


def _rotation_deg(rotation: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0))))


def align_to_trajectory(cloud: PointMap, gt_times: np.ndarray, gt_positions: np.ndarray, *,
                        tolerance: float = 0.02, estimate_scale: bool = True
                        ) -> tuple[PointMap, dict]:
    """Map ``cloud`` into a ground-truth frame by the similarity between its frames and the poses.

    Each frame is matched to the ground-truth pose nearest in time (within ``tolerance``);
    :func:`umeyama` on the matched camera centres gives ``s, R, t``, which is applied to every point
    and frame.

    Parameters
    ----------
    cloud : PointMap
        At least 3 frames matching a ground-truth timestamp.
    gt_times : (N,) float
        Ground-truth timestamps, in the unit of the cloud's ``frame_time`` (seconds).
    gt_positions : (N, 3) float
        Ground-truth camera centres.
    tolerance : float
        Largest ``|t_frame - t_pose|`` of a match, in the timestamps' unit.
    estimate_scale : bool
        Estimate the scale (monocular SLAM); ``False``: a rigid transform.

    Returns
    -------
    cloud : PointMap
        In the ground-truth frame and its units (metres for KITTI / TUM ground truth).
    report : dict
        ``matched`` frames, ``unmatched`` frames, ``scale`` (ground-truth units per cloud unit),
        ``rotation_deg`` (angle of R), ``ate_rmse`` (root-mean-square distance between the aligned and
        the ground-truth positions, ground-truth units: the absolute trajectory error) and ``ate_max``.

    Examples
    --------
    The ground truth is the cloud's 4 frames doubled and moved by 5 along x (the 4th within 0.02 s);
    the cloud's one point (1, 1, 0) goes to (7, 2, 0):

    >>> pos = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> cloud = PointMap(np.array([1.0, 2, 3, 4]), pos, np.repeat(np.eye(3)[None], 4, 0), np.array([[1.0, 1, 0]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> truth = np.r_[2 * pos + [5, 0, 0], [[0, 0, 0]]]
    >>> aligned, report = align_to_trajectory(cloud, np.array([1.0, 2, 3, 4.01, 9]), truth)
    >>> (aligned.points.round(6) + 0.0).tolist(), report["scale"], report["matched"], report["ate_rmse"]
    ([[7.0, 2.0, 0.0]], 2.0, 4, 0.0)
    """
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
    report = {"matched": int(ok.sum()), "unmatched": int((~ok).sum()), "scale": round(scale, 6),
              "rotation_deg": round(_rotation_deg(rotation), 3),
              "ate_rmse": round(float(np.sqrt(np.mean(residual ** 2))), 6),
              "ate_max": round(float(residual.max()), 6)}
    return apply_similarity(cloud, scale, rotation, translation), report

"""The vertical part of :func:`~stages.transform.align_cloud.fit_cloud_to_trajectory`: once the cloud is
turned, scaled and shifted in the ground plane, level it on the floor under the keyframes and find its height
offset from the cameras' vertical field of view.
"""

from __future__ import annotations

import numpy as np


def _level(moved: np.ndarray, path: np.ndarray, spacing: float, max_tilt_deg: float = 10.0
           ) -> tuple[np.ndarray, np.ndarray]:
    """The tilt (map frame, about the path's centre) that makes the lowest points under the keyframes level.

    Under each keyframe (cloud points within one spacing of it in the ground plane, at least 10) the
    80th percentile of the drop below the camera is taken as the floor's depth (a road under a car's
    camera); a plane ``depth = a + b x + c y`` fitted to them over the keyframes (least squares, again
    without the residuals beyond 3 robust sigmas) gives the cloud's tilt against the trajectory, and the
    rotation taking the plane's normal to up removes it. Identity when fewer than 20 keyframes qualify
    or the tilt exceeds ``max_tilt_deg``.
    """
    from scipy.spatial import cKDTree

    from .frames import rotation_between

    pivot = np.median(path, axis=0)
    cams = path[:: max(1, len(path) // 500)]
    near = cKDTree(moved[:, :2]).query_ball_point(cams[:, :2], spacing)
    rows = [(c[0], c[1], float(np.percentile(c[2] - moved[n, 2], 80))) for c, n in zip(cams, near, strict=True)
            if len(n) >= 10]
    if len(rows) < 20:
        return np.eye(3), pivot
    xyd = np.asarray(rows)
    design = np.c_[np.ones(len(xyd)), xyd[:, :2] - pivot[:2]]
    keep = np.ones(len(xyd), dtype=bool)
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(design[keep], xyd[keep, 2], rcond=None)
        residual = xyd[:, 2] - design @ coef
        keep = np.abs(residual) <= 3 * 1.4826 * np.median(np.abs(residual[keep])) + 1e-12
    # floor: z = cam_z - depth, so z + b x + c y = const: normal (b, c, 1)
    normal = np.array([coef[1], coef[2], 1.0])
    if np.degrees(np.arccos(1 / np.linalg.norm(normal))) > max_tilt_deg:
        return np.eye(3), pivot
    return rotation_between(normal, [0.0, 0.0, 1.0]), pivot


def _height_offset(moved: np.ndarray, path: np.ndarray, basis: np.ndarray, rotations: np.ndarray,
                   fov_y_deg: float, max_range: float) -> float:
    """The vertical shift (map z) under which the most (keyframe, point) pairs within ``max_range`` in the
    ground plane have the point inside the keyframe's vertical field of view.

    For each pair the shifts that keep the point in view form an interval (three linear conditions on the
    shift: in front, below the top edge, above the bottom edge); the answer is the middle of the shifts
    covered by the most intervals.
    """
    from scipy.spatial import cKDTree

    subset = moved[:: max(1, len(moved) // 5_000)]
    path, rotations = path[:: max(1, len(path) // 500)], rotations[:: max(1, len(path) // 500)]
    pairs = cKDTree(path[:, :2]).sparse_distance_matrix(cKDTree(subset[:, :2]), max_range, output_type="ndarray")
    frame, idx = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    if idx.size == 0:
        return float(np.median(path[:, 2]) - np.median(moved[:, 2]))
    rel = subset[idx] - path[frame]
    forward = (rotations[:, :, 2] @ basis.T)[frame]  # camera z and y axes in map coordinates
    down = (rotations[:, :, 1] @ basis.T)[frame]
    tan_y = np.tan(np.radians(fov_y_deg) / 2)
    z0, y0 = np.einsum("ij,ij->i", rel, forward), np.einsum("ij,ij->i", rel, down)
    a, b = forward[:, 2], down[:, 2]  # d z / d shift, d y / d shift
    lo, hi = np.full(len(rel), -np.inf), np.full(len(rel), np.inf)
    for c, m in ((z0, a), (tan_y * z0 - y0, tan_y * a - b), (tan_y * z0 + y0, tan_y * a + b)):  # c + m dz >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            root = -c / m
        lo = np.where(m > 0, np.maximum(lo, root), lo)
        hi = np.where(m < 0, np.minimum(hi, root), hi)
        hi = np.where((m == 0) & (c < 0), -np.inf, hi)
    ok = lo < hi
    if not ok.any():
        return float(np.median(path[:, 2]) - np.median(moved[:, 2]))
    events = np.concatenate([lo[ok], hi[ok]])
    steps = np.concatenate([np.ones(ok.sum()), -np.ones(ok.sum())])
    order = np.lexsort((steps, events))  # at a tie, closings (-1) first
    cover = np.cumsum(steps[order])
    best = int(np.argmax(cover))
    ends = events[order]
    upper = ends[best + 1] if best + 1 < len(ends) else ends[best]
    return float((ends[best] + upper) / 2)

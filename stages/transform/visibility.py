"""Which points each camera would see: frustum visibility for a cloud that has no observations."""

from __future__ import annotations

import numpy as np

from ..model import sort_observations
from ..progress import ProgressCallback, tracked


def frustum_visibility(points: np.ndarray, positions: np.ndarray, rotations: np.ndarray, *,
                       fov_x_deg: float, fov_y_deg: float, min_range: float, max_range: float,
                       progress: ProgressCallback | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Find the points each camera would see: inside its frustum and between ``min_range`` and ``max_range``.

    Cameras look along their +z axis with x right and y down (ORB-SLAM, KITTI, TUM convention).
    Occlusion is not modelled. Candidate points come from a SciPy KD-tree radius search (no Open3D: its
    import alone took seconds), in blocks of cameras.

    Parameters
    ----------
    points : (P, 3) float
        The cloud, any units.
    positions : (F, 3) float
        Camera centres, same units as ``points``.
    rotations : (F, 3, 3) float
        Camera→world rotations.
    fov_x_deg, fov_y_deg : float
        Full horizontal and vertical field of view, in degrees.
    min_range, max_range : float
        Distance limits from the camera centre, in the cloud's units.
    progress : callable, optional
        ``progress(done, total, description)``, told after each block of cameras.

    Returns
    -------
    obs_frame, obs_point : (E,) int32
        Observation links, sorted by frame.

    Examples
    --------
    Camera 0 looks along +z, camera 1 (turned half a turn about x) along −z. Camera 0 sees points 0
    and 4; point 2 is outside its 90° field of view, point 3 nearer than 0.5; camera 1 sees point 1:

    >>> points = np.array([[0, 0, 1.0], [0, 0, -1], [5, 0, 1], [0, 0, 0.1], [0.2, 0.1, 2]])
    >>> rotations = np.stack([np.eye(3), np.diag([1.0, -1, -1])])
    >>> frames, seen = frustum_visibility(points, np.zeros((2, 3)), rotations, fov_x_deg=90, fov_y_deg=60,
    ...                                   min_range=0.5, max_range=10)
    >>> frames.tolist(), seen.tolist()
    ([0, 0, 1], [0, 4, 1])
    """
    from scipy.spatial import cKDTree

    points = np.ascontiguousarray(points, np.float64)
    positions = np.asarray(positions, np.float64)
    tree = cKDTree(points)
    tan_x = np.tan(np.radians(fov_x_deg) / 2)
    tan_y = np.tan(np.radians(fov_y_deg) / 2)
    blocks = range(0, len(positions), _CAMERAS_PER_BLOCK)
    frames, pts = [], []
    for start in tracked(blocks, total=len(blocks), description="frustum visibility", progress=progress):
        stop = min(start + _CAMERAS_PER_BLOCK, len(positions))
        pairs = cKDTree(positions[start:stop]).sparse_distance_matrix(tree, max_range, output_type="ndarray")
        if not pairs.size:
            continue
        frame = pairs["i"].astype(np.int64) + start
        idx = pairs["j"].astype(np.int64)
        # world → camera: R^T (p - c), one rotation per candidate pair
        cam = np.einsum("nij,ni->nj", rotations[frame], points[idx] - positions[frame])
        z = cam[:, 2]
        seen = (z > 0) & (np.abs(cam[:, 0]) <= tan_x * z) & (np.abs(cam[:, 1]) <= tan_y * z)
        seen &= np.einsum("ij,ij->i", cam, cam) >= min_range * min_range
        frames.append(frame[seen])
        pts.append(idx[seen])
    if not frames:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    return sort_observations(np.concatenate(frames), np.concatenate(pts))


#: cameras per radius-search block (bounds the candidate pairs held at once)
_CAMERAS_PER_BLOCK = 128

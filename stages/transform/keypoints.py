"""ORB keypoints of colour frames, lifted to 3D with the depth, and chained across frames into tracks.

The steps of :func:`stages.transform.keypoint_map.keypoint_map`, one frame (or one pair of frames) at
a time. OpenCV is imported when a keypoint function runs, so that importing this module does not load
it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a camera, pixels."""

    fx: float
    fy: float
    cx: float
    cy: float

    def tuple(self) -> tuple[float, float, float, float]:
        """Return ``(fx, fy, cx, cy)``."""
        return (self.fx, self.fy, self.cx, self.cy)


def detect_orb(gray: np.ndarray, *, nfeatures: int = 1000, fast_threshold: int = 20
               ) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ORB keypoints of an 8-bit grey image.

    Parameters
    ----------
    gray : (H, W) uint8
        The image.
    nfeatures : int
        Most keypoints kept.
    fast_threshold : int
        ORB's FAST corner threshold (grey levels).

    Returns
    -------
    uv : (N, 2) float64
        Pixel positions ``(u, v)``.
    descriptors : (N, 32) uint8
        The 256-bit descriptors.

    Examples
    --------
    A white square on black has its corners as keypoints (ORB keeps 31 pixels off the image border):

    >>> image = np.zeros((128, 128), np.uint8)
    >>> image[48:80, 48:80] = 255
    >>> uv, descriptors = detect_orb(image)
    >>> sorted({(round(u), round(v)) for u, v in uv}), descriptors.shape[1]
    ([(49, 49), (49, 78), (78, 49), (78, 78)], 32)
    """
    import cv2

    orb = cv2.ORB_create(nfeatures=int(nfeatures), fastThreshold=int(fast_threshold))
    keypoints, descriptors = orb.detectAndCompute(gray, None)
    if not keypoints or descriptors is None:
        return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
    return np.array([k.pt for k in keypoints], np.float64), descriptors


def color_to_depth_pixels(uv: np.ndarray, *, color: tuple[float, float, float, float],
                          depth: tuple[float, float, float, float]) -> np.ndarray:
    """Map colour pixels to depth pixels, assuming one optical centre: rescale by both intrinsics.

    ``u_d = cx_d + (u_c - cx_c) fx_d / fx_c`` and likewise for ``v``.

    Parameters
    ----------
    uv : (N, 2) float
        Colour pixels ``(u, v)``.
    color, depth : tuple of 4 float
        ``(fx, fy, cx, cy)`` of the colour and of the depth camera, pixels.

    Returns
    -------
    (N, 2) float64
        Depth pixels ``(u, v)``.

    Examples
    --------
    >>> color_to_depth_pixels(np.array([[320.0, 240.0], [425.0, 240.0]]), color=(525, 525, 320, 240),
    ...                       depth=(585, 585, 320, 240))
    array([[320., 240.],
           [437., 240.]])
    """
    cfx, cfy, ccx, ccy = color
    dfx, dfy, dcx, dcy = depth
    uv = np.asarray(uv, np.float64)
    return np.stack([dcx + (uv[:, 0] - ccx) * dfx / cfx, dcy + (uv[:, 1] - ccy) * dfy / cfy], axis=1)


def sample_depth(depth_m: np.ndarray, uv: np.ndarray, *, window: int = 1, max_depth_step: float = 0.1,
                 depth_trunc: float = 4.0) -> np.ndarray:
    """Depth at sub-pixel positions: the median of the valid depths in a window around each.

    Parameters
    ----------
    depth_m : (H, W) float
        Depth image, metres (0 = invalid).
    uv : (N, 2) float
        Positions ``(u, v)``, pixels; the window is centred on the nearest pixel.
    window : int
        Half size of the ``(2 window + 1)²`` window, pixels.
    max_depth_step : float
        Largest spread of the window's valid depths, metres.
    depth_trunc : float
        Valid depths are ``0 < z <= depth_trunc``, metres.

    Returns
    -------
    (N,) float64
        Metres; NaN where the position is outside the image, fewer than half the window is valid, or the
        valid depths span more than ``max_depth_step``.

    Examples
    --------
    >>> d = np.full((5, 5), 2.0); d[0, :] = 0.0
    >>> sample_depth(d, np.array([[2.0, 2.0], [2.2, 1.4], [2.2, 0.4], [9.0, 9.0]]))
    array([ 2.,  2., nan, nan])
    """
    h, w = depth_m.shape
    n = len(uv)
    out = np.full(n, np.nan)
    if n == 0:
        return out
    u = np.rint(uv[:, 0]).astype(np.int64)
    v = np.rint(uv[:, 1]).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    offsets = np.arange(-window, window + 1)
    du, dv = np.meshgrid(offsets, offsets)
    uu = np.clip(u[inside, None] + du.reshape(1, -1), 0, w - 1)
    vv = np.clip(v[inside, None] + dv.reshape(1, -1), 0, h - 1)
    z = depth_m[vv, uu].astype(np.float64)
    valid = (z > 0) & (z <= depth_trunc) & np.isfinite(z)
    count = valid.sum(axis=1)
    ranked = np.sort(np.where(valid, z, np.inf), axis=1)  # the valid depths first, in order
    rows = np.arange(len(z))
    lo_mid, hi_mid = np.maximum(count - 1, 0) // 2, np.maximum(count, 1) // 2
    med = 0.5 * (ranked[rows, lo_mid] + ranked[rows, np.minimum(hi_mid, z.shape[1] - 1)])
    step = np.where(count > 0, np.where(valid, z, -np.inf).max(axis=1) - ranked[:, 0], np.inf)
    good = (count * 2 >= valid.shape[1]) & (step <= max_depth_step)
    out[np.flatnonzero(inside)] = np.where(good, med, np.nan)
    return out


def lift_pixels(uv: np.ndarray, z: np.ndarray, *, fx: float, fy: float, cx: float, cy: float,
                rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Back-project depth pixels with their depths and move them by the camera's pose.

    Parameters
    ----------
    uv : (N, 2) float
        Depth pixels ``(u, v)``.
    z : (N,) float
        Depths, metres.
    fx, fy, cx, cy : float
        The depth camera's intrinsics, pixels.
    rotation : (3, 3) float
        Camera→frame rotation.
    position : (3,) float
        Camera centre in the frame, metres.

    Returns
    -------
    (N, 3) float64
        Points in the frame, metres.

    Examples
    --------
    >>> lift_pixels(np.array([[3.0, 2.0]]), np.array([2.0]), fx=2.0, fy=2.0, cx=1.0, cy=2.0,
    ...             rotation=np.eye(3), position=np.array([0.0, 0.0, 1.0]))
    array([[2., 0., 3.]])
    """
    cam = np.stack([(uv[:, 0] - cx) * z / fx, (uv[:, 1] - cy) * z / fy, z], axis=1)
    return np.einsum("ij,nj->ni", rotation, cam) + position


def _frame_pair_matches(matcher, descriptors: np.ndarray, points: np.ndarray, a: tuple[int, int],
                        b: tuple[int, int], *, max_hamming: int, merge_distance: float
                        ) -> tuple[np.ndarray, np.ndarray] | None:
    """Match the keypoints ``a[0]:a[1]`` with ``b[0]:b[1]``: the accepted pairs (global indices)."""
    found = matcher.match(descriptors[a[0]:a[1]], descriptors[b[0]:b[1]])
    if not found:
        return None
    q = np.array([m.queryIdx for m in found]) + a[0]
    t = np.array([m.trainIdx for m in found]) + b[0]
    d = np.array([m.distance for m in found])
    ok = (d <= max_hamming) & (np.linalg.norm(points[q] - points[t], axis=1) <= merge_distance)
    return q[ok], t[ok]


def match_tracks(frame_of: np.ndarray, points: np.ndarray, descriptors: np.ndarray, *, match_frames: int = 2,
                 max_hamming: int = 50, merge_distance: float = 0.05) -> tuple[np.ndarray, int]:
    """Chain keypoints of nearby frames into tracks (one track = one 3D point).

    Brute-force Hamming matching with a cross check; a match whose lifted points lie within
    ``merge_distance`` is the same point seen twice; matches are chained (connected components).

    Parameters
    ----------
    frame_of : (N,) int
        Frame of each keypoint, non-decreasing.
    points : (N, 3) float
        Lifted keypoints, metres.
    descriptors : (N, 32) uint8
        ORB descriptors.
    match_frames : int
        Each frame is matched with the next ``match_frames`` frames.
    max_hamming : int
        Largest descriptor distance of a match, bits.
    merge_distance : float
        Largest distance between the lifted points of a match, metres.

    Returns
    -------
    track : (N,) int64
        Track index of each keypoint (0 … T-1, in order of first appearance).
    matches : int
        Matches accepted.

    Examples
    --------
    Keypoints 0, 2 and 4 (frames 0, 1, 2) share a descriptor and lie within 2 cm: one track; 1 and 3
    share another but lie 0.5 m apart: two tracks:

    >>> desc = np.random.default_rng(0).integers(0, 256, (2, 32), dtype=np.uint8)
    >>> points = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0.01], [1, 0, 0.5], [0, 0, 0.02]])
    >>> track, matches = match_tracks(np.array([0, 0, 1, 1, 2]), points, desc[[0, 1, 0, 1, 0]])
    >>> track.tolist(), matches
    ([0, 1, 0, 2, 0], 3)
    """
    import cv2
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(frame_of)
    if n == 0:
        return np.zeros(0, np.int64), 0
    n_frames = int(frame_of.max()) + 1
    bounds = np.searchsorted(frame_of, np.arange(n_frames + 1))
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    edges_a, edges_b = [], []
    for f in range(n_frames):
        if bounds[f + 1] - bounds[f] == 0:
            continue
        for g in range(f + 1, min(n_frames, f + 1 + match_frames)):
            if bounds[g + 1] - bounds[g] == 0:
                continue
            found = _frame_pair_matches(matcher, descriptors, points, (bounds[f], bounds[f + 1]),
                                        (bounds[g], bounds[g + 1]), max_hamming=max_hamming,
                                        merge_distance=merge_distance)
            if found is not None:
                edges_a.append(found[0])
                edges_b.append(found[1])
    a = np.concatenate(edges_a) if edges_a else np.zeros(0, np.int64)
    b = np.concatenate(edges_b) if edges_b else np.zeros(0, np.int64)
    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    # renumber the tracks in order of first appearance
    _, first, inverse = np.unique(label, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    return rank[inverse].astype(np.int64), int(len(a))

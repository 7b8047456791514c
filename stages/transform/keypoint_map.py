"""The sparse keypoint map of an RGB-D sequence: the map a feature-based visual SLAM system would build.

For each frame:

1. **Keypoints.** OpenCV ORB (``cv2.ORB_create``) on the grey colour image: up to ``nfeatures``
   keypoints with their 256-bit descriptors (:func:`~stages.transform.keypoints.detect_orb`).
2. **Colour → depth pixel.** The colour camera is not registered to the depth camera in 7-Scenes (and
   in general). We assume both cameras share one optical centre and rescale by the intrinsics:
   ``u_d = cx_d + (u_c - cx_c) fx_d / fx_c`` (and likewise for ``v``). 7-Scenes' colour camera has
   fx = fy ≈ 525, its depth camera 585, so a keypoint near the colour image's border falls outside the
   depth image and is dropped. The ~2.5 cm baseline between the two cameras is ignored: it shifts a
   keypoint by ``fx · b / z`` ≈ 6 px at 2.5 m, so points on thin structures may take the depth of what
   lies behind them. TUM RGB-D depth is registered to colour.
3. **Depth.** The median of the valid depths (``0 < z <= depth_trunc``) in the ``(2·window+1)²``
   pixels around the depth pixel; a keypoint is dropped when fewer than half the window is valid or
   the window spans a depth step larger than ``max_depth_step`` (it sits on an occlusion edge, where
   the unregistered colour makes the depth ambiguous).
4. **Lifting.** ``((u_d - cx_d) z / fx_d, (v_d - cy_d) z / fy_d, z)`` in the depth camera, then the
   frame's camera→world pose, then the z-up map frame (``basis``).

**Merging observations.** A keypoint is matched against the keypoints of the next ``match_frames``
frames (brute-force Hamming matching with a cross check, at most ``max_hamming`` bits apart); a match
whose two lifted points lie within ``merge_distance`` metres is the same 3D point seen twice. Matches
are chained into tracks; each track becomes one map point at the median of its lifted positions,
observed by every frame of the track. Tracks seen by fewer than ``min_observations`` frames are
dropped, as a SLAM system culls points it could not re-observe.

An optional height band classifies the points as :func:`stages.transform.depth.load_rgbd` does; the
floor height is estimated from the **dense** depth of a sample of the frames (every 8th pixel of up to
20 frames), since the sparse keypoints may hold few floor points.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from ..classify.height import class_counts, height_band_classes, reference_heights
from ..io.images import read_depth_image, read_gray
from ..model import OBSTACLE, PointMap, sort_observations
from ..progress import ProgressCallback, tracked
from .depth import clean_depth, poses_in_map
from .floor import estimate_floor_height
from .keypoints import Intrinsics, color_to_depth_pixels, detect_orb, lift_pixels, match_tracks, sample_depth

if TYPE_CHECKING:
    from ..io.rgbd import RgbdSequence


def _dense_floor_z(image: np.ndarray, depth: Intrinsics, depth_trunc: float, rotation: np.ndarray,
                   position: np.ndarray) -> np.ndarray:
    """Map z of every 8th pixel's valid depth (the sample the floor height is estimated from)."""
    v, u = np.mgrid[0:image.shape[0]:8, 0:image.shape[1]:8]
    zz = image[v, u]
    use = (zz > 0) & (zz <= depth_trunc)
    return lift_pixels(np.stack([u[use], v[use]], axis=1).astype(np.float64), zz[use], fx=depth.fx,
                       fy=depth.fy, cx=depth.cx, cy=depth.cy, rotation=rotation, position=position)[:, 2]


def _keypoint_frames(sequence: RgbdSequence, color_paths: tuple[str, ...], positions: np.ndarray,
                     rotations: np.ndarray, *, depth: Intrinsics, color: Intrinsics, depth_scale: float,
                     depth_trunc: float, orb: dict, sampling: dict, threads: int,
                     progress: ProgressCallback | None) -> list:
    """Per frame, in parallel: ``(lifted points, their descriptors, keypoints detected, floor z or None)``."""
    n = len(sequence.depth_paths)
    shape = read_depth_image(sequence.depth_paths[0]).shape
    floor_sample = set(np.linspace(0, n - 1, min(n, 20)).astype(int).tolist())

    def one(f: int):
        image = clean_depth(read_depth_image(sequence.depth_paths[f], shape)).astype(np.float64) / depth_scale
        uv_c, desc = detect_orb(read_gray(color_paths[f]), **orb)
        uv_d = color_to_depth_pixels(uv_c, color=color.tuple(), depth=depth.tuple())
        z = sample_depth(image, uv_d, depth_trunc=depth_trunc, **sampling)
        ok = np.isfinite(z)
        pts = lift_pixels(uv_d[ok], z[ok], fx=depth.fx, fy=depth.fy, cx=depth.cx, cy=depth.cy,
                          rotation=rotations[f], position=positions[f])
        floor_z = (_dense_floor_z(image, depth, depth_trunc, rotations[f], positions[f])
                   if f in floor_sample else None)
        return pts, desc[ok], len(uv_c), floor_z

    workers = threads or os.cpu_count() or 1
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(tracked(pool.map(one, range(n)), total=n, description="ORB keypoints", progress=progress))


def _track_points(lifted: np.ndarray, frame_of: np.ndarray, track_of: np.ndarray, min_observations: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Make one map point per track seen by ``min_observations`` frames (the median of its positions).

    Returns ``(points, obs_frame, obs_point)``: one observation per (frame, point).
    """
    n_tracks = int(track_of.max()) + 1 if len(track_of) else 0
    pairs = np.unique(np.stack([frame_of, track_of], axis=1), axis=0) if len(track_of) else np.zeros((0, 2), int)
    seen = np.bincount(pairs[:, 1], minlength=n_tracks) if len(pairs) else np.zeros(0, np.int64)
    keep = seen >= min_observations
    order = np.argsort(track_of, kind="stable")
    bounds = np.searchsorted(track_of[order], np.arange(n_tracks + 1))
    kept_tracks = np.flatnonzero(keep)
    points = np.array([np.median(lifted[order[bounds[t]:bounds[t + 1]]], axis=0) for t in kept_tracks]
                      ).reshape(-1, 3)
    new_index = np.where(keep, np.cumsum(keep) - 1, -1)
    use = keep[pairs[:, 1]] if len(pairs) else np.zeros(0, bool)
    obs_frame, obs_point = sort_observations(pairs[use, 0], new_index[pairs[use, 1]])
    return points, obs_frame, obs_point


def _map_points(results: list, *, match_frames: int, max_hamming: int, merge_distance: float,
                min_observations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The frames' lifted keypoints chained into tracks, one map point per track: points, observations and
    the report's counts.
    """
    n = len(results)
    counts = np.array([len(r[0]) for r in results], np.int64)
    lifted = np.concatenate([r[0] for r in results]) if counts.sum() else np.zeros((0, 3))
    descriptors = np.concatenate([r[1] for r in results]) if counts.sum() else np.zeros((0, 32), np.uint8)
    frame_of = np.repeat(np.arange(n), counts)
    track_of, matches = match_tracks(frame_of, lifted, descriptors, match_frames=match_frames,
                                     max_hamming=max_hamming, merge_distance=merge_distance)
    points, obs_frame, obs_point = _track_points(lifted, frame_of, track_of, min_observations)
    report = {"frames": n, "keypoints": int(sum(r[2] for r in results)), "lifted": int(counts.sum()),
              "matches": matches, "map_points": int(len(points)), "observations": int(len(obs_frame))}
    return points, obs_frame, obs_point, report


def _keypoint_band(points: np.ndarray, obs_frame: np.ndarray, obs_point: np.ndarray, positions: np.ndarray,
                   floor_samples: list, *, min_obstacle_height: float | None, max_obstacle_height: float | None,
                   height_reference: str, floor_height: float | None) -> tuple[np.ndarray, dict]:
    """Classify the map points by the band (all OBSTACLE without one); also return the report
    (``floor_height``, class counts).
    """
    report: dict = {}
    if min_obstacle_height is None or max_obstacle_height is None or not len(points):
        return np.full(len(points), OBSTACLE, np.uint8), report
    sensor_z = None
    if height_reference == "floor":
        if floor_height is None:
            sample = [z for z in floor_samples if z is not None and len(z)]
            try:
                floor_height = estimate_floor_height(np.concatenate(sample) if sample else np.zeros(0))
            except ValueError as exc:
                raise ValueError(f"cannot find the floor in the depth images ({exc}); give 'floor_height'"
                                 ) from None
        report["floor_height"] = round(float(floor_height), 4)
    elif height_reference == "sensor":
        mean_z = np.bincount(obs_point, weights=positions[obs_frame, 2], minlength=len(points))
        sensor_z = mean_z / np.maximum(np.bincount(obs_point, minlength=len(points)), 1)
    heights = reference_heights(points[:, 2], height_reference=height_reference, floor_height=floor_height,
                                sensor_z=sensor_z)
    classes = height_band_classes(heights, min_obstacle_height=min_obstacle_height,
                                  max_obstacle_height=max_obstacle_height)
    report.update(class_counts(classes))
    return classes, report


def keypoint_map(sequence: RgbdSequence, color_paths: tuple[str, ...], *, depth: Intrinsics, color: Intrinsics,
                 depth_scale: float, depth_trunc: float = 4.0, basis: np.ndarray | None = None,
                 nfeatures: int = 1000, fast_threshold: int = 20, window: int = 1, max_depth_step: float = 0.1,
                 match_frames: int = 2, max_hamming: int = 50, merge_distance: float = 0.05,
                 min_observations: int = 2, min_obstacle_height: float | None = None,
                 max_obstacle_height: float | None = None, height_reference: str = "floor",
                 floor_height: float | None = None, threads: int = 0,
                 progress: ProgressCallback | None = None) -> tuple[PointMap, dict]:
    """Build the sparse keypoint map of an RGB-D sequence (see the module docs for every step).

    Parameters
    ----------
    sequence : RgbdSequence
        Depth frames and camera→world poses (:func:`stages.io.rgbd.list_sequence`).
    color_paths : tuple of str
        The colour image of each frame (:func:`stages.io.rgbd.list_color_frames`).
    depth, color : Intrinsics
        Pinhole intrinsics of the depth and the colour camera, pixels.
    depth_scale, depth_trunc : float
        Raw depth units per metre; the farthest depth used, metres.
    basis : (3, 3) float, optional
        ``map = basis @ world``; identity by default.
    nfeatures, fast_threshold : int
        ORB: keypoints per frame, FAST corner threshold.
    window, max_depth_step
        Depth sampling (:func:`~stages.transform.keypoints.sample_depth`): half window in pixels, metres.
    match_frames, max_hamming, merge_distance
        Track building (:func:`~stages.transform.keypoints.match_tracks`).
    min_observations : int
        Points seen by fewer frames are dropped.
    min_obstacle_height, max_obstacle_height, height_reference, floor_height
        Optional height band, as :func:`stages.transform.depth.load_rgbd` (metres).
    threads : int
        Frames processed in parallel (0: the number of CPUs).
    progress : ProgressCallback, optional
        Told after each frame.

    Returns
    -------
    cloud : PointMap
        z-up map frame, metres; one observation per (frame, point).
    report : dict
        ``frames``, ``keypoints`` (detected), ``lifted`` (with a depth), ``matches``, ``map_points``,
        ``observations``, ``fps``; with the band, its class counts and ``floor_height``.

    Examples
    --------
    Two frames of one texture on a flat wall 1 m away, from one pose: each map point is seen twice, at z = 1:

    >>> import tempfile, cv2
    >>> from ..io.rgbd import RgbdSequence
    >>> texture = np.kron(np.random.default_rng(0).integers(0, 2, (16, 16)), np.full((8, 8), 255)).astype(np.uint8)
    >>> cam, wall = Intrinsics(100.0, 100.0, 64.0, 64.0), np.full((128, 128), 1000, np.uint16)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     paths = [f"{folder}/{name}.png" for name in ("c0", "c1", "d0", "d1")]
    ...     _ = [cv2.imwrite(path, texture if "/c" in path else wall) for path in paths]
    ...     seq = RgbdSequence(tuple(paths[2:]), np.array([0.0, 1.0]), np.zeros((2, 3)), np.stack([np.eye(3)] * 2))
    ...     cloud, report = keypoint_map(seq, tuple(paths[:2]), depth=cam, color=cam, depth_scale=1000.0, threads=1)
    >>> report["lifted"], report["map_points"], report["observations"], set(cloud.points[:, 2].tolist())
    (92, 46, 92, {1.0})
    """
    start = time.perf_counter()
    n = len(sequence.depth_paths)
    if n == 0 or len(color_paths) != n:
        raise ValueError(f"{len(color_paths)} colour images for {n} depth frames (need one per frame, and a frame)")
    positions, rotations = poses_in_map(sequence, basis)
    results = _keypoint_frames(sequence, color_paths, positions, rotations, depth=depth, color=color,
                               depth_scale=depth_scale, depth_trunc=depth_trunc, threads=threads, progress=progress,
                               orb={"nfeatures": nfeatures, "fast_threshold": fast_threshold},
                               sampling={"window": window, "max_depth_step": max_depth_step})
    points, obs_frame, obs_point, report = _map_points(results, match_frames=match_frames, max_hamming=max_hamming,
                                                       merge_distance=merge_distance, min_observations=min_observations)
    classes, band = _keypoint_band(points, obs_frame, obs_point, positions, [r[3] for r in results],
                                   min_obstacle_height=min_obstacle_height, max_obstacle_height=max_obstacle_height,
                                   height_reference=height_reference, floor_height=floor_height)
    report.update(band)
    cloud = PointMap(sequence.times.astype(np.float64), positions, rotations, points, classes, obs_frame, obs_point,
                     up="+z", units="m")
    report["fps"] = round(n / max(time.perf_counter() - start, 1e-9), 1)
    return cloud, report

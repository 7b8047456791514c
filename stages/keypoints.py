"""``load.rgbd_keypoints``: ORB keypoints of an RGB-D sequence, lifted to a sparse 3D map with the depth
and the poses: the map a feature-based visual SLAM system would build of the scene.

For each frame:

1. **Keypoints.** OpenCV ORB (``cv2.ORB_create``) on the grey colour image: up to ``nfeatures``
   keypoints with their 256-bit descriptors.
2. **Colour → depth pixel.** The colour camera is not registered to the depth camera in 7-Scenes (and
   in general). We assume both cameras share one optical centre and rescale by the intrinsics:
   ``u_d = cx_d + (u_c - cx_c) fx_d / fx_c`` (and likewise for ``v``). 7-Scenes' colour camera has
   fx = fy ≈ 525 (the defaults of ``color_fx`` … for that layout), its depth camera 585, so a keypoint
   near the colour image's border falls outside the depth image and is dropped. The ~2.5 cm baseline
   between the two cameras is ignored: it shifts a keypoint by ``fx · b / z`` ≈ 6 px at 2.5 m, so
   points on thin structures may take the depth of what lies behind them. TUM RGB-D depth is
   registered to colour (``color_*`` default to the depth intrinsics there).
3. **Depth.** The median of the valid depths (``0 < z <= depth_trunc``) in the ``(2·window+1)²``
   pixels around the depth pixel; a keypoint is dropped when fewer than half the window is valid or
   the window spans a depth step larger than ``max_depth_step`` (it sits on an occlusion edge, where
   the unregistered colour makes the depth ambiguous).
4. **Lifting.** ``((u_d - cx_d) z / fx_d, (v_d - cy_d) z / fy_d, z)`` in the depth camera, then the
   frame's camera→world pose, then the z-up map frame (up = −gravity, or a world axis, as
   ``load.rgbd``).

**Merging observations.** A keypoint is matched against the keypoints of the next ``match_frames``
frames (brute-force Hamming matching with a cross check, at most ``max_hamming`` bits apart); a match
whose two lifted points lie within ``merge_distance`` metres is the same 3D point seen twice. Matches
are chained with union-find into tracks; each track becomes one map point at the median of its lifted
positions, observed by every frame of the track. Tracks seen by fewer than ``min_observations``
frames are dropped, as a SLAM system culls points it could not re-observe.

An optional height band classifies the points as ``load.rgbd`` does (``min_height`` / ``max_height``
above the floor, the camera or the map z); the floor height is estimated from the **dense** depth of a
sample of the frames (every 8th pixel of up to 20 frames), since the sparse keypoints may hold few
floor points.

Plain functions: :func:`list_color_frames`, :func:`detect_orb`, :func:`color_to_depth_pixels`,
:func:`sample_depth`, :func:`lift_pixels`, :func:`match_tracks`, :func:`keypoint_map`.
"""

from __future__ import annotations

import hashlib
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import computed_field, model_validator

from pipeline.errors import InputFileError, StageError
from pipeline.progress import track
from pipeline.registry import InputLocation, InputPath, StageParams, param, stage

from .rgbd import (
    LAYOUT_DEFAULTS,
    RgbdSequence,
    associate_timestamps,
    clean_depth,
    estimate_floor_height,
    height_band_classes,
    list_sequence,
    map_basis,
    read_depth_image,
    read_depth_list,
    read_gravity_down,
    read_intrinsics,
)
from .types import GROUND, IGNORED, OBSTACLE, PointMap, sort_observations

COLOR_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".bmp")
#: colour intrinsics (fx, fy, cx, cy) per layout when not given; None = the depth camera's (registered)
COLOR_DEFAULTS = {"7scenes": (525.0, 525.0, 320.0, 240.0), "tum": None, "generic": None}


# -- reading ---------------------------------------------------------------------------------------


def list_color_frames(layout: str, sequence: RgbdSequence, path: str | Path, *, color_dir: str = "rgb",
                      tolerance: float = 0.02) -> tuple[str, ...]:
    """The colour image of each depth frame of ``sequence``.

    ``7scenes``: ``frame-N.color.jpg`` (or ``.png``) beside ``frame-N.depth.png``. ``tum``: the image of
    ``rgb.txt`` (or ``rgb/<timestamp>.png``) nearest in time to the depth frame, within ``tolerance``
    seconds. ``generic``: the images of ``color_dir`` (beside the trajectory), sorted by name, paired with
    the depth images by order. Raises InputFileError naming what is missing.
    """
    if layout == "7scenes":
        out = []
        for d in sequence.depth_paths:
            stem = d[: -len(".depth.png")] if d.endswith(".depth.png") else os.path.splitext(d)[0]
            for suffix in (".color.jpg", ".color.png"):
                if os.path.isfile(stem + suffix):
                    out.append(stem + suffix)
                    break
            else:
                raise InputFileError(stem + ".color.jpg", f"colour image missing for depth image {Path(d).name}")
        return tuple(out)
    if layout == "tum":
        folder = Path(path) if Path(path).is_dir() else Path(path).parent
        listing = folder / "rgb.txt"
        if listing.is_file():
            times, names, _ = read_depth_list(listing)
            paths = [str(folder / n) for n in names]
        else:
            found = sorted((folder / "rgb").glob("*.png"))
            if not found:
                raise InputFileError(folder, "no rgb.txt and no rgb/*.png: the colour images of the sequence")
            try:
                times = np.array([float(p.stem) for p in found])
            except ValueError:
                raise InputFileError(folder / "rgb", "image names must be timestamps") from None
            paths = [str(p) for p in found]
        nearest = associate_timestamps(sequence.times, np.asarray(times), tolerance)
        if (nearest < 0).any():
            k = int(np.flatnonzero(nearest < 0)[0])
            raise InputFileError(sequence.depth_paths[k], f"no colour image within {tolerance} s of this depth frame")
        return tuple(paths[i] for i in nearest)
    if layout == "generic":
        first = Path(sequence.pose_paths[0]) if sequence.pose_paths else Path(path)
        folder = first.parent / color_dir
        if not folder.is_dir():
            raise InputFileError(folder, "colour image folder not found (param 'color_dir')")
        paths = sorted(str(p) for p in folder.iterdir() if p.suffix.lower() in COLOR_SUFFIXES)
        if len(paths) < len(sequence.depth_paths):
            raise InputFileError(folder, f"has {len(paths)} colour images for {len(sequence.depth_paths)} depth images")
        return tuple(paths[: len(sequence.depth_paths)])
    raise ValueError(f"unknown layout {layout!r} (expected '7scenes', 'tum' or 'generic')")


def read_gray(path: str | Path) -> np.ndarray:
    """A colour (or grey) image as 8-bit grey; InputFileError naming the file when it cannot be read."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputFileError(path, "cannot read the colour image (missing, not an image, or corrupt)")
    return image


# -- per frame ---------------------------------------------------------------------------------------


def detect_orb(gray: np.ndarray, *, nfeatures: int = 1000, fast_threshold: int = 20
               ) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ORB keypoints of an 8-bit grey image: pixel positions (N, 2) float64 ``(u, v)`` and
    descriptors (N, 32) uint8."""
    orb = cv2.ORB_create(nfeatures=int(nfeatures), fastThreshold=int(fast_threshold))
    keypoints, descriptors = orb.detectAndCompute(gray, None)
    if not keypoints or descriptors is None:
        return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
    return np.array([k.pt for k in keypoints], np.float64), descriptors


def color_to_depth_pixels(uv: np.ndarray, *, color: tuple[float, float, float, float],
                          depth: tuple[float, float, float, float]) -> np.ndarray:
    """Colour pixels ``(u, v)`` → depth pixels, assuming one optical centre: rescale by the intrinsics
    ``(fx, fy, cx, cy)`` of each camera.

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
    """Depth (metres) at sub-pixel positions ``uv`` (N, 2): the median of the valid depths in the
    ``(2 window + 1)²`` pixels around the nearest pixel; NaN where the position is outside the image,
    fewer than half the window is valid (``0 < z <= depth_trunc``), or the valid depths span more than
    ``max_depth_step`` metres.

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
    """Depth pixels ``uv`` (N, 2) with depths ``z`` (N,) metres → points (N, 3) in the frame given by the
    camera→frame ``rotation`` (3, 3) and camera centre ``position`` (3,)."""
    cam = np.stack([(uv[:, 0] - cx) * z / fx, (uv[:, 1] - cy) * z / fy, z], axis=1)
    return np.einsum("ij,nj->ni", rotation, cam) + position


# -- tracks --------------------------------------------------------------------------------------------


def match_tracks(frame_of: np.ndarray, points: np.ndarray, descriptors: np.ndarray, *, match_frames: int = 2,
                 max_hamming: int = 50, merge_distance: float = 0.05) -> tuple[np.ndarray, int]:
    """Chain keypoints of nearby frames into tracks (one track = one 3D point).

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
    """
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
        a0, a1 = bounds[f], bounds[f + 1]
        if a1 - a0 == 0:
            continue
        for g in range(f + 1, min(n_frames, f + 1 + match_frames)):
            b0, b1 = bounds[g], bounds[g + 1]
            if b1 - b0 == 0:
                continue
            found = matcher.match(descriptors[a0:a1], descriptors[b0:b1])
            if not found:
                continue
            q = np.array([m.queryIdx for m in found]) + a0
            t = np.array([m.trainIdx for m in found]) + b0
            d = np.array([m.distance for m in found])
            ok = (d <= max_hamming) & (np.linalg.norm(points[q] - points[t], axis=1) <= merge_distance)
            edges_a.append(q[ok])
            edges_b.append(t[ok])
    a = np.concatenate(edges_a) if edges_a else np.zeros(0, np.int64)
    b = np.concatenate(edges_b) if edges_b else np.zeros(0, np.int64)
    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    # renumber the tracks in order of first appearance
    _, first, inverse = np.unique(label, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    return rank[inverse].astype(np.int64), int(len(a))


# -- the map ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float

    def tuple(self) -> tuple[float, float, float, float]:
        return (self.fx, self.fy, self.cx, self.cy)


def keypoint_map(sequence: RgbdSequence, color_paths: tuple[str, ...], *, depth: Intrinsics, color: Intrinsics,
                 depth_scale: float, depth_trunc: float = 4.0, basis: np.ndarray | None = None,
                 nfeatures: int = 1000, fast_threshold: int = 20, window: int = 1, max_depth_step: float = 0.1,
                 match_frames: int = 2, max_hamming: int = 50, merge_distance: float = 0.05,
                 min_observations: int = 2, min_height: float | None = None, max_height: float | None = None,
                 height_ref: str = "floor", floor_height: float | None = None, threads: int = 0,
                 progress: bool = False) -> tuple[PointMap, dict]:
    """The sparse keypoint map of an RGB-D sequence (see the module docs for every step).

    Parameters
    ----------
    sequence : RgbdSequence
        Depth frames and camera→world poses (:func:`stages.rgbd.list_sequence`).
    color_paths : tuple of str
        The colour image of each frame (:func:`list_color_frames`).
    depth, color : Intrinsics
        Pinhole intrinsics of the depth and the colour camera, pixels.
    depth_scale : float
        Raw depth units per metre.
    depth_trunc : float
        Farthest depth used, metres.
    basis : (3, 3) float, optional
        ``map = basis @ world``; identity by default.
    nfeatures, fast_threshold : int
        ORB: keypoints per frame, FAST corner threshold.
    window, max_depth_step
        Depth sampling (:func:`sample_depth`): half window in pixels, metres.
    match_frames, max_hamming, merge_distance
        Track building (:func:`match_tracks`).
    min_observations : int
        Points seen by fewer frames are dropped.
    min_height, max_height, height_ref, floor_height
        Optional height band, as ``load.rgbd`` (metres).

    Returns
    -------
    cloud : PointMap
        z-up map frame, metres; one observation per (frame, point).
    report : dict
        ``frames``, ``keypoints`` (detected), ``lifted`` (with a depth), ``matches``, ``map_points``,
        ``observations``, ``fps``; with the band, its class counts and ``floor_height``.
    """
    start = time.perf_counter()
    basis = np.eye(3) if basis is None else np.asarray(basis, np.float64)
    n = len(sequence.depth_paths)
    if n == 0:
        raise ValueError("the sequence has no frames")
    if len(color_paths) != n:
        raise ValueError(f"{len(color_paths)} colour images for {n} depth frames")
    if not (np.isfinite(sequence.positions).all() and np.isfinite(sequence.rotations).all()):
        bad = int(np.flatnonzero(~np.isfinite(sequence.positions).all(axis=1)
                                 | ~np.isfinite(sequence.rotations).all(axis=(1, 2)))[0])
        raise InputFileError(sequence.depth_paths[bad], "the pose of this frame is not finite (NaN or inf)")
    positions = sequence.positions @ basis.T
    rotations = np.einsum("ij,njk->nik", basis, sequence.rotations)
    shape = read_depth_image(sequence.depth_paths[0]).shape
    floor_sample = set(np.linspace(0, n - 1, min(n, 20)).astype(int).tolist())

    def one(f: int):
        image = clean_depth(read_depth_image(sequence.depth_paths[f], shape)).astype(np.float64) / depth_scale
        gray = read_gray(color_paths[f])
        uv_c, desc = detect_orb(gray, nfeatures=nfeatures, fast_threshold=fast_threshold)
        uv_d = color_to_depth_pixels(uv_c, color=color.tuple(), depth=depth.tuple())
        z = sample_depth(image, uv_d, window=window, max_depth_step=max_depth_step, depth_trunc=depth_trunc)
        ok = np.isfinite(z)
        pts = lift_pixels(uv_d[ok], z[ok], fx=depth.fx, fy=depth.fy, cx=depth.cx, cy=depth.cy,
                          rotation=rotations[f], position=positions[f])
        floor_z = None
        if f in floor_sample:
            v, u = np.mgrid[0:shape[0]:8, 0:shape[1]:8]
            zz = image[v, u]
            use = (zz > 0) & (zz <= depth_trunc)
            floor_z = lift_pixels(np.stack([u[use], v[use]], axis=1).astype(np.float64), zz[use], fx=depth.fx,
                                  fy=depth.fy, cx=depth.cx, cy=depth.cy, rotation=rotations[f],
                                  position=positions[f])[:, 2]
        return pts, desc[ok], len(uv_c), floor_z

    workers = threads or os.cpu_count() or 1
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = list(track(pool.map(one, range(n)), total=n, description="ORB keypoints", enabled=progress))
    counts = np.array([len(r[0]) for r in results], np.int64)
    lifted = np.concatenate([r[0] for r in results]) if counts.sum() else np.zeros((0, 3))
    descriptors = np.concatenate([r[1] for r in results]) if counts.sum() else np.zeros((0, 32), np.uint8)
    frame_of = np.repeat(np.arange(n), counts)
    track_of, matches = match_tracks(frame_of, lifted, descriptors, match_frames=match_frames,
                                     max_hamming=max_hamming, merge_distance=merge_distance)
    n_tracks = int(track_of.max()) + 1 if len(track_of) else 0
    # one observation per (frame, track); a track's point is the median of its lifted positions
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
    report = {"frames": n, "keypoints": int(sum(r[2] for r in results)), "lifted": int(counts.sum()),
              "matches": matches, "map_points": int(len(points)), "observations": int(len(obs_frame))}
    classes = np.full(len(points), OBSTACLE, np.uint8)
    if min_height is not None and max_height is not None and len(points):
        if height_ref == "floor":
            if floor_height is None:
                sample = [r[3] for r in results if r[3] is not None and len(r[3])]
                try:
                    floor_height = estimate_floor_height(np.concatenate(sample) if sample else np.zeros(0))
                except ValueError as exc:
                    raise ValueError(f"cannot find the floor in the depth images ({exc}); give 'floor_height'"
                                     ) from None
            heights = points[:, 2] - floor_height
            report["floor_height"] = round(float(floor_height), 4)
        elif height_ref == "sensor":
            mean_z = np.bincount(obs_point, weights=positions[obs_frame, 2], minlength=len(points))
            heights = points[:, 2] - mean_z / np.maximum(np.bincount(obs_point, minlength=len(points)), 1)
        elif height_ref == "map":
            heights = points[:, 2]
        else:
            raise ValueError(f"height_ref must be 'floor', 'sensor' or 'map' (got {height_ref!r})")
        classes = height_band_classes(heights, min_height=min_height, max_height=max_height)
        report.update(obstacle=int((classes == OBSTACLE).sum()), ground=int((classes == GROUND).sum()),
                      ignored=int((classes == IGNORED).sum()))
    cloud = PointMap(sequence.times.astype(np.float64), positions, rotations, points, classes, obs_frame, obs_point,
                     up="+z", units="m")
    report["fps"] = round(n / max(time.perf_counter() - start, 1e-9), 1)
    return cloud, report


# -- the stage -------------------------------------------------------------------------------------------


class RgbdKeypointsParams(StageParams):
    layout: Literal["7scenes", "tum", "generic"] = param("7scenes", description="7scenes | tum | generic, as "
                                                                                "load.rgbd")
    path: InputLocation = param(description="the sequence, as load.rgbd's 'path'")
    depth_dir: str = param("depth", description="generic: depth image folder, relative to the trajectory's")
    color_dir: str = param("rgb", description="generic: colour image folder (paired with the depth by order)")
    timestamp_tolerance: float = param(0.02, unit="s", ge=0, description="tum: max |t_depth - t_pose|, "
                                                                         "|t_depth - t_colour|")
    stride: int = param(1, ge=1, le=100000, description="use every n-th frame")
    depth_scale: float | None = param(None, unit="1/m", gt=0, description="raw depth units per metre "
                                                                         "(default: the layout's)")
    depth_trunc: float = param(4.0, unit="m", gt=0, description="keypoints deeper than this are dropped")
    fx: float | None = param(None, unit="px", gt=0, description="depth camera focal length x (default: the "
                                                                "layout's)")
    fy: float | None = param(None, unit="px", gt=0, description="depth camera focal length y")
    cx: float | None = param(None, unit="px", description="depth camera principal point x")
    cy: float | None = param(None, unit="px", description="depth camera principal point y")
    intrinsics_file: InputPath | None = param(None, description="depth intrinsics file (instead of fx..cy)")
    color_fx: float | None = param(None, unit="px", gt=0, description="colour camera focal length x (default: "
                                                                      "7scenes 525, else the depth camera's)")
    color_fy: float | None = param(None, unit="px", gt=0, description="colour camera focal length y")
    color_cx: float | None = param(None, unit="px", description="colour camera principal point x")
    color_cy: float | None = param(None, unit="px", description="colour camera principal point y")
    gravity_file: InputPath | None = param(None, description="world gravity vector (down): up = -gravity")
    up: Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"] = param(
        "auto", description="world up axis without gravity (auto: the layout's)")
    nfeatures: int = param(1000, ge=10, le=100000, description="ORB keypoints per frame")
    fast_threshold: int = param(20, ge=1, le=255, description="ORB FAST corner threshold")
    window: int = param(1, unit="px", ge=0, le=10, description="half size of the depth window at a keypoint")
    max_depth_step: float = param(0.1, unit="m", gt=0, description="drop keypoints whose depth window spans more")
    match_frames: int = param(2, ge=1, le=50, description="match each frame with this many following frames")
    max_hamming: int = param(50, ge=1, le=256, description="largest descriptor distance of a match (bits)")
    merge_distance: float = param(0.05, unit="m", gt=0, description="largest 3D distance of a match")
    min_observations: int = param(2, ge=1, le=1000, description="points seen by fewer frames are dropped")
    min_height: float | None = param(None, unit="m", description="height band: below → ground (free evidence)")
    max_height: float | None = param(None, unit="m", description="height band: above → ignored")
    height_ref: Literal["floor", "sensor", "map"] = param(
        "floor", description="band heights above the floor (estimated from the depth), the camera, or map z")
    floor_height: float | None = param(None, unit="m", description="map z of the floor (default: estimated)")
    threads: int = param(0, ge=0, le=256, description="frames processed in parallel (0 = all cores)")

    @model_validator(mode="after")
    def _consistent(self) -> RgbdKeypointsParams:
        for prefix in ("", "color_"):
            names = [prefix + k for k in ("fx", "fy", "cx", "cy")]
            given = [k for k in names if getattr(self, k) is not None]
            if given and len(given) != 4:
                missing = [k for k in names if k not in given]
                raise ValueError(f"give all of {', '.join(names)} or none (missing {', '.join(missing)})")
        if self.fx is not None and self.intrinsics_file is not None:
            raise ValueError("give the intrinsics as fx, fy, cx, cy or as 'intrinsics_file', not both")
        if self.layout == "generic" and self.fx is None and self.intrinsics_file is None:
            raise ValueError("layout 'generic' needs the intrinsics: fx, fy, cx, cy or 'intrinsics_file'")
        if self.gravity_file is not None and self.up != "auto":
            raise ValueError("'up' comes from the gravity vector when one is given; leave 'up' at auto")
        if self.layout != "generic":
            for name in ("depth_dir", "color_dir"):
                if name in self.model_fields_set:
                    raise ValueError(f"'{name}' is only used by layout 'generic' (layout is {self.layout!r})")
        if (self.min_height is None) != (self.max_height is None):
            raise ValueError("give both 'min_height' and 'max_height' for the height band, or neither")
        if self.min_height is not None and self.min_height >= self.max_height:
            raise ValueError(f"'min_height' ({self.min_height}) must be < 'max_height' ({self.max_height})")
        if self.floor_height is not None and self.height_ref != "floor":
            raise ValueError(f"'floor_height' is only used with height_ref 'floor' (got {self.height_ref!r})")
        return self

    def sequence(self) -> RgbdSequence:
        return list_sequence(self.layout, self.path, depth_dir=self.depth_dir, tolerance=self.timestamp_tolerance,
                             stride=self.stride)

    @computed_field
    @property
    def frames_sha256(self) -> str:
        """Content hash of the depth, colour and pose files this stage reads (the cache key follows them)."""
        seq = self.sequence()
        colors = list_color_frames(self.layout, seq, self.path, color_dir=self.color_dir,
                                   tolerance=self.timestamp_tolerance)
        digest = hashlib.sha256()
        for p in (*seq.depth_paths, *colors, *seq.pose_paths):
            digest.update(os.path.basename(p).encode())
            with open(p, "rb") as fh:
                for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                    digest.update(block)
        return digest.hexdigest()


@stage("load.rgbd_keypoints", version=1, params=RgbdKeypointsParams, outputs=("cloud",),
       description="RGB-D sequence → OpenCV ORB keypoints lifted with depth and poses, merged into tracks: "
                   "a sparse visual-SLAM-like map")
def run_rgbd_keypoints(inputs: dict, params: RgbdKeypointsParams) -> dict:
    name = "load.rgbd_keypoints"
    sequence = params.sequence()
    colors = list_color_frames(params.layout, sequence, params.path, color_dir=params.color_dir,
                               tolerance=params.timestamp_tolerance)
    default_scale, default_intrinsics, default_up = LAYOUT_DEFAULTS[params.layout]
    if params.fx is not None:
        depth = Intrinsics(params.fx, params.fy, params.cx, params.cy)
    elif params.intrinsics_file is not None:
        depth = Intrinsics(*read_intrinsics(params.intrinsics_file))
    else:
        depth = Intrinsics(*default_intrinsics)
    if params.color_fx is not None:
        color = Intrinsics(params.color_fx, params.color_fy, params.color_cx, params.color_cy)
    else:
        color = Intrinsics(*COLOR_DEFAULTS[params.layout]) if COLOR_DEFAULTS[params.layout] else depth
    gravity = read_gravity_down(params.gravity_file) if params.gravity_file is not None else None
    basis = map_basis(gravity_down=gravity, up=default_up if params.up == "auto" else params.up)
    try:
        cloud, report = keypoint_map(
            sequence, colors, depth=depth, color=color, depth_scale=params.depth_scale or default_scale,
            depth_trunc=params.depth_trunc, basis=basis, nfeatures=params.nfeatures,
            fast_threshold=params.fast_threshold, window=params.window, max_depth_step=params.max_depth_step,
            match_frames=params.match_frames, max_hamming=params.max_hamming,
            merge_distance=params.merge_distance, min_observations=params.min_observations,
            min_height=params.min_height, max_height=params.max_height, height_ref=params.height_ref,
            floor_height=params.floor_height, threads=params.threads, progress=True)
    except ValueError as exc:
        if isinstance(exc, InputFileError):
            raise
        raise StageError(name, str(exc)) from None
    if cloud.n_points == 0:
        raise StageError(name, f"no keypoint was seen by {params.min_observations} frames in {report['frames']} "
                               "frames (no texture, no valid depth, or poses too far apart: lower "
                               "'min_observations' or raise 'match_frames')")
    if sequence.unmatched:
        report["unmatched_frames"] = sequence.unmatched
    return {"cloud": cloud, "report": report}

"""``load.rgbd``: depth image sequences with camera poses → 3D points (Open3D) and/or depth frames.

Layouts (``layout`` param; ``path`` names the sequence folder or one file of it, see :class:`RgbdParams`):

- ``7scenes``: ``frame-NNNNNN.depth.png`` (uint16 millimetres, 0 and 65535 = invalid) beside
  ``frame-NNNNNN.pose.txt`` (4×4 camera→world, metres). The world is the first camera frame (x right,
  y down, z forward); ``gravity-direction.txt`` gives the world's down direction.
- ``tum``: TUM RGB-D: ``depth.txt`` (``timestamp filename``) or ``depth/<timestamp>.png`` (uint16,
  depth/5000 = metres) and ``groundtruth.txt`` (``t tx ty tz qx qy qz qw``), frames associated by the
  nearest groundtruth timestamp within ``timestamp_tolerance``; frames farther from any pose are dropped
  and counted.
- ``generic``: a folder of single-channel depth images (sorted by name, numerically when the names are
  numbers) and a trajectory file: TUM (8 columns; matched by timestamp when the image names are
  timestamps), ``tx ty tz qx qy qz qw`` (7), KITTI 3×4 (12) or 4×4 row-major (16), one pose per image.

Cameras use the optical convention (x right, y down, z forward); poses are camera→world. The output
is in cloudgrid's z-up map frame: up is −gravity (``gravity_file``) or a world axis (``up``); map x is
world x made horizontal.

Plain functions: :func:`list_sequence`, :func:`read_depth_image`, :func:`read_intrinsics`,
:func:`read_gravity_down`, :func:`map_basis`, :func:`associate_timestamps`, :func:`depth_to_points`,
:func:`estimate_floor_height`, :func:`height_band_classes`, :func:`load_rgbd`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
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
from pipeline.registry import InputLocation, InputPath, StageParams, Vector3, param, stage

from .formats import (
    quaternion_xyzw_to_matrix,
    read_bytes,
    read_fixed_table,
    read_gravity_down,
    read_ragged_table,
    read_tum_trajectory,
)
from .load import match_timestamps
from .transform import basis_from_up, up_axis_basis
from .types import GROUND, IGNORED, OBSTACLE, DepthFrames, PointMap

Layout = Literal["7scenes", "tum", "generic"]

#: per layout: (depth units per metre, (fx, fy, cx, cy) or None, up axis of the world)
LAYOUT_DEFAULTS = {
    "7scenes": (1000.0, (585.0, 585.0, 320.0, 240.0), "-y"),  # 7-Scenes depth camera; world = 1st camera
    "tum": (5000.0, (525.0, 525.0, 319.5, 239.5), "+z"),  # TUM's default (ROS) intrinsics; mocap world z up
    "generic": (1000.0, None, "-y"),
}

DEPTH_SUFFIXES = (".png", ".pgm", ".tif", ".tiff", ".exr")


@dataclass(frozen=True)
class RgbdSequence:
    """The frames of a sequence: depth image paths and camera→world poses (world = the source's)."""

    depth_paths: tuple[str, ...]
    times: np.ndarray  # (F,) s, or frame numbers
    positions: np.ndarray  # (F, 3) m
    rotations: np.ndarray  # (F, 3, 3) camera→world
    pose_paths: tuple[str, ...] = ()  # files the poses came from (for the cache fingerprint)
    unmatched: int = 0  # depth frames dropped: no pose within the tolerance


# -- reading ---------------------------------------------------------------------------------------


def _check_rotations(rotations: np.ndarray, path: str | Path, lines: np.ndarray | None = None) -> None:
    err = np.abs(np.einsum("nij,nkj->nik", rotations, rotations) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((err > 1e-2) | (np.linalg.det(rotations) < 0))
    if bad.size:
        k = int(bad[0])
        raise InputFileError(path, "rotation part of the pose is not a rotation (not orthonormal, or mirrored)",
                             None if lines is None else int(lines[k]))


def read_pose_matrix(path: str | Path) -> np.ndarray:
    """A 4×4 camera→world matrix from a text file (7-Scenes ``frame-*.pose.txt``), checked."""
    rows, lines = read_fixed_table(path, 4, "a 4x4 pose matrix row")
    if rows.shape[0] != 4:
        raise InputFileError(path, f"expected a 4x4 pose matrix, found {rows.shape[0]} rows of 4")
    if not np.allclose(rows[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise InputFileError(path, "last row of the pose must be 0 0 0 1", int(lines[3]))
    _check_rotations(rows[None, :3, :3], path, lines[:1])
    return rows


def _natural_key(path: Path) -> tuple:
    stem = path.name.split(".")[0]
    try:
        return (0, float(stem), path.name)
    except ValueError:
        return (1, 0.0, path.name)


def list_7scenes(anchor: str | Path, stride: int = 1) -> RgbdSequence:
    """Frames of a 7-Scenes sequence folder (the folder of ``anchor``): every ``frame-*.depth.png``
    with its ``frame-*.pose.txt``; the frame number is the timestamp. ``anchor`` is the folder or any
    file in it."""
    folder = Path(anchor) if Path(anchor).is_dir() else Path(anchor).parent
    depth = sorted(folder.glob("frame-*.depth.png"))
    if not depth:
        raise InputFileError(folder, "no 7-Scenes frames (frame-*.depth.png) in this folder")
    depth = depth[::stride]
    poses, numbers, pose_paths = [], [], []
    for d in depth:
        stem = d.name[: -len(".depth.png")]
        pose_path = d.with_name(stem + ".pose.txt")
        if not pose_path.is_file():
            raise InputFileError(pose_path, f"pose file missing for depth image {d.name}")
        poses.append(read_pose_matrix(pose_path))
        pose_paths.append(str(pose_path))
        try:
            numbers.append(float(stem.split("-", 1)[1]))
        except (IndexError, ValueError):
            numbers.append(float(len(numbers)))
    mats = np.stack(poses)
    return RgbdSequence(tuple(map(str, depth)), np.array(numbers), mats[:, :3, 3].copy(), mats[:, :3, :3].copy(),
                        tuple(pose_paths))


_LIST_LINE = re.compile(rb"(?m)^[ \t]*([^\s#][^\s]*)[ \t]+(\S+)")


def read_depth_list(path: str | Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """TUM ``depth.txt``: ``timestamp filename`` per line (``#`` comments). Returns times, relative file
    names and line numbers."""
    data = read_bytes(path)
    matches = list(_LIST_LINE.finditer(data))
    if not matches:
        raise InputFileError(path, "no 'timestamp filename' lines found")
    line_of = np.cumsum(np.frombuffer(data, np.uint8) == 0x0A)
    lines = np.array([int(line_of[m.start()]) - (data[m.start():m.start() + 1] == b"\n") + 1 for m in matches])
    try:
        times = np.array([m.group(1) for m in matches], dtype=np.float64)
    except ValueError:
        for m, line in zip(matches, lines, strict=True):
            try:
                float(m.group(1))
            except ValueError:
                raise InputFileError(path, f"not a timestamp: {m.group(1).decode(errors='replace')!r}",
                                     int(line)) from None
        raise
    if not np.isfinite(times).all():
        raise InputFileError(path, "non-finite timestamp", int(lines[np.flatnonzero(~np.isfinite(times))[0]]))
    return times, [m.group(2).decode() for m in matches], lines


def associate_timestamps(query: np.ndarray, reference: np.ndarray, tolerance: float) -> np.ndarray:
    """Index of the nearest ``reference`` timestamp for each ``query`` one, or -1 when the nearest is
    farther than ``tolerance`` (seconds). A reference stamp may serve several queries (poses are usually
    recorded faster than images).

    >>> associate_timestamps(np.array([1.0, 1.5, 3.0]), np.array([0.99, 1.52, 2.0]), 0.02)
    array([ 0,  1, -1])
    """
    if tolerance < 0:
        raise ValueError(f"tolerance must be >= 0 (got {tolerance})")
    if len(reference) == 0:
        return np.full(len(query), -1, np.int64)
    return match_timestamps(np.asarray(query, np.float64), np.asarray(reference, np.float64), tolerance)


def list_tum(groundtruth: str | Path, *, tolerance: float = 0.02, stride: int = 1) -> RgbdSequence:
    """Frames of a TUM RGB-D sequence: depth frames from ``depth.txt`` (or ``depth/*.png``) beside
    ``groundtruth``, each with the groundtruth pose nearest in time (within ``tolerance`` seconds).
    ``groundtruth`` may also be the sequence folder that holds it."""
    if Path(groundtruth).is_dir():
        groundtruth = Path(groundtruth) / "groundtruth.txt"
        if not groundtruth.is_file():
            raise InputFileError(groundtruth, "file not found (a TUM sequence folder holds groundtruth.txt)")
    folder = Path(groundtruth).parent
    listing = folder / "depth.txt"
    if listing.is_file():
        d_times, names, lines = read_depth_list(listing)
        paths = [folder / n for n in names]
        for p, line in zip(paths, lines, strict=True):
            if not p.is_file():
                raise InputFileError(listing, f"depth image {p.name} not found in {p.parent}", int(line))
    else:
        paths = sorted((p for p in (folder / "depth").glob("*.png")), key=_natural_key)
        if not paths:
            raise InputFileError(groundtruth, "no depth.txt and no depth/*.png beside the groundtruth file")
        try:
            d_times = np.array([float(p.stem) for p in paths])
        except ValueError:
            raise InputFileError(folder / "depth", "image names must be timestamps (e.g. 1305031102.160407.png)"
                                 ) from None
    g_times, positions, rotations = read_tum_trajectory(groundtruth)
    nearest = associate_timestamps(d_times, g_times, tolerance)
    ok = nearest >= 0
    if not ok.any():
        raise InputFileError(groundtruth, f"no depth frame has a pose within {tolerance} s "
                                          f"(depth {d_times.min():.3f}..{d_times.max():.3f}, poses "
                                          f"{g_times.min():.3f}..{g_times.max():.3f})")
    idx = np.flatnonzero(ok)[::stride]
    pick = nearest[idx]
    return RgbdSequence(tuple(str(paths[i]) for i in idx), d_times[idx], positions[pick], rotations[pick],
                        (str(groundtruth), *([str(listing)] if listing.is_file() else [])),
                        unmatched=int((~ok).sum()))


def read_pose_table(path: str | Path) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """A trajectory with one pose per line: TUM (8 columns), ``tx ty tz qx qy qz qw`` (7), KITTI 3×4
    (12) or 4×4 row-major (16). Returns ``(times or None, positions, rotations)`` (camera→world)."""
    _, counts, _ = read_ragged_table(path)
    if counts.size == 0:
        raise InputFileError(path, "no poses found (empty file?)")
    width = int(counts[0])
    if width == 8:
        return read_tum_trajectory(path)
    rows, lines = read_fixed_table(path, (7, 12, 16), "a pose (7: tx ty tz qx qy qz qw, 12: 3x4, 16: 4x4)")
    if rows.shape[1] == 7:
        norms = np.linalg.norm(rows[:, 3:7], axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-2)
        if bad.size:
            raise InputFileError(path, f"quaternion is not unit length (|q| = {norms[bad[0]]:.4g})", int(lines[bad[0]]))
        return None, rows[:, :3].copy(), quaternion_xyzw_to_matrix(rows[:, 3:7])
    mats = rows.reshape(len(rows), -1, 4)
    if rows.shape[1] == 16:
        bad = np.flatnonzero(~np.isclose(mats[:, 3], [0.0, 0.0, 0.0, 1.0], atol=1e-6).all(axis=1))
        if bad.size:
            raise InputFileError(path, "last row of a 4x4 pose must be 0 0 0 1", int(lines[bad[0]]))
    rotations = mats[:, :3, :3].copy()
    _check_rotations(rotations, path, lines)
    return None, mats[:, :3, 3].copy(), rotations


def list_generic(trajectory: str | Path, *, depth_dir: str = "depth", association: str = "auto",
                 tolerance: float = 0.02, stride: int = 1) -> RgbdSequence:
    """Frames of a folder of depth images (``depth_dir``, relative to the trajectory's folder) paired
    with the poses of ``trajectory``: by timestamp (TUM trajectory and numeric image names) or by order."""
    folder = Path(trajectory).parent / depth_dir
    if not folder.is_dir():
        raise InputFileError(folder, "depth image folder not found")
    paths = sorted((p for p in folder.iterdir() if p.suffix.lower() in DEPTH_SUFFIXES), key=_natural_key)
    if not paths:
        raise InputFileError(folder, f"no depth images ({', '.join(DEPTH_SUFFIXES)}) in this folder")
    times, positions, rotations = read_pose_table(trajectory)
    numeric = all(_natural_key(p)[0] == 0 for p in paths)
    if association == "auto":
        association = "timestamp" if times is not None and numeric else "order"
    if association == "timestamp":
        if times is None:
            raise InputFileError(trajectory, "association 'timestamp' needs a TUM trajectory (8 columns)")
        if not numeric:
            raise InputFileError(folder, "association 'timestamp' needs image names that are timestamps")
        d_times = np.array([_natural_key(p)[1] for p in paths])
        nearest = associate_timestamps(d_times, times, tolerance)
        ok = nearest >= 0
        if not ok.any():
            raise InputFileError(trajectory, f"no depth image has a pose within {tolerance} s")
        idx = np.flatnonzero(ok)[::stride]
        return RgbdSequence(tuple(str(paths[i]) for i in idx), d_times[idx], positions[nearest[idx]],
                            rotations[nearest[idx]], (str(trajectory),), unmatched=int((~ok).sum()))
    if len(paths) != len(positions):
        raise InputFileError(trajectory, f"has {len(positions)} poses for {len(paths)} depth images in {folder} "
                                         "(pairing by order needs one pose per image)")
    idx = np.arange(0, len(paths), stride)
    t = times if times is not None else np.arange(len(paths), dtype=np.float64)
    return RgbdSequence(tuple(str(paths[i]) for i in idx), t[idx], positions[idx], rotations[idx],
                        (str(trajectory),))


def list_sequence(layout: str, path: str | Path, *, depth_dir: str = "depth", association: str = "auto",
                  tolerance: float = 0.02, stride: int = 1) -> RgbdSequence:
    """The frames of a sequence in ``layout`` (``7scenes``, ``tum`` or ``generic``), every ``stride``-th."""
    if stride < 1:
        raise ValueError(f"stride must be >= 1 (got {stride})")
    if layout == "7scenes":
        return list_7scenes(path, stride)
    if layout == "tum":
        return list_tum(path, tolerance=tolerance, stride=stride)
    if layout == "generic":
        return list_generic(path, depth_dir=depth_dir, association=association, tolerance=tolerance, stride=stride)
    raise ValueError(f"unknown layout {layout!r} (expected '7scenes', 'tum' or 'generic')")


def read_depth_image(path: str | Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A single-channel depth image (uint16, or float32 for float images) read with OpenCV.

    Raises InputFileError naming the file when it cannot be decoded, is not single-channel 16-bit or
    float, or its size differs from ``shape`` (H, W).
    """
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputFileError(path, "cannot read the depth image (missing, not an image, or corrupt)")
    if image.ndim != 2:
        raise InputFileError(path, f"depth image has {image.shape[2]} channels; expected one "
                                   "(a 16-bit or float depth image, not a colour image)")
    if image.dtype == np.float64:
        image = image.astype(np.float32)
    if image.dtype not in (np.uint16, np.float32):
        raise InputFileError(path, f"depth image is {image.dtype}; expected 16-bit unsigned or float "
                                   "(an 8-bit image holds no depth)")
    if shape is not None and image.shape != tuple(shape):
        raise InputFileError(path, f"depth image is {image.shape[1]}x{image.shape[0]}, expected "
                                   f"{shape[1]}x{shape[0]} like the first frame and the intrinsics")
    return image


def read_intrinsics(path: str | Path) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` in pixels from an Open3D camera JSON (``intrinsic_matrix``, column-major), a
    3×3 camera matrix as text (7-Scenes/tsdf-fusion ``camera-intrinsics.txt``) or ``fx fy cx cy``."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(read_bytes(path))
            k = np.asarray(data["intrinsic_matrix"], np.float64).reshape(3, 3).T  # stored column-major
        except (ValueError, KeyError, TypeError) as exc:
            raise InputFileError(path, f"not an Open3D camera JSON with a 9-number 'intrinsic_matrix' ({exc})"
                                 ) from None
    else:
        values, _, _ = read_ragged_table(path)
        if values.size == 4:
            k = np.array([[values[0], 0, values[2]], [0, values[1], values[3]], [0, 0, 1]])
        elif values.size == 9:
            k = values.reshape(3, 3)
        else:
            raise InputFileError(path, f"expected a 3x3 camera matrix (9 numbers) or 'fx fy cx cy', "
                                       f"found {values.size} numbers")
    fx, fy, cx, cy = float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    if not (np.isfinite([fx, fy, cx, cy]).all() and fx > 0 and fy > 0):
        raise InputFileError(path, f"invalid intrinsics fx={fx} fy={fy} cx={cx} cy={cy} (need fx, fy > 0)")
    return fx, fy, cx, cy


def map_basis(*, gravity_down: np.ndarray | None = None, up: str = "-y") -> np.ndarray:
    """Rotation ``A`` (3×3, ``map = A @ world``) of the z-up map frame.

    With ``gravity_down`` (world frame), map z = −gravity and map x = world x made horizontal (world y
    if world x is nearly vertical); otherwise map z = the world axis ``up`` (:func:`up_axis_basis`).

    >>> np.round(map_basis(gravity_down=np.array([0.0, 1.0, 0.0])), 6) + 0.0   # y down → (x, z, -y)
    array([[ 1.,  0.,  0.],
           [ 0.,  0.,  1.],
           [ 0., -1.,  0.]])
    """
    if gravity_down is None:
        return up_axis_basis(up)
    return basis_from_up(-np.asarray(gravity_down, np.float64))


# -- depth → points --------------------------------------------------------------------------------


def clean_depth(depth: np.ndarray) -> np.ndarray:
    """``depth`` with every invalid pixel set to 0: 65535 (uint16 saturation; 7-Scenes' and the Kinect
    SDK's "no depth") and, for float images, NaN, inf and values <= 0.

    >>> clean_depth(np.array([[0, 1200, 65535]], np.uint16))
    array([[   0, 1200,    0]], dtype=uint16)
    """
    if depth.dtype == np.uint16:
        return np.where(depth == 65535, np.uint16(0), depth) if (depth == 65535).any() else depth
    depth = np.asarray(depth, np.float32)
    ok = np.isfinite(depth) & (depth > 0)
    return depth if ok.all() else np.where(ok, depth, np.float32(0))


def depth_to_points(depth: np.ndarray, *, fx: float, fy: float, cx: float, cy: float, depth_scale: float,
                    depth_trunc: float, pixel_stride: int = 1, camera_to_map: np.ndarray | None = None,
                    voxel_size: float = 0.0) -> tuple[np.ndarray, int, int]:
    """Back-project a depth image to 3D points with Open3D (``create_from_depth_image``).

    A pixel ``(u, v)`` with depth ``z = depth / depth_scale`` metres becomes the camera-frame point
    ``((u - cx) z / fx, (v - cy) z / fy, z)`` (x right, y down, z forward), then ``camera_to_map``
    (4×4) is applied. Invalid pixels (0, NaN, inf, negative) and pixels deeper than ``depth_trunc``
    metres are dropped, never turned into points, and counted (see :func:`clean_depth`).

    Parameters
    ----------
    depth : (H, W) uint16 or float32
        Depth along the optical axis in raw units (``depth_scale`` per metre).
    fx, fy, cx, cy : float
        Pinhole intrinsics, pixels.
    depth_scale : float
        Raw units per metre (1000: millimetres; 5000: TUM).
    depth_trunc : float
        Farthest depth kept, metres.
    pixel_stride : int
        Use every ``pixel_stride``-th pixel along both image axes.
    camera_to_map : (4, 4) float, optional
        Camera→map transform; the identity (camera frame) by default.
    voxel_size : float
        If > 0, down-sample the frame's points on a voxel grid of this size (metres, map frame).

    Returns
    -------
    points : (N, 3) float64
        Metres, in the map frame (or the camera frame).
    invalid : int
        Pixels (of the strided grid) without a valid depth.
    truncated : int
        Valid pixels dropped for lying beyond ``depth_trunc``.
    """
    import open3d as o3d

    depth = clean_depth(depth)
    h, w = depth.shape
    sampled = depth[::pixel_stride, ::pixel_stride]
    invalid = int(np.count_nonzero(sampled == 0))
    truncated = int(np.count_nonzero(sampled > depth_trunc * depth_scale))
    intrinsic = o3d.camera.PinholeCameraIntrinsic(w, h, fx, fy, cx, cy)
    extrinsic = np.eye(4) if camera_to_map is None else np.linalg.inv(camera_to_map)  # Open3D: world→camera
    pcd = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(np.ascontiguousarray(depth)), intrinsic, extrinsic, depth_scale=float(depth_scale),
        depth_trunc=float(depth_trunc), stride=int(pixel_stride), project_valid_depth_only=True)
    if voxel_size > 0 and len(pcd.points):
        pcd = pcd.voxel_down_sample(float(voxel_size))
    return np.asarray(pcd.points, dtype=np.float64), invalid, truncated


# -- a minimal height band -------------------------------------------------------------------------


def estimate_floor_height(z: np.ndarray, *, bin_size: float = 0.02, min_share: float = 0.01) -> float:
    """Height of the floor: the lowest ``bin_size`` height level holding at least ``min_share`` of the
    points (isolated noise below the floor holds far less), refined to the median height of the points
    within one bin of it. ``z`` in metres along the map's up axis.

    Raises ValueError when no level is dense enough (give the floor height explicitly then).
    """
    z = np.asarray(z, np.float64)
    z = z[np.isfinite(z)]
    if z.size == 0:
        raise ValueError("no points to find the floor height from")
    lo = np.floor(z.min() / bin_size) * bin_size
    counts = np.bincount(((z - lo) / bin_size).astype(np.int64))
    dense = np.flatnonzero(counts >= max(1.0, min_share * z.size))
    if dense.size == 0:
        raise ValueError(f"no height level of {bin_size} m holds {min_share:.0%} of the points")
    centre = lo + (dense[0] + 0.5) * bin_size
    near = z[np.abs(z - centre) <= bin_size]
    return float(np.median(near))


def height_band_classes(height: np.ndarray, *, min_height: float, max_height: float) -> np.ndarray:
    """The height band: below ``min_height`` → GROUND (free-floor evidence), from ``min_height`` to
    ``max_height`` (inclusive) → OBSTACLE, above ``max_height`` (and NaN) → IGNORED. Heights in metres.

    This is the same rule as ``classify.height``; it is built into ``load.rgbd`` so a depth pipeline
    works without the classification stages.

    >>> height_band_classes(np.array([0.02, 0.5, 2.5]), min_height=0.1, max_height=1.5)
    array([1, 0, 2], dtype=uint8)
    """
    if not min_height < max_height:
        raise ValueError(f"min_height ({min_height}) must be < max_height ({max_height})")
    cls = np.full(np.shape(height), IGNORED, np.uint8)
    with np.errstate(invalid="ignore"):
        cls[height < min_height] = GROUND
        cls[(height >= min_height) & (height <= max_height)] = OBSTACLE
    return cls


# -- the loader ------------------------------------------------------------------------------------


def load_rgbd(sequence: RgbdSequence, *, fx: float, fy: float, cx: float, cy: float, depth_scale: float,
              depth_trunc: float = 4.0, pixel_stride: int = 1, voxel_size: float = 0.0,
              basis: np.ndarray | None = None, points: bool = True, keep_depth: bool = False,
              min_height: float | None = None, max_height: float | None = None, height_ref: str = "floor",
              floor_height: float | None = None, threads: int = 0, progress: bool = False
              ) -> tuple[PointMap, DepthFrames, dict]:
    """Read every frame of ``sequence``; back-project it to points and/or keep its depth image.

    Parameters
    ----------
    sequence : RgbdSequence
        From :func:`list_sequence`.
    fx, fy, cx, cy, depth_scale, depth_trunc, pixel_stride, voxel_size
        As in :func:`depth_to_points` (pixels; units per metre; metres).
    basis : (3, 3) float, optional
        ``map = basis @ world`` (:func:`map_basis`); identity by default.
    points, keep_depth : bool
        Make the 3D points / keep the depth images (otherwise the cloud has no points / the depth
        frames have ``(F, 0, 0)`` images).
    min_height, max_height : float, optional
        The height band (metres, relative to ``height_ref``): points below are GROUND, between are
        OBSTACLE, above are IGNORED. Without it every point is an OBSTACLE.
    height_ref : {"floor", "sensor", "map"}
        Heights above the floor (``floor_height``, or :func:`estimate_floor_height`), relative to the
        frame's camera centre, or the map z itself.
    threads : int
        Frames decoded in parallel (0: the number of CPUs).

    Returns
    -------
    cloud : PointMap
        Frames (camera centres and camera→map rotations) and their points, each observed by its frame.
    depth : DepthFrames
    report : dict
        ``frames``, ``points``, ``invalid_depth`` and ``truncated_depth`` (pixels dropped), ``fps``
        (frames per second of this step), and the band's ``floor_height`` and class counts.
    """
    start = time.perf_counter()
    basis = np.eye(3) if basis is None else np.asarray(basis, np.float64)
    n = len(sequence.depth_paths)
    if n == 0:
        raise ValueError("the sequence has no frames")
    if not (np.isfinite(sequence.positions).all() and np.isfinite(sequence.rotations).all()):
        bad = int(np.flatnonzero(~np.isfinite(sequence.positions).all(axis=1)
                                 | ~np.isfinite(sequence.rotations).all(axis=(1, 2)))[0])
        raise InputFileError(sequence.depth_paths[bad], "the pose of this frame is not finite (NaN or inf)")
    positions = sequence.positions @ basis.T
    rotations = np.einsum("ij,njk->nik", basis, sequence.rotations)
    first = read_depth_image(sequence.depth_paths[0])
    shape = first.shape

    def one(f: int):
        image = clean_depth(first if f == 0 else read_depth_image(sequence.depth_paths[f], shape))
        pts, invalid, truncated = np.zeros((0, 3)), 0, 0
        if points:
            pose = np.eye(4)
            pose[:3, :3] = rotations[f]
            pose[:3, 3] = positions[f]
            pts, invalid, truncated = depth_to_points(image, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=depth_scale,
                                                      depth_trunc=depth_trunc, pixel_stride=pixel_stride,
                                                      camera_to_map=pose, voxel_size=voxel_size)
        else:
            invalid = int(np.count_nonzero(image == 0))
        return pts, invalid, truncated, (image if keep_depth else None)

    workers = threads or os.cpu_count() or 1
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = list(track(pool.map(one, range(n)), total=n, description="depth frames", enabled=progress))
    counts = np.array([len(r[0]) for r in results], np.int64)
    pts = np.concatenate([r[0] for r in results]) if points else np.zeros((0, 3))
    obs_frame = np.repeat(np.arange(n, dtype=np.int32), counts)
    report = {"frames": n, "points": int(len(pts)), "invalid_depth": int(sum(r[1] for r in results)),
              "truncated_depth": int(sum(r[2] for r in results))}
    classes = np.full(len(pts), OBSTACLE, np.uint8)
    if min_height is not None and max_height is not None and len(pts):
        if height_ref == "floor":
            if floor_height is None:
                try:
                    floor_height = estimate_floor_height(pts[:, 2])
                except ValueError as exc:
                    raise ValueError(f"cannot find the floor ({exc}); give 'floor_height'") from None
            heights = pts[:, 2] - floor_height
            report["floor_height"] = round(float(floor_height), 4)
        elif height_ref == "sensor":
            heights = pts[:, 2] - positions[obs_frame, 2]
        elif height_ref == "map":
            heights = pts[:, 2]
        else:
            raise ValueError(f"height_ref must be 'floor', 'sensor' or 'map' (got {height_ref!r})")
        classes = height_band_classes(heights, min_height=min_height, max_height=max_height)
        report.update(obstacle=int((classes == OBSTACLE).sum()), ground=int((classes == GROUND).sum()),
                      ignored=int((classes == IGNORED).sum()))
    cloud = PointMap(sequence.times.astype(np.float64), positions, rotations, pts, classes, obs_frame,
                     np.arange(len(pts), dtype=np.int32), up="+z", units="m")
    images = (np.stack([r[3] for r in results]) if keep_depth
              else np.zeros((n, 0, 0), first.dtype))
    depth = DepthFrames(sequence.times.astype(np.float64), positions, rotations, images, float(depth_scale),
                        float(fx), float(fy), float(cx), float(cy))
    report["fps"] = round(n / max(time.perf_counter() - start, 1e-9), 1)
    return cloud, depth, report


# -- the stage -------------------------------------------------------------------------------------


class RgbdParams(StageParams):
    layout: Layout = param("7scenes", description="7scenes | tum | generic (see the stage's module docs)")
    path: InputLocation = param(description="the sequence: 7scenes: the frames folder (or any file in it); "
                                            "tum: the sequence folder or its groundtruth.txt; generic: the "
                                            "trajectory file")
    depth_dir: str = param("depth", description="generic: depth image folder, relative to the trajectory's")
    association: Literal["auto", "timestamp", "order"] = param(
        "auto", description="generic: pair images and poses by timestamp (TUM trajectory, numeric names) or order")
    timestamp_tolerance: float = param(0.02, unit="s", ge=0, description="tum/generic: max |t_depth - t_pose|")
    stride: int = param(1, ge=1, le=100000, description="use every n-th frame")
    depth_scale: float | None = param(None, unit="1/m", gt=0,
                                      description="raw depth units per metre (default: 7scenes 1000, tum 5000, "
                                                  "generic 1000)")
    depth_trunc: float = param(4.0, unit="m", gt=0, description="depths beyond this are dropped (and counted)")
    pixel_stride: int = param(1, ge=1, le=64, description="use every n-th pixel along both image axes")
    voxel_size: float = param(0.0, unit="m", ge=0, description="per-frame voxel down-sampling (0 = off)")
    fx: float | None = param(None, unit="px", gt=0, description="focal length x (default: the layout's)")
    fy: float | None = param(None, unit="px", gt=0, description="focal length y")
    cx: float | None = param(None, unit="px", description="principal point x")
    cy: float | None = param(None, unit="px", description="principal point y")
    intrinsics_file: InputPath | None = param(None, description="Open3D camera JSON, 3x3 matrix text or "
                                                                "'fx fy cx cy' (instead of fx..cy)")
    gravity_file: InputPath | None = param(None, description="world gravity vector, pointing down "
                                                             "(7-Scenes gravity-direction.txt): up = -gravity")
    gravity: Vector3 | None = param(None, description="the gravity vector itself")
    up: Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"] = param(
        "auto", description="world up axis without gravity (auto: 7scenes/generic -y, tum +z)")
    output: Literal["points", "depth", "both"] = param(
        "points", description="make 3D points (cloud), keep the depth images (depth), or both")
    min_height: float | None = param(None, unit="m", description="height band: below → ground (free evidence)")
    max_height: float | None = param(None, unit="m", description="height band: above → ignored")
    height_ref: Literal["floor", "sensor", "map"] = param(
        "floor", description="band heights above the floor, relative to the camera, or the map z")
    floor_height: float | None = param(None, unit="m", description="map z of the floor (default: estimated)")
    threads: int = param(0, ge=0, le=256, description="frames decoded in parallel (0 = all cores)")

    @model_validator(mode="after")
    def _consistent(self) -> RgbdParams:
        given = [k for k in ("fx", "fy", "cx", "cy") if getattr(self, k) is not None]
        if given and len(given) != 4:
            missing = [k for k in ("fx", "fy", "cx", "cy") if k not in given]
            raise ValueError(f"give all of fx, fy, cx, cy or none (missing {', '.join(missing)})")
        if given and self.intrinsics_file is not None:
            raise ValueError("give the intrinsics as fx, fy, cx, cy or as 'intrinsics_file', not both")
        if self.layout == "generic" and not given and self.intrinsics_file is None:
            raise ValueError("layout 'generic' needs the intrinsics: fx, fy, cx, cy or 'intrinsics_file'")
        if self.gravity is not None and self.gravity_file is not None:
            raise ValueError("give 'gravity' or 'gravity_file', not both")
        if self.gravity is not None:
            g = np.asarray(self.gravity, np.float64)
            if not np.isfinite(g).all() or np.linalg.norm(g) < 1e-9:
                raise ValueError(f"'gravity' must be a finite non-zero vector (got {self.gravity})")
        if (self.gravity is not None or self.gravity_file is not None) and self.up != "auto":
            raise ValueError("'up' comes from the gravity vector when one is given; leave 'up' at auto")
        if self.layout != "generic":
            for name in ("depth_dir", "association"):
                if name in self.model_fields_set:
                    raise ValueError(f"'{name}' is only used by layout 'generic' (layout is {self.layout!r})")
        if (self.min_height is None) != (self.max_height is None):
            raise ValueError("give both 'min_height' and 'max_height' for the height band, or neither")
        if self.min_height is not None and self.min_height >= self.max_height:
            raise ValueError(f"'min_height' ({self.min_height}) must be < 'max_height' ({self.max_height})")
        if self.min_height is not None and self.output == "depth":
            raise ValueError("the height band classifies points; output 'depth' makes none")
        if self.floor_height is not None and self.height_ref != "floor":
            raise ValueError(f"'floor_height' is only used with height_ref 'floor' (got {self.height_ref!r})")
        return self

    def sequence(self) -> RgbdSequence:
        return list_sequence(self.layout, self.path, depth_dir=self.depth_dir, association=self.association,
                             tolerance=self.timestamp_tolerance, stride=self.stride)

    @computed_field
    @property
    def frames_sha256(self) -> str:
        """Content hash of the depth images and pose files this stage reads, so that the cache key
        follows the frames (``path`` names a folder, or only one file of the sequence)."""
        seq = self.sequence()
        digest = hashlib.sha256()
        for p in (*seq.depth_paths, *seq.pose_paths):
            digest.update(os.path.basename(p).encode())
            with open(p, "rb") as fh:
                for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                    digest.update(block)
        return digest.hexdigest()


def resolve_intrinsics(params: RgbdParams) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)``: the params, the intrinsics file, or the layout's default."""
    if params.fx is not None:
        return params.fx, params.fy, params.cx, params.cy
    if params.intrinsics_file is not None:
        return read_intrinsics(params.intrinsics_file)
    return LAYOUT_DEFAULTS[params.layout][1]


@stage("load.rgbd", version=1, params=RgbdParams, outputs=("cloud", "depth"),
       description="Depth image sequence + poses (7-Scenes, TUM RGB-D, generic) → 3D points (Open3D) / depth frames")
def run_rgbd(inputs: dict, params: RgbdParams) -> dict:
    sequence = params.sequence()
    fx, fy, cx, cy = resolve_intrinsics(params)
    default_scale, _, default_up = LAYOUT_DEFAULTS[params.layout]
    gravity = None
    if params.gravity_file is not None:
        gravity = read_gravity_down(params.gravity_file)
    elif params.gravity is not None:
        gravity = np.asarray(params.gravity, np.float64) / np.linalg.norm(params.gravity)
    basis = map_basis(gravity_down=gravity, up=default_up if params.up == "auto" else params.up)
    try:
        cloud, depth, report = load_rgbd(
            sequence, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=params.depth_scale or default_scale,
            depth_trunc=params.depth_trunc, pixel_stride=params.pixel_stride, voxel_size=params.voxel_size,
            basis=basis, points=params.output != "depth", keep_depth=params.output != "points",
            min_height=params.min_height, max_height=params.max_height, height_ref=params.height_ref,
            floor_height=params.floor_height, threads=params.threads, progress=True)
    except ValueError as exc:
        if isinstance(exc, InputFileError):
            raise
        raise StageError("load.rgbd", str(exc)) from None
    if params.output != "depth" and cloud.n_points == 0:
        raise StageError("load.rgbd", f"no valid depth in {report['frames']} frames (all pixels invalid or "
                                      f"beyond depth_trunc {params.depth_trunc} m)")
    if sequence.unmatched:
        report["unmatched_frames"] = sequence.unmatched
    return {"cloud": cloud, "depth": depth, "report": report}

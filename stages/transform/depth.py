"""Depth images → 3D points (Open3D), and a whole RGB-D sequence → a cloud and/or depth frames.

Cameras use the optical convention (x right, y down, z forward); poses are camera→world, and the
output is in cloudgrid's z-up map frame (``basis``, :func:`stages.transform.frames.map_basis`).
The sequence's frames are listed by :mod:`stages.io.rgbd` and decoded by :mod:`stages.io.images`.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from ..classify.height import class_counts, height_band_classes, reference_heights
from ..errors import InputFileError
from ..io.images import read_depth_image
from ..model import OBSTACLE, DepthFrames, PointMap
from ..progress import ProgressCallback, tracked
from .floor import estimate_floor_height

if TYPE_CHECKING:
    from ..io.rgbd import RgbdSequence


def clean_depth(depth: np.ndarray) -> np.ndarray:
    """Set every invalid pixel of a depth image to 0.

    Invalid: 65535 (uint16 saturation; 7-Scenes' and the Kinect SDK's "no depth") and, for float
    images, NaN, inf and values <= 0.

    Parameters
    ----------
    depth : (H, W) uint16 or float
        Raw depth.

    Returns
    -------
    (H, W) uint16 or float32
        The image (itself when it has no invalid pixel), invalid pixels 0.

    Examples
    --------
    >>> clean_depth(np.array([[0, 1200, 65535]], np.uint16))
    array([[   0, 1200,    0]], dtype=uint16)
    """
    if depth.dtype == np.uint16:
        return np.where(depth == 65535, np.uint16(0), depth) if (depth == 65535).any() else depth
    depth = np.asarray(depth, np.float32)
    ok = np.isfinite(depth) & (depth > 0)
    return depth if ok.all() else np.where(ok, depth, np.float32(0))


def block_median(depth: np.ndarray, size: int) -> np.ndarray:
    """Reduce a depth image by ``size`` along both axes: each block's median valid depth (0: none valid).

    The lower median of the block's valid (non-zero) pixels: always one of their depths, never a value
    between two surfaces (a block across a depth edge gives the nearer or the farther surface, not a
    flying pixel between them). Blocks at the right and bottom edges may be partial.

    Parameters
    ----------
    depth : (H, W) uint16 or float32
        A cleaned depth image (:func:`clean_depth`: invalid pixels 0).
    size : int
        Block side, pixels.

    Returns
    -------
    (ceil(H / size), ceil(W / size)) array of ``depth``'s dtype
        Pixel ``(i, j)`` stands for the block centre ``(size i + (size - 1) / 2, size j + (size - 1) / 2)``.

    Examples
    --------
    >>> block_median(np.array([[1000, 1002, 0, 0], [1001, 3000, 0, 2000]], np.uint16), 2)
    array([[1001, 2000]], dtype=uint16)
    """
    h, w = depth.shape
    hb, wb = -(-h // size), -(-w // size)
    padded = np.zeros((hb * size, wb * size), depth.dtype)
    padded[:h, :w] = depth
    blocks = padded.reshape(hb, size, wb, size).transpose(0, 2, 1, 3).reshape(hb, wb, size * size)
    valid = np.count_nonzero(blocks, axis=2)
    ordered = np.sort(np.where(blocks > 0, blocks, np.inf if blocks.dtype.kind == "f" else np.iinfo(blocks.dtype).max),
                      axis=2)
    pick = np.take_along_axis(ordered, np.maximum(valid - 1, 0)[..., None] // 2, axis=2)[..., 0]
    return np.where(valid > 0, pick, 0).astype(depth.dtype)


def depth_to_points(depth: np.ndarray, *, fx: float, fy: float, cx: float, cy: float, depth_scale: float,
                    depth_trunc: float, pixel_stride: int = 1, camera_to_map: np.ndarray | None = None,
                    voxel_size: float = 0.0, pixel_reduce: str = "sample") -> tuple[np.ndarray, int, int]:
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
    pixel_reduce : {"sample", "median"}
        ``sample``: the pixels ``(pixel_stride i, pixel_stride j)``; ``median``: one point per block of
        ``pixel_stride`` × ``pixel_stride`` pixels, at the block's centre, with its median valid depth
        (:func:`block_median`): the axial noise drops about ``pixel_stride``-fold on a flat surface.

    Returns
    -------
    points : (N, 3) float64
        Metres, in the map frame (or the camera frame).
    invalid : int
        Pixels (of the strided grid) without a valid depth.
    truncated : int
        Valid pixels dropped for lying beyond ``depth_trunc``.

    Examples
    --------
    With ``fx = fy = 1`` and the principal point at pixel (0, 0), pixel (u, v) at depth z is (u z, v z, z):
    pixel (0, 0) at 1 m and (0, 1) at 2 m become points, (1, 0) has no depth and (1, 1) at 9 m is truncated:

    >>> depth = np.array([[1000, 0], [2000, 9000]], np.uint16)
    >>> points, invalid, truncated = depth_to_points(depth, fx=1.0, fy=1.0, cx=0.0, cy=0.0, depth_scale=1000.0,
    ...                                              depth_trunc=4.0)
    >>> points.tolist(), invalid, truncated
    ([[0.0, 0.0, 1.0], [0.0, 2.0, 2.0]], 1, 1)
    """
    import open3d as o3d

    depth = clean_depth(depth)
    if pixel_reduce not in ("sample", "median"):
        raise ValueError(f"pixel_reduce must be 'sample' or 'median' (got {pixel_reduce!r})")
    if pixel_reduce == "median" and pixel_stride > 1:
        s = pixel_stride
        depth = block_median(depth, s)
        fx, fy, cx, cy, pixel_stride = fx / s, fy / s, (cx - (s - 1) / 2) / s, (cy - (s - 1) / 2) / s, 1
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


def camera_pose(rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Build the 4×4 camera→map matrix of a camera.

    Parameters
    ----------
    rotation : (3, 3) float
        Camera→map rotation.
    position : (3,) float
        Camera centre in the map frame, metres.

    Returns
    -------
    (4, 4) float64
        ``[[R, t], [0, 1]]``.

    Examples
    --------
    >>> camera_pose(np.eye(3), np.array([1.0, 2.0, 3.0]))[:3, 3]
    array([1., 2., 3.])
    """
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = position
    return pose


def poses_in_map(sequence: RgbdSequence, basis: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Put the camera poses of a sequence into the map frame, checking that they are finite.

    Parameters
    ----------
    sequence : RgbdSequence
        Camera→world poses (world = the source's).
    basis : (3, 3) float, optional
        ``map = basis @ world``; identity by default.

    Returns
    -------
    positions : (F, 3) float64
        Camera centres in the map frame, metres.
    rotations : (F, 3, 3) float64
        Camera→map rotations.

    Raises
    ------
    InputFileError
        Naming the depth image of the first frame whose pose is not finite.

    Examples
    --------
    >>> from ..io.rgbd import RgbdSequence
    >>> from .frames import up_axis_basis
    >>> seq = RgbdSequence(("0.png",), np.zeros(1), np.array([[1.0, 2.0, 3.0]]), np.eye(3)[None])
    >>> positions, rotations = poses_in_map(seq, up_axis_basis("-y"))
    >>> positions.tolist(), rotations[0].tolist()
    ([[1.0, 3.0, -2.0]], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    """
    basis = np.eye(3) if basis is None else np.asarray(basis, np.float64)
    if not (np.isfinite(sequence.positions).all() and np.isfinite(sequence.rotations).all()):
        bad = int(np.flatnonzero(~np.isfinite(sequence.positions).all(axis=1)
                                 | ~np.isfinite(sequence.rotations).all(axis=(1, 2)))[0])
        raise InputFileError(sequence.depth_paths[bad], "the pose of this frame is not finite (NaN or inf)")
    positions = sequence.positions @ basis.T
    rotations = np.einsum("ij,njk->nik", basis, sequence.rotations)
    return positions, rotations


def _read_frames(sequence: RgbdSequence, positions: np.ndarray, rotations: np.ndarray, *, camera: dict,
                 points: bool, keep_depth: bool, threads: int, progress: ProgressCallback | None
                 ) -> tuple[np.ndarray, list]:
    """Read, clean and back-project every frame in parallel.

    Returns the first image and per frame ``(points, invalid, truncated, image or None)``.
    """
    first = read_depth_image(sequence.depth_paths[0])
    shape = first.shape

    def one(f: int):
        image = clean_depth(first if f == 0 else read_depth_image(sequence.depth_paths[f], shape))
        pts, invalid, truncated = np.zeros((0, 3)), 0, 0
        if points:
            pts, invalid, truncated = depth_to_points(image, **camera,
                                                      camera_to_map=camera_pose(rotations[f], positions[f]))
        else:
            invalid = int(np.count_nonzero(image == 0))
        return pts, invalid, truncated, (image if keep_depth else None)

    n = len(sequence.depth_paths)
    workers = threads or os.cpu_count() or 1
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = list(tracked(pool.map(one, range(n)), total=n, description="depth frames", progress=progress))
    return first, results


def _points_band(pts: np.ndarray, sensor_z: np.ndarray, *, min_obstacle_height: float,
                 max_obstacle_height: float, height_reference: str, floor_height: float | None
                 ) -> tuple[np.ndarray, dict]:
    """Classify dense points by the band; also return the report (``floor_height``, class counts)."""
    report: dict = {}
    if height_reference == "floor":
        if floor_height is None:
            try:
                floor_height = estimate_floor_height(pts[:, 2])
            except ValueError as exc:
                raise ValueError(f"cannot find the floor ({exc}); give 'floor_height'") from None
        report["floor_height"] = round(float(floor_height), 4)
    heights = reference_heights(pts[:, 2], height_reference=height_reference, floor_height=floor_height,
                                sensor_z=sensor_z if height_reference == "sensor" else None)
    classes = height_band_classes(heights, min_obstacle_height=min_obstacle_height,
                                  max_obstacle_height=max_obstacle_height)
    report.update(class_counts(classes))
    return classes, report


def load_rgbd(sequence: RgbdSequence, *, fx: float, fy: float, cx: float, cy: float, depth_scale: float,
              depth_trunc: float = 4.0, pixel_stride: int = 1, voxel_size: float = 0.0,
              basis: np.ndarray | None = None, points: bool = True, keep_depth: bool = False,
              min_obstacle_height: float | None = None, max_obstacle_height: float | None = None,
              height_reference: str = "floor", floor_height: float | None = None, threads: int = 0,
              progress: ProgressCallback | None = None) -> tuple[PointMap, DepthFrames, dict]:
    """Read every frame of ``sequence``; back-project it to points and/or keep its depth image.

    Parameters
    ----------
    sequence : RgbdSequence
        From :func:`stages.io.rgbd.list_sequence`.
    fx, fy, cx, cy, depth_scale, depth_trunc, pixel_stride, voxel_size
        As in :func:`depth_to_points` (pixels; units per metre; metres).
    basis : (3, 3) float, optional
        ``map = basis @ world`` (:func:`stages.transform.frames.map_basis`); identity by default.
    points, keep_depth : bool
        Make the 3D points / keep the depth images (otherwise the cloud has no points / the depth
        frames have ``(F, 0, 0)`` images).
    min_obstacle_height, max_obstacle_height : float, optional
        The height band (metres, relative to ``height_reference``): points below are GROUND, between
        are OBSTACLE, above are IGNORED (:func:`stages.classify.height.height_band_classes`). Without it
        every point is an OBSTACLE.
    height_reference : {"floor", "sensor", "map"}
        Heights above the floor (``floor_height``, or :func:`stages.transform.floor.estimate_floor_height`),
        relative to the frame's camera centre, or the map z itself.
    floor_height : float, optional
        Map z of the floor, metres (``height_reference`` floor).
    threads : int
        Frames decoded in parallel (0: the number of CPUs).
    progress : ProgressCallback, optional
        Told after each frame.

    Returns
    -------
    cloud : PointMap
        Frames (camera centres and camera→map rotations) and their points, each observed by its frame.
    depth : DepthFrames
        The frames' poses and intrinsics, with their (cleaned) depth images when ``keep_depth``.
    report : dict
        ``frames``, ``points``, ``invalid_depth`` and ``truncated_depth`` (pixels dropped), ``fps``
        (frames per second of this step), and the band's ``floor_height`` and class counts.

    Examples
    --------
    One 2 × 2 frame 1 m deep (16-bit PNG, millimetres) from a camera at the origin, ``fx`` 1 px:

    >>> import tempfile, cv2
    >>> from ..io.rgbd import RgbdSequence
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     _ = cv2.imwrite(f"{tmp}/0.png", np.full((2, 2), 1000, np.uint16))
    ...     seq = RgbdSequence((f"{tmp}/0.png",), np.zeros(1), np.zeros((1, 3)), np.eye(3)[None])
    ...     cloud, depth, report = load_rgbd(seq, fx=1.0, fy=1.0, cx=0.5, cy=0.5, depth_scale=1000.0, threads=1)
    >>> cloud.points.tolist(), report["points"]
    ([[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [-0.5, 0.5, 1.0], [0.5, 0.5, 1.0]], 4)
    """
    start = time.perf_counter()
    n = len(sequence.depth_paths)
    if n == 0:
        raise ValueError("the sequence has no frames")
    positions, rotations = poses_in_map(sequence, basis)
    camera = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "depth_scale": depth_scale, "depth_trunc": depth_trunc,
              "pixel_stride": pixel_stride, "voxel_size": voxel_size}
    first, results = _read_frames(sequence, positions, rotations, camera=camera, points=points,
                                  keep_depth=keep_depth, threads=threads, progress=progress)
    counts = np.array([len(r[0]) for r in results], np.int64)
    pts = np.concatenate([r[0] for r in results]) if points else np.zeros((0, 3))
    obs_frame = np.repeat(np.arange(n, dtype=np.int32), counts)
    report = {"frames": n, "points": int(len(pts)), "invalid_depth": int(sum(r[1] for r in results)),
              "truncated_depth": int(sum(r[2] for r in results))}
    classes, band = _band_classes(pts, positions[:, 2], obs_frame, (min_obstacle_height, max_obstacle_height),
                                  height_reference, floor_height)
    report.update(band)
    cloud = PointMap(sequence.times.astype(np.float64), positions, rotations, pts, classes, obs_frame,
                     np.arange(len(pts), dtype=np.int32), up="+z", units="m")
    images = np.stack([r[3] for r in results]) if keep_depth else np.zeros((n, 0, 0), first.dtype)
    depth = DepthFrames(sequence.times.astype(np.float64), positions, rotations, images, float(depth_scale),
                        float(fx), float(fy), float(cx), float(cy))
    report["fps"] = round(n / max(time.perf_counter() - start, 1e-9), 1)
    return cloud, depth, report


def _band_classes(pts: np.ndarray, frame_z: np.ndarray, obs_frame: np.ndarray,
                  band: tuple[float | None, float | None], height_reference: str, floor_height: float | None
                  ) -> tuple[np.ndarray, dict]:
    """The points' classes in the height band ``(min, max)`` (metres), and the band's report; every
    point an OBSTACLE when the band is not given.
    """
    if band[0] is None or band[1] is None or not len(pts):
        return np.full(len(pts), OBSTACLE, np.uint8), {}
    sensor_z = frame_z[obs_frame] if height_reference == "sensor" else None  # per point: only when used
    return _points_band(pts, sensor_z, min_obstacle_height=band[0],
                        max_obstacle_height=band[1], height_reference=height_reference, floor_height=floor_height)

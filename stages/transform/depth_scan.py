"""Depth frames → laser scans: ``depthimage_to_laserscan`` rows or a ``pointcloud_to_laserscan`` band.

The conversions of one image or one set of points are in :mod:`stages.transform.scan`; this module runs
them over every frame of a :class:`~stages.model.DepthFrames`.
"""

from __future__ import annotations

import time

import numpy as np

from ..classify.height import reference_heights
from ..model import DepthFrames, LaserScans
from ..progress import ProgressCallback, tracked
from .depth import camera_pose, depth_to_points
from .floor import estimate_floor_height
from .scan import (
    CAMERA_TO_LASER,
    beam_report,
    camera_yaw,
    depth_image_scan_geometry,
    depth_rows_to_ranges,
    points_to_band_ranges,
    yaw_rotations,
)


def _row_scans(frames: DepthFrames, *, scan_height: int, range_min: float, range_max: float,
               far_as_no_return: bool, progress: ProgressCallback | None) -> LaserScans:
    """Run the rows method: each frame's ``depthimage_to_laserscan`` scan, in the camera's tilted x-z plane."""
    n, _, w = frames.depth.shape
    a_min, a_inc, _ = depth_image_scan_geometry(w, frames.fx, frames.cx)
    chunks = []
    step = 32
    for f0 in tracked(range(0, n, step), total=(n + step - 1) // step, description="depth → scan",
                      progress=progress):
        r, _, _ = depth_rows_to_ranges(frames.depth[f0:f0 + step], fx=frames.fx, cx=frames.cx, cy=frames.cy,
                                       depth_scale=frames.depth_scale, scan_height=scan_height,
                                       range_min=range_min, range_max=range_max, far_as_no_return=far_as_no_return)
        chunks.append(r)
    ranges = np.concatenate(chunks)
    rotation = frames.frame_rotation @ CAMERA_TO_LASER
    return LaserScans(frames.frame_time.copy(), frames.frame_position.copy(), rotation, ranges,
                      float(a_min), float(a_inc), float(range_min), float(range_max))


def _frame_points(frames: DepthFrames, f: int, pixel_stride: int) -> np.ndarray:
    """Every ``pixel_stride``-th pixel of frame ``f``, back-projected into the map frame (no truncation)."""
    pose = camera_pose(frames.frame_rotation[f], frames.frame_position[f])
    pts, _, _ = depth_to_points(frames.depth[f], fx=frames.fx, fy=frames.fy, cx=frames.cx, cy=frames.cy,
                                depth_scale=frames.depth_scale, depth_trunc=1e6, pixel_stride=pixel_stride,
                                camera_to_map=pose)
    return pts


def _band_scans(frames: DepthFrames, *, min_obstacle_height: float | None, max_obstacle_height: float | None,
                height_reference: str, floor_height: float | None, pixel_stride: int, beams: tuple,
                ranges: dict, progress: ProgressCallback | None) -> tuple[LaserScans, dict]:
    """Run the band method: a level scan per frame of the points in the height band.

    ``beams`` is ``(angle_min, angle_max, angle_increment)``, ``ranges`` the keywords of
    :func:`points_to_band_ranges` about ranges.
    """
    if min_obstacle_height is None or max_obstacle_height is None:
        raise ValueError("method 'band' needs 'min_obstacle_height' and 'max_obstacle_height'")
    if height_reference not in ("sensor", "floor", "map"):
        raise ValueError(f"height_reference must be 'sensor', 'floor' or 'map' (got {height_reference!r})")
    n = frames.n_frames
    lo, hi, inc = beams
    yaw = camera_yaw(frames.frame_rotation)
    report: dict = {}
    if height_reference == "floor" and floor_height is None:
        sample = [_frame_points(frames, f, pixel_stride)[:, 2] for f in range(0, n, max(1, n // 20))]
        floor_height = estimate_floor_height(np.concatenate(sample))
        report["floor_height"] = round(floor_height, 4)
    rows = []
    for f in tracked(range(n), total=n, description="depth → band scan", progress=progress):
        pts = _frame_points(frames, f, pixel_stride)
        heights = reference_heights(pts[:, 2], height_reference=height_reference, floor_height=floor_height,
                                    sensor_z=frames.frame_position[f, 2])
        rows.append(points_to_band_ranges(pts, heights, frames.frame_position[f, :2], float(yaw[f]),
                                          min_obstacle_height=min_obstacle_height,
                                          max_obstacle_height=max_obstacle_height, angle_min=lo, angle_max=hi,
                                          angle_increment=inc, **ranges))
    range_min, range_max = ranges["range_min"], ranges["range_max"]
    scans = LaserScans(frames.frame_time.copy(), frames.frame_position.copy(),
                       yaw_rotations(np.asarray(yaw, np.float64)), np.stack(rows), float(lo), float(inc),
                       float(range_min), float(range_max))
    return scans, report


def depth_to_scans(frames: DepthFrames, *, method: str = "rows", scan_height: int = 1, range_min: float = 0.45,
                   range_max: float = 10.0, far_as_no_return: bool = True,
                   min_obstacle_height: float | None = None, max_obstacle_height: float | None = None,
                   height_reference: str = "sensor", floor_height: float | None = None, pixel_stride: int = 2,
                   angle_min: float | None = None, angle_max: float | None = None,
                   angle_increment: float | None = None, empty_as_no_return: bool = False,
                   progress: ProgressCallback | None = None) -> tuple[LaserScans, dict]:
    """Turn every depth frame into a laser scan.

    Parameters
    ----------
    frames : DepthFrames
        With their images.
    method : {"rows", "band"}
        ``rows``: :func:`depth_rows_to_ranges` (``depthimage_to_laserscan``); the scan keeps the
        camera's pose, its plane is the camera's x-z plane (tilted with the camera). ``band``:
        :func:`points_to_band_ranges` on the frame's points (Open3D back-projection, every
        ``pixel_stride``-th pixel); the scan is level, at the camera centre, heading along the optical
        axis projected on the ground.
    scan_height : int
        Rows: image rows used.
    range_min, range_max : float
        Valid ranges, metres.
    far_as_no_return : bool
        Beams with readings only beyond ``range_max`` are no returns (``+inf``).
    min_obstacle_height, max_obstacle_height : float, optional
        Band (required): the height band, metres.
    height_reference : {"sensor", "floor", "map"}
        Band: heights relative to the camera, above the floor (``floor_height`` or estimated from the
        points), or the map z.
    floor_height : float, optional
        Band, floor: map z of the floor, metres.
    pixel_stride : int
        Band: every n-th pixel is back-projected.
    angle_min, angle_max, angle_increment : float, optional
        Band: the beams, radians (default: the camera's field of view as in the rows method).
    empty_as_no_return : bool
        Band: beams with no band point are no returns.
    progress : ProgressCallback, optional
        Told after each chunk of frames.

    Returns
    -------
    scans : LaserScans
        One scan per frame.
    report : dict
        ``scans``, ``beams``, beams with a return (``returns``), ``no_return`` and ``invalid`` beams,
        ``fps``; band, floor: the estimated ``floor_height``.

    Examples
    --------
    Rows: a 1 × 3 image 2 m deep, ``fx`` 1 px: the side pixels look 45° out, so their beams are 2√2 m:

    >>> frames = DepthFrames(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.full((1, 1, 3), 2000, np.uint16),
    ...                      1000.0, 1.0, 1.0, 1.0, 0.0)
    >>> scans, report = depth_to_scans(frames)
    >>> scans.ranges.astype(float).round(6).tolist(), report["returns"]
    ([[2.828427, 2.0, 2.828427]], 3)
    """
    start = time.perf_counter()
    if not frames.has_images:
        raise ValueError("the depth input holds no images: set load.rgbd's 'output' to 'depth' or 'both'")
    n, _, w = frames.depth.shape
    report: dict = {}
    if method == "rows":
        scans = _row_scans(frames, scan_height=scan_height, range_min=range_min, range_max=range_max,
                           far_as_no_return=far_as_no_return, progress=progress)
    elif method == "band":
        ranges = {"range_min": range_min, "range_max": range_max, "far_as_no_return": far_as_no_return,
                  "empty_as_no_return": empty_as_no_return}
        scans, report = _band_scans(frames, min_obstacle_height=min_obstacle_height,
                                    max_obstacle_height=max_obstacle_height, height_reference=height_reference,
                                    floor_height=floor_height, pixel_stride=pixel_stride,
                                    beams=_band_beams(frames, w, angle_min, angle_max, angle_increment),
                                    ranges=ranges, progress=progress)
    else:
        raise ValueError(f"method must be 'rows' or 'band' (got {method!r})")
    report.update(beam_report(scans))
    report["fps"] = round(n / max(time.perf_counter() - start, 1e-9), 1)
    return scans, report


def _band_beams(frames: DepthFrames, width: int, angle_min: float | None, angle_max: float | None,
                angle_increment: float | None) -> tuple[float, float, float]:
    """The band scan's ``(angle_min, angle_max, angle_increment)``, radians: the given ones, else the
    camera's field of view as in the rows method.
    """
    a_min, a_inc, _ = depth_image_scan_geometry(width, frames.fx, frames.cx)
    return (a_min if angle_min is None else angle_min,
            a_min + a_inc * (width - 1) if angle_max is None else angle_max,
            a_inc if angle_increment is None else angle_increment)

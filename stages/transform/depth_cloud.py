"""Depth frames → a classified 3D cloud: every frame's pixels back-projected, one cloud frame per depth frame.

The dense counterpart of :mod:`stages.transform.depth_scan`: instead of a level scan per frame, the
frames' points themselves, for the 3D-points log-odds map (``grid.logodds`` with ``source: cloud``).
:func:`depth_frames_to_cloud` lifts each frame with :func:`stages.transform.depth.depth_to_points`
(optionally one point per block of pixels at the block's median depth) and classifies the points by a
height band, as ``load.rgbd`` does for a sequence on disk.
"""

from __future__ import annotations

import time

import numpy as np

from ..model import OBSTACLE, DepthFrames, PointMap
from ..progress import ProgressCallback, tracked
from .depth import _points_band, camera_pose, depth_to_points


def depth_frames_to_cloud(frames: DepthFrames, *, pixel_stride: int = 4, pixel_reduce: str = "sample",
                          depth_trunc: float = 6.0, min_obstacle_height: float | None = None,
                          max_obstacle_height: float | None = None, height_reference: str = "floor",
                          floor_height: float | None = None,
                          progress: ProgressCallback | None = None) -> tuple[PointMap, dict]:
    """Back-project every depth frame into one z-up cloud, each point observed by its frame.

    Parameters
    ----------
    frames : DepthFrames
        Depth images with their camera poses (camera→map) and intrinsics.
    pixel_stride, pixel_reduce, depth_trunc
        As :func:`~stages.transform.depth.depth_to_points` (``median``: one point per block at its
        median depth; metres).
    min_obstacle_height, max_obstacle_height, height_reference, floor_height
        The height band (metres), as :func:`~stages.transform.depth.load_rgbd`: below GROUND, in it
        OBSTACLE, above IGNORED; without it every point is an OBSTACLE.
    progress : ProgressCallback, optional
        Told after each frame.

    Returns
    -------
    cloud : PointMap
        The frames' poses and their points (``up="+z"``, metres).
    report : dict
        ``frames``, ``points``, ``invalid_depth`` and ``truncated_depth`` (pixels, or blocks, dropped),
        ``fps``, and the band's class counts (and ``floor_height`` when estimated).

    Examples
    --------
    One 2 × 2 frame looking down from 1 m (camera z along map -z): three pixels on the floor, one missing.

    >>> down = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
    >>> frames = DepthFrames(np.zeros(1), np.array([[0.0, 0, 1]]), down[None], np.array([[[1000, 1000],
    ...                      [1000, 0]]], np.uint16), 1000.0, 100.0, 100.0, 0.5, 0.5)
    >>> cloud, report = depth_frames_to_cloud(frames, pixel_stride=1, min_obstacle_height=0.1,
    ...                                       max_obstacle_height=0.6, height_reference="map")
    >>> cloud.n_points, report["invalid_depth"], report["ground"], np.round(cloud.points[:, 2], 6).tolist()
    (3, 1, 3, [0.0, 0.0, 0.0])
    """
    start = time.perf_counter()
    if frames.n_frames == 0 or frames.depth.size == 0:
        raise ValueError("no depth images (the depth frames are empty)")
    pts, counts = [], []
    invalid = truncated = 0
    for f in tracked(range(frames.n_frames), total=frames.n_frames, description="depth → points",
                     progress=progress):
        p, bad, far = depth_to_points(frames.depth[f], fx=frames.fx, fy=frames.fy, cx=frames.cx, cy=frames.cy,
                                      depth_scale=frames.depth_scale, depth_trunc=depth_trunc,
                                      pixel_stride=pixel_stride, pixel_reduce=pixel_reduce,
                                      camera_to_map=camera_pose(frames.frame_rotation[f], frames.frame_position[f]))
        pts.append(p)
        counts.append(len(p))
        invalid += bad
        truncated += far
    points = np.concatenate(pts)
    obs_frame = np.repeat(np.arange(frames.n_frames, dtype=np.int32), counts)
    report: dict = {"frames": int(frames.n_frames), "points": int(len(points)), "invalid_depth": int(invalid),
                    "truncated_depth": int(truncated)}
    classes = np.full(len(points), OBSTACLE, np.uint8)
    if min_obstacle_height is not None and max_obstacle_height is not None and len(points):
        sensor_z = frames.frame_position[obs_frame, 2] if height_reference == "sensor" else None
        classes, band = _points_band(points, sensor_z, min_obstacle_height=min_obstacle_height,
                                     max_obstacle_height=max_obstacle_height, height_reference=height_reference,
                                     floor_height=floor_height)
        report.update(band)
    cloud = PointMap(frames.frame_time.copy(), frames.frame_position.copy(), frames.frame_rotation.copy(), points,
                     classes, obs_frame, np.arange(len(points), dtype=np.int32), up="+z", units="m")
    report["fps"] = round(frames.n_frames / max(time.perf_counter() - start, 1e-9), 1)
    return cloud, report

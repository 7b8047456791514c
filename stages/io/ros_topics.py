"""Reading one sensor topic of a :class:`~stages.io.rosbag.Bag`, message by message, each message posed
with a :class:`~stages.io.ros_poses.Poser`: LaserScan → :class:`~stages.model.LaserScans`, PointCloud2
→ a cloud (:class:`~stages.transform.lidar.ScanMapBuilder`), depth Image → :class:`~stages.model.DepthFrames`
and their points. The messages are decoded by :mod:`stages.io.ros_messages`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..model import DepthFrames, LaserScans, PointMap
from ..progress import ProgressCallback
from ..transform.depth import depth_to_points
from ..transform.lidar import ScanMapBuilder, needs_floor_sample, sample_floor_height, sample_indices
from .ros_messages import (
    camera_intrinsics,
    depth_image,
    header_stamp,
    laserscan_geometry,
    laserscan_ranges,
    pointcloud2_xyz,
)


def _stamped(msg: Any, bag_time: float) -> tuple[float, str]:
    return header_stamp(msg, bag_time), str(msg.header.frame_id)


def read_laser_scans(bag: Any, topic: str, poser: Any, *, stride: int = 1, far_as_no_return: bool = True,
                     progress: ProgressCallback | None = None) -> tuple[LaserScans, dict]:
    """The ``sensor_msgs/LaserScan`` messages of ``topic`` as :class:`~stages.model.LaserScans`, posed.

    Every message must have the first one's beam count, ``angle_min`` and ``angle_increment``; messages
    without a pose within the tolerance are dropped and counted (``no_pose``).

    Examples
    --------
    The robot moves from x = 0 to x = 2 between 1 s and 2 s; a scan at 3 s lies 1 s beyond the tf data,
    farther than the Poser's 0.1 s tolerance, and is dropped:

    >>> import tempfile
    >>> from ._example_bags import write_bag
    >>> from .ros_poses import Poser, read_tf
    >>> from .rosbag import Bag
    >>> tf = [(1.0, "odom", "base", (0, 0, 0), 0.0), (2.0, "odom", "base", (2, 0, 0), 0.0)]
    >>> with tempfile.TemporaryDirectory() as folder, Bag(write_bag(f"{folder}/a.bag", tf=tf, scans=[
    ...         (1.5, "base", [1.0, np.inf]), (3.0, "base", [2.0, 2.0])])) as bag:
    ...     scans, counts = read_laser_scans(bag, "/scan", Poser(read_tf(bag)[0], "odom", 0.1))
    >>> scans.sensor_position.tolist(), scans.ranges.tolist(), counts["no_pose"], counts["no_return"]
    ([[1.0, 0.0, 0.0]], [[1.0, inf]], 1, 1)
    """
    rows, stamps, frames, geometry = [], [], [], None
    for k, _, bag_time, msg in bag.messages([topic], select=lambda i: i % stride == 0, progress=progress,
                                            description=f"{topic} scans"):
        geom = laserscan_geometry(msg)
        if geometry is None:
            geometry = geom
        elif geom[0] != geometry[0] or abs(geom[1] - geometry[1]) > 1e-6 or abs(geom[2] - geometry[2]) > 1e-9:
            raise ValueError(f"{topic}: message {k} has {geom[0]} beams from {geom[1]:.6f} rad by {geom[2]:.6g} rad, "
                             f"the first one {geometry[0]} from {geometry[1]:.6f} by {geometry[2]:.6g}; scans of "
                             "one topic must share their beam geometry")
        rows.append(laserscan_ranges(msg, far_as_no_return=far_as_no_return))
        stamp, frame = _stamped(msg, bag_time)
        stamps.append(stamp)
        frames.append(frame)
    if not rows:
        raise ValueError(f"topic {topic} has no messages")
    poses, ok = poser.poses(frames, np.asarray(stamps))
    if not ok.any():
        raise ValueError(poser.no_pose_message(topic, stamps))
    scans = LaserScans(np.asarray(stamps)[ok], poses[ok, :3, 3].copy(), poses[ok, :3, :3].copy(),
                       np.stack(rows)[ok], geometry[1], geometry[2], geometry[3], geometry[4])
    r = scans.ranges
    return scans, {"scans": scans.n_scans, "beams": scans.n_beams, "no_pose": int((~ok).sum()),
                   "returns": int(np.isfinite(r).sum()), "no_return": int(np.isposinf(r).sum()),
                   "invalid": int(np.isnan(r).sum()), "frame": frames[0]}


def _floor_sample(bag: Any, topic: str, poser: Any, decode: Callable, stride: int, options: dict) -> float:
    """The floor height (map z) from up to 8 messages spread over ``topic`` (see ``sample_floor_height``)."""
    n = -(-bag.count(topic) // stride)
    chosen = set((sample_indices(n) * stride).tolist())
    sample = []
    for _, _, bag_time, msg in bag.messages([topic], select=chosen.__contains__):
        stamp, frame = _stamped(msg, bag_time)
        pose, ok = poser.poses([frame], np.array([stamp]))
        if ok[0]:
            sample.append((decode(msg), pose[0]))
    return sample_floor_height(sample, min_range=options.get("min_range", 0.0), max_range=options.get("max_range"),
                               voxel_size=options.get("voxel_size", 0.0))


def read_point_clouds(bag: Any, topic: str, poser: Any, *, stride: int = 1,
                      progress: ProgressCallback | None = None, decode: Callable | None = None,
                      description: str = "", **options) -> tuple[PointMap, dict]:
    """The ``sensor_msgs/PointCloud2`` messages of ``topic`` as one cloud, message by message
    (:class:`~stages.transform.lidar.ScanMapBuilder` ``options``); ``decode(msg) -> (N, 3)`` replaces the
    PointCloud2 decoding (depth images use it).

    Examples
    --------
    Two points of a cloud taken at 1.5 s, when the sensor is at x = 1, land 1 m further along x:

    >>> import tempfile
    >>> from ._example_bags import write_bag
    >>> from .ros_poses import Poser, read_tf
    >>> from .rosbag import Bag
    >>> tf = [(1.0, "odom", "base", (0, 0, 0), 0.0), (2.0, "odom", "base", (2, 0, 0), 0.0)]
    >>> with tempfile.TemporaryDirectory() as folder, Bag(write_bag(f"{folder}/a.bag", tf=tf, clouds=[
    ...         (1.5, "base", np.array([[1.0, 0, 0], [0, 2.0, 0]]))])) as bag:
    ...     cloud, report = read_point_clouds(bag, "/points", Poser(read_tf(bag)[0], "odom", 0.1))
    >>> cloud.points.tolist(), cloud.frame_position.tolist(), report["points"]
    ([[2.0, 0.0, 0.0], [1.0, 2.0, 0.0]], [[1.0, 0.0, 0.0]], 2)
    """
    dropped_nan = 0

    def xyz(msg: Any) -> np.ndarray:
        nonlocal dropped_nan
        points, nan = pointcloud2_xyz(msg)
        dropped_nan += nan
        return points

    decode = decode or xyz
    if needs_floor_sample(options):
        options["floor_height"] = _floor_sample(bag, topic, poser, decode, stride, options)
        dropped_nan = 0
    builder = ScanMapBuilder(**options)
    stamps, no_pose = [], 0
    for _, _, bag_time, msg in bag.messages([topic], select=lambda i: i % stride == 0, progress=progress,
                                            description=description or f"{topic} clouds"):
        stamp, frame = _stamped(msg, bag_time)
        stamps.append(stamp)
        pose, ok = poser.poses([frame], np.array([stamp]))
        if ok[0]:
            builder.add(stamp, decode(msg), pose[0])
        else:
            no_pose += 1
    if not stamps:
        raise ValueError(f"topic {topic} has no messages")
    if no_pose == len(stamps):
        raise ValueError(poser.no_pose_message(topic, stamps))
    cloud, report = builder.result()
    report["no_pose"] = no_pose
    if decode is xyz:
        report["non_finite"] += dropped_nan
    return cloud, report


def read_depth_frames(bag: Any, topic: str, info_topic: str, poser: Any, *, stride: int = 1,
                      depth_trunc: float = 10.0, pixel_stride: int = 1, output: str = "points",
                      progress: ProgressCallback | None = None, **options
                      ) -> tuple[DepthFrames, PointMap | None, dict]:
    """The depth ``sensor_msgs/Image`` messages of ``topic``, posed, with the intrinsics of ``info_topic``.

    Parameters
    ----------
    output : {"points", "depth", "both"}
        Back-project each frame into the cloud (:func:`stages.transform.depth.depth_to_points` with
        ``depth_trunc`` metres and ``pixel_stride``, then the ``options`` of
        :class:`~stages.transform.lidar.ScanMapBuilder`), keep the images, or both.

    Returns
    -------
    depth : DepthFrames
        ``(F, 0, 0)`` images unless ``output`` keeps them.
    cloud : PointMap or None
    report : dict

    Examples
    --------
    A 3 × 2 image 1 m deep everywhere (fx = fy = 2, cx = 1, cy = 0.5), taken at x = 1: pixel (u, v)
    lifts to ((u - 1) / 2, (v - 0.5) / 2, 1) in the camera frame:

    >>> import tempfile
    >>> from ._example_bags import write_bag
    >>> from .ros_poses import Poser, read_tf
    >>> from .rosbag import Bag
    >>> tf = [(1.0, "odom", "base", (0, 0, 0), 0.0), (2.0, "odom", "base", (2, 0, 0), 0.0)]
    >>> with tempfile.TemporaryDirectory() as folder, Bag(write_bag(f"{folder}/a.bag", tf=tf, camera=(2, 2, 1, 0.5),
    ...         depth=[(1.5, "base", np.full((2, 3), 1000, np.uint16))])) as bag:
    ...     depth, cloud, report = read_depth_frames(bag, "/camera/depth/image_raw", "/camera/depth/camera_info",
    ...                                              Poser(read_tf(bag)[0], "odom", 0.1), output="both")
    >>> cloud.points[:3].tolist(), depth.depth.shape, report["frames"]
    ([[0.5, -0.25, 1.0], [1.0, -0.25, 1.0], [1.5, -0.25, 1.0]], (1, 2, 3), 1)
    """
    info = next(bag.messages([info_topic]), None)
    if info is None:
        raise ValueError(f"{info_topic} has no messages")
    fx, fy, cx, cy, width, height = camera_intrinsics(info[3])
    first: dict = {}

    def decode(msg: Any) -> np.ndarray:
        image, scale = depth_image(msg)
        if width and height and image.shape != (height, width):
            raise ValueError(f"{topic}: a {image.shape[1]} x {image.shape[0]} image, but {info_topic} says "
                             f"{width} x {height}")
        if first.setdefault("scale", scale) != scale or first.setdefault("dtype", image.dtype) != image.dtype:
            raise ValueError(f"{topic}: images of one topic must share their encoding (found {msg.encoding} "
                             "after another)")
        if output != "points":
            first.setdefault("images", []).append(image)
        return image

    def points(msg: Any) -> np.ndarray:
        image = decode(msg)
        return depth_to_points(image, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=first["scale"],
                               depth_trunc=depth_trunc, pixel_stride=pixel_stride)[0]

    def image_only(msg: Any) -> np.ndarray:
        decode(msg)
        return np.zeros((0, 3))

    keep = output != "points"
    if output == "depth":
        options = {}  # the images only: no cloud options apply
    cloud, report = read_point_clouds(bag, topic, poser, stride=stride, progress=progress,
                                      decode=image_only if output == "depth" else points,
                                      description=f"{topic} depth", **options)
    if keep and len(first.get("images", [])) != cloud.n_frames:  # the floor sample decoded some twice
        first["images"] = first["images"][-cloud.n_frames:]
    images = np.stack(first["images"]) if keep else np.zeros((cloud.n_frames, 0, 0), np.uint16)
    frames = DepthFrames(cloud.frame_time, cloud.frame_position, cloud.frame_rotation, images,
                         float(first.get("scale", 1000.0)), fx, fy, cx, cy)
    report.update(frames=cloud.n_frames, fx=fx, fy=fy, cx=cx, cy=cy)
    return frames, (None if output == "depth" else cloud), report

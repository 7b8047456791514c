"""Decoding ROS sensor messages into NumPy arrays: LaserScan, PointCloud2, depth Image, CameraInfo, tf, Odometry.

The functions take the message objects the ``rosbags`` library deserialises (any object with the ROS
field names works: ROS 1's ``K`` and ROS 2's ``k`` are both read), so they need no ROS install. Stamps are
seconds (``header.stamp.sec + nanosec / 1e9``); a malformed message raises ``ValueError`` saying what is
wrong with it.

The topic readers (:func:`read_laser_scans`, :func:`read_point_clouds`, :func:`read_depth_frames`) read
one sensor topic of a :class:`~stages.io.rosbag.Bag` message by message, posing each one with a
:class:`~stages.io.ros_tf.Poser`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..model import DepthFrames, LaserScans, PointMap
from ..progress import ProgressCallback
from ..transform.depth import depth_to_points
from ..transform.lidar import ScanMapBuilder, needs_floor_sample, sample_floor_height, sample_indices

#: sensor_msgs/PointField datatypes → NumPy type codes
POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
#: depth image encodings → (NumPy type code, raw units per metre)
DEPTH_ENCODINGS = {"16UC1": ("u2", 1000.0), "mono16": ("u2", 1000.0), "32FC1": ("f4", 1.0)}


def stamp_seconds(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time`` (or ROS 1 ``time``: ``secs``/``nsecs``).

    >>> from types import SimpleNamespace
    >>> stamp_seconds(SimpleNamespace(sec=10, nanosec=500_000_000))
    10.5
    """
    sec = getattr(stamp, "sec", None)
    if sec is None:
        return float(stamp.secs) + float(stamp.nsecs) * 1e-9
    return float(sec) + float(stamp.nanosec) * 1e-9


def header_stamp(msg: Any, bag_time: float) -> float:
    """The message's ``header.stamp`` in seconds, or its bag time when the stamp is zero (unset)."""
    stamp = stamp_seconds(msg.header.stamp)
    return stamp if stamp > 0 else bag_time


def laserscan_ranges(msg: Any, *, far_as_no_return: bool = True) -> np.ndarray:
    """The ranges of a ``sensor_msgs/LaserScan``, in cloudgrid's encoding (ROS REP 117).

    A finite range within ``[range_min, range_max]`` is a return. ``+inf`` is a no return, and so is a
    finite range beyond ``range_max`` when ``far_as_no_return`` (the sensor saw nothing within its
    range); a range below ``range_min``, 0, ``-inf`` and NaN are invalid (NaN).

    Parameters
    ----------
    msg : sensor_msgs/LaserScan
    far_as_no_return : bool
        Treat finite readings beyond ``range_max`` as no returns (else they are invalid).

    Returns
    -------
    (B,) float32
        Metres; ``+inf`` no return, NaN invalid.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> scan = NS(ranges=[1.0, 0.05, 12.0, float("inf"), float("nan"), 0.0], range_min=0.1, range_max=10.0)
    >>> laserscan_ranges(scan).tolist(), laserscan_ranges(scan, far_as_no_return=False).tolist()[2]
    ([1.0, nan, inf, inf, nan, nan], nan)
    """
    r = np.asarray(msg.ranges, np.float32).copy()
    with np.errstate(invalid="ignore"):
        far = np.isfinite(r) & (r > np.float32(msg.range_max))
        bad = np.isnan(r) | np.isneginf(r) | (r < np.float32(msg.range_min)) | (r <= 0)
    r[far] = np.inf if far_as_no_return else np.nan
    r[bad] = np.nan
    return r


def laserscan_geometry(msg: Any) -> tuple[int, float, float, float, float]:
    """``(beams, angle_min, angle_increment, range_min, range_max)`` of a LaserScan (radians, metres)."""
    return (len(msg.ranges), float(msg.angle_min), float(msg.angle_increment), float(msg.range_min),
            float(msg.range_max))


def _field_dtype(msg: Any, name: str) -> tuple[str, int]:
    for f in msg.fields:
        if f.name == name:
            if f.datatype not in POINTFIELD_TYPES:
                raise ValueError(f"PointCloud2 field {name!r} has unknown datatype {f.datatype}")
            return POINTFIELD_TYPES[f.datatype], int(f.offset)
    names = ", ".join(f.name for f in msg.fields) or "none"
    raise ValueError(f"PointCloud2 has no field {name!r} (its fields: {names})")


def pointcloud2_xyz(msg: Any) -> tuple[np.ndarray, int]:
    """The x, y, z of every point of a ``sensor_msgs/PointCloud2``, whatever its layout.

    Any ``point_step`` and field order is read (padding and other fields are skipped), with the byte
    order of ``is_bigendian`` and rows of ``row_step`` bytes. Points with a NaN or infinite coordinate are
    dropped whether or not the message claims ``is_dense``.

    Parameters
    ----------
    msg : sensor_msgs/PointCloud2

    Returns
    -------
    points : (N, 3) float64
        In the message's frame, metres.
    dropped : int
        Points left out for a non-finite coordinate.

    Raises
    ------
    ValueError
        A missing x/y/z field, a field beyond ``point_step``, or less data than the header announces.

    Examples
    --------
    Two points of 16 bytes (x, y, z float32 and 4 bytes of padding); the second has a NaN and is dropped:

    >>> from types import SimpleNamespace as NS
    >>> fields = [NS(name=n, datatype=7, offset=4 * i) for i, n in enumerate("xyz")]
    >>> data = np.array([[1, 2, 3, 0], [np.nan, 0, 0, 0]], "<f4").view(np.uint8).ravel()
    >>> pointcloud2_xyz(NS(fields=fields, is_bigendian=False, width=2, height=1, point_step=16, row_step=32, data=data))
    (array([[1., 2., 3.]]), 1)
    """
    order = ">" if msg.is_bigendian else "<"
    width, height, step, row_step = int(msg.width), int(msg.height), int(msg.point_step), int(msg.row_step)
    formats, offsets = [], []
    for name in ("x", "y", "z"):
        code, offset = _field_dtype(msg, name)
        if offset + np.dtype(code).itemsize > step:
            raise ValueError(f"PointCloud2 field {name!r} (offset {offset}) lies beyond point_step {step}")
        formats.append(order + code)
        offsets.append(offset)
    data = np.asarray(msg.data, np.uint8)
    if width * height == 0:
        return np.zeros((0, 3)), 0
    row_step = max(row_step, width * step)
    need = (height - 1) * row_step + width * step
    if data.size < need:
        raise ValueError(f"PointCloud2 holds {data.size} bytes, but {width} x {height} points of {step} bytes "
                         f"(row_step {row_step}) need {need}")
    if height > 1 and row_step != width * step:  # rows with padding at their end
        rows = np.lib.stride_tricks.as_strided(data, (height, width * step), (row_step, 1))
        data = np.ascontiguousarray(rows).reshape(-1)
    dtype = np.dtype({"names": ["x", "y", "z"], "formats": formats, "offsets": offsets, "itemsize": step})
    records = np.frombuffer(np.ascontiguousarray(data), dtype=dtype, count=width * height)
    points = np.stack([records["x"], records["y"], records["z"]], axis=1).astype(np.float64)
    finite = np.isfinite(points).all(axis=1)
    if finite.all():
        return points, 0
    return points[finite], int((~finite).sum())


def depth_image(msg: Any) -> tuple[np.ndarray, float]:
    """The depth image of a ``sensor_msgs/Image``: ``16UC1`` / ``mono16`` millimetres or ``32FC1`` metres.

    Parameters
    ----------
    msg : sensor_msgs/Image

    Returns
    -------
    depth : (H, W) uint16 or float32
        Raw depth, native byte order; 0 (and for floats NaN) is no measurement.
    depth_scale : float
        Raw units per metre: 1000 for 16-bit images, 1 for float images.

    Raises
    ------
    ValueError
        Another encoding (colour, 8-bit, compressed…), or less data than the header announces.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> data = np.array([232, 3, 0, 0], np.uint8)  # 1000 and 0, little-endian uint16
    >>> depth_image(NS(encoding="16UC1", is_bigendian=False, height=1, width=2, step=4, data=data))
    (array([[1000,    0]], dtype=uint16), 1000.0)
    """
    encoding = str(msg.encoding)
    if encoding not in DEPTH_ENCODINGS:
        raise ValueError(f"image encoding {encoding!r} is not a depth encoding (supported: 16UC1 and mono16 "
                         "in millimetres, 32FC1 in metres)")
    code, scale = DEPTH_ENCODINGS[encoding]
    dtype = np.dtype((">" if msg.is_bigendian else "<") + code)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if step < w * dtype.itemsize or data.size < h * step:
        raise ValueError(f"{encoding} image of {w} x {h} with step {step} needs {h * max(step, w * dtype.itemsize)} "
                         f"bytes, the message holds {data.size}")
    rows = data[:h * step].reshape(h, step)[:, :w * dtype.itemsize]
    image = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    return image.astype(dtype.newbyteorder("=")), scale


def camera_intrinsics(msg: Any) -> tuple[float, float, float, float, int, int]:
    """``(fx, fy, cx, cy, width, height)`` of a ``sensor_msgs/CameraInfo`` (pixels), from its matrix K.

    Raises
    ------
    ValueError
        A non-positive or non-finite focal length (an uncalibrated camera has K = 0).

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> camera_intrinsics(NS(K=[525.0, 0, 319.5, 0, 526.0, 239.5, 0, 0, 1], width=640, height=480))  # ROS 1: K
    (525.0, 526.0, 319.5, 239.5, 640, 480)
    """
    k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, np.float64).reshape(-1)
    fx, fy, cx, cy = float(k[0]), float(k[4]), float(k[2]), float(k[5])
    if not (np.isfinite([fx, fy, cx, cy]).all() and fx > 0 and fy > 0):
        raise ValueError(f"CameraInfo has no usable intrinsics (K = {k.tolist()})")
    return fx, fy, cx, cy, int(msg.width), int(msg.height)


def tf_transforms(msg: Any) -> list[tuple[str, str, float, np.ndarray, np.ndarray]]:
    """The links of a ``tf2_msgs/TFMessage``: ``(parent, child, stamp s, translation (3,), quaternion xyzw (4,))``."""
    out = []
    for t in msg.transforms:
        tr, q = t.transform.translation, t.transform.rotation
        out.append((t.header.frame_id, t.child_frame_id, stamp_seconds(t.header.stamp),
                    np.array([tr.x, tr.y, tr.z], np.float64), np.array([q.x, q.y, q.z, q.w], np.float64)))
    return out


def odometry_transform(msg: Any) -> tuple[str, str, float, np.ndarray, np.ndarray]:
    """The pose of a ``nav_msgs/Odometry`` as a link ``header.frame_id → child_frame_id``
    (``(parent, child, stamp s, translation (3,), quaternion xyzw (4,))``).
    """
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return (msg.header.frame_id, msg.child_frame_id, stamp_seconds(msg.header.stamp),
            np.array([p.x, p.y, p.z], np.float64), np.array([q.x, q.y, q.z, q.w], np.float64))


# -- one topic at a time ---------------------------------------------------------------------------


def _stamped(msg: Any, bag_time: float) -> tuple[float, str]:
    return header_stamp(msg, bag_time), str(msg.header.frame_id)


def read_laser_scans(bag: Any, topic: str, poser: Any, *, stride: int = 1, far_as_no_return: bool = True,
                     progress: ProgressCallback | None = None) -> tuple[LaserScans, dict]:
    """The ``sensor_msgs/LaserScan`` messages of ``topic`` as :class:`~stages.model.LaserScans`, posed.

    Every message must have the first one's beam count, ``angle_min`` and ``angle_increment``; messages
    without a pose within the tolerance are dropped and counted (``no_pose``).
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

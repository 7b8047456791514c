"""Decoding ROS sensor messages into NumPy arrays: LaserScan, PointCloud2, depth Image, CameraInfo, tf, Odometry.

The functions take the message objects the ``rosbags`` library deserialises (any object with the ROS
field names works: ROS 1's ``K`` and ROS 2's ``k`` are both read), so they need no ROS install. Stamps are
seconds (``header.stamp.sec + nanosec / 1e9``); a malformed message raises ``ValueError`` saying what is
wrong with it.

The topic readers of :mod:`stages.io.ros_topics` decode with these one sensor topic of a bag, message by
message.
"""

from __future__ import annotations

from typing import Any

import numpy as np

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
    """The message's ``header.stamp`` in seconds, or its bag time when the stamp is zero (unset).

    >>> from types import SimpleNamespace as NS
    >>> header_stamp(NS(header=NS(stamp=NS(sec=3, nanosec=250_000_000))), 9.0)
    3.25
    >>> header_stamp(NS(header=NS(stamp=NS(sec=0, nanosec=0))), 9.0)
    9.0
    """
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
    """``(beams, angle_min, angle_increment, range_min, range_max)`` of a LaserScan (radians, metres).

    >>> from types import SimpleNamespace as NS
    >>> laserscan_geometry(NS(ranges=[1.0, 2.0, 3.0], angle_min=-0.5, angle_increment=0.5, range_min=0.1, range_max=8))
    (3, -0.5, 0.5, 0.1, 8.0)
    """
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
    """The links of a ``tf2_msgs/TFMessage``: ``(parent, child, stamp s, translation (3,), quaternion xyzw (4,))``.

    >>> from types import SimpleNamespace as NS
    >>> link = NS(header=NS(frame_id="odom", stamp=NS(sec=2, nanosec=500_000_000)), child_frame_id="base",
    ...           transform=NS(translation=NS(x=1.0, y=2.0, z=0.0), rotation=NS(x=0.0, y=0.0, z=1.0, w=0.0)))
    >>> [(p, c, t, xyz.tolist(), q.tolist()) for p, c, t, xyz, q in tf_transforms(NS(transforms=[link]))]
    [('odom', 'base', 2.5, [1.0, 2.0, 0.0], [0.0, 0.0, 1.0, 0.0])]
    """
    out = []
    for t in msg.transforms:
        tr, q = t.transform.translation, t.transform.rotation
        out.append((t.header.frame_id, t.child_frame_id, stamp_seconds(t.header.stamp),
                    np.array([tr.x, tr.y, tr.z], np.float64), np.array([q.x, q.y, q.z, q.w], np.float64)))
    return out


def odometry_transform(msg: Any) -> tuple[str, str, float, np.ndarray, np.ndarray]:
    """The pose of a ``nav_msgs/Odometry`` as a link ``header.frame_id → child_frame_id``
    (``(parent, child, stamp s, translation (3,), quaternion xyzw (4,))``).

    >>> from types import SimpleNamespace as NS
    >>> pose = NS(position=NS(x=3.0, y=-1.0, z=0.0), orientation=NS(x=0.0, y=0.0, z=0.0, w=1.0))
    >>> msg = NS(header=NS(frame_id="odom", stamp=NS(sec=7, nanosec=0)), child_frame_id="base", pose=NS(pose=pose))
    >>> parent, child, stamp, xyz, q = odometry_transform(msg)
    >>> parent, child, stamp, xyz.tolist(), q.tolist()
    ('odom', 'base', 7.0, [3.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    """
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return (msg.header.frame_id, msg.child_frame_id, stamp_seconds(msg.header.stamp),
            np.array([p.x, p.y, p.z], np.float64), np.array([q.x, q.y, q.z, q.w], np.float64))

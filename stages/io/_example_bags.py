"""Tiny ROS 1 bags for the examples of :mod:`stages.io.rosbag`, :mod:`stages.io.ros_poses` and
:mod:`stages.io.ros_topics`, written with ``rosbags``' own writer (as ``tests/test_rosbag.py`` does).

Every message is given by hand, so an example can state what reading the bag must give: a pose is a
position and a yaw about z (radians), a LaserScan's beams start at angle 0 and are a quarter turn
apart (range limits 0.1–10 m), a PointCloud2 holds ``x y z`` float32, a depth image is uint16
millimetres (``16UC1``) with the CameraInfo ``camera = (fx, fy, cx, cy)``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

Pose = tuple[float, str, str, Sequence[float], float]  # stamp s, parent, child, (x, y, z), yaw rad


@functools.cache
def _typestore() -> object:
    """ROS 1 Noetic's message types with ``tf2_msgs/TFMessage`` (one store: it keeps its compiled serialisers)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in store.types:  # the Noetic store has no tf2_msgs
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return store


class _Writer:
    def __init__(self, path: Path) -> None:
        from rosbags.rosbag1 import Writer

        self.store = _typestore()
        self.writer, self.connections = Writer(path), {}

    def msg(self, msgtype: str, **fields: object) -> object:
        return self.store.types[msgtype](**fields)

    def header(self, stamp: float, frame: str) -> object:
        sec = int(math.floor(stamp))
        time = self.msg("builtin_interfaces/msg/Time", sec=sec, nanosec=int(round((stamp - sec) * 1e9)))
        return self.msg("std_msgs/msg/Header", seq=0, stamp=time, frame_id=frame)

    def write(self, topic: str, msgtype: str, stamp: float, message: object) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        self.writer.write(self.connections[topic], int(round(stamp * 1e9)),
                          self.store.serialize_ros1(message, msgtype))

    def pose(self, xyz: Sequence[float], yaw: float) -> tuple[object, object]:
        v = self.msg("geometry_msgs/msg/Vector3", x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
        q = self.msg("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        return v, q

    def transform(self, stamp: float, parent: str, child: str, xyz: Sequence[float], yaw: float) -> object:
        v, q = self.pose(xyz, yaw)
        return self.msg("geometry_msgs/msg/TransformStamped", header=self.header(stamp, parent), child_frame_id=child,
                        transform=self.msg("geometry_msgs/msg/Transform", translation=v, rotation=q))

    def odometry(self, stamp: float, parent: str, child: str, xyz: Sequence[float], yaw: float) -> object:
        v, q = self.pose(xyz, yaw)
        point = self.msg("geometry_msgs/msg/Point", x=v.x, y=v.y, z=v.z)
        pose = self.msg("geometry_msgs/msg/PoseWithCovariance", covariance=np.zeros(36),
                        pose=self.msg("geometry_msgs/msg/Pose", position=point, orientation=q))
        zero = self.msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0)
        twist = self.msg("geometry_msgs/msg/TwistWithCovariance", covariance=np.zeros(36),
                         twist=self.msg("geometry_msgs/msg/Twist", linear=zero, angular=zero))
        return self.msg("nav_msgs/msg/Odometry", header=self.header(stamp, parent), child_frame_id=child,
                        pose=pose, twist=twist)


def _sensor_messages(w: _Writer, scans: Sequence, clouds: Sequence, depth: Sequence,
                     camera: Sequence[float] | None) -> None:
    for stamp, frame, ranges in scans:
        n = len(ranges)
        w.write("/scan", "sensor_msgs/msg/LaserScan", stamp, w.msg(
            "sensor_msgs/msg/LaserScan", header=w.header(stamp, frame), angle_min=0.0,
            angle_max=math.pi / 2 * (n - 1), angle_increment=math.pi / 2, time_increment=0.0, scan_time=0.0,
            range_min=0.1, range_max=10.0, ranges=np.asarray(ranges, np.float32), intensities=np.zeros(0, np.float32)))
    field = w.store.types["sensor_msgs/msg/PointField"]
    for stamp, frame, points in clouds:
        data = np.ascontiguousarray(points, np.float32).view(np.uint8).reshape(-1)
        w.write("/points", "sensor_msgs/msg/PointCloud2", stamp, w.msg(
            "sensor_msgs/msg/PointCloud2", header=w.header(stamp, frame), height=1, width=len(points),
            fields=[field(name=c, offset=4 * k, datatype=7, count=1) for k, c in enumerate("xyz")],
            is_bigendian=False, point_step=12, row_step=12 * len(points), data=data, is_dense=True))
    for stamp, frame, image in depth:
        h, wd = image.shape
        data = np.ascontiguousarray(image, np.uint16).view(np.uint8).reshape(-1)
        w.write("/camera/depth/image_raw", "sensor_msgs/msg/Image", stamp, w.msg(
            "sensor_msgs/msg/Image", header=w.header(stamp, frame), height=h, width=wd, encoding="16UC1",
            is_bigendian=0, step=2 * wd, data=data))
        if camera is not None:
            fx, fy, cx, cy = camera
            roi = w.msg("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0,
                        do_rectify=False)
            w.write("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", stamp, w.msg(
                "sensor_msgs/msg/CameraInfo", header=w.header(stamp, frame), height=h, width=wd,
                distortion_model="plumb_bob", D=np.zeros(5), K=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1.0]),
                R=np.eye(3).reshape(-1), P=np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0.0]), binning_x=0,
                binning_y=0, roi=roi))


def write_bag(path: str | Path, *, tf: Sequence[Pose] = (), static_tf: Sequence[tuple[str, str, Sequence[float]]] = (),
              odometry: Sequence[Pose] = (), scans: Sequence = (), clouds: Sequence = (), depth: Sequence = (),
              camera: Sequence[float] | None = None) -> Path:
    """Write a ROS 1 bag: ``tf`` and ``odometry`` ``(stamp, parent, child, xyz, yaw)`` on ``/tf`` and
    ``/odom``, ``static_tf`` ``(parent, child, xyz)`` on ``/tf_static`` (stamped 0.001 s), ``scans``
    ``(stamp, frame, ranges)`` on ``/scan``, ``clouds`` ``(stamp, frame, (N, 3) points)`` on ``/points``,
    ``depth`` ``(stamp, frame, (H, W) mm)`` on ``/camera/depth/image_raw`` (with ``camera`` on
    ``/camera/depth/camera_info``); returns ``path``.

    Examples
    --------
    >>> import tempfile
    >>> from .rosbag import Bag
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     with Bag(write_bag(f"{folder}/a.bag", odometry=[(1.0, "odom", "base", (1, 2, 0), 0.0)])) as bag:
    ...         bag.describe()
    '/odom nav_msgs/msg/Odometry (1)'
    """
    path = Path(path)
    w = _Writer(path)
    w.writer.open()
    try:
        for stamp, parent, child, xyz, yaw in tf:
            w.write("/tf", "tf2_msgs/msg/TFMessage", stamp,
                    w.msg("tf2_msgs/msg/TFMessage", transforms=[w.transform(stamp, parent, child, xyz, yaw)]))
        if static_tf:
            links = [w.transform(0.001, parent, child, xyz, 0.0) for parent, child, xyz in static_tf]
            w.write("/tf_static", "tf2_msgs/msg/TFMessage", 0.001, w.msg("tf2_msgs/msg/TFMessage", transforms=links))
        for pose in odometry:
            w.write("/odom", "nav_msgs/msg/Odometry", pose[0], w.odometry(*pose))
        _sensor_messages(w, scans, clouds, depth, camera)
    finally:
        w.writer.close()
    return path

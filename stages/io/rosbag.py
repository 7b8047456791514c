"""ROS 1 (``.bag``) and ROS 2 (``.db3``, ``.mcap``) bags, read with the pure-Python ``rosbags`` library.

:class:`Bag` opens a recording and lists its topics; :func:`choose_topic` finds the sensor topic by
type when none is named; :func:`~stages.io.ros_poses.read_tf` fills a :class:`~stages.io.ros_tf.TfBuffer`
from ``/tf`` and ``/tf_static`` (or a ``nav_msgs/Odometry`` topic) and the mounts given by hand;
:func:`read_bag` reads one sensor topic (:mod:`stages.io.ros_topics`) with the poses of its messages:
LaserScan → :class:`~stages.model.LaserScans`, PointCloud2 → a cloud (:mod:`stages.transform.lidar`),
depth Image + CameraInfo → :class:`~stages.model.DepthFrames` (and their points as a cloud).

The bag is read twice: the tf (or odometry) messages first, then the sensor's, so that every sensor
message is posed, and dropped, as soon as it is read: memory stays bounded for long point-cloud bags.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputFileError
from ..model import DepthFrames, LaserScans, PointMap
from ..progress import ProgressCallback, tracked
from .ros_poses import Poser, default_fixed_frame, read_tf
from .ros_topics import read_depth_frames, read_laser_scans, read_point_clouds

#: the sensor kinds and their message types
SENSOR_TYPES = {"scan": "sensor_msgs/msg/LaserScan", "points": "sensor_msgs/msg/PointCloud2",
                "depth": "sensor_msgs/msg/Image"}
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


@dataclass(frozen=True)
class Topic:
    """One topic of a bag: its name, message type and message count."""

    name: str
    msgtype: str
    count: int


def bag_paths(path: str | Path) -> list[Path]:
    """What ``rosbags`` opens for ``path``: a ``.bag`` file, a folder of them, or a ROS 2 bag folder
    (a ``.db3`` / ``.mcap`` file or the ``metadata.yaml`` inside it names its folder); InputFileError else.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     ros2 = Path(folder, "ros2")
    ...     ros2.mkdir()
    ...     for name in ("b.bag", "a.bag", "ros2/metadata.yaml", "ros2/run_0.db3"):
    ...         _ = Path(folder, name).write_bytes(b"")
    ...     [p.name for p in bag_paths(folder)], bag_paths(ros2 / "run_0.db3") == [ros2]
    (['a.bag', 'b.bag'], True)
    """
    path = Path(path)
    if path.is_file() and path.suffix == ".bag":
        return [path]
    if path.is_file() and (path.suffix in (".db3", ".mcap") or path.name == "metadata.yaml"):
        return [path.parent] if (path.parent / "metadata.yaml").is_file() else [path]
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return [path]
        bags = sorted(path.glob("*.bag"))
        if bags:
            return bags
    raise InputFileError(path, "not a ROS bag: expected a .bag file (ROS 1), or a ROS 2 bag folder "
                               "(metadata.yaml with .db3 or .mcap files)")


class Bag:
    """An open recording (``path``: see :func:`bag_paths`): ``with Bag(path) as bag: bag.topics``."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        paths = bag_paths(path)
        ros1 = all(p.suffix == ".bag" for p in paths)
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
        try:
            self._reader = AnyReader(paths, default_typestore=store)
        except Exception as exc:  # rosbags raises its own error types for unreadable bags
            raise InputFileError(self.path, f"cannot open the bag: {exc}") from None

    def __enter__(self) -> Bag:
        try:
            self._reader.open()
        except Exception as exc:
            raise InputFileError(self.path, f"cannot read the bag: {exc}") from None
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._reader.close()

    @property
    def topics(self) -> list[Topic]:
        """Every topic, sorted by name."""
        return [Topic(name, info.msgtype or "?", int(info.msgcount))
                for name, info in sorted(self._reader.topics.items())]

    def describe(self) -> str:
        """``"/odom nav_msgs/msg/Odometry (1190), /scan …"``: what the bag holds, for error messages."""
        return ", ".join(f"{t.name} {t.msgtype} ({t.count})" for t in self.topics) or "no topics"

    def of_type(self, *msgtypes: str) -> list[Topic]:
        """The topics whose message type is one of ``msgtypes``."""
        return [t for t in self.topics if t.msgtype in msgtypes]

    def count(self, topic: str) -> int:
        """Messages on ``topic`` (0 when the bag has no such topic)."""
        return next((t.count for t in self.topics if t.name == topic), 0)

    def messages(self, topics: Sequence[str], *, select: Callable[[int], bool] | None = None,
                 progress: ProgressCallback | None = None, description: str = "bag messages"
                 ) -> Iterator[tuple[int, str, float, Any]]:
        """``(index, topic, bag time s, message)`` of the ``topics``, in bag time order, deserialised.

        ``select(index)`` (index: the message's position in this stream) skips the messages it rejects
        without deserialising them.
        """
        connections = [c for c in self._reader.connections if c.topic in topics]
        total = sum(self.count(t) for t in set(topics))
        raw = self._reader.messages(connections=connections) if connections else iter(())
        for index, (conn, timestamp, data) in enumerate(tracked(raw, total=total, description=description,
                                                                progress=progress)):
            if select is not None and not select(index):
                continue
            try:
                msg = self._reader.deserialize(data, conn.msgtype)
            except Exception as exc:
                raise InputFileError(self.path, f"cannot decode a {conn.msgtype} message on {conn.topic} "
                                                f"at {timestamp * 1e-9:.9f} s: {exc}") from None
            yield index, conn.topic, timestamp * 1e-9, msg


def choose_topic(bag: Bag, kind: str = "auto", topic: str | None = None) -> tuple[str, str]:
    """The sensor topic to read and its kind (``"scan"``, ``"points"`` or ``"depth"``).

    Parameters
    ----------
    bag : Bag
    kind : {"auto", "scan", "points", "depth"}
        The sensor kind; ``"auto"``: the kind of ``topic``, or of the bag's one sensor topic.
    topic : str, optional
        The topic; detected by type when None.

    Raises
    ------
    ValueError
        A missing topic, a topic of another type, or no or several candidates; the message lists what
        the bag holds (topic, type, count).

    Examples
    --------
    A bag with one LaserScan topic (and its tf) has one sensor topic:

    >>> import tempfile
    >>> import numpy as np
    >>> from ._example_bags import write_bag
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = write_bag(Path(folder.name, "a.bag"), tf=[(1.0, "odom", "laser", (0, 0, 0), 0.0)],
    ...                  scans=[(1.0, "laser", [1.0, 2.0])])
    >>> with Bag(path) as bag:
    ...     choose_topic(bag), choose_topic(bag, "scan", "/scan")
    (('/scan', 'scan'), ('/scan', 'scan'))
    >>> with Bag(path) as bag:
    ...     choose_topic(bag, "points")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ValueError: the bag has no PointCloud2 topic; it holds: /scan sensor_msgs/msg/LaserScan (1), /tf ...
    >>> folder.cleanup()
    """
    kinds = list(SENSOR_TYPES) if kind == "auto" else [kind]
    if kind not in ("auto", *SENSOR_TYPES):
        raise ValueError(f"source must be 'auto', 'scan', 'points' or 'depth' (got {kind!r})")
    wanted = " or ".join(SENSOR_TYPES[k].rsplit("/", 1)[1] for k in kinds)
    if topic is not None:
        found = [t for t in bag.topics if t.name == topic]
        if not found:
            raise ValueError(f"topic {topic!r} is not in the bag; it holds: {bag.describe()}")
        match = [k for k in kinds if SENSOR_TYPES[k] == found[0].msgtype]
        if not match:
            raise ValueError(f"topic {topic!r} is {found[0].msgtype}, not a {wanted}; the bag holds: "
                             f"{bag.describe()}")
        return topic, match[0]
    candidates = [(t.name, k) for k in kinds for t in bag.of_type(SENSOR_TYPES[k])]
    if not candidates:
        raise ValueError(f"the bag has no {wanted} topic; it holds: {bag.describe()}")
    if len(candidates) > 1:
        raise ValueError(f"several {wanted} topics ({', '.join(c[0] for c in candidates)}): choose one with "
                         f"'topic'; the bag holds: {bag.describe()}")
    return candidates[0]


def sensor_topic(path: str | Path, source: str = "auto", topic: str | None = None) -> tuple[str, str]:
    """:func:`choose_topic` on the bag at ``path``: ``(topic, kind)``.

    Examples
    --------
    >>> import tempfile
    >>> import numpy as np
    >>> from ._example_bags import write_bag
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = write_bag(Path(folder.name, "a.bag"), clouds=[(1.0, "lidar", np.zeros((1, 3)))])
    >>> sensor_topic(path), sensor_topic(path, topic="/points")
    (('/points', 'points'), ('/points', 'points'))
    >>> folder.cleanup()
    """
    with Bag(path) as bag:
        return choose_topic(bag, source, topic)


def choose_camera_info(bag: Bag, image_topic: str, topic: str | None = None) -> str:
    """The ``sensor_msgs/CameraInfo`` topic of ``image_topic``: the one given, the bag's only one, or the
    sibling ``…/camera_info`` of the image topic.

    Examples
    --------
    >>> import tempfile
    >>> import numpy as np
    >>> from ._example_bags import write_bag
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = write_bag(Path(folder.name, "a.bag"), depth=[(1.0, "camera", np.ones((2, 2), np.uint16))],
    ...                  camera=(2.0, 2.0, 0.5, 0.5))
    >>> with Bag(path) as bag:
    ...     choose_camera_info(bag, "/camera/depth/image_raw")
    '/camera/depth/camera_info'
    >>> folder.cleanup()
    """
    infos = [t.name for t in bag.of_type(CAMERA_INFO_TYPE)]
    if topic is not None:
        if topic not in infos:
            raise ValueError(f"camera_info_topic {topic!r} is not a CameraInfo topic of the bag; it holds: "
                             f"{bag.describe()}")
        return topic
    sibling = image_topic.rsplit("/", 1)[0] + "/camera_info"
    if len(infos) == 1 or sibling in infos:
        return infos[0] if len(infos) == 1 else sibling
    if not infos:
        raise ValueError(f"depth images need the camera's intrinsics, but the bag has no CameraInfo topic; it "
                         f"holds: {bag.describe()}")
    raise ValueError(f"several CameraInfo topics ({', '.join(infos)}): choose one with 'camera_info_topic'")


@dataclass(frozen=True)
class BagData:
    """What :func:`read_bag` read: one sensor ``kind`` and its artifacts (None for the others)."""

    kind: str
    scans: LaserScans | None = None
    cloud: PointMap | None = None
    depth: DepthFrames | None = None


def _read_sensor(bag: Bag, kind: str, topic: str, info_topic: str | None, poser: Poser, *, stride: int,
                 progress: ProgressCallback | None, far_as_no_return: bool, depth_trunc: float, pixel_stride: int,
                 depth_output: str, options: dict) -> tuple[BagData, dict]:
    """The sensor topic ``topic`` of ``kind`` read by its reader (:mod:`stages.io.ros_topics`), and its counts."""
    if kind == "scan":
        if options:
            raise ValueError(f"{', '.join(sorted(options))} apply to 3D points, not to the LaserScan topic {topic}")
        scans, counts = read_laser_scans(bag, topic, poser, stride=stride, far_as_no_return=far_as_no_return,
                                         progress=progress)
        return BagData(kind, scans=scans), counts
    if kind == "points":
        cloud, counts = read_point_clouds(bag, topic, poser, stride=stride, progress=progress, **options)
        return BagData(kind, cloud=cloud), counts
    depth, cloud, counts = read_depth_frames(bag, topic, info_topic, poser, stride=stride, depth_trunc=depth_trunc,
                                             pixel_stride=pixel_stride, output=depth_output, progress=progress,
                                             **options)
    return BagData(kind, cloud=cloud, depth=depth), counts


def read_bag(path: str | Path, *, source: str = "auto", topic: str | None = None,
             camera_info_topic: str | None = None, pose_source: str = "tf", odometry_topic: str | None = None,
             fixed_frame: str | None = None, static_transforms: Sequence[tuple[str, str, Any]] = (),
             tf_tolerance: float = 0.1, tf_max_speed: float | None = None, tf_max_turn_rate: float | None = None,
             stride: int = 1, far_as_no_return: bool = True, depth_trunc: float = 10.0,
             pixel_stride: int = 1, depth_output: str = "points", progress: ProgressCallback | None = None,
             **options) -> tuple[BagData, dict]:
    """Read one sensor topic of a bag with the pose of every message.

    Parameters
    ----------
    path : str or Path
        The bag (:func:`bag_paths`).
    source, topic
        The sensor (:func:`choose_topic`): ``"scan"`` (LaserScan), ``"points"`` (PointCloud2) or
        ``"depth"`` (Image, with the CameraInfo of ``camera_info_topic``: :func:`choose_camera_info`).
    pose_source, odometry_topic, static_transforms
        Where the poses come from (:func:`~stages.io.ros_poses.read_tf`).
    fixed_frame : str, optional
        The map frame (:func:`~stages.io.ros_poses.default_fixed_frame`: ``map``, else ``odom``).
    tf_tolerance : float
        How far outside the tf data a message stamp may lie, seconds (farther: dropped, counted).
    tf_max_speed, tf_max_turn_rate : float, optional
        Plausible motion of the time-stamped links, m/s and rad/s: faster samples are corrupt
        (:func:`~stages.io.ros_poses.read_tf`).
    stride : int
        Read every n-th sensor message.
    far_as_no_return : bool
        LaserScan: readings beyond ``range_max`` are no returns (:func:`laserscan_ranges`).
    depth_trunc, pixel_stride, depth_output
        Depth images: :func:`~stages.io.ros_topics.read_depth_frames`.
    progress : ProgressCallback, optional
    **options
        PointCloud2 and depth points: :class:`~stages.transform.lidar.ScanMapBuilder`'s parameters.

    Returns
    -------
    data : BagData
    report : dict
        ``topic``, ``kind``, ``fixed_frame``, the reader's counts, ``messages`` read and ``msgs_per_s``.

    Examples
    --------
    A laser 0.5 m up (``base → laser`` on ``/tf_static``) on a robot moving 1 m along x between its scans:

    >>> import tempfile
    >>> import numpy as np
    >>> from ._example_bags import write_bag
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = write_bag(Path(folder.name, "a.bag"), static_tf=[("base", "laser", (0, 0, 0.5))],
    ...                  tf=[(1.0, "odom", "base", (0, 0, 0), 0.0), (2.0, "odom", "base", (1, 0, 0), 0.0)],
    ...                  scans=[(1.0, "laser", [1.0, np.inf]), (2.0, "laser", [2.0, 3.0])])
    >>> data, report = read_bag(path)
    >>> data.kind, data.scans.sensor_position.tolist(), data.scans.ranges.tolist(), report["fixed_frame"]
    ('scan', [[0.0, 0.0, 0.5], [1.0, 0.0, 0.5]], [[1.0, inf], [2.0, 3.0]], 'odom')
    >>> folder.cleanup()
    """
    if stride < 1 or tf_tolerance < 0:
        raise ValueError(f"need stride >= 1 and tf_tolerance >= 0 (got {stride}, {tf_tolerance})")
    start = time.perf_counter()
    with Bag(path) as bag:
        topic, kind = choose_topic(bag, source, topic)
        info_topic = choose_camera_info(bag, topic, camera_info_topic) if kind == "depth" else None
        tf, report = read_tf(bag, pose_source=pose_source, odometry_topic=odometry_topic,
                             static_transforms=static_transforms, max_speed=tf_max_speed,
                             max_turn_rate=tf_max_turn_rate, progress=progress)
        if not tf.links():
            raise ValueError(f"the bag has no tf data to place {topic} in a map (it holds: {bag.describe()}); give "
                             "pose_source 'odometry', or static_transforms with a fixed_frame")
        poser = Poser(tf, default_fixed_frame(tf, fixed_frame), tf_tolerance)
        report.update(topic=topic, kind=kind, fixed_frame=poser.fixed)
        data, counts = _read_sensor(bag, kind, topic, info_topic, poser, stride=stride, progress=progress,
                                    far_as_no_return=far_as_no_return, depth_trunc=depth_trunc,
                                    pixel_stride=pixel_stride, depth_output=depth_output, options=options)
        messages = report["pose_messages"] + bag.count(topic)
        report["tf_rejected"] = tf.rejected()
    seconds = time.perf_counter() - start
    report.update(counts)
    report.update(messages=messages, msgs_per_s=round(messages / max(seconds, 1e-9), 1))
    return data, report

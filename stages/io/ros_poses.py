"""The poses of a bag's messages: its tf tree (``/tf``, ``/tf_static``, or a ``nav_msgs/Odometry``
topic, and mounts given by hand) read into a :class:`~stages.io.ros_tf.TfBuffer` (:func:`read_tf`),
the fixed frame poses are expressed in (:func:`default_fixed_frame`), and :class:`Poser`, which looks
up the sensor → fixed-frame pose of each message.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..progress import ProgressCallback
from .ros_messages import odometry_transform, tf_transforms
from .ros_tf import TfBuffer

if TYPE_CHECKING:
    from .rosbag import Bag

TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"


def read_tf(bag: Bag, *, pose_source: str = "tf", odometry_topic: str | None = None,
            static_transforms: Sequence[tuple[str, str, Any]] = (), max_speed: float | None = None,
            max_turn_rate: float | None = None, progress: ProgressCallback | None = None) -> tuple[TfBuffer, dict]:
    """The bag's frames: ``/tf`` (or an odometry topic), ``/tf_static``, then the mounts given by hand.

    Parameters
    ----------
    bag : Bag
    pose_source : {"tf", "odometry"}
        Time-stamped links from the tf topics, or from a ``nav_msgs/Odometry`` topic
        (``header.frame_id → child_frame_id``; ``/tf`` is then not read, ``/tf_static`` still is).
    odometry_topic : str, optional
        The odometry topic; detected by type when None.
    static_transforms : sequence of (parent, child, (4, 4) matrix)
        Mounts the bag lacks (or overrides of its static ones).
    max_speed, max_turn_rate : float, optional
        Time-stamped samples moving faster (m/s, rad/s) against their neighbours are corrupt and left out
        (:class:`~stages.io.ros_tf.TfBuffer`).
    progress : ProgressCallback, optional

    Returns
    -------
    tf : TfBuffer
    report : dict
        ``pose_messages`` (tf and odometry messages read; and ``odometry_topic``).

    Examples
    --------
    The robot at x = 0 at 1 s and x = 2 at 2 s, its laser mounted 0.5 m up: at 1.5 s the laser is at
    (1, 0, 0.5) in ``odom``:

    >>> import tempfile
    >>> from ._example_bags import write_bag
    >>> from .rosbag import Bag
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = write_bag(f"{folder}/a.bag", static_tf=[("base", "laser", (0, 0, 0.5))],
    ...                      tf=[(1.0, "odom", "base", (0, 0, 0), 0.0), (2.0, "odom", "base", (2, 0, 0), 0.0)])
    ...     with Bag(path) as bag:
    ...         tf, report = read_tf(bag)
    >>> T, ok = tf.lookup("odom", "laser", np.array([1.5]))
    >>> T[0, :3, 3].tolist(), ok.tolist(), report
    ([1.0, 0.0, 0.5], [True], {'pose_messages': 3})
    """
    if pose_source not in ("tf", "odometry"):
        raise ValueError(f"pose_source must be 'tf' or 'odometry' (got {pose_source!r})")
    tf_topics = [t.name for t in bag.of_type(*TF_TYPES)]
    static = [t for t in tf_topics if "tf_static" in t]
    topics = static if pose_source == "odometry" else tf_topics
    report: dict = {}
    if pose_source == "odometry":
        odometry_topic = _odometry_topic(bag, odometry_topic)
        topics = [*topics, odometry_topic]
        report["odometry_topic"] = odometry_topic
    tf = TfBuffer(max_speed=max_speed, max_turn_rate=max_turn_rate)
    n = 0
    for _, topic, _, msg in bag.messages(topics, progress=progress, description="tf and odometry"):
        n += 1
        if topic in tf_topics:
            for parent, child, stamp, xyz, q in tf_transforms(msg):
                tf.add(parent, child, xyz, q, stamp=None if topic in static else stamp, source=topic)
        else:
            parent, child, stamp, xyz, q = odometry_transform(msg)
            tf.add(parent, child, xyz, q, stamp=stamp, source=topic)
    for parent, child, matrix in static_transforms:
        tf.add_matrix(parent, child, matrix)
    report["pose_messages"] = n
    return tf, report


def _odometry_topic(bag: Bag, topic: str | None) -> str:
    odometry = [t.name for t in bag.of_type(ODOMETRY_TYPE)]
    if topic is not None and topic not in odometry:
        raise ValueError(f"odometry_topic {topic!r} is not a nav_msgs/Odometry topic of the bag; it holds: "
                         f"{bag.describe()}")
    if topic is None and len(odometry) != 1:
        what = "no" if not odometry else f"several ({', '.join(odometry)})"
        raise ValueError(f"pose_source 'odometry' needs an Odometry topic; the bag has {what}: choose with "
                         f"'odometry_topic'; it holds: {bag.describe()}")
    return topic or odometry[0]


def default_fixed_frame(tf: TfBuffer, fixed_frame: str | None = None) -> str:
    """The frame poses are expressed in: ``fixed_frame``, else ``map`` when the tree has it, else ``odom``.

    Examples
    --------
    >>> tf = TfBuffer()
    >>> tf.add("odom", "base", (0, 0, 0), (0, 0, 0, 1), stamp=1.0)
    >>> default_fixed_frame(tf), default_fixed_frame(tf, "/base")
    ('odom', 'base')
    >>> tf.add("map", "odom", (5, 0, 0), (0, 0, 0, 1))
    >>> default_fixed_frame(tf)
    'map'
    """
    frames = tf.frames
    if fixed_frame is not None:
        name = fixed_frame.lstrip("/")
        if name not in frames:
            raise ValueError(f"fixed_frame {fixed_frame!r} is in no tf link (the bag has: "
                             f"{'; '.join(tf.links()) or 'no transforms'})")
        return name
    for name in ("map", "odom"):
        if name in frames:
            return name
    raise ValueError(f"the tf tree has neither a 'map' nor an 'odom' frame (roots: {', '.join(tf.roots()) or 'none'}"
                     "): give 'fixed_frame', or poses with pose_source 'odometry'")


class Poser:
    """Sensor → fixed-frame poses of messages from a tf buffer (see :meth:`TfBuffer.lookup`).

    Parameters
    ----------
    tf : TfBuffer
    fixed_frame : str
        The frame poses are expressed in.
    tolerance : float
        How far outside a time-stamped link's samples a stamp may lie, seconds.
    """

    def __init__(self, tf: TfBuffer, fixed_frame: str, tolerance: float) -> None:
        self.tf, self.fixed, self.tolerance = tf, fixed_frame, tolerance
        self.spans: dict[str, tuple[float, float] | None] = {}

    def poses(self, frames: Sequence[str], stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(T (N, 4, 4), ok (N,))`` for messages of sensor ``frames`` at ``stamps`` (seconds)."""
        stamps = np.asarray(stamps, np.float64)
        out, ok = np.tile(np.eye(4), (len(stamps), 1, 1)), np.zeros(len(stamps), bool)
        names = np.asarray([f.lstrip("/") for f in frames])
        for frame in np.unique(names):
            at = np.flatnonzero(names == frame)
            out[at], ok[at] = self.tf.lookup(self.fixed, frame, stamps[at], tolerance=self.tolerance)
            self.spans.setdefault(frame, self.tf.span(frame, self.fixed))
        return out, ok

    def no_pose_message(self, topic: str, stamps: Sequence[float]) -> str:
        """Why no message of ``topic`` got a pose: the stamps against the tf data's time span."""
        spans = ", ".join(f"{frame}: {s[0]:.3f} … {s[1]:.3f} s" for frame, s in self.spans.items() if s)
        return (f"no {topic} message lies within the tf data's time span (messages {min(stamps):.3f} … "
                f"{max(stamps):.3f} s; transforms to {self.fixed!r}: {spans or 'none'}); raise 'tf_tolerance' "
                "or check the clocks")

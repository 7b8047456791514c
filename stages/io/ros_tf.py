"""A tf buffer: the tree of coordinate frames of a ROS recording, looked up along its chains.

Each link is a transform ``T_parent_child`` (it maps child-frame coordinates into the parent frame, as
``geometry_msgs/TransformStamped`` does): **static** (``/tf_static``, or a mount given by hand) or
**time-stamped** (``/tf``, or a ``nav_msgs/Odometry`` topic). A frame has one parent, so the frames form
trees. :meth:`TfBuffer.lookup` walks from both frames up to their common ancestor and composes the links,
each time-stamped one interpolated at the query stamp: linearly for the translation, by spherical linear
interpolation (:class:`scipy.spatial.transform.Slerp`) for the rotation. Frame names are compared without
a leading ``/`` (ROS 1 wrote ``/odom``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation


def _scipy_rotation():
    """The ``Rotation`` and ``Slerp`` of scipy, imported on first use (slow: the stage registry imports us)."""
    from scipy.spatial.transform import Rotation, Slerp

    return Rotation, Slerp


def rigid_matrix(xyz: Sequence[float] = (0.0, 0.0, 0.0), *, rpy: Sequence[float] | None = None,
                 quaternion: Sequence[float] | None = None) -> np.ndarray:
    """The 4×4 rigid transform of a translation and a rotation (roll-pitch-yaw or a quaternion).

    Parameters
    ----------
    xyz : (3,) float
        Translation, metres.
    rpy : (3,) float, optional
        Roll, pitch, yaw about the fixed x, y, z axes, radians (ROS / URDF: ``R = Rz(yaw) Ry(pitch) Rx(roll)``).
    quaternion : (4,) float, optional
        Rotation as ``qx qy qz qw`` (normalised here). Give at most one of ``rpy`` and ``quaternion``;
        neither is the identity.

    Returns
    -------
    (4, 4) float64
        ``[[R, t], [0, 0, 0, 1]]``.

    Raises
    ------
    ValueError
        Both rotations given, a non-finite value, or a zero quaternion.

    Examples
    --------
    >>> rigid_matrix([1.0, 2.0, 3.0], rpy=[0.0, 0.0, np.pi / 2]).round(6)[:3]
    array([[ 0., -1.,  0.,  1.],
           [ 1.,  0.,  0.,  2.],
           [ 0.,  0.,  1.,  3.]])
    """
    if rpy is not None and quaternion is not None:
        raise ValueError("give the rotation as 'rpy' or as 'quaternion', not both")
    t = np.asarray(xyz, np.float64)
    if t.shape != (3,) or not np.isfinite(t).all():
        raise ValueError(f"'xyz' must be 3 finite numbers (got {list(xyz)})")
    matrix = np.eye(4)
    matrix[:3, 3] = t
    if rpy is not None:
        angles = np.asarray(rpy, np.float64)
        if angles.shape != (3,) or not np.isfinite(angles).all():
            raise ValueError(f"'rpy' must be 3 finite angles in radians (got {list(rpy)})")
        matrix[:3, :3] = _scipy_rotation()[0].from_euler("xyz", angles).as_matrix()
    elif quaternion is not None:
        q = np.asarray(quaternion, np.float64)
        if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
            raise ValueError(f"'quaternion' must be 4 finite numbers qx qy qz qw, not all 0 (got {list(quaternion)})")
        matrix[:3, :3] = _scipy_rotation()[0].from_quat(q).as_matrix()
    return matrix


#: a translation beyond this (metres) is a corrupt message (no place on Earth is this far from another)
MAX_COORDINATE = 1e8
#: neighbours on each side a time-stamped sample is checked against (:func:`jump_outliers`)
JUMP_WINDOW = 3


def jump_outliers(times: np.ndarray, xyz: np.ndarray, rotations: Rotation, *, max_speed: float | None = None,
                  max_turn_rate: float | None = None) -> np.ndarray:
    """Samples of a time series of poses that jump away from their neighbours (corrupt messages).

    A Hampel-like filter: each sample is compared with the median of the :data:`JUMP_WINDOW` samples on
    each side and itself (component-wise, for rotations on quaternions of one sign). It is an outlier
    when it lies farther from that median than the series moves in one typical sample interval at
    ``max_speed`` (translation) or ``max_turn_rate`` (rotation). Runs of up to ``JUMP_WINDOW`` corrupt
    samples are found; on a smooth path the median is the sample itself. The first and last samples
    are compared with the first and last full window, with the interval allowed once more per sample
    they lie off its centre.

    Parameters
    ----------
    times : (N,) float
        Stamps, seconds, increasing.
    xyz : (N, 3) float
        Translations, metres.
    rotations : scipy Rotation of length N
    max_speed : float, optional
        Largest plausible speed, m/s (None: not checked).
    max_turn_rate : float, optional
        Largest plausible rotation rate, rad/s (None: not checked).

    Returns
    -------
    (N,) bool
        True for an outlier.

    Examples
    --------
    >>> t = np.arange(9) * 0.1
    >>> xyz = np.c_[t, np.zeros(9), np.zeros(9)]
    >>> xyz[3:5, 1] = 5.0
    >>> from scipy.spatial.transform import Rotation
    >>> jump_outliers(t, xyz, Rotation.identity(9), max_speed=2.0).nonzero()[0]
    array([3, 4])
    """
    n = len(times)
    out = np.zeros(n, bool)
    if n < 2 * JUMP_WINDOW + 1 or (max_speed is None and max_turn_rate is None):
        return out
    width = 2 * JUMP_WINDOW + 1
    # the window of each sample: centred on it, or the first / last one at the ends, where a sample
    # k samples from the window's centre may lie k intervals away from its median
    start = np.clip(np.arange(n) - JUMP_WINDOW, 0, n - width)
    allowed = float(np.median(np.diff(times))) * (1 + np.abs(np.arange(n) - start - JUMP_WINDOW))

    def windows(values: np.ndarray) -> np.ndarray:  # (N, width, D)
        return np.lib.stride_tricks.sliding_window_view(values, width, axis=0).transpose(0, 2, 1)[start]

    if max_speed is not None:
        out |= np.linalg.norm(xyz - np.median(windows(xyz), axis=1), axis=1) > max_speed * allowed
    if max_turn_rate is not None:
        q = rotations.as_quat()
        near = windows(q).copy()
        near *= np.sign(np.einsum("nwd,nd->nw", near, q) + 1e-300)[..., None]  # one sign, the sample's own
        med = np.median(near, axis=1)
        med /= np.maximum(np.linalg.norm(med, axis=1, keepdims=True), 1e-12)
        angle = 2 * np.arccos(np.clip(np.abs(np.einsum("nd,nd->n", med, q)), 0.0, 1.0))
        out |= angle > max_turn_rate * allowed
    return out


def _name(frame: str) -> str:
    return frame.lstrip("/")


@dataclass
class _Link:
    """One parent → child link: static (one sample, no stamp) or a time series."""

    parent: str
    child: str
    static: bool
    source: str
    limits: dict = field(default_factory=dict)
    times: list = field(default_factory=list)
    translations: list = field(default_factory=list)
    quaternions: list = field(default_factory=list)
    rejected: int = 0
    _ready: tuple | None = None

    def add(self, stamp: float, translation: Sequence[float], quaternion: Sequence[float]) -> None:
        self.times.append(float(stamp))
        self.translations.append(np.asarray(translation, np.float64))
        self.quaternions.append(np.asarray(quaternion, np.float64))
        self._ready = None

    def _prepare(self) -> tuple:
        if self._ready is None:
            rotation, slerp_class = _scipy_rotation()
            times = np.asarray(self.times, np.float64)
            order = np.argsort(times, kind="stable")
            times = times[order]
            keep = np.ones(times.size, bool)  # of equal stamps the last one received wins
            keep[:-1] = times[1:] != times[:-1]
            idx = order[keep]
            times, xyz, quat = times[keep], np.asarray(self.translations)[idx], np.asarray(self.quaternions)[idx]
            good = (np.isfinite(np.hstack([xyz, quat])).all(axis=1) & (np.linalg.norm(quat, axis=1) > 1e-9)
                    & (np.abs(xyz).max(axis=1) <= MAX_COORDINATE))
            if not self.static and good.sum() >= 2 * JUMP_WINDOW + 1:
                good[good] = ~jump_outliers(times[good], xyz[good], rotation.from_quat(quat[good]), **self.limits)
            self.rejected = int((~good).sum())
            if not good.any():
                raise ValueError(f"{self.source}: no usable transform {self.parent} → {self.child} (all "
                                 f"{len(good)} are corrupt: not finite, a zero quaternion, or beyond "
                                 f"{MAX_COORDINATE:.0e} m)")
            times, xyz = times[good], xyz[good]
            rotations = rotation.from_quat(quat[good])
            slerp = slerp_class(times, rotations) if len(times) > 1 else None
            self._ready = (times, xyz, rotations, slerp)
        return self._ready

    def span(self) -> tuple[float, float]:
        times = self._prepare()[0]
        return float(times[0]), float(times[-1])

    def at(self, t: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
        """``(T (N, 4, 4), ok (N,))``: the link at stamps ``t``; ``ok`` is False outside its span ± tolerance."""
        times, xyz, rotations, slerp = self._prepare()
        out = np.tile(np.eye(4), (len(t), 1, 1))
        if self.static:
            out[:, :3, :3] = rotations[0].as_matrix()
            out[:, :3, 3] = xyz[0]
            return out, np.ones(len(t), bool)
        ok = (t >= times[0] - tolerance) & (t <= times[-1] + tolerance)
        tc = np.clip(t, times[0], times[-1])
        if slerp is None:
            out[:, :3, :3] = rotations[0].as_matrix()
            out[:, :3, 3] = xyz[0]
        else:
            out[:, :3, :3] = slerp(tc).as_matrix()
            out[:, :3, 3] = np.stack([np.interp(tc, times, xyz[:, k]) for k in range(3)], axis=1)
        return out, ok


class TfBuffer:
    """The frames of a recording and the transforms between them (see the module docs).

    Time-stamped samples that are corrupt are left out when the link is first looked up: non-finite
    values, a zero quaternion, a translation beyond :data:`MAX_COORDINATE`, and, with ``max_speed`` or
    ``max_turn_rate``, samples that jump away from their neighbours (:func:`jump_outliers`).

    Parameters
    ----------
    max_speed : float, optional
        Largest plausible speed of a time-stamped link, m/s.
    max_turn_rate : float, optional
        Largest plausible rotation rate, rad/s.

    Examples
    --------
    >>> tf = TfBuffer()
    >>> tf.add("odom", "base_link", [0.0, 0.0, 0.0], [0, 0, 0, 1], stamp=0.0)
    >>> tf.add("odom", "base_link", [2.0, 0.0, 0.0], [0, 0, 0, 1], stamp=2.0)
    >>> tf.add("base_link", "laser", [0.0, 0.0, 0.5], [0, 0, 0, 1])
    >>> T, ok = tf.lookup("odom", "laser", np.array([1.0]))
    >>> T[0, :3, 3], ok
    (array([1. , 0. , 0.5]), array([ True]))
    """

    def __init__(self, *, max_speed: float | None = None, max_turn_rate: float | None = None) -> None:
        self._links: dict[str, _Link] = {}
        self._limits = {"max_speed": max_speed, "max_turn_rate": max_turn_rate}

    def add(self, parent: str, child: str, translation: Sequence[float], quaternion: Sequence[float], *,
            stamp: float | None = None, source: str = "tf") -> None:
        """Add the link ``parent → child`` (``T_parent_child``): static when ``stamp`` (seconds) is None.

        ``translation`` (metres) is the child's origin in the parent frame, ``quaternion`` (``qx qy qz qw``)
        the child → parent rotation, ``source`` (a topic, a param) names it in errors. ValueError for a
        frame given two parents, or a link both static and time-stamped.
        """
        parent, child = _name(parent), _name(child)
        if parent == child:
            raise ValueError(f"{source}: a transform from frame {child!r} to itself")
        link = self._links.get(child)
        static = stamp is None
        if link is None:
            link = self._links[child] = _Link(parent, child, static, source, dict(self._limits))
        elif link.parent != parent:
            raise ValueError(f"frame {child!r} has two parents: {link.parent!r} ({link.source}) and {parent!r} "
                             f"({source}); a tf tree gives each frame one parent")
        elif link.static != static:
            raise ValueError(f"the link {parent} → {child} is both static ({link.source if link.static else source}) "
                             f"and time-stamped ({source if link.static else link.source})")
        if static:
            link.times, link.translations, link.quaternions = [], [], []
        link.add(0.0 if static else stamp, translation, quaternion)

    def add_matrix(self, parent: str, child: str, matrix: np.ndarray, *, source: str = "static_transforms") -> None:
        """Add a static link from its 4×4 matrix ``T_parent_child``."""
        m = np.asarray(matrix, np.float64)
        self.add(parent, child, m[:3, 3], _scipy_rotation()[0].from_matrix(m[:3, :3]).as_quat(), source=source)

    def rejected(self) -> int:
        """Time-stamped samples left out as corrupt (not finite, absurd, or :func:`jump_outliers`) in the links
        looked up so far.
        """
        return sum(link.rejected for link in self._links.values() if link._ready is not None)

    @property
    def frames(self) -> set[str]:
        """Every frame some link names."""
        return {*self._links, *(link.parent for link in self._links.values())}

    def links(self) -> list[str]:
        """``"parent → child"`` of every link (``"(static)"`` marks the static ones), sorted."""
        return sorted(f"{link.parent} → {child}{' (static)' if link.static else ''}"
                      for child, link in self._links.items())

    def ancestors(self, frame: str) -> list[str]:
        """``[frame, its parent, …, its root]``."""
        chain = [_name(frame)]
        while chain[-1] in self._links:
            chain.append(self._links[chain[-1]].parent)
            if len(chain) > len(self._links) + 1:
                raise ValueError(f"the tf links around {frame!r} form a loop: {' → '.join(chain[-6:])}")
        return chain

    def roots(self) -> list[str]:
        """The frames without a parent, sorted."""
        return sorted(f for f in self.frames if f not in self._links)

    def span(self, frame: str, target: str) -> tuple[float, float] | None:
        """The stamps every time-stamped link between ``frame`` and ``target`` covers; None when all static."""
        from_frame, from_target = self._path(target, frame)
        spans = [self._links[f].span() for f in (*from_frame, *from_target) if not self._links[f].static]
        if not spans:
            return None
        return max(s[0] for s in spans), min(s[1] for s in spans)

    def _path(self, target: str, source: str) -> tuple[list[str], list[str]]:
        """The children of the links from ``source`` up to the common ancestor, and from ``target`` up to it."""
        up_source, up_target = self.ancestors(source), self.ancestors(target)
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            raise ValueError(self.missing_link_message(target, source))
        return up_source[:up_source.index(common)], up_target[:up_target.index(common)]

    def missing_link_message(self, target: str, source: str) -> str:
        """One line naming the missing link between ``source`` and ``target`` and how to supply it."""
        source, target = _name(source), _name(target)
        known = "; ".join(self.links()) or "no transforms at all"
        if source not in self.frames:
            leaves = sorted(f for f in self.frames if f not in {link.parent for link in self._links.values()})
            parent = leaves[0] if len(leaves) == 1 and target in self.ancestors(leaves[0]) else "PARENT"
            return (f"no transform from frame {source!r} to {target!r}: {source!r} is in no tf link (the bag has: "
                    f"{known}); give its mount as static_transforms: [{{parent: {parent}, child: {source}, "
                    "xyz: [x, y, z], rpy: [roll, pitch, yaw]}]")
        if target not in self.frames:
            return (f"fixed frame {target!r} is in no tf link (the bag has: {known}); choose one of the roots "
                    f"{', '.join(self.roots())} as the fixed frame")
        root_s, root_t = self.ancestors(source)[-1], self.ancestors(target)[-1]
        return (f"no transform from frame {source!r} to {target!r}: the link between {root_s!r} (top of "
                f"{source!r}'s tree) and {target!r}'s tree (top {root_t!r}) is missing (the bag has: {known}); "
                f"add it as static_transforms: [{{parent: {target if root_t == target else root_t}, "
                f"child: {root_s}, xyz: [x, y, z], rpy: [roll, pitch, yaw]}}]")

    def lookup(self, target: str, source: str, times: np.ndarray, *, tolerance: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
        """The transforms ``T_target_source`` at ``times``.

        Parameters
        ----------
        target, source : str
            Frame ids: the result maps ``source`` coordinates into ``target``.
        times : (N,) float
            Stamps, seconds.
        tolerance : float
            How far before the first or after the last sample of a time-stamped link a stamp may lie
            (seconds; the link's end value is used there).

        Returns
        -------
        transforms : (N, 4, 4) float64
        ok : (N,) bool
            False where some link has no data within ``tolerance`` of the stamp.

        Raises
        ------
        ValueError
            When the frames are not connected (:meth:`missing_link_message`).
        """
        times = np.atleast_1d(np.asarray(times, np.float64))
        from_source, from_target = self._path(target, source)
        ok = np.ones(len(times), bool)

        def chain(children: list[str]) -> np.ndarray:
            total = np.tile(np.eye(4), (len(times), 1, 1))
            for child in children:  # child → … → common ancestor: T_anc_child = T_anc_p @ T_p_child
                link, link_ok = self._links[child].at(times, tolerance)
                total = link @ total
                ok[:] &= link_ok
            return total

        t_common_source = chain(from_source)
        t_common_target = chain(from_target)
        return _rigid_inverse(t_common_target) @ t_common_source, ok


def _rigid_inverse(transforms: np.ndarray) -> np.ndarray:
    """Inverses of rigid transforms (N, 4, 4): ``[[R^T, -R^T t], [0, 1]]``."""
    out = np.tile(np.eye(4), (len(transforms), 1, 1))
    rt = np.transpose(transforms[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", rt, transforms[:, :3, 3])
    return out

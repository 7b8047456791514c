"""The z-up map frame whose x-y plane is the ground, and the rigid moves that put a cloud into it.

A basis ``A`` (3×3) maps world coordinates to map coordinates, ``map = A @ world``; its rows are the
map axes in world coordinates. These helpers are written out rather than taken from
``scipy.spatial.transform``: scipy's ``Rotation.align_vectors`` differs from :func:`rotation_between`
in the last bits, which would change the maps cloudgrid writes.
"""

from __future__ import annotations

import numpy as np

from ..model import PointMap

_AXES = {"x": 0, "y": 1, "z": 2}


def up_axis_basis(up: str) -> np.ndarray:
    """Return the basis of the z-up map frame for a world whose up axis is ``up``.

    The map frame is right-handed with z up and, when up is ±y or ±z, **map x = world x**; then
    map y = up × x. For up = ±x, map x = world y.

    Parameters
    ----------
    up : {"+x", "-x", "+y", "-y", "+z", "-z"}
        The world axis pointing up.

    Returns
    -------
    (3, 3) float64
        ``A`` with ``map = A @ world``.

    Examples
    --------
    >>> up_axis_basis("-y") @ np.array([1.0, 2.0, 3.0])   # ORB-SLAM: map (x, y, z) = (x, z, -y)
    array([ 1.,  3., -2.])
    """
    if len(up) != 2 or up[0] not in "+-" or up[1] not in _AXES:
        raise ValueError(f"up must be one of +x, -x, +y, -y, +z, -z (got {up!r})")
    z_axis = np.zeros(3)
    z_axis[_AXES[up[1]]] = 1.0 if up[0] == "+" else -1.0
    x_axis = np.array([0.0, 1.0, 0.0]) if up[1] == "x" else np.array([1.0, 0.0, 0.0])
    y_axis = np.cross(z_axis, x_axis)
    return np.stack([x_axis, y_axis, z_axis])  # rows: map axes in world coordinates


def to_ground_frame(cloud: PointMap, *, up: str | None = None, scale: float = 1.0) -> PointMap:
    """Rotate ``cloud`` so that ``up`` becomes +z, then scale it.

    Parameters
    ----------
    cloud : PointMap
        Any cloud.
    up : str, optional
        The world axis pointing up (``"-y"`` for ORB-SLAM); default: the cloud's own ``up``.
    scale : float
        Multiplies every coordinate (a monocular map's arbitrary unit → metres, for example); > 0.

    Returns
    -------
    PointMap
        Points, sensor positions and rotations in the z-up frame (``up="+z"``), in units × ``scale``.

    Examples
    --------
    ORB-SLAM's y points down: world (1, 2, 3) is map (1, 3, −2), doubled by ``scale``:

    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.0, 2.0, 3.0]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32), up="-y")
    >>> ground = to_ground_frame(cloud, scale=2.0)
    >>> ground.points.tolist(), ground.up
    ([[2.0, 6.0, -4.0]], '+z')
    """
    if scale <= 0 or not np.isfinite(scale):
        raise ValueError(f"scale must be a positive number (got {scale!r})")
    basis = up_axis_basis(up or cloud.up) * scale
    rot = basis / scale
    return cloud.replace(points=cloud.points @ basis.T, frame_position=cloud.frame_position @ basis.T,
                         frame_rotation=np.einsum("ij,njk->nik", rot, cloud.frame_rotation), up="+z",
                         scale=None if cloud.scale is None else cloud.scale / scale)  # metres per (new) unit


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the smallest rotation taking direction ``a`` onto direction ``b`` (Rodrigues' formula).

    Parameters
    ----------
    a, b : (3,) float
        Directions (need not be unit length).

    Returns
    -------
    (3, 3) float64
        ``R`` with ``R @ a / |a| = b / |b|``; half a turn about an axis orthogonal to ``a`` when the two
        are opposite.

    Examples
    --------
    >>> np.round(rotation_between([1.0, 0.0, 0.0], [0.0, 2.0, 0.0]) @ [1.0, 0.0, 0.0], 12) + 0.0
    array([0., 1., 0.])
    """
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-12:  # opposite: half a turn about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def basis_from_up(up: np.ndarray) -> np.ndarray:
    """Return the basis of the z-up map frame whose z is the direction ``up``.

    Map x is world x made horizontal (world y if world x is nearly vertical); map y = z × x.

    Parameters
    ----------
    up : (3,) float
        The up direction in world coordinates (need not be unit length).

    Returns
    -------
    (3, 3) float64
        ``A`` with ``map = A @ world``.

    Examples
    --------
    >>> basis_from_up(np.array([0.0, 0.0, 2.0]))
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 1.]])
    """
    z = np.asarray(up, np.float64) / np.linalg.norm(up)
    x = np.array([1.0, 0.0, 0.0])
    if abs(x @ z) > 0.9:
        x = np.array([0.0, 1.0, 0.0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def map_basis(*, gravity_down: np.ndarray | None = None, up: str = "-y") -> np.ndarray:
    """Return the basis of the z-up map frame, from a gravity vector or a world up axis.

    Parameters
    ----------
    gravity_down : (3,) float, optional
        Gravity in world coordinates, pointing down: map z = −gravity and map x = world x made
        horizontal (:func:`basis_from_up`).
    up : str
        Without ``gravity_down``: the world axis pointing up (:func:`up_axis_basis`).

    Returns
    -------
    (3, 3) float64
        ``A`` with ``map = A @ world``.

    Examples
    --------
    >>> np.round(map_basis(gravity_down=np.array([0.0, 1.0, 0.0])), 6) + 0.0   # y down → (x, z, -y)
    array([[ 1.,  0.,  0.],
           [ 0.,  0.,  1.],
           [ 0., -1.,  0.]])
    """
    if gravity_down is None:
        return up_axis_basis(up)
    return basis_from_up(-np.asarray(gravity_down, np.float64))


def apply_rigid(cloud: PointMap, rotation: np.ndarray, translation: np.ndarray) -> PointMap:
    """Move a cloud rigidly: ``p ↦ R p + t``.

    Parameters
    ----------
    cloud : PointMap
        Any cloud.
    rotation : (3, 3) float
        ``R``.
    translation : (3,) float
        ``t``, in the cloud's units.

    Returns
    -------
    PointMap
        Points and sensor positions moved; sensor rotations become ``R · R_frame``.

    Examples
    --------
    A quarter turn about z, then 10 along x:

    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.0, 2.0, 3.0]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> quarter = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    >>> moved = apply_rigid(cloud, quarter, np.array([10.0, 0, 0]))
    >>> moved.points.tolist(), moved.frame_position.tolist(), moved.frame_rotation[0].tolist() == quarter.tolist()
    ([[8.0, 1.0, 3.0]], [[10.0, 0.0, 0.0]], True)
    """
    return cloud.replace(points=cloud.points @ rotation.T + translation,
                         frame_position=cloud.frame_position @ rotation.T + translation,
                         frame_rotation=np.einsum("ij,njk->nik", rotation, cloud.frame_rotation))

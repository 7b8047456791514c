"""Camera trajectories (TUM, KITTI, pose tables, 4×4 pose files), gravity vectors, and timestamp matching.

Every pose is camera→world: a position (the camera centre) and a rotation whose columns are the camera
axes in the world. A malformed file raises :class:`~stages.errors.InputFileError` naming ``path:line``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import read_fixed_table, read_ragged_table


def quaternion_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from unit quaternions in **x, y, z, w** order.

    Parameters
    ----------
    q : (N, 4) float
        Quaternions ``x y z w``; normalised first.

    Returns
    -------
    (N, 3, 3) float64
        The rotation matrices.

    Raises
    ------
    ValueError
        A zero-length quaternion.

    Examples
    --------
    >>> quaternion_xyzw_to_matrix(np.array([[0.0, 0.0, 0.0, 2.0]]))[0]
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 1.]])
    """
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("zero-length quaternion")
    x, y, z, w = (q / norm).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def read_tum_trajectory(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Read a TUM trajectory ``timestamp tx ty tz qx qy qz qw`` (camera→world).

    Parameters
    ----------
    path : str or Path
        The trajectory file.

    Returns
    -------
    timestamps : (N,) float64
        Seconds (or the source's unit); all different.
    positions : (N, 3) float64
        Camera centres, the trajectory's units.
    rotations : (N, 3, 3) float64
        Camera→world rotations.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "kf.txt"
    >>> _ = path.write_text("1.0 0 0 0 0 0 0 1\n2.5 1 2 3 0 0 0.7071068 0.7071068\n")
    >>> times, positions, rotations = read_tum_trajectory(path)
    >>> times.tolist(), positions[1].tolist(), np.allclose(rotations[1], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    ([1.0, 2.5], [1.0, 2.0, 3.0], True)
    """
    rows, lines = read_fixed_table(path, 8, "a TUM pose (timestamp tx ty tz qx qy qz qw)")
    with np.errstate(over="ignore"):  # a 1e308 component: |q| = inf, reported below
        norms = np.linalg.norm(rows[:, 4:8], axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-2)
    if bad.size:
        raise InputFileError(path, f"quaternion is not unit length (|q| = {norms[bad[0]]:.4g})",
                             int(lines[bad[0]]))
    times = rows[:, 0].copy()
    _, first = np.unique(times, return_index=True)
    repeated = np.ones(len(times), dtype=bool)
    repeated[first] = False
    if repeated.any():
        k = int(np.flatnonzero(repeated)[0])
        raise InputFileError(path, f"duplicate keyframe timestamp {float(times[k])!r}", int(lines[k]))
    return times, rows[:, 1:4].copy(), quaternion_xyzw_to_matrix(rows[:, 4:8])


def read_kitti_trajectory(path: str | Path, times_path: str | Path | None = None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Read a KITTI trajectory: the 3×4 camera→world matrix per row (12 numbers, row-major), or 13 numbers,
    a timestamp followed by the matrix (as some tools write it).

    Parameters
    ----------
    path : str or Path
        The trajectory file.
    times_path : str or Path, optional
        KITTI ``times.txt`` (one timestamp per line, one per pose). Without it the timestamps are the
        rows' own (13 columns), else the row indices.

    Returns
    -------
    timestamps : (N,) float64
        Seconds, or row indices.
    positions : (N, 3) float64
        Camera centres, the trajectory's units.
    rotations : (N, 3, 3) float64
        Camera→world rotations.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "poses.txt"
    >>> _ = path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 4 0 1 0 5 0 0 1 6\n")
    >>> times, positions, rotations = read_kitti_trajectory(path)
    >>> times.tolist(), positions[1].tolist(), rotations[1].tolist() == np.eye(3).tolist()
    ([0.0, 1.0], [4.0, 5.0, 6.0], True)
    """
    rows, lines = read_fixed_table(path, (12, 13), "a KITTI pose (3x4 matrix, 12 numbers, or t + 12)")
    own_times = rows[:, 0].copy() if rows.shape[1] == 13 else None
    mats = rows[:, -12:].reshape(-1, 3, 4)
    rotations = mats[:, :, :3]
    err = np.abs(np.einsum("nij,nkj->nik", rotations, rotations) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(err > 1e-2)
    if bad.size:
        raise InputFileError(path, "rotation part is not orthonormal", int(lines[bad[0]]))
    mirrored = np.flatnonzero(np.linalg.det(rotations) < 0)
    if mirrored.size:
        raise InputFileError(path, "rotation part is a reflection (determinant -1), not a rotation",
                             int(lines[mirrored[0]]))
    if times_path is not None:
        times, _ = read_fixed_table(times_path, 1, "a timestamp")
        times = times[:, 0]
        if len(times) != len(rows):
            raise InputFileError(times_path, f"has {len(times)} timestamps for {len(rows)} poses in {path}")
    elif own_times is not None:
        times = own_times
    else:
        times = np.arange(len(rows), dtype=np.float64)
    return times, mats[:, :, 3].copy(), rotations.copy()


def sniff_trajectory_format(path: str | Path) -> str:
    r"""Tell a trajectory's format from its first data line.

    Parameters
    ----------
    path : str or Path
        The trajectory file.

    Returns
    -------
    str
        ``"tum"`` (8 columns) or ``"kitti"`` (12 columns, or 13 with a timestamp).

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "t.txt"
    >>> _ = path.write_text("1.0 0 0 0 0 0 0 1\n")
    >>> sniff_trajectory_format(path)
    'tum'
    """
    _, counts, lines = read_ragged_table(path)
    if counts.size == 0:
        raise InputFileError(path, "no poses found (empty file?)")
    if counts[0] == 8:
        return "tum"
    if counts[0] in (12, 13):
        return "kitti"
    raise InputFileError(path, f"cannot tell the trajectory format from {counts[0]} columns "
                               "(TUM has 8, KITTI 12 or 13)", int(lines[0]))


def read_trajectory(path: str | Path, fmt: str = "auto", times_path: str | Path | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Read a TUM or KITTI trajectory (camera→world).

    Parameters
    ----------
    path : str or Path
        The trajectory file.
    fmt : {"auto", "tum", "kitti"}
        The format; ``"auto"`` tells it from the first line (:func:`sniff_trajectory_format`).
    times_path : str or Path, optional
        KITTI ``times.txt`` (:func:`read_kitti_trajectory`).

    Returns
    -------
    timestamps : (N,) float64
        Seconds, or row indices.
    positions : (N, 3) float64
        Camera centres, the trajectory's units.
    rotations : (N, 3, 3) float64
        Camera→world rotations.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "t.txt"
    >>> _ = path.write_text("1 0 0 7 0 1 0 8 0 0 1 9\n")
    >>> read_trajectory(path)[1].tolist()
    [[7.0, 8.0, 9.0]]
    """
    if fmt == "auto":
        fmt = sniff_trajectory_format(path)
    if fmt == "tum":
        times, positions, rotations = read_tum_trajectory(path)
    elif fmt == "kitti":
        times, positions, rotations = read_kitti_trajectory(path, times_path)
    else:
        raise ValueError(f"unknown trajectory format {fmt!r} (expected 'auto', 'tum' or 'kitti')")
    return times, positions, rotations


def match_timestamps(query: np.ndarray, reference: np.ndarray, tolerance: float) -> np.ndarray:
    """Match each ``query`` timestamp with the nearest ``reference`` one.

    Parameters
    ----------
    query : (Q,) float
        Timestamps to match.
    reference : (R,) float
        Timestamps to match them with (R >= 1), in any order.
    tolerance : float
        Largest accepted ``|query - reference|``, the timestamps' unit.

    Returns
    -------
    (Q,) int64
        Index into ``reference`` of each match, or -1 when the nearest is farther than ``tolerance``.

    Examples
    --------
    >>> match_timestamps(np.array([0.0, 1.1, 5.0]), np.array([1.0, 0.0]), 0.2)
    array([ 1,  0, -1])
    """
    order = np.argsort(reference)
    ref_sorted = reference[order]
    pos = np.clip(np.searchsorted(ref_sorted, query), 1, max(len(ref_sorted) - 1, 1))
    left = ref_sorted[pos - 1]
    right = ref_sorted[np.minimum(pos, len(ref_sorted) - 1)]
    pick_right = np.abs(right - query) < np.abs(query - left)
    nearest = np.where(pick_right, pos, pos - 1)
    nearest = np.minimum(nearest, len(ref_sorted) - 1)
    ok = np.abs(ref_sorted[nearest] - query) <= tolerance
    return np.where(ok, order[nearest], -1)


def associate_timestamps(query: np.ndarray, reference: np.ndarray, tolerance: float) -> np.ndarray:
    """Match each ``query`` timestamp with the nearest ``reference`` one, accepting an empty reference.

    A reference stamp may serve several queries (poses are usually recorded faster than images).

    Parameters
    ----------
    query : (Q,) float
        Timestamps to match, seconds.
    reference : (R,) float
        Timestamps to match them with, seconds.
    tolerance : float
        Largest accepted ``|query - reference|``, seconds (>= 0).

    Returns
    -------
    (Q,) int64
        Index into ``reference`` of each match, or -1.

    Examples
    --------
    >>> associate_timestamps(np.array([1.0, 1.5, 3.0]), np.array([0.99, 1.51, 2.0]), 0.02)
    array([ 0,  1, -1])
    """
    if tolerance < 0:
        raise ValueError(f"tolerance must be >= 0 (got {tolerance})")
    if len(reference) == 0:
        return np.full(len(query), -1, np.int64)
    return match_timestamps(np.asarray(query, np.float64), np.asarray(reference, np.float64), tolerance)


def _check_rotations(rotations: np.ndarray, path: str | Path, lines: np.ndarray | None = None) -> None:
    err = np.abs(np.einsum("nij,nkj->nik", rotations, rotations) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((err > 1e-2) | (np.linalg.det(rotations) < 0))
    if bad.size:
        k = int(bad[0])
        raise InputFileError(path, "rotation part of the pose is not a rotation (not orthonormal, or mirrored)",
                             None if lines is None else int(lines[k]))


def read_pose_matrix(path: str | Path) -> np.ndarray:
    r"""Read one 4×4 camera→world matrix from a text file (7-Scenes ``frame-*.pose.txt``), checked.

    Parameters
    ----------
    path : str or Path
        The pose file: 4 rows of 4 numbers, the last ``0 0 0 1``.

    Returns
    -------
    (4, 4) float64
        The pose; its rotation part is a rotation, its translation in the file's units (metres).

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "frame-000000.pose.txt"
    >>> _ = path.write_text("0 -1 0 1\n1 0 0 2\n0 0 1 3\n0 0 0 1\n")
    >>> read_pose_matrix(path)[:3, 3].tolist()
    [1.0, 2.0, 3.0]
    """
    rows, lines = read_fixed_table(path, 4, "a 4x4 pose matrix row")
    if rows.shape[0] != 4:
        raise InputFileError(path, f"expected a 4x4 pose matrix, found {rows.shape[0]} rows of 4")
    if not np.allclose(rows[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise InputFileError(path, "last row of the pose must be 0 0 0 1", int(lines[3]))
    _check_rotations(rows[None, :3, :3], path, lines[:1])
    return rows


def read_pose_table(path: str | Path) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    r"""Read a trajectory with one pose per line: TUM (8 columns), ``tx ty tz qx qy qz qw`` (7), KITTI 3×4
    (12) or 4×4 row-major (16).

    Parameters
    ----------
    path : str or Path
        The trajectory file.

    Returns
    -------
    timestamps : (N,) float64 or None
        The TUM timestamps, seconds; None for the formats without any.
    positions : (N, 3) float64
        Camera centres, the file's units.
    rotations : (N, 3, 3) float64
        Camera→world rotations.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "poses.txt"
    >>> _ = path.write_text("1 2 3 0 0 0 1\n")
    >>> times, positions, rotations = read_pose_table(path)
    >>> times, positions.tolist(), rotations[0].tolist() == np.eye(3).tolist()
    (None, [[1.0, 2.0, 3.0]], True)
    """
    _, counts, _ = read_ragged_table(path)
    if counts.size == 0:
        raise InputFileError(path, "no poses found (empty file?)")
    width = int(counts[0])
    if width == 8:
        return read_tum_trajectory(path)
    rows, lines = read_fixed_table(path, (7, 12, 16), "a pose (7: tx ty tz qx qy qz qw, 12: 3x4, 16: 4x4)")
    if rows.shape[1] == 7:
        with np.errstate(over="ignore"):
            norms = np.linalg.norm(rows[:, 3:7], axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-2)
        if bad.size:
            raise InputFileError(path, f"quaternion is not unit length (|q| = {norms[bad[0]]:.4g})", int(lines[bad[0]]))
        return None, rows[:, :3].copy(), quaternion_xyzw_to_matrix(rows[:, 3:7])
    mats = rows.reshape(len(rows), -1, 4)
    if rows.shape[1] == 16:
        bad = np.flatnonzero(~np.isclose(mats[:, 3], [0.0, 0.0, 0.0, 1.0], atol=1e-6).all(axis=1))
        if bad.size:
            raise InputFileError(path, "last row of a 4x4 pose must be 0 0 0 1", int(lines[bad[0]]))
    rotations = mats[:, :3, :3].copy()
    _check_rotations(rotations, path, lines)
    return None, mats[:, :3, 3].copy(), rotations


def read_gravity_down(path: str | Path) -> np.ndarray:
    r"""Read a gravity vector from a file of 3 numbers (7-Scenes ``gravity-direction.txt``).

    Parameters
    ----------
    path : str or Path
        The file: ``gx gy gz``, pointing **down**, in the world frame.

    Returns
    -------
    (3,) float64
        The unit gravity vector (down).

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "gravity-direction.txt"
    >>> _ = path.write_text("0 3 4\n")
    >>> read_gravity_down(path).tolist()
    [0.0, 0.6, 0.8]
    """
    values, _, lines = read_ragged_table(path)
    if values.size != 3:
        raise InputFileError(path, f"expected one gravity vector 'gx gy gz', found {values.size} numbers")
    norm = float(np.linalg.norm(values))
    if not np.isfinite(values).all() or norm < 1e-9:
        raise InputFileError(path, "gravity vector must be finite and non-zero", int(lines[0]))
    return values / norm

"""Readers for the text formats of trajectories and SLAM map dumps, parsed with NumPy (no per-line loop).

Every reader reports a malformed file as :class:`~pipeline.errors.InputFileError` with ``path:line``.
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import numpy as np

from pipeline.errors import InputFileError

_COMMENT = re.compile(rb"(?m)^[ \t]*#[^\n]*")


def read_bytes(path: str | Path) -> bytes:
    """File content; ``.gz`` files are decompressed. Missing files raise InputFileError."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputFileError(path, "file not found") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None
    if path.suffix == ".gz" or data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError) as exc:
            raise InputFileError(path, f"corrupt gzip data: {exc}") from None
    return data


def read_ragged_table(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a whitespace-separated numeric table whose lines may have different lengths.

    Blank lines and lines starting with ``#`` are skipped.

    Returns
    -------
    values : (T,) float64
        All numbers, line after line.
    counts : (L,) int64
        How many numbers each kept line holds; ``values`` splits at ``cumsum(counts)``.
    line_numbers : (L,) int64
        The 1-based line number in the file of each kept line.
    """
    return parse_ragged(read_bytes(path), path)


def parse_ragged(data: bytes, path: str | Path = "<bytes>") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`read_ragged_table` on bytes already read; ``path`` names them in errors."""
    if b"#" in data:
        # blank out comment lines but keep their newline so that line numbers stay right
        data = _COMMENT.sub(b"", data)
    buf = np.frombuffer(data, dtype=np.uint8)
    is_space = (buf == 0x20) | (buf == 0x09) | (buf == 0x0A) | (buf == 0x0D) | (buf == 0x0B) | (buf == 0x0C)
    starts = ~is_space
    starts[1:] &= is_space[:-1]
    start_pos = np.flatnonzero(starts)
    newlines_before = np.cumsum(buf == 0x0A)
    # number of newlines strictly before each token start = its 0-based line index
    token_line = newlines_before[start_pos] - (buf[start_pos] == 0x0A)
    tokens = data.split()
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        for k, tok in enumerate(tokens):
            try:
                float(tok)
            except ValueError:
                raise InputFileError(path, f"not a number: {tok.decode(errors='replace')!r}",
                                     int(token_line[k]) + 1) from None
        raise
    if values.size == 0:
        return values, np.zeros(0, np.int64), np.zeros(0, np.int64)
    line_ids, counts = np.unique(token_line, return_counts=True)
    return values, counts.astype(np.int64), line_ids.astype(np.int64) + 1


def read_fixed_table(path: str | Path, n_columns: int | tuple[int, ...], what: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a numeric table with a fixed number of columns; returns ``(rows, line_numbers)``.

    ``n_columns`` may be a tuple of accepted widths; every line must then have the first width found.
    Non-finite values (NaN, inf) are errors naming the line.
    """
    values, counts, lines = read_ragged_table(path)
    if counts.size == 0:
        raise InputFileError(path, f"no {what} rows found (empty file?)")
    accepted = (n_columns,) if isinstance(n_columns, int) else tuple(n_columns)
    width = int(counts[0]) if int(counts[0]) in accepted else accepted[0]
    bad = np.flatnonzero(counts != width)
    if bad.size:
        k = bad[0]
        raise InputFileError(path, f"expected {width} columns for {what}, found {counts[k]}", int(lines[k]))
    rows = values.reshape(-1, width)
    finite = np.isfinite(rows).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise InputFileError(path, f"non-finite value (NaN or inf) in {what}", int(lines[k]))
    return rows, lines


def quaternion_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) from unit quaternions (N, 4) in **x, y, z, w** order.

    Quaternions are normalised first; a zero quaternion raises ValueError.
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
    """TUM trajectory ``timestamp tx ty tz qx qy qz qw`` (camera→world).

    Returns ``(timestamps (N,), positions (N, 3), rotations (N, 3, 3))``.
    """
    rows, lines = read_fixed_table(path, 8, "a TUM pose (timestamp tx ty tz qx qy qz qw)")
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
    """KITTI trajectory: 12 numbers per row, the 3×4 camera→world matrix, row-major; or 13, a timestamp
    followed by the matrix (as some tools write it).

    Timestamps come from ``times_path`` (one per line, KITTI ``times.txt``), else from the rows' own
    timestamps (13 columns), else are the row indices.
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
    """``"tum"`` (8 columns) or ``"kitti"`` (12 columns, or 13 with a timestamp), from the first data line."""
    _, counts, lines = read_ragged_table(path)
    if counts.size == 0:
        raise InputFileError(path, "no poses found (empty file?)")
    if counts[0] == 8:
        return "tum"
    if counts[0] in (12, 13):
        return "kitti"
    raise InputFileError(path, f"cannot tell the trajectory format from {counts[0]} columns "
                               "(TUM has 8, KITTI 12 or 13)", int(lines[0]))


def read_orbslam_map_points(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ORB-SLAM2 dump ``x y z t_1 ... t_k`` per map point (timestamps of observing keyframes).

    Returns
    -------
    points : (P, 3) float64
    obs_point : (E,) int64
        Index of the point of each observation.
    obs_time : (E,) float64
        Keyframe timestamp of each observation.
    line_numbers : (P,) int64
    """
    values, counts, lines = read_ragged_table(path)
    if counts.size == 0:
        raise InputFileError(path, "no map points found (empty file?)")
    short = np.flatnonzero(counts < 3)
    if short.size:
        k = short[0]
        raise InputFileError(path, f"expected 'x y z t_1 ... t_k', found {counts[k]} numbers", int(lines[k]))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    xyz_index = starts[:, None] + np.arange(3)
    points = values[xyz_index]
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise InputFileError(path, "non-finite map point position (NaN or inf)", int(lines[k]))
    n_obs = counts - 3
    obs_point = np.repeat(np.arange(len(counts)), n_obs)
    is_xyz = np.zeros(values.size, dtype=bool)
    is_xyz[xyz_index.ravel()] = True
    obs_time = values[~is_xyz]
    if not np.isfinite(obs_time).all():
        k = int(obs_point[np.flatnonzero(~np.isfinite(obs_time))[0]])
        raise InputFileError(path, "non-finite keyframe timestamp", int(lines[k]))
    return points, obs_point, obs_time, lines


_OBJ_VERTEX = re.compile(rb"(?m)^[ \t]*v[ \t]+([^\n]*)")


def read_obj_vertices(path: str | Path) -> np.ndarray:
    """Vertex positions (N, 3) of a Wavefront OBJ file, from its ``v x y z [w | r g b]`` lines.

    Faces and every other record are ignored, so a vertex-only OBJ (ORB-SLAM3's map point dump) works
    (Open3D's mesh reader drops vertices that no face uses).
    """
    data = read_bytes(path)
    matches = list(_OBJ_VERTEX.finditer(data))
    if not matches:
        raise InputFileError(path, "no vertices ('v x y z' lines) found")

    def line_of(k: int) -> int:
        return data.count(b"\n", 0, matches[k].start()) + 1

    payload = b"\n".join(m.group(1) for m in matches)
    try:
        values, counts, lines = parse_ragged(payload, path)
    except InputFileError as exc:  # the payload's line k is the k-th vertex line
        raise InputFileError(path, exc.message, line_of(exc.line - 1)) from None
    if len(counts) != len(matches) or (counts < 3).any():
        present = np.zeros(len(matches), np.int64)
        present[lines - 1] = counts
        k = int(np.flatnonzero(present < 3)[0])
        raise InputFileError(path, f"expected 'v x y z', found {present[k]} numbers", line_of(k))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    points = values[starts[:, None] + np.arange(3)]
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        raise InputFileError(path, "non-finite vertex (NaN or inf)", line_of(int(np.flatnonzero(~finite)[0])))
    return points


def read_gravity_down(path: str | Path) -> np.ndarray:
    """Unit gravity vector (pointing **down**, world frame) from a file of 3 numbers (7-Scenes
    ``gravity-direction.txt``)."""
    values, _, lines = read_ragged_table(path)
    if values.size != 3:
        raise InputFileError(path, f"expected one gravity vector 'gx gy gz', found {values.size} numbers")
    norm = float(np.linalg.norm(values))
    if not np.isfinite(values).all() or norm < 1e-9:
        raise InputFileError(path, "gravity vector must be finite and non-zero", int(lines[0]))
    return values / norm

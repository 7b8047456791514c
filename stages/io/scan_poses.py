"""Pose files that place a sequence of 3D scans (:mod:`stages.io.scans`), sensor (or body) → world.

- ``tum``: ``t tx ty tz qx qy qz qw``;
- ``kitti``: 12 numbers per line (the 3×4 matrix, row-major), timestamps from a ``times.txt``;
- ``matrix``: 4×4 matrices, comma- or space-separated, either one per line (16 numbers, or a timestamp
  and 16) or one per block of four lines. The last row ``0 0 0 1`` may carry the timestamp instead of
  the 1, as the Hilti / BALM ``alidarPose.csv`` does (``0,0,0,t,``);
- ``columns``: a CSV with a header naming its columns, such as a ``nav_msgs/Odometry`` export
  (``field.pose.pose.position.x``…), EuRoC ground truth (``p_RS_R_x``…) or ``t,x,y,z,qx,qy,qz,qw``.
  Stamps in nanoseconds (larger than 1e15) are turned into seconds.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import parse_ragged, read_bytes
from .trajectory import _check_rotations, quaternion_xyzw_to_matrix, read_kitti_trajectory, read_tum_trajectory

POSE_FORMATS = ("auto", "tum", "kitti", "matrix", "columns")
POSE_ROLES = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
_NUMBER = re.compile(rb"^[\s,;]*[-+]?(\d|\.\d|nan|inf)", re.IGNORECASE)


def _first_line(data: bytes) -> bytes:
    for line in data.splitlines():
        if line.strip() and not (line.lstrip().startswith(b"#") and b"," not in line):
            return line.strip()
    return b""


def sniff_pose_format(path: str | Path) -> str:
    r"""``"columns"`` (a CSV header), ``"tum"`` (8 numbers), ``"kitti"`` (12 or 13) or ``"matrix"`` (4, 16, 17).

    Raises
    ------
    InputFileError
        An empty file, or another count of numbers.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = Path(folder) / "poses.txt"
    ...     for first_line in ("0.5 1 2 3 0 0 0 1", "1 0 0 0 0 1 0 0 0 0 1 0", "t,x,y,z,qx,qy,qz,qw"):
    ...         _ = path.write_text(first_line + "\n")
    ...         print(sniff_pose_format(path))
    tum
    kitti
    columns
    """
    line = _first_line(read_bytes(path))
    if not line:
        raise InputFileError(path, "no poses found (empty file?)")
    if not _NUMBER.match(line):
        return "columns"
    n = len(line.replace(b",", b" ").split())
    fmt = {8: "tum", 12: "kitti", 13: "kitti", 4: "matrix", 16: "matrix", 17: "matrix"}.get(n)
    if fmt is None:
        raise InputFileError(path, f"cannot tell the pose format from {n} numbers on the first line (TUM has 8, "
                                   "KITTI 12, a 4x4 matrix 16 or 4 per line); give pose_format")
    return fmt


def _check_rigid(path: str | Path, mats: np.ndarray, lines: np.ndarray) -> None:
    _check_rotations(mats[:, :3, :3], path, lines)
    bad = np.flatnonzero(np.abs(mats[:, 3, :3]).max(axis=1) > 1e-6)
    if bad.size:
        raise InputFileError(path, "the last row of a 4x4 pose must be 0 0 0 1 (or 0 0 0 t)", int(lines[bad[0]]))


def read_matrix_poses(path: str | Path) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    r"""Read 4×4 pose matrices: one per line (16 numbers, or ``t`` + 16) or one per block of four lines.

    Commas, semicolons and trailing separators are accepted. In a block, a last row ``0 0 0 t`` with
    ``t != 1`` holds the pose's timestamp (the Hilti / BALM layout).

    Returns
    -------
    times : (N,) float64 or None
        Timestamps, seconds (None when the file has none).
    positions : (N, 3) float64
    rotations : (N, 3, 3) float64

    Raises
    ------
    InputFileError
        ``path:line`` for a line of another width, an incomplete block, or a matrix that is not rigid.

    Examples
    --------
    One Hilti block: a quarter turn about z, at (1, 2, 3), stamped 7.5 s in its last row:

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = Path(folder) / "alidarPose.csv"
    ...     _ = path.write_text("0,-1,0,1,\n1,0,0,2,\n0,0,1,3,\n0,0,0,7.5,\n")
    ...     times, positions, rotations = read_matrix_poses(path)
    >>> times, positions, rotations[0] @ [1.0, 0.0, 0.0]
    (array([7.5]), array([[1., 2., 3.]]), array([0., 1., 0.]))
    """
    data = read_bytes(path).replace(b",", b" ").replace(b";", b" ")
    values, counts, lines = parse_ragged(data, path)
    if counts.size == 0:
        raise InputFileError(path, "no poses found (empty file?)")
    width = int(counts[0])
    if width not in (4, 16, 17):
        raise InputFileError(path, f"expected 4, 16 or 17 numbers per line of a matrix pose file, found {width}",
                             int(lines[0]))
    bad = np.flatnonzero(counts != width)
    if bad.size:
        raise InputFileError(path, f"expected {width} numbers, found {counts[bad[0]]}", int(lines[bad[0]]))
    times = None
    if width == 4:
        if counts.size % 4:
            raise InputFileError(path, f"{counts.size} rows of 4 is not a whole number of 4x4 matrices",
                                 int(lines[-1]))
        mats = values.reshape(-1, 4, 4).copy()
        first_lines = lines[::4]
        stamp = mats[:, 3, 3]
        if not np.all(stamp == 1.0):
            times = stamp.copy()
            mats[:, 3, 3] = 1.0
    else:
        rows = values.reshape(-1, width)
        if width == 17:
            times = rows[:, 0].copy()
        mats = rows[:, -16:].reshape(-1, 4, 4)
        first_lines = lines
        if not np.allclose(mats[:, 3, 3], 1.0):
            raise InputFileError(path, "the last value of a 4x4 pose must be 1",
                                 int(first_lines[np.flatnonzero(~np.isclose(mats[:, 3, 3], 1.0))[0]]))
    _check_rigid(path, mats, first_lines)
    if times is not None and not np.isfinite(times).all():
        raise InputFileError(path, "a pose timestamp is not finite", int(first_lines[~np.isfinite(times)][0]))
    return times, mats[:, :3, 3].copy(), mats[:, :3, :3].copy()


def _normalise(name: str) -> str:
    name = re.sub(r"[\[(].*?[\])]", "", name).strip().strip("#%").strip().lower()
    return name.removeprefix("field.")


def _role_candidates(role: str, name: str) -> int | None:
    """Priority (lower first) with which column ``name`` (normalised) fills ``role``; None: it does not."""
    if role == "t":
        for rank, test in enumerate((lambda n: n.endswith("header.stamp"), lambda n: n in ("t", "timestamp"),
                                     lambda n: n in ("time", "stamp"))):
            if test(name):
                return rank
        return None
    axis = role[-1]
    if role.startswith("q"):
        tests = (name in (f"q{axis}", f"q_{axis}", f"quat_{axis}", f"orientation_{axis}"),
                 name.endswith((f"orientation.{axis}", f"rotation.{axis}")), re.fullmatch(rf"q_\w+_{axis}", name))
    else:
        tests = (name in (axis, f"t{axis}", f"p{axis}", f"p_{axis}", f"pos_{axis}", f"position_{axis}"),
                 name.endswith((f"position.{axis}", f"translation.{axis}")), re.fullmatch(rf"p_\w+_{axis}", name))
    return next((rank for rank, hit in enumerate(tests) if hit), None)


def _pick_columns(path: str | Path, header: list[str], columns: dict[str, str] | None) -> dict[str, int]:
    names = [_normalise(h) for h in header]
    picked = {}
    for role in POSE_ROLES:
        if columns and role in columns:
            wanted = columns[role]
            hits = [i for i, h in enumerate(header) if h.strip() == wanted or names[i] == _normalise(wanted)]
            if not hits:
                raise InputFileError(path, f"pose_columns: no column {wanted!r} for {role!r} (columns: "
                                           f"{', '.join(h.strip() for h in header)})", 1)
            picked[role] = hits[0]
            continue
        ranks = [(_role_candidates(role, n), i) for i, n in enumerate(names)]
        ranks = [(r, i) for r, i in ranks if r is not None]
        if not ranks:
            raise InputFileError(path, f"no column for {role!r} among {', '.join(h.strip() for h in header)}; "
                                       "name it with pose_columns", 1)
        best = min(r for r, _ in ranks)
        hits = [i for r, i in ranks if r == best]
        if len(hits) > 1:
            raise InputFileError(path, f"several columns could be {role!r}: "
                                       f"{', '.join(header[i].strip() for i in hits)}; choose with pose_columns", 1)
        picked[role] = hits[0]
    return picked


def read_column_poses(path: str | Path, columns: dict[str, str] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Read a CSV of poses whose header names the columns (``t x y z qx qy qz qw`` by any common name).

    Parameters
    ----------
    path : str or Path
        The CSV; the first line is the header.
    columns : dict, optional
        Column name per role (``{"t": "%time", "x": ...}``) where the automatic choice fails.

    Returns
    -------
    times : (N,) float64
        Seconds (nanosecond stamps are converted).
    positions : (N, 3) float64
    rotations : (N, 3, 3) float64

    Examples
    --------
    EuRoC's column names, a nanosecond stamp, the identity rotation:

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = Path(folder) / "data.csv"
    ...     _ = path.write_text("#timestamp,p_RS_R_x,p_RS_R_y,p_RS_R_z,q_RS_w,q_RS_x,q_RS_y,q_RS_z\n"
    ...                         "1500000000250000000,1.0,-2.0,0.5,1,0,0,0\n")
    ...     times, positions, rotations = read_column_poses(path)
    >>> times.round(6).tolist(), positions.tolist(), rotations[0].tolist() == np.eye(3).tolist()
    ([1500000000.25], [[1.0, -2.0, 0.5]], True)
    """
    text = read_bytes(path).decode("utf-8", errors="replace").splitlines()
    header_at = next((i for i, line in enumerate(text) if line.strip()), None)
    if header_at is None:
        raise InputFileError(path, "no poses found (empty file?)")
    header = text[header_at].split(",")
    picked = _pick_columns(path, header, columns)
    idx = [picked[r] for r in POSE_ROLES]
    rows, lines = [], []
    for number, line in enumerate(text[header_at + 1:], header_at + 2):
        if not line.strip():
            continue
        cells = line.split(",")
        try:
            rows.append([float(cells[i]) for i in idx])
        except (ValueError, IndexError):
            raise InputFileError(path, f"expected numbers in columns {', '.join(header[i].strip() for i in idx)}",
                                 number) from None
        lines.append(number)
    if not rows:
        raise InputFileError(path, "no poses found below the header")
    table = np.asarray(rows, np.float64)
    bad = np.flatnonzero(~np.isfinite(table).all(axis=1))
    if bad.size:
        raise InputFileError(path, "non-finite value (NaN or inf) in a pose", lines[bad[0]])
    norms = np.linalg.norm(table[:, 4:8], axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-2)
    if bad.size:
        raise InputFileError(path, f"quaternion is not unit length (|q| = {norms[bad[0]]:.4g})", lines[bad[0]])
    times = table[:, 0] / 1e9 if np.median(np.abs(table[:, 0])) > 1e15 else table[:, 0]
    return times, table[:, 1:4].copy(), quaternion_xyzw_to_matrix(table[:, 4:8])


def read_poses(path: str | Path, fmt: str = "auto", *, times_path: str | Path | None = None,
               columns: dict[str, str] | None = None) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, str]:
    r"""Read a pose file in any of the module's formats (``fmt`` "auto": :func:`sniff_pose_format`).

    ``times_path`` is a KITTI ``times.txt``; ``columns`` names the column of each role (``columns``).

    Returns
    -------
    times : (N,) float64 or None
        Seconds; None when the file has no timestamps.
    positions : (N, 3) float64
    rotations : (N, 3, 3) float64
    fmt : str
        The format read.

    Examples
    --------
    A KITTI line without a ``times.txt`` has no timestamps (KITTI's are row numbers):

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = Path(folder) / "00.txt"
    ...     _ = path.write_text("1 0 0 4 0 1 0 5 0 0 1 6\n")
    ...     times, positions, rotations, fmt = read_poses(path)
    >>> times is None, positions.tolist(), fmt
    (True, [[4.0, 5.0, 6.0]], 'kitti')
    """
    if fmt not in POSE_FORMATS:
        raise ValueError(f"pose_format must be one of {', '.join(POSE_FORMATS)} (got {fmt!r})")
    if fmt == "auto":
        fmt = sniff_pose_format(path)
    if fmt == "tum":
        return (*read_tum_trajectory(path), fmt)
    if fmt == "kitti":
        times, positions, rotations = read_kitti_trajectory(path, times_path)
        width = len(_first_line(read_bytes(path)).replace(b",", b" ").split())
        own = times_path is not None or width == 13  # else the times are row numbers
        return (times if own else None), positions, rotations, fmt
    if fmt == "matrix":
        return (*read_matrix_poses(path), fmt)
    return (*read_column_poses(path, columns), fmt)

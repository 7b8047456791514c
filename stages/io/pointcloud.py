"""Point cloud files: PLY / PCD / XYZ / PTS through Open3D, and the vertices of Wavefront OBJ files."""

from __future__ import annotations

import contextlib
import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .pcd import check_pcd, declared_points
from .text import parse_ragged, read_bytes, read_ragged_table, refuse_cut_tail


@contextlib.contextmanager
def _native_stderr_quiet() -> Iterator[None]:
    """Point file descriptor 2 at /dev/null for a native read: Open3D's PLY parser (RPly) prints
    ``RPly: Invalid file format`` there on a damaged header, beside the one-line error raised after it.
    """
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stderr.flush()
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


_OBJ_VERTEX = re.compile(rb"(?m)^[ \t]*v[ \t]+([^\n]*)")

# the suffixes read_point_cloud hands to Open3D
_OPEN3D_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def _header(path: Path, end: bytes) -> tuple[list[str], int]:
    """The header lines of a PLY / PCD file up to the line starting with ``end``, and its byte length."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    lines, pos = [], 0
    while True:
        nl = head.find(b"\n", pos)
        if nl < 0:
            raise InputFileError(path, f"no '{end.decode()}' line in the first 64 kB: a damaged header")
        line = head[pos:nl].decode("ascii", errors="replace").strip()
        lines.append(line)
        pos = nl + 1
        if line.encode().startswith(end):
            return lines, pos


def _check_ply(path: Path) -> int:
    """Check a PLY file against its header (declared vertices present, ASCII rows numeric and finite);
    returns the declared vertex count.
    """
    lines, header_bytes = _header(path, b"end_header")
    if not lines or lines[0] != "ply":
        raise InputFileError(path, "not a PLY file (no 'ply' on the first line)", 1)
    fmt = next((ln.split()[1] for ln in lines if ln.startswith("format ") and len(ln.split()) > 1), None)
    elements: list[list] = []  # [name, count, [property types], line]
    for k, ln in enumerate(lines, 1):
        words = ln.split()
        if words[:1] == ["element"] and len(words) == 3:
            elements.append([words[1], words[2], [], k])
        elif words[:1] == ["property"] and elements and len(words) >= 3:
            elements[-1][2].append(words[1] if words[1] != "list" else "list")
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None:
        raise InputFileError(path, "the PLY header declares no 'element vertex'")
    n = declared_points(path, vertex[1], vertex[3])
    first = elements[0] is vertex
    if fmt in ("binary_little_endian", "binary_big_endian") and first and "list" not in vertex[2]:
        need = n * sum(_PLY_SIZES.get(t, 0) for t in vertex[2])
        have = path.stat().st_size - header_bytes
        if have < need:
            raise InputFileError(path, f"truncated: the header declares {n} vertices ({need} bytes) but only "
                                       f"{have} bytes follow it", vertex[3])
    elif fmt == "ascii" and first and n:
        _check_ascii_rows(path, header_bytes, len(lines), n, len(vertex[2]))
    return n


def _check_ascii_rows(path: Path, header_bytes: int, header_lines: int, n: int, width: int) -> None:
    """The first ``n`` rows after an ASCII PLY header each hold ``width`` finite numbers."""
    body = path.read_bytes()[header_bytes:]
    try:
        values, counts, rows = parse_ragged(body, path)
    except InputFileError as exc:  # its line counts from the end of the header
        raise InputFileError(path, exc.message, header_lines + (exc.line or 0)) from None
    if len(counts) < n:
        raise InputFileError(path, f"truncated: the header declares {n} vertices, found {len(counts)} rows",
                             header_lines + (int(rows[-1]) if len(rows) else 0))
    if len(counts) == n:  # vertices only: the last row is a vertex
        refuse_cut_tail(body, path, header_lines + int(rows[-1]))
    bad = np.flatnonzero(counts[:n] != width)
    if bad.size:
        k = int(bad[0])
        raise InputFileError(path, f"expected {width} values per vertex, found {counts[k]}",
                             header_lines + int(rows[k]))
    starts = np.concatenate([[0], np.cumsum(counts[:n])[:-1]])
    xyz = values[starts[:, None] + np.arange(min(3, width))]
    finite = np.isfinite(xyz).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise InputFileError(path, "non-finite vertex coordinate (NaN or inf)", header_lines + int(rows[k]))


def _check_xyz(path: Path) -> int:
    """Every row of an XYZ-like text cloud holds the same number (>= 3) of numbers; returns the row count."""
    _, counts, lines = read_ragged_table(path, check_tail=True)
    if counts.size == 0:
        raise InputFileError(path, "no points could be read (empty file)")
    width = int(counts[0])
    bad = np.flatnonzero((counts != width) | (counts < 3))
    if bad.size:
        k = int(bad[0])
        raise InputFileError(path, f"expected {max(width, 3)} numbers per point, found {counts[k]}", int(lines[k]))
    return len(counts)


def _declared_count(path: Path, suffix: str) -> int | None:
    """How many points the file says it holds (None: the format does not say), checking it first."""
    if suffix == ".ply":
        return _check_ply(path)
    if suffix == ".pcd":
        return check_pcd(path)
    if suffix in (".xyz", ".xyzn", ".xyzrgb"):
        return _check_xyz(path)
    return None


def read_obj_vertices(path: str | Path) -> np.ndarray:
    r"""Read the vertex positions of a Wavefront OBJ file, from its ``v x y z [w | r g b]`` lines.

    Faces and every other record are ignored, so a vertex-only OBJ (ORB-SLAM3's map point dump) works
    (Open3D's mesh reader drops vertices that no face uses).

    Parameters
    ----------
    path : str or Path
        The OBJ file (plain or gzip).

    Returns
    -------
    (N, 3) float64
        The vertices, the file's units.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "map.obj"
    >>> _ = path.write_text("# ORB-SLAM3 map points\nv 1 2 3\nv 4 5 6\nf 1 2 1\n")
    >>> read_obj_vertices(path).tolist()
    [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    """
    data = read_bytes(path)
    points = _plain_vertices(data, path)
    if points is not None:
        return points
    matches = list(_OBJ_VERTEX.finditer(data))
    if not matches:
        raise InputFileError(path, "no vertices ('v x y z' lines) found")

    def line_of(k: int) -> int:
        return data.count(b"\n", 0, matches[k].start()) + 1

    if data[data.rfind(b"\n") + 1:].split() == [b"v"]:  # the file ends at a bare "v": cut
        raise InputFileError(path, "the file ends without a newline at a 'v' with no numbers: is it truncated?",
                             data.count(b"\n") + 1)
    payload = b"\n".join(m.group(1) for m in matches)
    if matches[-1].end() == len(data):  # the file ends inside its last vertex line
        refuse_cut_tail(payload, path, line_of(len(matches) - 1))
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


def _plain_vertices(data: bytes, path: str | Path) -> np.ndarray | None:
    """The vertices of an OBJ made only of ``v x y z`` lines of plain numbers, each ended by a newline (an
    ORB-SLAM3 map point dump), in one pass; None for anything else (the general reader decides).
    """
    from .text import PLAIN_NUMBER_BYTES, parse_plain_table

    if not data.startswith(b"v ") or not data.endswith(b"\n") or data.count(b"\nv ") != data.count(b"\n") - 1:
        return None
    payload = data.replace(b"v ", b"  ")
    if payload.translate(None, PLAIN_NUMBER_BYTES):
        return None
    values, counts, lines = parse_plain_table(payload, path)
    if len(counts) != data.count(b"\n") or (counts != 3).any():
        return None
    points = values.reshape(-1, 3)
    if not np.isfinite(points).all():
        return None
    return points


def read_point_cloud(path: str | Path) -> np.ndarray:
    r"""Read the points of a PLY / PCD / XYZ / PTS file (through Open3D) or the vertices of an OBJ file.

    Parameters
    ----------
    path : str or Path
        The point cloud file; its suffix tells the format.

    Returns
    -------
    (N, 3) float64
        The points (N >= 1, all finite), the file's units.

    Raises
    ------
    InputFileError
        A missing file, an unsupported suffix, no points, or non-finite coordinates.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "cloud.xyz"
    >>> _ = path.write_text("0 0 0\n1.5 2 3\n")
    >>> read_point_cloud(path).tolist()
    [[0.0, 0.0, 0.0], [1.5, 2.0, 3.0]]
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "file not found")
    suffix = path.suffix.lower()
    if suffix == ".obj":
        points = read_obj_vertices(path)
    elif suffix in _OPEN3D_SUFFIXES:
        import open3d as o3d  # (lazy: an OBJ needs no Open3D)

        declared = _declared_count(path, suffix)
        with _native_stderr_quiet():
            points = np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64)
        if declared is not None and len(points) != declared:
            raise InputFileError(path, f"truncated or malformed: read {len(points)} of the {declared} points "
                                       "the file declares")
    else:
        raise InputFileError(path, f"unsupported point cloud format {suffix!r} "
                                   "(expected .ply, .pcd, .xyz, .xyzn, .xyzrgb, .pts or .obj)")
    if points.size == 0:
        raise InputFileError(path, "no points could be read (empty or malformed point cloud)")
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        raise InputFileError(path, f"{int((~finite).sum())} points have non-finite coordinates")
    return points

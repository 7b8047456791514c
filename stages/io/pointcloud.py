"""Point cloud files: PLY / PCD / XYZ / PTS through Open3D, and the vertices of Wavefront OBJ files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import parse_ragged, read_bytes

_OBJ_VERTEX = re.compile(rb"(?m)^[ \t]*v[ \t]+([^\n]*)")

# the suffixes read_point_cloud hands to Open3D
_OPEN3D_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")


def read_obj_vertices(path: str | Path) -> np.ndarray:
    """Read the vertex positions of a Wavefront OBJ file, from its ``v x y z [w | r g b]`` lines.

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


def read_point_cloud(path: str | Path) -> np.ndarray:
    """Read the points of a PLY / PCD / XYZ / PTS file (through Open3D) or the vertices of an OBJ file.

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
    """
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "file not found")
    suffix = path.suffix.lower()
    if suffix == ".obj":
        points = read_obj_vertices(path)
    elif suffix in _OPEN3D_SUFFIXES:
        points = np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64)
    else:
        raise InputFileError(path, f"unsupported point cloud format {suffix!r} "
                                   "(expected .ply, .pcd, .xyz, .xyzn, .xyzrgb, .pts or .obj)")
    if points.size == 0:
        raise InputFileError(path, "no points could be read (empty or malformed point cloud)")
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        raise InputFileError(path, f"{int((~finite).sum())} points have non-finite coordinates")
    return points

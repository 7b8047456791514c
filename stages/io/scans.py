"""Sequences of 3D scans on disk (one file per lidar sweep), and which pose places each one.

Scans: PCD, PLY and XYZ files (read with Open3D) and KITTI velodyne ``.bin`` files (float32
``x y z intensity`` records), points in the sensor frame, metres. The pose files are read by
:mod:`stages.io.scan_poses`.

Scans are matched with poses by the timestamp in their file names (``1630577758.569490.pcd``,
nanoseconds too) within a tolerance, or by index: the number in the name (``full7.pcd``, ``000007.bin``)
or, for names without one, the file order.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import read_bytes
from .trajectory import match_timestamps

SCAN_SUFFIXES = (".pcd", ".ply", ".xyz", ".bin")
_INDEX_NAME = re.compile(r"^\D*?(\d+)$")


def _natural_key(path: Path) -> tuple:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name))


def list_scan_files(folder: str | Path, pattern: str = "*") -> list[Path]:
    """The scan files of ``folder`` whose names match the glob ``pattern``, in natural order (``full2``
    before ``full10``); only PCD, PLY, XYZ and BIN files are taken. InputFileError without any.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     for name in ("full10.pcd", "full2.pcd", "notes.txt", "other.bin"):
    ...         _ = (Path(folder) / name).write_bytes(b"")
    ...     [p.name for p in list_scan_files(folder, "full*")], len(list_scan_files(folder))
    (['full2.pcd', 'full10.pcd'], 3)
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(folder, "not a folder of scans")
    files = sorted((p for p in folder.glob(pattern) if p.is_file() and p.suffix.lower() in SCAN_SUFFIXES),
                   key=_natural_key)
    if not files:
        raise InputFileError(folder, f"no scan files matching {pattern!r} (expected {', '.join(SCAN_SUFFIXES)})")
    return files


def _binary_pcd(data: bytes) -> np.ndarray | None:
    """The x y z of a ``DATA binary`` PCD with one value per field (the common lidar layout), read as one
    NumPy record array (Open3D's reader takes about 40 times as long on an Ouster sweep); None for any
    other PCD (ASCII, compressed, multi-value fields), which Open3D reads.
    """
    end = data.find(b"\nDATA binary\n")
    if end < 0:
        return None
    head = dict(line.split(None, 1) for line in data[:end].decode("ascii", "replace").splitlines()
                if line.strip() and not line.startswith("#") and len(line.split()) > 1)
    names, sizes, types = head.get("FIELDS", "").split(), head.get("SIZE", "").split(), head.get("TYPE", "").split()
    if not ({"x", "y", "z"} <= set(names) and len(names) == len(sizes) == len(types)) or \
            set(head.get("COUNT", "1").split()) != {"1"} or not head.get("POINTS", "").strip().isdigit():
        return None
    dtype = np.dtype({"names": [f"{n}_{k}" for k, n in enumerate(names)],
                      "formats": [f"<{t.lower()}{s}" for t, s in zip(types, sizes, strict=True)]})
    n = int(head["POINTS"])
    if len(data) - end - 13 < n * dtype.itemsize:
        return None
    rec = np.frombuffer(data, dtype, count=n, offset=end + 13)
    return np.stack([rec[f"{c}_{names.index(c)}"] for c in "xyz"], axis=1).astype(np.float64)


def read_scan_file(path: str | Path) -> np.ndarray:
    """The points of one scan file, (N, 3) float64 in the sensor frame (metres; NaN rows kept).

    Raises
    ------
    InputFileError
        A missing or unreadable file, a ``.bin`` whose size is not a multiple of 16 bytes, or a file
        Open3D reads no point from.

    Examples
    --------
    Two KITTI records (x y z intensity, float32); the intensity is dropped:

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = Path(folder) / "000000.bin"
    ...     np.array([[1, 2, 3, 0.5], [-4, 0, 0.25, 1]], np.float32).tofile(path)
    ...     read_scan_file(path)
    array([[ 1.  ,  2.  ,  3.  ],
           [-4.  ,  0.  ,  0.25]])
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".bin", ".pcd"):
        data = read_bytes(path)
        if suffix == ".pcd":
            points = _binary_pcd(data)
            if points is not None:
                return points
        elif len(data) % 16:
            raise InputFileError(path, f"{len(data)} bytes is not a whole number of KITTI records "
                                       "(float32 x y z intensity, 16 bytes)")
        else:
            return np.frombuffer(data, "<f4").reshape(-1, 4)[:, :3].astype(np.float64)
    import open3d as o3d

    if not path.is_file():
        raise InputFileError(path, "file not found")
    points = np.asarray(o3d.io.read_point_cloud(str(path), remove_nan_points=False,
                                                remove_infinite_points=False).points, np.float64)
    if points.size == 0:
        raise InputFileError(path, "no points could be read (empty or malformed scan)")
    return points


# -- matching scans with poses ----------------------------------------------------------------------


def scan_file_times(paths: list[Path]) -> np.ndarray | None:
    """Timestamps (seconds) in the scan file names, or None unless every name is one (integers below 1e6
    are indices, not times; above 1e15 they are nanoseconds).

    Examples
    --------
    >>> scan_file_times([Path("1630577758.5.pcd"), Path("1630577759.25.pcd")]).tolist()
    [1630577758.5, 1630577759.25]
    >>> scan_file_times([Path("1630577758500000000.pcd")]).tolist()  # nanoseconds
    [1630577758.5]
    >>> print(scan_file_times([Path("000007.bin"), Path("000008.bin")]))
    None
    """
    try:
        values = np.array([float(p.stem) for p in paths], np.float64)
    except ValueError:
        return None
    if not np.isfinite(values).all() or (np.all(values == np.round(values)) and values.max() < 1e6):
        return None
    return values / 1e9 if np.median(values) > 1e15 else values


def scan_file_indices(paths: list[Path]) -> np.ndarray:
    """The pose index of each scan file: the number its name ends with, or its position in the list.

    Examples
    --------
    >>> scan_file_indices([Path("full7.pcd"), Path("full9.pcd")])
    array([7, 9])
    >>> scan_file_indices([Path("a.pcd"), Path("b.pcd")])  # no numbers: the list order
    array([0, 1])
    """
    found = [_INDEX_NAME.match(p.stem) for p in paths]
    if all(found):
        numbers = np.array([int(m.group(1)) for m in found], np.int64)
        if len(np.unique(numbers)) == len(numbers):
            return numbers
    return np.arange(len(paths), dtype=np.int64)


def match_scans(paths: list[Path], pose_times: np.ndarray | None, n_poses: int, *, match: str = "auto",
                tolerance: float = 0.05) -> tuple[np.ndarray, str]:
    """The pose of each scan file, among ``n_poses`` poses with timestamps ``pose_times`` (s, or None).

    ``match`` ``"auto"`` is by timestamp when every file name is one and the poses have times, else by
    index; a timestamp match is within ``tolerance`` seconds.

    Returns
    -------
    pose_index : (S,) int64
        -1 for a scan without a pose within ``tolerance``.
    mode : str
        ``"timestamp"`` or ``"index"``.

    Examples
    --------
    Timestamped names find the pose within 0.05 s (none is near 12.0):

    >>> paths = [Path("10.02.pcd"), Path("11.0.pcd"), Path("12.0.pcd")]
    >>> match_scans(paths, np.array([10.0, 11.0, 11.5]), 3)
    (array([ 0,  1, -1]), 'timestamp')
    >>> match_scans([Path("full2.pcd"), Path("full0.pcd")], None, 3)
    (array([2, 0]), 'index')
    """
    file_times = scan_file_times(paths)
    if match == "auto":
        match = "timestamp" if file_times is not None and pose_times is not None else "index"
    if match == "timestamp":
        if file_times is None:
            raise InputFileError(paths[0].parent, f"match 'timestamp' needs file names that are timestamps "
                                                  f"(e.g. 1630577758.569490.pcd), got {paths[0].name!r}")
        if pose_times is None:
            raise ValueError("match 'timestamp' needs poses with timestamps (this pose file has none: use match "
                             "'index', or give kitti_times)")
        return match_timestamps(file_times, np.asarray(pose_times, np.float64), tolerance), match
    if match != "index":
        raise ValueError(f"match must be 'auto', 'timestamp' or 'index' (got {match!r})")
    index = scan_file_indices(paths)
    beyond = np.flatnonzero(index >= n_poses)
    if beyond.size:
        raise InputFileError(paths[beyond[0]], f"scan index {index[beyond[0]]} but the pose file has only "
                                               f"{n_poses} poses")
    return index, match

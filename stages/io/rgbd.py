"""RGB-D sequences on disk: which depth (and colour) image goes with which camera pose.

Layouts:

- ``7scenes``: ``frame-NNNNNN.depth.png`` (uint16 millimetres, 0 and 65535 = invalid) beside
  ``frame-NNNNNN.pose.txt`` (4×4 camera→world, metres) and ``frame-NNNNNN.color.png``. The world is the
  first camera frame (x right, y down, z forward); ``gravity-direction.txt`` gives the world's down
  direction.
- ``tum``: TUM RGB-D: ``depth.txt`` (``timestamp filename``) or ``depth/<timestamp>.png`` (uint16,
  depth/5000 = metres) and ``groundtruth.txt`` (``t tx ty tz qx qy qz qw``), frames associated by the
  nearest groundtruth timestamp within a tolerance; frames farther from any pose are dropped and
  counted. Colour: ``rgb.txt`` or ``rgb/<timestamp>.png``, nearest in time.
- ``generic``: a folder of single-channel depth images (sorted by name, numerically when the names are
  numbers) and a trajectory file: TUM (8 columns; matched by timestamp when the image names are
  timestamps), ``tx ty tz qx qy qz qw`` (7), KITTI 3×4 (12) or 4×4 row-major (16), one pose per image.
  Colour: a folder of images paired with the depth images by order.

Cameras use the optical convention (x right, y down, z forward); poses are camera→world. The images
themselves are decoded by :mod:`stages.io.images`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import read_bytes
from .trajectory import associate_timestamps, read_pose_matrix, read_pose_table, read_tum_trajectory

#: per layout: (depth units per metre, (fx, fy, cx, cy) or None, up axis of the world)
LAYOUT_DEFAULTS = {
    "7scenes": (1000.0, (585.0, 585.0, 320.0, 240.0), "-y"),  # 7-Scenes depth camera; world = 1st camera
    "tum": (5000.0, (525.0, 525.0, 319.5, 239.5), "+z"),  # TUM's default (ROS) intrinsics; mocap world z up
    "generic": (1000.0, None, "-y"),
}

DEPTH_SUFFIXES = (".png", ".pgm", ".tif", ".tiff", ".exr")
COLOR_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".bmp")
#: colour intrinsics (fx, fy, cx, cy) per layout when not given; None = the depth camera's (registered)
COLOR_DEFAULTS = {"7scenes": (525.0, 525.0, 320.0, 240.0), "tum": None, "generic": None}


@dataclass(frozen=True)
class RgbdSequence:
    """The frames of a sequence: depth image paths and camera→world poses (world = the source's).

    Attributes
    ----------
    depth_paths : tuple of str
        The depth image of each frame.
    times : (F,) float64
        Timestamps, seconds, or frame numbers.
    positions : (F, 3) float64
        Camera centres, metres.
    rotations : (F, 3, 3) float64
        Camera→world rotations.
    pose_paths : tuple of str
        The files the poses (and the depth listing) came from.
    unmatched : int
        Depth frames dropped: no pose within the tolerance.
    """

    depth_paths: tuple[str, ...]
    times: np.ndarray  # (F,) s, or frame numbers
    positions: np.ndarray  # (F, 3) m
    rotations: np.ndarray  # (F, 3, 3) camera→world
    pose_paths: tuple[str, ...] = ()  # files the poses came from (for the cache fingerprint)
    unmatched: int = 0  # depth frames dropped: no pose within the tolerance


# -- depth frames and poses ------------------------------------------------------------------------


def _natural_key(path: Path) -> tuple:
    stem = path.name.split(".")[0]
    try:
        return (0, float(stem), path.name)
    except ValueError:
        return (1, 0.0, path.name)


def list_7scenes(anchor: str | Path, stride: int = 1) -> RgbdSequence:
    r"""List the frames of a 7-Scenes sequence folder: every ``frame-*.depth.png`` with its ``frame-*.pose.txt``.

    Parameters
    ----------
    anchor : str or Path
        The sequence folder, or any file in it.
    stride : int
        Keep every ``stride``-th frame.

    Returns
    -------
    RgbdSequence
        The frames; the frame number is the timestamp.

    Examples
    --------
    >>> import tempfile; seq = Path(tempfile.mkdtemp())
    >>> for k in (0, 1, 2):
    ...     _ = (seq / f"frame-{k:06d}.depth.png").write_bytes(b"")
    ...     _ = (seq / f"frame-{k:06d}.pose.txt").write_text(f"1 0 0 {k}\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    >>> frames = list_7scenes(seq, stride=2)
    >>> [Path(p).name for p in frames.depth_paths], frames.times.tolist(), frames.positions[:, 0].tolist()
    (['frame-000000.depth.png', 'frame-000002.depth.png'], [0.0, 2.0], [0.0, 2.0])
    """
    folder = Path(anchor) if Path(anchor).is_dir() else Path(anchor).parent
    depth = sorted(folder.glob("frame-*.depth.png"))
    if not depth:
        raise InputFileError(folder, "no 7-Scenes frames (frame-*.depth.png) in this folder")
    depth = depth[::stride]
    poses, numbers, pose_paths = [], [], []
    for d in depth:
        stem = d.name[: -len(".depth.png")]
        pose_path = d.with_name(stem + ".pose.txt")
        if not pose_path.is_file():
            raise InputFileError(pose_path, f"pose file missing for depth image {d.name}")
        poses.append(read_pose_matrix(pose_path))
        pose_paths.append(str(pose_path))
        try:
            numbers.append(float(stem.split("-", 1)[1]))
        except (IndexError, ValueError):
            numbers.append(float(len(numbers)))
    mats = np.stack(poses)
    return RgbdSequence(tuple(map(str, depth)), np.array(numbers), mats[:, :3, 3].copy(), mats[:, :3, :3].copy(),
                        tuple(pose_paths))


_LIST_LINE = re.compile(rb"(?m)^[ \t]*([^\s#][^\s]*)[ \t]+(\S+)")


def read_depth_list(path: str | Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    r"""Read a TUM image listing (``depth.txt``, ``rgb.txt``): ``timestamp filename`` per line, ``#`` comments.

    Parameters
    ----------
    path : str or Path
        The listing.

    Returns
    -------
    times : (N,) float64
        Timestamps, seconds.
    names : list of str
        The image file names, relative to the listing's folder.
    line_numbers : (N,) int
        The 1-based line of each entry.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "depth.txt"
    >>> _ = path.write_text("# timestamp filename\n1.50 depth/1.50.png\n1.53 depth/1.53.png\n")
    >>> times, names, lines = read_depth_list(path)
    >>> times.tolist(), names, lines.tolist()
    ([1.5, 1.53], ['depth/1.50.png', 'depth/1.53.png'], [2, 3])
    """
    data = read_bytes(path)
    matches = list(_LIST_LINE.finditer(data))
    if not matches:
        raise InputFileError(path, "no 'timestamp filename' lines found")
    line_of = np.cumsum(np.frombuffer(data, np.uint8) == 0x0A)
    lines = np.array([int(line_of[m.start()]) - (data[m.start():m.start() + 1] == b"\n") + 1 for m in matches])
    try:
        times = np.array([m.group(1) for m in matches], dtype=np.float64)
    except ValueError:
        for m, line in zip(matches, lines, strict=True):
            try:
                float(m.group(1))
            except ValueError:
                raise InputFileError(path, f"not a timestamp: {m.group(1).decode(errors='replace')!r}",
                                     int(line)) from None
        raise
    if not np.isfinite(times).all():
        raise InputFileError(path, "non-finite timestamp", int(lines[np.flatnonzero(~np.isfinite(times))[0]]))
    return times, [m.group(2).decode() for m in matches], lines


def _tum_depth_frames(groundtruth: Path, folder: Path, listing: Path) -> tuple[np.ndarray, list[Path]]:
    """The depth frames of a TUM sequence: from ``depth.txt``, else ``depth/<timestamp>.png``."""
    if listing.is_file():
        d_times, names, lines = read_depth_list(listing)
        paths = [folder / n for n in names]
        for p, line in zip(paths, lines, strict=True):
            if not p.is_file():
                raise InputFileError(listing, f"depth image {p.name} not found in {p.parent}", int(line))
        return d_times, paths
    paths = sorted((p for p in (folder / "depth").glob("*.png")), key=_natural_key)
    if not paths:
        raise InputFileError(groundtruth, "no depth.txt and no depth/*.png beside the groundtruth file")
    try:
        d_times = np.array([float(p.stem) for p in paths])
    except ValueError:
        raise InputFileError(folder / "depth", "image names must be timestamps (e.g. 1305031102.160407.png)"
                             ) from None
    return d_times, paths


def list_tum(groundtruth: str | Path, *, tolerance: float = 0.02, stride: int = 1) -> RgbdSequence:
    r"""List the frames of a TUM RGB-D sequence, each with the groundtruth pose nearest in time.

    Parameters
    ----------
    groundtruth : str or Path
        ``groundtruth.txt``, or the sequence folder that holds it; the depth frames come from
        ``depth.txt`` (or ``depth/*.png``) beside it.
    tolerance : float
        Largest ``|t_depth - t_pose|``, seconds; farther frames are dropped and counted.
    stride : int
        Keep every ``stride``-th matched frame.

    Returns
    -------
    RgbdSequence
        The matched frames (``unmatched``: how many were dropped).

    Examples
    --------
    >>> import tempfile; seq = Path(tempfile.mkdtemp()); (seq / "depth").mkdir()
    >>> for t in ("1.00", "2.00", "9.00"):
    ...     _ = (seq / "depth" / f"{t}.png").write_bytes(b"")
    >>> _ = (seq / "depth.txt").write_text("1.00 depth/1.00.png\n2.00 depth/2.00.png\n9.00 depth/9.00.png\n")
    >>> _ = (seq / "groundtruth.txt").write_text("1.01 0 0 0 0 0 0 1\n2.00 3 0 0 0 0 0 1\n")
    >>> frames = list_tum(seq)  # the frame at 9 s has no pose within 0.02 s
    >>> frames.times.tolist(), frames.positions[:, 0].tolist(), frames.unmatched
    ([1.0, 2.0], [0.0, 3.0], 1)
    """
    if Path(groundtruth).is_dir():
        groundtruth = Path(groundtruth) / "groundtruth.txt"
        if not groundtruth.is_file():
            raise InputFileError(groundtruth, "file not found (a TUM sequence folder holds groundtruth.txt)")
    folder = Path(groundtruth).parent
    listing = folder / "depth.txt"
    d_times, paths = _tum_depth_frames(Path(groundtruth), folder, listing)
    g_times, positions, rotations = read_tum_trajectory(groundtruth)
    nearest = associate_timestamps(d_times, g_times, tolerance)
    ok = nearest >= 0
    if not ok.any():
        raise InputFileError(groundtruth, f"no depth frame has a pose within {tolerance} s "
                                          f"(depth {d_times.min():.3f}..{d_times.max():.3f}, poses "
                                          f"{g_times.min():.3f}..{g_times.max():.3f})")
    idx = np.flatnonzero(ok)[::stride]
    pick = nearest[idx]
    return RgbdSequence(tuple(str(paths[i]) for i in idx), d_times[idx], positions[pick], rotations[pick],
                        (str(groundtruth), *([str(listing)] if listing.is_file() else [])),
                        unmatched=int((~ok).sum()))


def _generic_by_timestamp(trajectory: str | Path, folder: Path, paths: list[Path], times: np.ndarray | None,
                          positions: np.ndarray, rotations: np.ndarray, numeric: bool, tolerance: float,
                          stride: int) -> RgbdSequence:
    """Generic layout, images paired with the poses of a TUM trajectory by timestamp."""
    if times is None:
        raise InputFileError(trajectory, "association 'timestamp' needs a TUM trajectory (8 columns)")
    if not numeric:
        raise InputFileError(folder, "association 'timestamp' needs image names that are timestamps")
    d_times = np.array([_natural_key(p)[1] for p in paths])
    nearest = associate_timestamps(d_times, times, tolerance)
    ok = nearest >= 0
    if not ok.any():
        raise InputFileError(trajectory, f"no depth image has a pose within {tolerance} s")
    idx = np.flatnonzero(ok)[::stride]
    return RgbdSequence(tuple(str(paths[i]) for i in idx), d_times[idx], positions[nearest[idx]],
                        rotations[nearest[idx]], (str(trajectory),), unmatched=int((~ok).sum()))


def list_generic(trajectory: str | Path, *, depth_dir: str = "depth", association: str = "auto",
                 tolerance: float = 0.02, stride: int = 1) -> RgbdSequence:
    r"""List a folder of depth images paired with the poses of a trajectory.

    Parameters
    ----------
    trajectory : str or Path
        The trajectory file (:func:`~stages.io.trajectory.read_pose_table`).
    depth_dir : str
        The depth image folder, relative to the trajectory's folder.
    association : {"auto", "timestamp", "order"}
        Pair images and poses by timestamp (TUM trajectory and numeric image names) or by order
        (one pose per image); ``"auto"``: by timestamp when both allow it.
    tolerance : float
        Largest ``|t_depth - t_pose|`` by timestamp, seconds.
    stride : int
        Keep every ``stride``-th frame.

    Returns
    -------
    RgbdSequence
        The frames.

    Examples
    --------
    >>> import tempfile; seq = Path(tempfile.mkdtemp()); (seq / "depth").mkdir()
    >>> for name in ("b.png", "a.png"):
    ...     _ = (seq / "depth" / name).write_bytes(b"")
    >>> _ = (seq / "poses.txt").write_text("0 0 0 0 0 0 1\n5 0 0 0 0 0 1\n")  # tx ty tz qx qy qz qw, by order
    >>> frames = list_generic(seq / "poses.txt")
    >>> [Path(p).name for p in frames.depth_paths], frames.positions[:, 0].tolist()
    (['a.png', 'b.png'], [0.0, 5.0])
    """
    folder = Path(trajectory).parent / depth_dir
    if not folder.is_dir():
        raise InputFileError(folder, "depth image folder not found")
    paths = sorted((p for p in folder.iterdir() if p.suffix.lower() in DEPTH_SUFFIXES), key=_natural_key)
    if not paths:
        raise InputFileError(folder, f"no depth images ({', '.join(DEPTH_SUFFIXES)}) in this folder")
    times, positions, rotations = read_pose_table(trajectory)
    numeric = all(_natural_key(p)[0] == 0 for p in paths)
    if association == "auto":
        association = "timestamp" if times is not None and numeric else "order"
    if association == "timestamp":
        return _generic_by_timestamp(trajectory, folder, paths, times, positions, rotations, numeric, tolerance,
                                     stride)
    if len(paths) != len(positions):
        raise InputFileError(trajectory, f"has {len(positions)} poses for {len(paths)} depth images in {folder} "
                                         "(pairing by order needs one pose per image)")
    idx = np.arange(0, len(paths), stride)
    t = times if times is not None else np.arange(len(paths), dtype=np.float64)
    return RgbdSequence(tuple(str(paths[i]) for i in idx), t[idx], positions[idx], rotations[idx],
                        (str(trajectory),))


def list_sequence(layout: str, path: str | Path, *, depth_dir: str = "depth", association: str = "auto",
                  tolerance: float = 0.02, stride: int = 1) -> RgbdSequence:
    r"""List the frames of a sequence in ``layout``, every ``stride``-th.

    Parameters
    ----------
    layout : {"7scenes", "tum", "generic"}
        The sequence's layout (see the module docs).
    path : str or Path
        7scenes: the frames folder (or any file in it); tum: the sequence folder or its
        ``groundtruth.txt``; generic: the trajectory file.
    depth_dir, association : str
        Generic layout only (:func:`list_generic`).
    tolerance : float
        tum / generic: largest ``|t_depth - t_pose|``, seconds.
    stride : int
        Keep every ``stride``-th frame (>= 1).

    Returns
    -------
    RgbdSequence
        The frames.

    Examples
    --------
    >>> import tempfile; seq = Path(tempfile.mkdtemp())
    >>> _ = (seq / "frame-000000.depth.png").write_bytes(b"")
    >>> _ = (seq / "frame-000000.pose.txt").write_text("1 0 0 1\n0 1 0 2\n0 0 1 3\n0 0 0 1\n")
    >>> list_sequence("7scenes", seq).positions.tolist()
    [[1.0, 2.0, 3.0]]
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1 (got {stride})")
    if layout == "7scenes":
        return list_7scenes(path, stride)
    if layout == "tum":
        return list_tum(path, tolerance=tolerance, stride=stride)
    if layout == "generic":
        return list_generic(path, depth_dir=depth_dir, association=association, tolerance=tolerance, stride=stride)
    raise ValueError(f"unknown layout {layout!r} (expected '7scenes', 'tum' or 'generic')")

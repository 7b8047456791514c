"""Colour frames of an RGB-D sequence: which colour image goes with which depth frame (7-Scenes by
frame number, TUM by the nearest timestamp, generic by order).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .rgbd import COLOR_SUFFIXES, RgbdSequence, read_depth_list
from .trajectory import associate_timestamps

# -- colour frames ---------------------------------------------------------------------------------

def _color_7scenes(sequence: RgbdSequence) -> tuple[str, ...]:
    out = []
    for d in sequence.depth_paths:
        stem = d[: -len(".depth.png")] if d.endswith(".depth.png") else os.path.splitext(d)[0]
        for suffix in (".color.jpg", ".color.png"):
            if os.path.isfile(stem + suffix):
                out.append(stem + suffix)
                break
        else:
            raise InputFileError(stem + ".color.jpg", f"colour image missing for depth image {Path(d).name}")
    return tuple(out)


def _color_tum(sequence: RgbdSequence, path: str | Path, tolerance: float) -> tuple[str, ...]:
    folder = Path(path) if Path(path).is_dir() else Path(path).parent
    listing = folder / "rgb.txt"
    if listing.is_file():
        times, names, _ = read_depth_list(listing)
        paths = [str(folder / n) for n in names]
    else:
        found = sorted((folder / "rgb").glob("*.png"))
        if not found:
            raise InputFileError(folder, "no rgb.txt and no rgb/*.png: the colour images of the sequence")
        try:
            times = np.array([float(p.stem) for p in found])
        except ValueError:
            raise InputFileError(folder / "rgb", "image names must be timestamps") from None
        paths = [str(p) for p in found]
    nearest = associate_timestamps(sequence.times, np.asarray(times), tolerance)
    if (nearest < 0).any():
        k = int(np.flatnonzero(nearest < 0)[0])
        raise InputFileError(sequence.depth_paths[k], f"no colour image within {tolerance} s of this depth frame")
    return tuple(paths[i] for i in nearest)


def _color_generic(sequence: RgbdSequence, path: str | Path, color_dir: str) -> tuple[str, ...]:
    first = Path(sequence.pose_paths[0]) if sequence.pose_paths else Path(path)
    folder = first.parent / color_dir
    if not folder.is_dir():
        raise InputFileError(folder, "colour image folder not found (param 'color_dir')")
    paths = sorted(str(p) for p in folder.iterdir() if p.suffix.lower() in COLOR_SUFFIXES)
    if len(paths) < len(sequence.depth_paths):
        raise InputFileError(folder, f"has {len(paths)} colour images for {len(sequence.depth_paths)} depth images")
    return tuple(paths[: len(sequence.depth_paths)])


def list_color_frames(layout: str, sequence: RgbdSequence, path: str | Path, *, color_dir: str = "rgb",
                      tolerance: float = 0.02) -> tuple[str, ...]:
    r"""List the colour image of each depth frame of ``sequence``.

    ``7scenes``: ``frame-N.color.jpg`` (or ``.png``) beside ``frame-N.depth.png``. ``tum``: the image of
    ``rgb.txt`` (or ``rgb/<timestamp>.png``) nearest in time to the depth frame, within ``tolerance``
    seconds. ``generic``: the images of ``color_dir`` (beside the trajectory), sorted by name, paired with
    the depth images by order.

    Parameters
    ----------
    layout : {"7scenes", "tum", "generic"}
        The sequence's layout.
    sequence : RgbdSequence
        Its depth frames (:func:`list_sequence`).
    path : str or Path
        The sequence's ``path``, as given to :func:`list_sequence`.
    color_dir : str
        Generic layout: the colour image folder, relative to the trajectory's.
    tolerance : float
        tum: largest ``|t_depth - t_colour|``, seconds.

    Returns
    -------
    tuple of str
        One colour image per depth frame.

    Raises
    ------
    InputFileError
        Naming what is missing.

    Examples
    --------
    TUM: each depth frame takes the colour image nearest in time (1.01 → 1.00, 1.09 → 1.10):

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "rgb.txt").write_text("# colour images\n1.00 rgb/1.00.png\n1.10 rgb/1.10.png\n")
    ...     depth = (str(Path(d) / "depth" / "1.01.png"), str(Path(d) / "depth" / "1.09.png"))
    ...     seq = RgbdSequence(depth, np.array([1.01, 1.09]), np.zeros((2, 3)), np.repeat(np.eye(3)[None], 2, 0))
    ...     [Path(p).name for p in list_color_frames("tum", seq, d)]
    ['1.00.png', '1.10.png']
    """
    if layout == "7scenes":
        return _color_7scenes(sequence)
    if layout == "tum":
        return _color_tum(sequence, path, tolerance)
    if layout == "generic":
        return _color_generic(sequence, path, color_dir)
    raise ValueError(f"unknown layout {layout!r} (expected '7scenes', 'tum' or 'generic')")

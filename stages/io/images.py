"""Depth and colour images (OpenCV) and pinhole camera intrinsics files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import read_bytes, read_ragged_table


def imread_quiet(path: str | Path, flags: int) -> np.ndarray | None:
    r"""``cv2.imread`` with OpenCV's own logging silenced: a damaged image gives None, and no
    ``[ERROR:0@...] imread_`` lines on the process's stderr beside the one-line error.

    Parameters
    ----------
    path : str or Path
        The image.
    flags : int
        ``cv2.IMREAD_*`` flags.

    Returns
    -------
    ndarray or None
        The image, or None when OpenCV cannot read it.

    Examples
    --------
    >>> import cv2, tempfile; path = Path(tempfile.mkdtemp()) / "cut.pgm"
    >>> _ = path.write_bytes(b"P5\n20 10\n255\n\0")  # 1 of 200 pixels
    >>> imread_quiet(path, cv2.IMREAD_UNCHANGED) is None
    True
    """
    import cv2

    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        return cv2.imread(str(path), flags)
    finally:
        cv2.utils.logging.setLogLevel(level)


def read_depth_image(path: str | Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a single-channel depth image with OpenCV.

    Parameters
    ----------
    path : str or Path
        The image (16-bit PNG/PGM/TIFF, or a float TIFF/EXR).
    shape : (H, W), optional
        The size it must have (the first frame's), pixels.

    Returns
    -------
    (H, W) uint16 or float32
        The raw depth (float64 images become float32).

    Raises
    ------
    InputFileError
        Naming the file when it cannot be decoded, is not single-channel 16-bit or float, or its size
        differs from ``shape``.

    Examples
    --------
    >>> import cv2, tempfile; path = Path(tempfile.mkdtemp()) / "depth.png"
    >>> _ = cv2.imwrite(str(path), np.array([[0, 1000], [2500, 65535]], np.uint16))
    >>> depth = read_depth_image(path, shape=(2, 2))
    >>> depth.dtype, depth.tolist()
    (dtype('uint16'), [[0, 1000], [2500, 65535]])
    """
    import cv2

    image = imread_quiet(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputFileError(path, "cannot read the depth image (missing, not an image, or corrupt)")
    if image.ndim != 2:
        raise InputFileError(path, f"depth image has {image.shape[2]} channels; expected one "
                                   "(a 16-bit or float depth image, not a colour image)")
    if image.dtype == np.float64:
        image = image.astype(np.float32)
    if image.dtype not in (np.uint16, np.float32):
        raise InputFileError(path, f"depth image is {image.dtype}; expected 16-bit unsigned or float "
                                   "(an 8-bit image holds no depth)")
    if shape is not None and image.shape != tuple(shape):
        raise InputFileError(path, f"depth image is {image.shape[1]}x{image.shape[0]}, expected "
                                   f"{shape[1]}x{shape[0]} like the first frame and the intrinsics")
    return image


def read_gray(path: str | Path) -> np.ndarray:
    """Read a colour (or grey) image as 8-bit grey with OpenCV.

    Parameters
    ----------
    path : str or Path
        The image.

    Returns
    -------
    (H, W) uint8
        The grey image.

    Examples
    --------
    >>> import cv2, tempfile; path = Path(tempfile.mkdtemp()) / "rgb.png"
    >>> _ = cv2.imwrite(str(path), np.full((2, 3, 3), (255, 0, 0), np.uint8))  # pure blue (BGR)
    >>> read_gray(path).tolist()  # 0.114 * 255
    [[29, 29, 29], [29, 29, 29]]
    """
    import cv2

    image = imread_quiet(path, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputFileError(path, "cannot read the colour image (missing, not an image, or corrupt)")
    return image


def read_intrinsics(path: str | Path) -> tuple[float, float, float, float]:
    r"""Read pinhole intrinsics from an Open3D camera JSON, a 3×3 camera matrix as text, or ``fx fy cx cy``.

    Parameters
    ----------
    path : str or Path
        An Open3D camera JSON (``intrinsic_matrix``, column-major), a text 3×3 camera matrix
        (7-Scenes / tsdf-fusion ``camera-intrinsics.txt``) or the four numbers ``fx fy cx cy``.

    Returns
    -------
    fx, fy, cx, cy : float
        Focal lengths and principal point, pixels.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "camera-intrinsics.txt"
    >>> _ = path.write_text("585 0 320\n0 586 240\n0 0 1\n")
    >>> read_intrinsics(path)
    (585.0, 586.0, 320.0, 240.0)
    """
    path = Path(path)
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(read_bytes(path))
            k = np.asarray(data["intrinsic_matrix"], np.float64).reshape(3, 3).T  # stored column-major
        except (ValueError, KeyError, TypeError) as exc:
            raise InputFileError(path, f"not an Open3D camera JSON with a 9-number 'intrinsic_matrix' ({exc})"
                                 ) from None
    else:
        values, _, _ = read_ragged_table(path)
        if values.size == 4:
            k = np.array([[values[0], 0, values[2]], [0, values[1], values[3]], [0, 0, 1]])
        elif values.size == 9:
            k = values.reshape(3, 3)
        else:
            raise InputFileError(path, f"expected a 3x3 camera matrix (9 numbers) or 'fx fy cx cy', "
                                       f"found {values.size} numbers")
    fx, fy, cx, cy = float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    if not (np.isfinite([fx, fy, cx, cy]).all() and fx > 0 and fy > 0):
        raise InputFileError(path, f"invalid intrinsics fx={fx} fy={fy} cx={cx} cy={cy} (need fx, fy > 0)")
    return fx, fy, cx, cy

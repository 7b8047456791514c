"""Depth and colour images (OpenCV) and pinhole camera intrinsics files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import read_bytes, read_ragged_table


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
    """
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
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
    """
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputFileError(path, "cannot read the colour image (missing, not an image, or corrupt)")
    return image


def read_intrinsics(path: str | Path) -> tuple[float, float, float, float]:
    """Read pinhole intrinsics from an Open3D camera JSON, a 3×3 camera matrix as text, or ``fx fy cx cy``.

    Parameters
    ----------
    path : str or Path
        An Open3D camera JSON (``intrinsic_matrix``, column-major), a text 3×3 camera matrix
        (7-Scenes / tsdf-fusion ``camera-intrinsics.txt``) or the four numbers ``fx fy cx cy``.

    Returns
    -------
    fx, fy, cx, cy : float
        Focal lengths and principal point, pixels.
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

"""Read a published map picture (PNG, JPG, PGM; no YAML) into a ternary map, by grey level.

Published occupancy maps (the Radish ``*-corrected.png`` thumbnails, a figure of a paper) come as a bare
picture: no resolution, no origin. :func:`read_map_image` classifies each pixel by its grey level: dark is
occupied, light is free, the grey between is unknown. The defaults fit the Radish thumbnails (free white
255, unknown grey 230, walls dark; anti-aliased wall pixels in between) and map_server pictures (254 /
205 / 0) alike. Without a resolution the map's units are reference pixels (origin at the lower-left
corner, rows flipped as map_server does), and ``eval.compare`` with ``image_scale: search`` finds the scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid
from .images import imread_quiet

#: grey levels (0-255) at or below which a pixel is occupied, at or above which it is free
OCCUPIED_MAX, FREE_MIN = 191, 235


def grey_classes(grey: np.ndarray, *, occupied_max: int = OCCUPIED_MAX, free_min: int = FREE_MIN) -> np.ndarray:
    """FREE / OCCUPIED / UNKNOWN of 8-bit grey levels.

    Parameters
    ----------
    grey : (H, W) uint8
        Grey levels, 0 black … 255 white.
    occupied_max : int
        Grey levels ``<= occupied_max`` are occupied.
    free_min : int
        Grey levels ``>= free_min`` are free; the levels between are unknown.

    Returns
    -------
    (H, W) int8

    Examples
    --------
    >>> grey_classes(np.array([[0, 205, 230, 254]], np.uint8)).tolist()
    [[100, -1, -1, 0]]
    """
    if not 0 <= occupied_max < free_min <= 255:
        raise ValueError(f"grey levels must satisfy 0 <= occupied_max < free_min <= 255 (got occupied_max "
                         f"{occupied_max}, free_min {free_min})")
    cells = np.full(grey.shape, UNKNOWN, np.int8)
    cells[grey <= occupied_max] = OCCUPIED
    cells[grey >= free_min] = FREE
    return cells


def _grey(image: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """8-bit grey levels and the alpha channel (or None) of an image as ``cv2.imread`` returns it."""
    if image.dtype == np.uint16:
        image = np.rint(image / 257.0).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise ValueError(f"unsupported image sample type {image.dtype} (expected 8 or 16 bit)")
    if image.ndim == 2:
        return image, None
    alpha = image[:, :, 3] if image.shape[2] == 4 else None
    if image.shape[2] == 1:
        return image[:, :, 0], None
    import cv2  # (lazy: importing this module, to read its constants, stays light)

    return cv2.cvtColor(np.ascontiguousarray(image[:, :, :3]), cv2.COLOR_BGR2GRAY), alpha


def read_map_image(path: str | Path, *, occupied_max: int = OCCUPIED_MAX, free_min: int = FREE_MIN,
                   resolution: float | None = None, origin: tuple[float, float] = (0.0, 0.0)) -> TernaryGrid:
    """A map picture as a :class:`~stages.model.TernaryGrid` (classes by grey level, :func:`grey_classes`).

    Colour pictures are turned grey (``cv2.COLOR_BGR2GRAY``); 16-bit samples are scaled to 8 bits; a
    transparent pixel (alpha < 128) is unknown. Row 0 of the picture is the top of the map.

    Parameters
    ----------
    path : path
        PNG, JPG, PGM or any picture OpenCV reads.
    occupied_max, free_min : int
        The grey-level classes (:func:`grey_classes`).
    resolution : float, optional
        Map units per pixel; default 1 (the map's units are then reference pixels: scale unknown).
    origin : (float, float)
        Map-plane position of the lower-left corner of the picture, map units.

    Returns
    -------
    TernaryGrid
        With no trajectory.

    Raises
    ------
    InputFileError
        A file that is not a picture OpenCV reads, or an unsupported sample type.

    Examples
    --------
    >>> import cv2, tempfile; path = Path(tempfile.mkdtemp()) / "map.png"
    >>> _ = cv2.imwrite(str(path), np.array([[0, 255, 210], [255, 255, 255]], np.uint8))
    >>> grid = read_map_image(path, resolution=0.5)
    >>> grid.cells.tolist(), grid.geometry.resolution  # row 0: the bottom of the picture
    ([[0, 0, 0], [100, 0, -1]], 0.5)
    """
    if resolution is not None and not resolution > 0:
        raise ValueError(f"resolution must be > 0 (got {resolution})")
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such map image")
    import cv2

    image = imread_quiet(path, cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InputFileError(path, "cannot read the map image (not a PNG, JPG, PGM or other picture OpenCV reads)")
    try:
        grey, alpha = _grey(image)
    except ValueError as exc:
        raise InputFileError(path, str(exc)) from None
    cells = grey_classes(grey, occupied_max=occupied_max, free_min=free_min)
    if alpha is not None:
        cells[alpha < 128] = UNKNOWN
    cells = np.ascontiguousarray(cells[::-1])
    res = 1.0 if resolution is None else float(resolution)
    geometry = GridGeometry(float(origin[0]), float(origin[1]), res, cells.shape[1], cells.shape[0])
    p_free = np.where(cells == FREE, 1.0, np.where(cells == OCCUPIED, 0.0, np.nan)).astype(np.float32)
    return TernaryGrid(geometry, cells, p_free)

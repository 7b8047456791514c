"""PNG pictures of a map for people: the ternary cells in three greys, north up, with the trajectory on them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN, TernaryGrid
from .files import atomic_write_bytes

#: BGR colour of each ternary value in :func:`preview_image`
PREVIEW_COLOURS = {FREE: (255, 255, 255), UNKNOWN: (205, 205, 205), OCCUPIED: (0, 0, 0)}
#: BGR colour of the sensor trajectory, and of the dot at its start
TRAJECTORY_BGR = (40, 40, 220)
START_BGR = (40, 180, 40)


def _draw_trajectory(img: np.ndarray, ternary: TernaryGrid, upscale: int) -> None:
    """Draw ``ternary.frame_xy`` on ``img`` (row 0 = top, ``upscale`` pixels per cell), in place."""
    import cv2

    xy = ternary.frame_xy
    g = ternary.geometry
    px = (xy[:, 0] - g.origin_x) / g.resolution * upscale
    py = (g.height - (xy[:, 1] - g.origin_y) / g.resolution) * upscale
    pts = np.stack([px, py], axis=1)
    pts = np.rint(pts * 16).astype(np.int32)  # 4 fractional bits: sub-pixel lines
    thickness = max(1, upscale // 2)
    cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, TRAJECTORY_BGR, thickness, cv2.LINE_AA, shift=4)
    cv2.circle(img, tuple(int(v) for v in pts[0]), max(2, upscale) * 16, START_BGR, -1, cv2.LINE_AA, shift=4)


def preview_image(ternary: TernaryGrid, *, upscale: int = 1, draw_trajectory: bool = True,
                  colours: dict | None = None) -> np.ndarray:
    """Draw a BGR picture of the map (row 0 = top, north up) with the sensor trajectory on it.

    Parameters
    ----------
    ternary : TernaryGrid
        The map; its ``frame_xy`` is the trajectory.
    upscale : int
        Pixels per cell (nearest-neighbour enlargement).
    draw_trajectory : bool
        Draw the trajectory (:data:`TRAJECTORY_BGR`) and its start (:data:`START_BGR`) when there is one.
    colours : dict, optional
        BGR colour of each ternary value (default :data:`PREVIEW_COLOURS`).

    Returns
    -------
    (H * upscale, W * upscale, 3) uint8
        The picture, BGR.

    Examples
    --------
    >>> from stages.model import GridGeometry
    >>> cells = np.array([[FREE, OCCUPIED]], np.int8)
    >>> grid = TernaryGrid(GridGeometry(0, 0, 1, 2, 1), cells, np.zeros((1, 2), np.float32))
    >>> preview_image(grid, upscale=2).shape
    (2, 4, 3)
    """
    import cv2  # (lazy: importing stages.io stays light)

    colours = colours or PREVIEW_COLOURS
    cells = ternary.cells[::-1]
    img = np.zeros((*cells.shape, 3), np.uint8)
    for value, bgr in colours.items():
        img[cells == value] = bgr
    if upscale > 1:
        img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    if draw_trajectory and len(ternary.frame_xy):
        _draw_trajectory(img, ternary, upscale)
    return img


def png_bytes(image: np.ndarray) -> bytes:
    """Encode an image as PNG.

    Parameters
    ----------
    image : (H, W) or (H, W, 3 | 4) uint8 / uint16
        Grey, BGR or BGRA (OpenCV's channel order).

    Returns
    -------
    bytes
        The PNG file's content.

    Examples
    --------
    >>> import cv2
    >>> image = np.array([[0, 128, 255]], np.uint8)
    >>> data = png_bytes(image)
    >>> data[1:4], cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED).tolist()
    (b'PNG', [[0, 128, 255]])
    """
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("OpenCV could not encode the PNG")
    return buf.tobytes()


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an image as a PNG, atomically.

    Parameters
    ----------
    path : str or Path
        The file to write.
    image : (H, W) or (H, W, 3 | 4) uint8 / uint16
        Grey, BGR or BGRA.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import cv2, tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = write_png(Path(d) / "map.png", np.full((2, 3, 3), 205, np.uint8))
    ...     cv2.imread(str(path)).shape, int(cv2.imread(str(path))[1, 2, 0])
    ((2, 3, 3), 205)
    """
    return atomic_write_bytes(path, png_bytes(image))

"""Recovering obstacles at the borders of a ternary map: the source's Canny edges, or evidence-backed borders."""

from __future__ import annotations

import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN


def ternary_grey(cells: np.ndarray) -> np.ndarray:
    """Draw the source system's 8-bit picture of a ternary map: occupied 0, unknown 128, free 255.

    Parameters
    ----------
    cells : (H, W) int8
        A ternary map (0 / 100 / -1).

    Returns
    -------
    (H, W) uint8
        The grey levels.

    Examples
    --------
    >>> ternary_grey(np.array([[0, 100, -1]], np.int8)).tolist()
    [[255, 0, 128]]
    """
    grey = np.full(cells.shape, 128, np.uint8)
    grey[cells == FREE] = 255
    grey[cells == OCCUPIED] = 0
    return grey


def canny_boundary(cells: np.ndarray, *, low: float = 350.0) -> np.ndarray:
    """Find the cells ``cv2.Canny(grey, low, 2·low)`` marks on the ternary map's grey picture.

    The source's recovery of obstacles lost at free/unknown borders. With 350/700, free|occupied steps
    are strong edges and free|unknown steps weak ones that survive only through hysteresis.

    Parameters
    ----------
    cells : (H, W) int8
        A ternary map.
    low : float
        Canny's lower threshold (the upper is ``2 · low``), on the grey levels of :func:`ternary_grey`.

    Returns
    -------
    (H, W) bool
        The edge cells.

    Examples
    --------
    A free|occupied step is a strong edge (marked on the free cell beside it); a free|unknown step alone is weak
    and is dropped:

    >>> free_occ = np.array([[0, 0, 100]] * 3, np.int8)
    >>> canny_boundary(free_occ).astype(int).tolist()
    [[0, 1, 0], [0, 1, 0], [0, 1, 0]]
    >>> int(canny_boundary(np.array([[0, 0, -1]] * 3, np.int8)).sum())
    0
    """
    import cv2

    return cv2.Canny(ternary_grey(cells), low, 2 * low) > 0


def evidence_boundary(cells: np.ndarray, occupied_evidence: np.ndarray, *, radius: int = 2) -> np.ndarray:
    """Find the free cells on a free|unknown border that have occupied evidence within ``radius`` cells.

    Our alternative to Canny: only where the rays saw hits near the border (a sparse obstacle lost to
    the visit threshold or to thresholding) is the border closed; a border with no evidence nearby is
    just the end of what the sensor saw, and stays open. Unlike Canny it never touches the inside of
    the map, so it does not thicken obstacles on the free road or mark edges around free islands.

    Parameters
    ----------
    cells : (H, W) int8
        A ternary map.
    occupied_evidence : (H, W) bool
        Cells with occupied evidence (hits).
    radius : int
        How near a hit must be, in cells.

    Returns
    -------
    (H, W) bool
        The border cells to close.

    Examples
    --------
    The free column next to the unknown one is border; only its cell within one cell of the hit is closed:

    >>> cells = np.array([[0, 0, -1]] * 3, np.int8)
    >>> hits = np.zeros((3, 3), bool)
    >>> hits[0, 2] = True
    >>> evidence_boundary(cells, hits, radius=1).astype(int).tolist()
    [[0, 1, 0], [0, 0, 0], [0, 0, 0]]
    """
    import cv2

    free = cells == FREE
    unknown = (cells == UNKNOWN).astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    border = free & (cv2.dilate(unknown, cross) > 0)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    near_hit = cv2.dilate(np.asarray(occupied_evidence, np.uint8), disk) > 0
    return border & near_hit

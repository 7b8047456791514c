"""Lattices and resampling: put two ternary maps on one lattice (same resolution and origin), one frame.

Every transform is a 3 × 3 homogeneous matrix acting on map-plane points ``(x, y, 1)``, in the maps'
own units.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid

#: the most cells a common evaluation lattice may have
MAX_EVAL_CELLS = 60_000_000
_RANK = np.zeros(256, np.uint8)  # priority when several cells merge: occupied > free > unknown
_RANK[FREE], _RANK[OCCUPIED & 0xFF] = 1, 2
_FROM_RANK = np.array([UNKNOWN, FREE, OCCUPIED], np.int8)


def _apply(transform: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Map-plane points ``xy`` (N, 2) through the homogeneous 2D ``transform`` (3, 3)."""
    return xy @ transform[:2, :2].T + transform[:2, 2]


def _pixel_matrix(geometry: GridGeometry) -> np.ndarray:
    """Homogeneous map-plane point → continuous cell coordinates whose integers are cell centres."""
    r = geometry.resolution
    return np.array([[1 / r, 0, -geometry.origin_x / r - 0.5], [0, 1 / r, -geometry.origin_y / r - 0.5],
                     [0, 0, 1.0]])


def transform_scale(transform: np.ndarray) -> float:
    """The scale of a 2D similarity / affine (``sqrt |det A|``).

    Parameters
    ----------
    transform : (3, 3) float
        Homogeneous map-plane transform.

    Returns
    -------
    float
        The factor lengths are multiplied by (dimensionless).

    >>> transform_scale(np.diag([2.0, 2.0, 1.0]))
    2.0
    """
    return float(math.sqrt(abs(np.linalg.det(transform[:2, :2]))))


def lattice_covering(lo: np.ndarray, hi: np.ndarray, resolution: float, *, anchor: tuple[float, float] = (0.0, 0.0)
                     ) -> GridGeometry:
    """The smallest grid of cells ``resolution`` wide, on the lattice through ``anchor``, covering ``[lo, hi]``.

    Parameters
    ----------
    lo, hi : (2,) float
        Corners of the box to cover, map units.
    resolution : float
        Cell size, map units per cell.
    anchor : (float, float)
        A lattice point (a cell corner), map units.

    Returns
    -------
    GridGeometry

    Raises
    ------
    ValueError
        If the grid would have more than :data:`MAX_EVAL_CELLS` cells.

    >>> g = lattice_covering(np.array([0.1, 0.1]), np.array([0.9, 0.4]), 0.5)
    >>> (g.origin_x, g.origin_y, g.width, g.height)
    (0.0, 0.0, 2, 1)
    """
    ax, ay = anchor
    kx0 = math.floor((lo[0] - ax) / resolution + 1e-9)
    ky0 = math.floor((lo[1] - ay) / resolution + 1e-9)
    kx1 = max(kx0 + 1, math.ceil((hi[0] - ax) / resolution - 1e-9))
    ky1 = max(ky0 + 1, math.ceil((hi[1] - ay) / resolution - 1e-9))
    width, height = kx1 - kx0, ky1 - ky0
    if width * height > MAX_EVAL_CELLS:
        raise ValueError(f"the common lattice would be {width} x {height} cells at resolution {resolution:g} "
                         f"(max {MAX_EVAL_CELLS:.3g}): the maps are far apart or of very different units")
    return GridGeometry(ax + kx0 * resolution, ay + ky0 * resolution, float(resolution), int(width), int(height))


def known_bounds(cells: np.ndarray, geometry: GridGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Map-plane corners ``(lo, hi)`` of the box of the known cells.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN on ``geometry``.
    geometry : GridGeometry

    Returns
    -------
    lo, hi : (2,) float64
        Lower-left and upper-right corners, map units.

    Raises
    ------
    ValueError
        If no cell is known.

    Examples
    --------
    Two known cells, (1, 1) and (2, 1), of a 0.5-unit grid at (1, 2):

    >>> cells = np.array([[-1, -1, -1], [-1, 0, 100], [-1, -1, -1]], np.int8)
    >>> lo, hi = known_bounds(cells, GridGeometry(1.0, 2.0, 0.5, 3, 3))
    >>> lo.tolist(), hi.tolist()
    ([1.5, 2.5], [2.5, 3.0])
    """
    iy, ix = np.nonzero(cells != UNKNOWN)
    if ix.size == 0:
        raise ValueError("no known cells")
    r = geometry.resolution
    lo = np.array([geometry.origin_x + ix.min() * r, geometry.origin_y + iy.min() * r])
    hi = np.array([geometry.origin_x + (ix.max() + 1) * r, geometry.origin_y + (iy.max() + 1) * r])
    return lo, hi


def resample_cells(cells: np.ndarray, geometry: GridGeometry, target: GridGeometry, *,
                   transform: np.ndarray | None = None) -> np.ndarray:
    """Resample a ternary map onto another lattice, optionally through a 2D similarity / affine.

    Each target cell takes the class of the source cell under its centre (nearest neighbour). When the
    target cells are larger than the (transformed) source cells, a target cell also takes the strongest
    class of the source cells whose centres fall in it, in the order occupied > free > unknown, so that
    a one-cell wall survives down-sampling.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN on ``geometry``.
    geometry, target : GridGeometry
        Source and target lattices (any resolutions and origins).
    transform : (3, 3) float, optional
        Source map-plane point → target map-plane point (identity when None), units of each map.

    Returns
    -------
    (target.height, target.width) int8
        Cells outside the source are UNKNOWN.

    Examples
    --------
    Halving the resolution keeps the one-cell wall (occupied > free); a shift by one cell moves the cells:

    >>> resample_cells(np.array([[0, 100, 0, 0]], np.int8), GridGeometry(0, 0, 0.5, 4, 1),
    ...                GridGeometry(0, 0, 1.0, 2, 1)).tolist()
    [[100, 0]]
    >>> shift = np.array([[1.0, 0, 1], [0, 1, 0], [0, 0, 1]])
    >>> resample_cells(np.array([[0, 100]], np.int8), GridGeometry(0, 0, 1, 2, 1), GridGeometry(0, 0, 1, 3, 1),
    ...                transform=shift).tolist()
    [[-1, 0, 100]]
    """
    transform = np.eye(3) if transform is None else np.asarray(transform, np.float64)
    rank = _RANK[cells.view(np.uint8)]
    # target cell coordinates → source cell coordinates, for warpAffine's inverse map
    to_source = _pixel_matrix(geometry) @ np.linalg.inv(transform) @ np.linalg.inv(_pixel_matrix(target))
    out = cv2.warpAffine(rank, to_source[:2], (target.width, target.height),
                         flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)
    if geometry.resolution * transform_scale(transform) < target.resolution * (1 - 1e-9):
        _merge_down(out, rank, geometry, target, transform)
    return _FROM_RANK[out]


def _merge_down(out: np.ndarray, rank: np.ndarray, geometry: GridGeometry, target: GridGeometry,
                transform: np.ndarray) -> None:
    """Raise each target cell of ``out`` (ranks) to the strongest rank of the source cells whose centres
    fall in it (down-sampling).
    """
    for value in (1, 2):  # free first, then occupied over it
        iy, ix = np.nonzero(rank == value)
        if ix.size == 0:
            continue
        centres = geometry.cell_centres(np.stack([ix, iy], axis=1))
        tc = target.cell_of(_apply(transform, centres))
        keep = target.inside(tc)
        tx, ty = tc[keep, 0], tc[keep, 1]
        out[ty, tx] = np.maximum(out[ty, tx], value)


def axis_aligned(grid: TernaryGrid) -> TernaryGrid:
    """A map whose lattice is rotated (``geometry.yaw`` != 0) resampled onto the axis-aligned lattice covering it.

    The lattice turns by ``yaw`` about its origin (a map_server YAML's ``origin[2]``, which Nav2 keeps as
    the map's orientation). A map with yaw 0 is returned as it is.

    Parameters
    ----------
    grid : TernaryGrid

    Returns
    -------
    TernaryGrid
        On an axis-aligned lattice anchored at the origin; ``p_free`` is 1 / 0 / NaN by class.

    Examples
    --------
    A 2 × 1 lattice turned by 90° about its origin becomes a 1 × 2 column left of it:

    >>> turned = TernaryGrid(GridGeometry(0.0, 0.0, 1.0, 2, 1, yaw=math.pi / 2), np.array([[0, 100]], np.int8),
    ...                      np.zeros((1, 2), np.float32))
    >>> grid = axis_aligned(turned)
    >>> (grid.geometry.origin_x, grid.geometry.width, grid.geometry.height), grid.cells.tolist()
    ((-1.0, 1, 2), [[0], [100]])
    """
    import dataclasses

    g = grid.geometry
    if abs(g.yaw) <= 1e-12:
        return grid
    ox, oy, c, s = g.origin_x, g.origin_y, math.cos(g.yaw), math.sin(g.yaw)
    rotate = np.array([[c, -s, ox - (c * ox - s * oy)], [s, c, oy - (s * ox + c * oy)], [0, 0, 1.0]])
    w, h = g.width * g.resolution, g.height * g.resolution
    corners = _apply(rotate, np.array([[ox, oy], [ox + w, oy], [ox, oy + h], [ox + w, oy + h]]))
    target = lattice_covering(corners.min(axis=0), corners.max(axis=0), g.resolution, anchor=(ox, oy))
    cells = resample_cells(grid.cells, dataclasses.replace(g, yaw=0.0), target, transform=rotate)
    p_free = np.where(cells == UNKNOWN, np.nan, np.where(cells == OCCUPIED, 0.0, 1.0)).astype(np.float32)
    return dataclasses.replace(grid, geometry=target, cells=cells, p_free=p_free)

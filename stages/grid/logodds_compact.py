"""The compact log-odds grid: 2 bytes a cell, for the models whose cells can reach at most 255 values.

With clamping, the log-odds a cell can reach from ``l0`` by the updates ``l ← clamp(l + l_occ − l0)`` and
``l ← clamp(l + l_free − l0)`` form a set that is often small: the default model (+1 / −1, clamp −2 /
3.5) reaches the 12 multiples of 0.5 in [−2, 3.5]. :func:`logodds_table` finds that set with the
kernel's own float64 operations (so the values are exactly the float64 kernel's, bit for bit) and the
tables of the next value after each kind of update; a :class:`CompactGrid` then keeps per cell one byte
of value index and one byte of frame stamp (:mod:`stages.grid._logodds_compact`), a quarter of the
packed float32 grid's memory traffic. A model whose steps are not dyadic (``l_free = −0.4``) reaches
more than 100 000 distinct float64 values (their roundings differ by path) and keeps the packed grids
of :func:`stages.grid.new_state`.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import GridGeometry
from ._logodds_compact import compact_band, compact_bands
from ._logodds_rays import frame_flags
from .logodds_state import _band_bounds, _checked_beams

#: value indices of a compact cell: 0 means never updated (value ``l0``)
MAX_INDICES = 256


def logodds_table(l0: float, l_occ: float, l_free: float, l_min: float, l_max: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Find every log-odds value a cell can reach, and the value after each kind of update.

    The values are found breadth-first from ``l0`` with the float64 kernel's operations
    (``clamp(l + (l_occ − l0))``, ``clamp(l + (l_free − l0))``); index 0 stands for a cell never updated
    (value ``l0``) and moves as index 1 (``l0`` once updated) does.

    Parameters
    ----------
    l0, l_occ, l_free : float
        The prior and the model's log-odds at a return and on the way to it.
    l_min, l_max : float
        Clamping bounds.

    Returns
    -------
    (values, occ_next, free_next) or None
        ``values`` (float64) the log-odds of each index, ``occ_next`` / ``free_next`` (uint16, 256
        entries) the index after an occupied / free update; None when more than 255 values are reachable.

    Examples
    --------
    >>> values, occ_next, free_next = logodds_table(0.0, 1.0, -1.0, -2.0, 3.5)
    >>> len(values), float(values[occ_next[0]]), float(values[free_next[free_next[free_next[0]]]])
    (13, 1.0, -2.0)
    >>> logodds_table(0.0, 1.0, -0.4, -2.0, 3.5) is None
    True
    """
    deltas = (float(l_occ - l0), float(l_free - l0))
    lo, hi = float(l_min), float(l_max)
    values = [float(l0), float(l0)]
    index = {(float(l0), math.copysign(1.0, l0)): 1}
    tables = (np.zeros(MAX_INDICES, np.uint16), np.zeros(MAX_INDICES, np.uint16))
    i = 1
    while i < len(values):
        for delta, table in zip(deltas, tables, strict=True):
            x = values[i] + delta
            x = lo if x < lo else (hi if x > hi else x)
            key = (x, math.copysign(1.0, x))
            if key not in index:
                if len(values) == MAX_INDICES:
                    return None
                index[key] = len(values)
                values.append(x)
            table[i] = index[key]
        i += 1
    for table in tables:
        table[0] = table[1]
    return np.array(values, np.float64), tables[0], tables[1]


class CompactGrid:
    """A log-odds grid of 2 bytes a cell (a value index and a frame stamp), for :func:`cast_logodds_compact`.

    Parameters
    ----------
    geometry : GridGeometry
        The grid.
    table : tuple
        The model's :func:`logodds_table`.

    Attributes
    ----------
    cells : (H, W) uint16
        Per cell: value index (low byte; 0: never updated) and stamp (high byte).
    cast : (H, W) int32
        Kept for compatibility (made on first use, all -1): the kernel no longer needs it (see
        :func:`stages.grid.cast_logodds`).

    Examples
    --------
    >>> grid = CompactGrid(GridGeometry(0.0, 0.0, 1.0, 2, 1), logodds_table(0.5, 1.5, -0.5, -1.0, 2.0))
    >>> grid.logodds().tolist(), grid.observed().tolist()
    ([[0.5, 0.5]], [[False, False]])
    """

    def __init__(self, geometry: GridGeometry, table: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        self.values, self.occ_next, self.free_next = table
        self.cells = np.zeros(geometry.shape, np.uint16)
        self._cast: np.ndarray | None = None

    @property
    def cast(self) -> np.ndarray:
        """The former traced-beam stamp, (H, W) int32 (unused by the kernel)."""
        if self._cast is None:
            self._cast = np.full(self.cells.shape, -1, np.int32)
        return self._cast

    def logodds(self) -> np.ndarray:
        """The log-odds of every cell, (H, W) float64 (``l0`` where never updated)."""
        return self.values[self.cells & 0xFF]

    def observed(self) -> np.ndarray:
        """The cells some frame updated, (H, W) bool."""
        return (self.cells & 0xFF) != 0


def cast_logodds_compact(origin_cells: np.ndarray, indptr: np.ndarray, end_cells: np.ndarray,
                         end_kind: np.ndarray, grid: CompactGrid, *, frame_offset: int = 0,
                         half_alpha_cells: float = 1.0, threads: int | None = 1, rows: tuple[int, int] | None = None,
                         cast: np.ndarray | None = None) -> tuple[int, int]:
    """Ray-cast frames of beams into a :class:`CompactGrid` (updated in place), as :func:`~stages.grid.cast_logodds`.

    The same beams, cells and updates, frame by frame, as :func:`~stages.grid.cast_logodds` with the
    grid's model; the values are the float64 ones exactly. Frames must be cast in order, each once:
    ``frame_offset`` is the index of frame 0 among all frames cast into this grid.

    Parameters
    ----------
    origin_cells, indptr, end_cells, end_kind : np.ndarray
        The frames' beams, as :func:`~stages.grid.cast_logodds`.
    grid : CompactGrid
        The grid, modified in place.
    frame_offset : int
        Index of frame 0 among all frames cast into this grid.
    half_alpha_cells : float
        Half the obstacle thickness α, in cells.
    threads : int, optional
        Row bands cast in parallel (None: :func:`~stages.grid.default_threads`).
    rows : (int, int), optional
        Update only the rows ``[lo, hi)``, as :func:`~stages.grid.cast_logodds`.
    cast : (H, W) int32, optional
        Kept for compatibility and checked, no longer used (identical beams are found per call).

    Returns
    -------
    n_occupied, n_free : int
        Number of occupied and free updates made.

    Examples
    --------
    >>> grid = CompactGrid(GridGeometry(0.0, 0.0, 1.0, 4, 1), logodds_table(0.0, 1.0, -1.0, -2.0, 3.5))
    >>> cast_logodds_compact(np.array([[0, 0]]), np.array([0, 1]), np.array([[2, 0]]), np.array([0], np.uint8), grid,
    ...                      half_alpha_cells=0.0), grid.logodds().tolist(), grid.observed().tolist()
    ((1, 2), [[-1.0, -1.0, 1.0, 0.0]], [[True, True, True, False]])
    """
    origin_cells, indptr, end_cells, end_kind = _checked_beams(origin_cells, indptr, end_cells, end_kind)
    height, width = grid.cells.shape
    if cast is not None and not (cast.dtype == np.int32 and cast.shape == grid.cells.shape):
        raise ValueError("cast must be an int32 grid of the shape of the compact grid")
    bounds = _band_bounds(origin_cells, indptr, end_cells, rows, height, threads)
    flags = frame_flags(indptr, end_cells, end_kind, width, height)
    args = (origin_cells, indptr, end_cells, end_kind, flags, grid.cells.reshape(-1), grid.occ_next, grid.free_next,
            width, height)
    if len(bounds) == 2:
        n_occ, n_free = compact_band(*args, bounds[0], bounds[1], int(frame_offset), float(half_alpha_cells))
    else:
        n_occ, n_free = compact_bands(*args, bounds, int(frame_offset), float(half_alpha_cells))
    return int(n_occ), int(n_free)

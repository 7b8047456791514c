"""The log-odds kernel's state: the grids (:func:`new_state`, separate or packed), the float32 exactness
test (:func:`exact_in_float32`), the kernel's flat view of a state and the row bands of its threads.
"""

from __future__ import annotations

import numpy as np

from ..model import GridGeometry


def new_state(geometry: GridGeometry, l0: float, *, layout: str = "separate"
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Make a fresh kernel state: log-odds (all ``l0``), the per-cell update stamp, the traced-beam stamp.

    Parameters
    ----------
    geometry : GridGeometry
        The grid.
    l0 : float
        The prior log-odds.
    layout : {"separate", "packed32", "packed64"}
        ``separate``: a float64 log-odds grid and an int32 stamp grid. ``packed32`` / ``packed64``: one
        buffer of (value, stamp) pairs, float32 + int32 (8 bytes a cell) or float64 + int64 (16), so that
        a cell's value and stamp share a cache line; the two grids returned are strided views of it.

    Returns
    -------
    logodds : (H, W) float64 or float32
        All ``l0``.
    stamp : (H, W) int32 or int64
        All -1.
    cast : (H, W) int32
        All -1.

    Examples
    --------
    >>> logodds, stamp, cast = new_state(GridGeometry(0.0, 0.0, 1.0, 2, 1), 0.5)
    >>> logodds.tolist(), stamp.tolist()
    ([[0.5, 0.5]], [[-1, -1]])
    >>> logodds, stamp, _ = new_state(GridGeometry(0.0, 0.0, 1.0, 2, 1), 0.5, layout="packed32")
    >>> logodds.dtype, stamp.dtype, logodds.tolist(), stamp.tolist()
    (dtype('float32'), dtype('int32'), [[0.5, 0.5]], [[-1, -1]])
    """
    shape = geometry.shape
    cast = np.full(shape, -1, np.int32)
    if layout == "separate":
        return np.full(shape, l0, np.float64), np.full(shape, -1, np.int32), cast
    if layout not in PACKED:
        raise ValueError(f"layout must be 'separate', 'packed32' or 'packed64' (got {layout!r})")
    value_type, stamp_type = PACKED[layout]
    buffer = np.empty((*shape, 2), value_type)
    buffer[..., 0] = l0
    buffer.view(stamp_type)[..., 1] = -1
    return buffer[..., 0], buffer.view(stamp_type)[..., 1], cast


#: the packed layouts: value and stamp types
PACKED = {"packed32": (np.float32, np.int32), "packed64": (np.float64, np.int64)}


def exact_in_float32(l0: float, l_occ: float, l_free: float, l_min: float, l_max: float) -> bool:
    """Whether float32 accumulation gives exactly the float64 values (so the same map, bit for bit).

    True when the prior, both updates and both bounds are multiples of one power of two ``2^-k`` (k <= 20)
    and every sum ``value + update`` (``|value| <= max(|l_min|, |l_max|)``) stays below ``2^24 · 2^-k``:
    then every value either type can reach is exactly representable in both, each add is exact in both, and
    the clamps decide alike. The default model (±1, clamp -2 / 3.5) is exact; -0.4 (not dyadic) is not.

    Parameters
    ----------
    l0, l_occ, l_free, l_min, l_max : float
        The model (as :func:`cast_logodds`).

    Returns
    -------
    bool

    Examples
    --------
    >>> exact_in_float32(0.0, 1.0, -1.0, -2.0, 3.5), exact_in_float32(0.0, 1.0, -0.4, -2.0, 3.5)
    (True, False)
    """
    values = [l0, l_occ - l0, l_free - l0, l_min, l_max]
    bound = max(abs(l_min), abs(l_max), abs(l0)) + max(abs(l_occ - l0), abs(l_free - l0))
    for k in range(21):
        scale = 2.0 ** k
        if all(float(v * scale).is_integer() for v in values):
            return bound * scale < 2.0 ** 24
    return False


def _flat_state(logodds: np.ndarray, stamp: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The kernel's view of a state: value buffer, stamp buffer, stamp offset and cell stride."""
    if logodds.shape != stamp.shape or logodds.ndim != 2 or logodds.dtype.kind != "f" or stamp.dtype.kind != "i":
        raise ValueError("logodds (float) and stamp (int) must be grids of one shape")
    if logodds.flags.c_contiguous and stamp.flags.c_contiguous:
        return logodds.reshape(-1), stamp.reshape(-1), 0, 1
    size = logodds.dtype.itemsize
    row = 2 * size * logodds.shape[1]
    if not (stamp.dtype.itemsize == size and logodds.strides == stamp.strides == (row, 2 * size)
            and stamp.ctypes.data == logodds.ctypes.data + size):
        raise ValueError("logodds and stamp must be contiguous grids or the two halves of new_state's packed buffer")
    flat = np.lib.stride_tricks.as_strided(logodds, (logodds.size * 2,), (size,))
    return flat, flat.view(stamp.dtype), 1, 2


def _checked_beams(origin_cells, indptr, end_cells, end_kind) -> tuple[np.ndarray, ...]:
    """The beams as the kernel's contiguous arrays, their lengths checked."""
    origin_cells = np.ascontiguousarray(origin_cells, np.int64).reshape(-1, 2)
    end_cells = np.ascontiguousarray(end_cells, np.int64).reshape(-1, 2)
    end_kind = np.ascontiguousarray(end_kind, np.uint8)
    indptr = np.ascontiguousarray(indptr, np.int64)
    if len(indptr) != len(origin_cells) + 1 or indptr[-1] != len(end_cells) or len(end_kind) != len(end_cells):
        raise ValueError("indptr does not match origin_cells / end_cells / end_kind")
    return origin_cells, indptr, end_cells, end_kind


def _band_bounds(origin_cells: np.ndarray, indptr: np.ndarray, end_cells: np.ndarray,
                 rows: tuple[int, int] | None, height: int, threads: int | None) -> np.ndarray:
    """The row bands of ``threads`` threads (None: the default) over ``rows`` (None: all); one band: ``[lo, hi]``."""
    from .counters import default_threads

    lo, hi = (0, height) if rows is None else (max(0, int(rows[0])), min(height, int(rows[1])))
    n_bands = default_threads() if threads is None else max(1, int(threads))
    if n_bands > 1 and len(end_cells) and hi - lo > n_bands:
        return _row_bands(origin_cells, indptr, end_cells, lo, hi, n_bands)
    return np.array([lo, hi], np.int64)


def _row_bands(origin_cells: np.ndarray, indptr: np.ndarray, end_cells: np.ndarray, row_lo: int, row_hi: int,
               n: int) -> np.ndarray:
    """Split the rows into ``n`` bands of about equal work: each beam's cells spread evenly over its rows.

    The work per row is summed in one compiled pass (:func:`~stages.grid._logodds_rays.row_work`): on
    W1's million beams the NumPy version's temporaries took a fifth of a second, serial, before the threads.
    """
    from ._logodds_rays import row_work

    height = row_hi - row_lo
    per_row = row_work(np.ascontiguousarray(origin_cells, np.int64).reshape(-1, 2),
                       np.ascontiguousarray(indptr, np.int64),
                       np.ascontiguousarray(end_cells, np.int64).reshape(-1, 2), int(row_lo), int(row_hi))
    work = np.cumsum(per_row)
    cuts = np.searchsorted(work, work[-1] * np.arange(1, n) / n) if work[-1] > 0 else np.arange(1, n) * height // n
    return row_lo + np.concatenate([[0], np.maximum.accumulate(cuts), [height]]).astype(np.int64)

"""From counters to a map: the probability that a cell is free, and the ternary map cut from it."""

from __future__ import annotations

import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN


def free_probability(visit: np.ndarray, occupied: np.ndarray, *, visit_thresh: int = 0) -> np.ndarray:
    """Compute ``p_free = 1 - occupied / visit`` where ``visit > visit_thresh``, NaN (unknown) elsewhere.

    Cells that rays only crossed (visited, never hit) get ``p_free = 1``: they are free, not unknown.

    Parameters
    ----------
    visit, occupied : (H, W) array
        Counters (votes) of one shape, as :class:`~stages.model.CounterGrid` holds them (int32, or
        float32 once smoothed).
    visit_thresh : int
        Cells with ``visit <= visit_thresh`` stay unknown; >= 0.

    Returns
    -------
    (H, W) float32
        ``p_free`` in [0, 1], NaN where unknown.

    Examples
    --------
    >>> free_probability(np.array([[0, 4, 4]]), np.array([[0, 0, 1]]))
    array([[ nan, 1.  , 0.75]], dtype=float32)
    """
    visit = np.asarray(visit)
    occupied = np.asarray(occupied)
    if visit.shape != occupied.shape:
        raise ValueError(f"visit {visit.shape} and occupied {occupied.shape} differ in shape")
    if visit_thresh < 0:
        raise ValueError(f"visit_thresh must be >= 0 (got {visit_thresh})")
    known = visit > visit_thresh
    p_free = np.full(visit.shape, np.nan, np.float32)
    p_free[known] = 1.0 - occupied[known].astype(np.float64) / visit[known]
    return np.clip(p_free, 0.0, 1.0, out=p_free, where=known)


def ternary_from_p_free(p_free: np.ndarray, *, free_thresh: float = 0.55, occupied_thresh: float = 0.50
                        ) -> np.ndarray:
    """Cut ``p_free`` into :data:`FREE`, :data:`OCCUPIED` and :data:`UNKNOWN`.

    Free where ``p ≥ free_thresh``, occupied where ``p < occupied_thresh``, unknown in between or NaN.

    Parameters
    ----------
    p_free : (H, W) float
        The probability that each cell is free (NaN = unknown).
    free_thresh, occupied_thresh : float
        Thresholds on ``p_free``, ``0 <= occupied_thresh < free_thresh <= 1``.

    Returns
    -------
    (H, W) int8
        0 (free), 100 (occupied) or -1 (unknown), as nav_msgs/OccupancyGrid.

    Examples
    --------
    >>> ternary_from_p_free(np.array([[1.0, 0.52, 0.1, np.nan]])).tolist()
    [[0, -1, 100, -1]]
    """
    if not 0.0 <= occupied_thresh < free_thresh <= 1.0:
        raise ValueError(f"need 0 <= occupied_thresh < free_thresh <= 1 on p_free "
                         f"(got occupied_thresh={occupied_thresh}, free_thresh={free_thresh})")
    cells = np.full(p_free.shape, UNKNOWN, np.int8)
    with np.errstate(invalid="ignore"):
        cells[p_free >= free_thresh] = FREE
        cells[p_free < occupied_thresh] = OCCUPIED
    return cells

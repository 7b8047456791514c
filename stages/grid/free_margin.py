"""Free margin: a sparse map does not call a cell free next to its obstacle evidence.

A sparse feature map (ORB keypoints, a few per obstacle cell at most) samples an obstacle's surface a few
cells apart: between two keypoints of a kitchen island's top, around a table leg, along the foot of a wall,
the cells are part of the obstacle but hold no point, while rays to points farther on pass over or beside
them and give them visits. A cell whose point fell in the neighbouring cell is also the discretisation's
error: a surface at a cell boundary. So, within ``margin`` of a cell with an occupied vote, a cell with no
occupied vote of its own gets no free evidence: its visits are dropped and it stays unknown, which a robot
treats as "do not drive" (a planner inflates obstacles by its radius anyway, so it loses little).
"""

from __future__ import annotations

import numpy as np


def drop_free_near_obstacles(visit: np.ndarray, occupied: np.ndarray, margin_cells: float
                             ) -> tuple[np.ndarray, int]:
    """Counters with no free evidence within ``margin_cells`` of a cell with an occupied vote.

    Parameters
    ----------
    visit, occupied : (H, W) array
        Counters, as :class:`~stages.model.CounterGrid` holds them.
    margin_cells : float
        The margin in cells: a cell whose centre lies within this Euclidean distance of the centre of a
        cell with ``occupied > 0``, and that has ``occupied == 0`` itself, gets ``visit = 0`` (unknown).
        0: nothing changes.

    Returns
    -------
    visit : (H, W) array
        A copy of ``visit`` (the same dtype) with those cells' visits dropped.
    dropped : int
        Cells that had visits and lost them.

    Examples
    --------
    One obstacle vote in the middle of a 1 × 5 row of visited cells, a margin of 1 cell:

    >>> visit, dropped = drop_free_near_obstacles(np.array([[3, 3, 3, 3, 3]]), np.array([[0, 0, 1, 0, 0]]), 1.0)
    >>> visit.tolist(), dropped
    ([[3, 0, 3, 0, 3]], 2)
    """
    import cv2

    visit = np.asarray(visit)
    occupied = np.asarray(occupied)
    if visit.shape != occupied.shape:
        raise ValueError(f"visit {visit.shape} and occupied {occupied.shape} differ in shape")
    if not margin_cells >= 0:
        raise ValueError(f"margin_cells must be >= 0 (got {margin_cells})")
    out = visit.copy()
    votes = occupied > 0
    if margin_cells == 0 or not votes.any():
        return out, 0
    # exact Euclidean distance (cells) from each cell's centre to the nearest vote's centre
    distance = cv2.distanceTransform(np.where(votes, 0, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    drop = (distance <= margin_cells + 1e-6) & ~votes & (visit > 0)
    out[drop] = 0
    return out, int(drop.sum())

"""The shape of a map's obstacles: their visible surfaces, and how thick they are drawn.

:func:`obstacle_surfaces` keeps the obstacle cells a sensor can see (those beside free space; the inside
of a solid becomes unknown): scored against it, a map is neither right nor wrong inside a thick wall or a
cabinet. :func:`wall_thickness` measures how many cells thick a set of obstacle cells is, on average:
its cells per cell of its skeleton (its length), so a map that draws a 2-cell wall 4 cells thick reads 4
where the truth reads 2.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN


def obstacle_surfaces(cells: np.ndarray) -> np.ndarray:
    """The obstacle surfaces a sensor can see: the occupied cells beside a free cell.

    An occupied cell stays occupied when it shares an edge with a free cell (it holds part of an
    obstacle's boundary with the free space, where a ray can end); the occupied cells inside a solid
    (the core of a thick wall, of a cabinet), and those beside unknown cells only, become
    :data:`~stages.model.UNKNOWN`. Free and unknown cells are kept.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN.

    Returns
    -------
    (H, W) int8

    Examples
    --------
    >>> c = np.full((5, 5), 0, np.int8); c[1:4, 1:4] = 100
    >>> int((obstacle_surfaces(c) == 100).sum()), int(obstacle_surfaces(c)[2, 2])
    (8, -1)
    """
    occupied = cells == OCCUPIED
    free = np.pad(cells == FREE, 1)
    beside_free = free[:-2, 1:-1] | free[2:, 1:-1] | free[1:-1, :-2] | free[1:-1, 2:]
    out = np.array(cells, copy=True)
    out[occupied & ~beside_free] = UNKNOWN
    return out


def skeleton(mask: np.ndarray) -> np.ndarray:
    """The one-cell-wide skeleton of a set of cells: Zhang-Suen thinning (8-connected), in NumPy.

    Each pass peels the boundary cells whose removal keeps the set's connectivity (two sub-steps, as
    Zhang & Suen 1984; scikit-image's ``skeletonize`` uses the same rule), until nothing changes. Here in
    NumPy so that scoring a map does not import SciPy and scikit-image (seconds of start-up).

    Parameters
    ----------
    mask : (H, W) bool

    Returns
    -------
    (H, W) bool

    Examples
    --------
    >>> bar = np.zeros((5, 9), bool); bar[1:4, 1:8] = True
    >>> skeleton(bar).astype(int).sum(axis=0).tolist()      # one cell per column, the ends peeled
    [0, 0, 1, 1, 1, 1, 0, 0, 0]
    """
    img = np.pad(np.asarray(mask, bool), 1).astype(np.uint8)
    while True:
        changed = False
        for step in (0, 1):
            p = [img[0:-2, 1:-1], img[0:-2, 2:], img[1:-1, 2:], img[2:, 2:],  # P2 (north), P3 ... clockwise
                 img[2:, 1:-1], img[2:, 0:-2], img[1:-1, 0:-2], img[0:-2, 0:-2]]
            neighbours = sum(q.astype(np.int16) for q in p)
            transitions = sum(((p[k] == 0) & (p[(k + 1) % 8] == 1)).astype(np.int16) for k in range(8))
            n, e, s, w = p[0], p[2], p[4], p[6]
            if step == 0:
                keep = ((n & e & s) == 0) & ((e & s & w) == 0)
            else:
                keep = ((n & e & w) == 0) & ((n & s & w) == 0)
            peel = (img[1:-1, 1:-1] == 1) & (neighbours >= 2) & (neighbours <= 6) & (transitions == 1) & keep
            if peel.any():
                img[1:-1, 1:-1][peel] = 0
                changed = True
        if not changed:
            return img[1:-1, 1:-1].astype(bool)


def wall_thickness(mask: np.ndarray) -> float:
    """The mean thickness of a set of obstacle cells, in cells: its cells per cell of its skeleton.

    The skeleton (:func:`skeleton`, one cell wide) runs along the middle of each wall, so its cell count
    is the walls' length in cells, and the set's cell count over it is the walls' mean thickness across.
    A straight wall ``t`` cells thick and ``L >> t`` long reads a little more than ``t`` (the skeleton
    stops about ``t / 2`` short of each end: 2.12 for 2 × 36 cells); an isolated cell reads 1; a solid
    block reads more than its side (its skeleton is short): compare maps of one scene with each other or
    with their truth, not with a fixed number.

    Parameters
    ----------
    mask : (H, W) bool
        The obstacle cells (e.g. ``cells == OCCUPIED``).

    Returns
    -------
    float
        NaN for an empty set.

    Examples
    --------
    >>> wall = np.zeros((8, 40), bool); wall[3:5, 2:38] = True       # 2 cells thick, 36 long
    >>> round(wall_thickness(wall), 2)
    2.12
    >>> wall[2:6, 2:38] = True                                        # drawn 4 cells thick
    >>> round(wall_thickness(wall), 2)
    4.5
    """
    mask = np.asarray(mask, bool)
    n = int(mask.sum())
    if n == 0:
        return math.nan
    return n / max(int(skeleton(mask).sum()), 1)

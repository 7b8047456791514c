"""Map evaluation helpers (plain functions; the ``eval.*`` stages build on them)."""

from __future__ import annotations

import numpy as np

from .types import FREE, OCCUPIED, GridGeometry


def trajectory_cells(geometry: GridGeometry, frame_xy: np.ndarray, *, samples_per_segment: int = 10) -> np.ndarray:
    """The distinct grid cells ``(ix, iy)`` the sensor path passes, sampling each segment between
    consecutive frames ``samples_per_segment`` times; cells outside the grid are dropped."""
    xy = np.asarray(frame_xy, np.float64)
    if len(xy) == 0:
        return np.zeros((0, 2), np.int64)
    if len(xy) == 1:
        path = xy
    else:
        t = np.arange(samples_per_segment) / samples_per_segment
        path = (xy[:-1, None, :] + t[None, :, None] * (xy[1:] - xy[:-1])[:, None, :]).reshape(-1, 2)
        path = np.vstack([path, xy[-1:]])
    cells = np.unique(geometry.cell_of(path), axis=0)
    return cells[geometry.inside(cells)]


def path_occupancy(cells: np.ndarray, geometry: GridGeometry, frame_xy: np.ndarray) -> dict:
    """How the driven path looks in a ternary map: its cells, and how many are occupied and free.

    A map the robot could follow its own trajectory in has no occupied cell on that path.
    """
    path = trajectory_cells(geometry, frame_xy)
    values = cells[path[:, 1], path[:, 0]]
    return {"path_cells": int(len(path)), "path_occupied": int((values == OCCUPIED).sum()),
            "path_free": int((values == FREE).sum())}

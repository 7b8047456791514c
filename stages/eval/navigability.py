"""Navigability: could a round robot follow the driven trajectory on the map?

:func:`inflate_obstacles` grows the obstacles by the robot's radius; :func:`navigability` plans a path
between consecutive trajectory waypoints around them (scikit-image ``MCP_Geometric``);
:func:`path_occupancy` counts the occupied cells on the driven path itself. The picture and the JSON of
a result are :mod:`stages.eval.navigability_files`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN, GridGeometry


def trajectory_cells(geometry: GridGeometry, frame_xy: np.ndarray, *, samples_per_segment: int = 10) -> np.ndarray:
    """The distinct grid cells the sensor path passes.

    Parameters
    ----------
    geometry : GridGeometry
    frame_xy : (F, 2) float
        Sensor positions, map units; each segment between consecutive frames is sampled
        ``samples_per_segment`` times.
    samples_per_segment : int

    Returns
    -------
    (N, 2) int64
        Cells ``(ix, iy)`` inside the grid (cells outside it are dropped).

    >>> g = GridGeometry(0.0, 0.0, 1.0, 4, 3)
    >>> trajectory_cells(g, np.array([[0.5, 0.5], [2.5, 1.5]]), samples_per_segment=4).tolist()
    [[0, 0], [1, 0], [1, 1], [2, 1]]
    """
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

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN on ``geometry``.
    geometry : GridGeometry
    frame_xy : (F, 2) float
        The trajectory, map units.

    Returns
    -------
    dict
        ``path_cells``, ``path_occupied``, ``path_free`` (cell counts).

    >>> cells = np.zeros((3, 5), np.int8)
    >>> cells[1, 2] = 100
    >>> path_occupancy(cells, GridGeometry(0.0, 0.0, 1.0, 5, 3), np.array([[0.5, 1.5], [4.5, 1.5]]))
    {'path_cells': 5, 'path_occupied': 1, 'path_free': 4}
    """
    path = trajectory_cells(geometry, frame_xy)
    values = cells[path[:, 1], path[:, 0]]
    return {"path_cells": int(len(path)), "path_occupied": int((values == OCCUPIED).sum()),
            "path_free": int((values == FREE).sum())}


def inflate_obstacles(cells: np.ndarray, resolution: float, robot_radius: float, *,
                      unknown_is_obstacle: bool = True) -> np.ndarray:
    """Cells where a round robot's centre cannot be: within ``robot_radius`` of an obstacle cell.

    An obstacle cell is a square; a centre at distance ``d`` from the obstacle cell's centre clears it
    when ``d - resolution / 2 >= robot_radius`` (exact along the axes), so a corridor ``w`` wide is
    passable exactly when ``w >= 2 * robot_radius``.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN.
    resolution : float
        Units per cell.
    robot_radius : float
        Units (metres for metric maps); 0 blocks the obstacle cells only.
    unknown_is_obstacle : bool
        Treat unknown cells as obstacles too (a cautious planner).

    Returns
    -------
    (H, W) bool
        True where the robot's centre may not go.

    Examples
    --------
    A radius of half a cell blocks the obstacle cell only; a little more blocks its 4 neighbours too:

    >>> cells = np.array([[0, 0, 0], [0, 100, 0], [0, 0, 0]], np.int8)
    >>> int(inflate_obstacles(cells, 1.0, 0.5).sum()), inflate_obstacles(cells, 1.0, 0.6).astype(int).tolist()
    (1, [[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    """
    if robot_radius < 0 or not math.isfinite(robot_radius):
        raise ValueError(f"robot_radius must be >= 0 (got {robot_radius})")
    obstacle = cells == OCCUPIED
    if unknown_is_obstacle:
        obstacle |= cells == UNKNOWN
    if not obstacle.any():
        return obstacle
    distance = cv2.distanceTransform(np.where(obstacle, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return obstacle | (distance * resolution - resolution / 2 < robot_radius - 1e-9)


def waypoint_indices(frame_xy: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of trajectory frames about ``spacing`` apart along the path (first and last included).

    Parameters
    ----------
    frame_xy : (F, 2) float
        The trajectory, map units.
    spacing : float
        Arc length between waypoints, map units (<= 0: every frame).

    Returns
    -------
    (K,) int64

    >>> waypoint_indices(np.array([[0.0, 0], [1, 0], [2, 0], [3, 0]]), 2.0).tolist()
    [0, 2, 3]
    """
    xy = np.asarray(frame_xy, np.float64)
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    if spacing <= 0:
        return np.arange(len(xy))
    marks = np.searchsorted(arc, np.arange(0.0, arc[-1], spacing))
    return np.unique(np.concatenate([marks, [len(xy) - 1]])).astype(np.int64)


@dataclass(frozen=True)
class Navigability:
    """Planned paths between trajectory waypoints on a map.

    Attributes
    ----------
    fraction : float
        Length of the trajectory between waypoints joined by a planned path / its whole length.
    waypoints : (K, 2) float
        Map-plane positions of the waypoints.
    traversable : (K-1,) bool
        Segment k (waypoint k → k+1) was reached by a path no longer than ``max_detour`` × its length.
    driven_length : (K-1,) float
        Trajectory length of each segment, units.
    planned_length : (K-1,) float
        Length of its planned path, units (inf when none was found).
    paths : list of (N, 2) int arrays
        Cells ``(ix, iy)`` of each traversable segment's path.
    blocked : (H, W) bool
        The inflated obstacles the planner avoided.
    report : dict
    """

    fraction: float
    waypoints: np.ndarray
    traversable: np.ndarray
    driven_length: np.ndarray
    planned_length: np.ndarray
    paths: list
    blocked: np.ndarray
    report: dict


def _plan_segment(costs: np.ndarray, geometry: GridGeometry, a: np.ndarray, b: np.ndarray, budget: float
                  ) -> tuple[float, np.ndarray | None] | None:
    """The shortest 8-connected path from cell ``a`` to cell ``b`` within a window around them.

    Returns None when no path can be within ``budget`` cells (or none exists), else its length in
    cells and its cells ``(ix, iy)`` (None when longer than ``budget``).
    """
    from skimage.graph import MCP_Geometric

    straight = float(np.hypot(*(b - a)))
    if straight > budget:
        return None
    margin = int(math.ceil((budget - straight) / 2)) + 1
    x0, y0 = max(0, min(a[0], b[0]) - margin), max(0, min(a[1], b[1]) - margin)
    x1 = min(geometry.width, max(a[0], b[0]) + margin + 1)
    y1 = min(geometry.height, max(a[1], b[1]) + margin + 1)
    mcp = MCP_Geometric(costs[y0:y1, x0:x1], fully_connected=True)
    start, end = (a[1] - y0, a[0] - x0), (b[1] - y0, b[0] - x0)
    cumulative, _ = mcp.find_costs([start], [end])
    length = float(cumulative[end])
    if not math.isfinite(length):
        return None
    if length > budget:
        return length, None
    path = np.asarray(mcp.traceback(end), np.int64)
    return length, np.stack([path[:, 1] + x0, path[:, 0] + y0], axis=1)


def _check_navigability(spacing: float, max_detour: float, xy: np.ndarray) -> None:
    if spacing <= 0 or not math.isfinite(spacing):
        raise ValueError(f"spacing must be > 0 (got {spacing})")
    if max_detour < 1:
        raise ValueError(f"max_detour must be >= 1 (got {max_detour})")
    if len(xy) < 2:
        raise ValueError(f"the map carries {len(xy)} trajectory frames (frame_xy); navigability needs at least 2")


def navigability(cells: np.ndarray, geometry: GridGeometry, frame_xy: np.ndarray, *, robot_radius: float,
                 spacing: float, unknown_is_obstacle: bool = True, max_detour: float = 1.5) -> Navigability:
    """How much of the driven trajectory a round robot could follow on the map.

    The trajectory is cut into waypoints ``spacing`` apart (:func:`waypoint_indices`). Between each pair
    of consecutive waypoints a shortest path is planned over the cells outside the inflated obstacles
    (:func:`inflate_obstacles`), 8-connected, with scikit-image's ``MCP_Geometric``. A segment is
    traversable if a path exists that is at most ``max_detour`` times as long as the segment's stretch of
    trajectory (plus two cells); a waypoint outside the map or inside an inflated obstacle blocks its
    segments.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN on ``geometry``.
    geometry : GridGeometry
    frame_xy : (F, 2) float
        The trajectory, map-plane units.
    robot_radius, spacing : float
        Units (metres for metric maps).
    unknown_is_obstacle : bool
        Inflate unknown cells too (False: plan through them).
    max_detour : float
        A path longer than this many times the driven length counts as blocked (the map closed the road).

    Returns
    -------
    Navigability

    Examples
    --------
    Radius 0.4 goes round the one obstacle cell (a path 2 + 2√2 long); a wall across the map blocks it:

    >>> cells = np.zeros((3, 5), np.int8)
    >>> cells[1, 2] = 100
    >>> g, xy = GridGeometry(0.0, 0.0, 1.0, 5, 3), np.array([[0.5, 1.5], [4.5, 1.5]])
    >>> nav = navigability(cells, g, xy, robot_radius=0.4, spacing=2.0)
    >>> nav.fraction, nav.planned_length.round(3).tolist()
    (1.0, [4.828])
    >>> cells[:, 2] = 100
    >>> navigability(cells, g, xy, robot_radius=0.4, spacing=2.0).report["blocked_segments"]
    1
    """
    xy = np.asarray(frame_xy, np.float64).reshape(-1, 2)
    _check_navigability(spacing, max_detour, xy)
    res = geometry.resolution
    blocked = inflate_obstacles(cells, res, robot_radius, unknown_is_obstacle=unknown_is_obstacle)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    idx = waypoint_indices(xy, spacing)
    wp = xy[idx]
    wp_cells = geometry.cell_of(wp)
    inside = geometry.inside(wp_cells)
    ok_cell = inside.copy()
    ok_cell[inside] = ~blocked[wp_cells[inside, 1], wp_cells[inside, 0]]
    n_seg = len(idx) - 1
    driven = np.diff(arc[idx])
    planned = np.full(n_seg, np.inf)
    traversable = np.zeros(n_seg, bool)
    paths: list[np.ndarray] = []
    costs = np.where(blocked, np.inf, 1.0)
    for k in range(n_seg):
        if not (ok_cell[k] and ok_cell[k + 1]):
            continue
        budget = max_detour * driven[k] / res + 2.0  # cells
        found = _plan_segment(costs, geometry, wp_cells[k], wp_cells[k + 1], budget)
        if found is None:
            continue
        planned[k] = found[0] * res
        if found[1] is not None:
            traversable[k] = True
            paths.append(found[1])
    total = float(driven.sum())
    fraction = float(driven[traversable].sum() / total) if total > 0 else 0.0
    report = {"traversable_fraction": round(fraction, 4), "trajectory_length": round(total, 3),
              "traversable_length": round(float(driven[traversable].sum()), 3), "waypoints": int(len(idx)),
              "segments": int(n_seg), "blocked_segments": int(n_seg - traversable.sum()),
              "blocked_waypoints": int((~ok_cell).sum())}
    return Navigability(fraction, wp, traversable, driven, planned, paths, blocked, report)

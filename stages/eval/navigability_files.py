"""The navigability picture and JSON: what :func:`~stages.eval.navigability.navigability` found, drawn
on the map (inflated obstacles, planned paths, blocked segments) and written with its settings.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from ..io.files import atomic_path
from ..model import OCCUPIED, UNKNOWN, TernaryGrid
from .files import _auto_upscale, _json_value
from .navigability import Navigability

PATH_BGR = (60, 170, 30)
BLOCKED_BGR = (40, 40, 220)
INFLATED_BGR = (190, 190, 235)


def navigability_image(ternary: TernaryGrid, result: Navigability, *, upscale: int = 1) -> np.ndarray:
    """The map with the inflated obstacles in pink, planned paths in green and the blocked segments of
    the trajectory as red lines.

    Parameters
    ----------
    ternary : TernaryGrid
        The map planned on.
    result : Navigability
        :func:`navigability` of it.
    upscale : int
        Pixels per cell along each axis.

    Returns
    -------
    (H * upscale, W * upscale, 3) uint8
        BGR, row 0 = top.

    Examples
    --------
    At 4 pixels per cell, the wall (column 2: pixels 8-11) is black, the blocked segment along the
    middle row (y = 1.5: pixel rows 5-7) red, the free cells white:

    >>> from stages.eval.navigability import navigability
    >>> from stages.model import GridGeometry
    >>> cells, g = np.zeros((3, 5), np.int8), GridGeometry(0.0, 0.0, 1.0, 5, 3)
    >>> cells[:, 2] = 100  # a wall across the map, between the two ends of the trajectory
    >>> xy = np.array([[0.5, 1.5], [4.5, 1.5]])
    >>> nav = navigability(cells, g, xy, robot_radius=0.4, spacing=2.0)
    >>> img = navigability_image(TernaryGrid(g, cells, np.float32(cells == 0), xy), nav, upscale=4)
    >>> img.shape, img[0, 8].tolist(), img[6, 4].tolist() == list(BLOCKED_BGR), img[0, 0].tolist()
    ((12, 20, 3), [0, 0, 0], True, [255, 255, 255])
    """
    from ..io.png import preview_image

    img = preview_image(ternary, draw_trajectory=False)
    inflated = result.blocked[::-1] & (ternary.cells[::-1] != OCCUPIED) & (ternary.cells[::-1] != UNKNOWN)
    img[inflated] = INFLATED_BGR
    if upscale > 1:
        img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    g = ternary.geometry

    def pixels(xy_cells: np.ndarray) -> np.ndarray:  # cell centres → sub-pixel image points (shift 4)
        px = (xy_cells[:, 0] + 0.5) * upscale
        py = (g.height - (xy_cells[:, 1] + 0.5)) * upscale
        return np.rint(np.stack([px, py], axis=1) * 16).astype(np.int32).reshape(-1, 1, 2)

    thickness = max(1, upscale // 2)
    for path in result.paths:
        cv2.polylines(img, [pixels(path)], False, PATH_BGR, thickness, cv2.LINE_AA, shift=4)
    wp = (result.waypoints - [g.origin_x, g.origin_y]) / g.resolution - 0.5
    for k in np.flatnonzero(~result.traversable):
        cv2.polylines(img, [pixels(wp[k:k + 2])], False, BLOCKED_BGR, thickness + 1, cv2.LINE_AA, shift=4)
    return img


def navigability_record(result: Navigability, *, robot_radius: float, spacing: float, unknown_is_obstacle: bool,
                        max_detour: float) -> dict:
    """What the navigability JSON holds: the report, the settings and each segment's lengths.

    Parameters
    ----------
    result : Navigability
    robot_radius, spacing, unknown_is_obstacle, max_detour
        The settings :func:`navigability` ran with (units).

    Returns
    -------
    dict
        JSON-ready (non-finite numbers → None).

    Examples
    --------
    The segment across the wall has no path (its infinite planned length is written as None):

    >>> from stages.eval.navigability import navigability
    >>> from stages.model import GridGeometry
    >>> cells, g = np.zeros((3, 5), np.int8), GridGeometry(0.0, 0.0, 1.0, 5, 3)
    >>> cells[:, 2] = 100  # a wall across the map, between the two ends of the trajectory
    >>> xy = np.array([[0.5, 1.5], [4.5, 1.5]])
    >>> nav = navigability(cells, g, xy, robot_radius=0.4, spacing=2.0)
    >>> record = navigability_record(nav, robot_radius=0.4, spacing=2.0, unknown_is_obstacle=True, max_detour=1.5)
    >>> {k: record[k] for k in ("traversable_fraction", "segment_driven_length", "segment_planned_length")}
    {'traversable_fraction': 0.0, 'segment_driven_length': [4.0], 'segment_planned_length': [None]}
    """
    return _json_value({**result.report, "robot_radius": robot_radius, "spacing": spacing,
                        "unknown_is_obstacle": unknown_is_obstacle, "max_detour": max_detour,
                        "segments_traversable": result.traversable.tolist(),
                        "segment_driven_length": result.driven_length.round(4).tolist(),
                        "segment_planned_length": [round(v, 4) if math.isfinite(v) else None
                                                   for v in result.planned_length.tolist()]})


def write_navigability(ternary: TernaryGrid, result: Navigability, image_path: str | Path,
                       metrics_path: str | Path, **settings: object) -> tuple[Path, Path]:
    """Write the navigability PNG (:func:`navigability_image`, about 1000 pixels across) and JSON
    (:func:`navigability_record`), both atomically (both or neither).

    Parameters
    ----------
    ternary : TernaryGrid
    result : Navigability
    image_path, metrics_path : path
    **settings
        ``robot_radius``, ``spacing``, ``unknown_is_obstacle``, ``max_detour``, for the JSON.

    Returns
    -------
    image_path, metrics_path : Path

    Examples
    --------
    A 5 × 3 map drawn at 16 pixels per cell (80 × 48), and its JSON:

    >>> import tempfile
    >>> from stages.eval.navigability import navigability
    >>> from stages.model import GridGeometry
    >>> cells, g = np.zeros((3, 5), np.int8), GridGeometry(0.0, 0.0, 1.0, 5, 3)
    >>> cells[:, 2] = 100  # a wall across the map, between the two ends of the trajectory
    >>> xy = np.array([[0.5, 1.5], [4.5, 1.5]])
    >>> nav = navigability(cells, g, xy, robot_radius=0.4, spacing=2.0)
    >>> settings = {"robot_radius": 0.4, "spacing": 2.0, "unknown_is_obstacle": True, "max_detour": 1.5}
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     png, metrics = write_navigability(TernaryGrid(g, cells, np.float32(cells == 0), xy), nav,
    ...                                       Path(folder) / "nav.png", Path(folder) / "nav.json", **settings)
    ...     cv2.imread(str(png)).shape, json.loads(metrics.read_text())["blocked_segments"]
    ((48, 80, 3), 1)
    """
    ok, png = cv2.imencode(".png", navigability_image(ternary, result, upscale=_auto_upscale(ternary.geometry)))
    if not ok:
        raise RuntimeError("OpenCV could not encode the navigability PNG")
    record = navigability_record(result, **settings)
    image_path, metrics_path = Path(image_path), Path(metrics_path)
    with atomic_path(image_path) as tmp_png, atomic_path(metrics_path) as tmp_json:
        tmp_png.write_bytes(png.tobytes())
        tmp_json.write_text(json.dumps(record, indent=1) + "\n")
    return image_path, metrics_path

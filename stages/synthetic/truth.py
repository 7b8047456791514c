"""The exact ground truth of the procedural building, for a robot's height band.

A cell is OCCUPIED when any solid whose height range meets the robot's band
``[min_obstacle_height, max_obstacle_height]`` covers part of it (the boxes' footprints are rasterised,
every cell the footprint overlaps with a positive area); FREE when it lies on the building's floor
otherwise; UNKNOWN outside the building. So with a band up to 0.6 m the table's legs are occupied and
the floor under its top is free; with a band up to 0.8 m the whole table is occupied. The grid is the
building's bounds plus ``padding``, snapped to whole cells (:func:`stages.grid.geometry.auto_geometry`),
so a map made with the same resolution lies on the same lattice.

The **observable** obstacle cells (:func:`observable_cells`) are the obstacle surfaces a sensor can
see: the occupied cells beside a free cell; the inside of a solid is unknown there.

The **observed** area (:class:`ObservedArea`) holds the cells the depth camera saw: a cell is observed
when a noise-free depth ray within the valid range ends on the floor in it, or on a solid surface in it
at a height within the band (counting the pixels a random dropout or a grazing angle loses: the sensor
looked there). Completeness against a reference cut to it is the completeness of the observed area.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..eval.shape import obstacle_surfaces
from ..grid.geometry import auto_geometry
from ..model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid
from .building import Scene


def scene_geometry(scene: Scene, *, resolution: float = 0.05, padding: float = 0.5) -> GridGeometry:
    """The ground-truth grid: the building's outer bounds plus ``padding``, snapped to whole cells.

    Parameters
    ----------
    scene : Scene
    resolution : float
        Cell size, metres per cell.
    padding : float
        Margin around the building, metres.

    Returns
    -------
    GridGeometry
        Any grid of that resolution with a whole-cell origin shares its lattice.

    Examples
    --------
    A 1 × 0.75 m building with 0.25 m of padding, on 0.25 m cells:

    >>> import dataclasses
    >>> from .building import make_scene
    >>> boxes = np.array([[0.0, 0, -0.05, 1, 0.75, 0], [0.25, 0.25, 0, 0.5, 0.5, 0.5], [0.5, 0, 0.6, 1, 0.25, 0.7]])
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1), footprint=np.array([0.0, 0, 1, 0.75]),
    ...                             boxes=boxes, labels=("floor", "crate", "table_top"))
    >>> g = scene_geometry(scene, resolution=0.25, padding=0.25)
    >>> g.origin_x, g.origin_y, g.width, g.height
    (-0.25, -0.25, 6, 5)
    """
    f = scene.footprint
    return auto_geometry(np.array([[f[0], f[1]], [f[2], f[3]]]), resolution, padding)


def _cell_span(lo: float, hi: float, origin: float, resolution: float, n: int) -> tuple[int, int]:
    """Cells ``[a, b)`` that the interval ``[lo, hi]`` overlaps with a positive length."""
    a = math.floor((lo - origin) / resolution + 1e-6)
    b = math.ceil((hi - origin) / resolution - 1e-6)
    return max(a, 0), min(b, n)


def ground_truth_cells(scene: Scene, geometry: GridGeometry, *, min_obstacle_height: float,
                       max_obstacle_height: float) -> np.ndarray:
    """The exact occupancy of the scene for a robot's height band, rasterised on ``geometry``.

    A cell is :data:`~stages.model.OCCUPIED` when the footprint of a solid box whose height range
    ``[z0, z1]`` meets ``[min_obstacle_height, max_obstacle_height]`` (closed intervals; the floor slab
    never counts) overlaps the cell with a positive area; :data:`~stages.model.FREE` when it overlaps the
    building's footprint otherwise; :data:`~stages.model.UNKNOWN` outside the building.

    Parameters
    ----------
    scene : Scene
    geometry : GridGeometry
    min_obstacle_height, max_obstacle_height : float
        The robot's band, metres above the floor.

    Returns
    -------
    (H, W) int8

    Examples
    --------
    A crate (0 to 0.5 m) and a table top from 0.6 to 0.7 m: a band up to 0.6 includes the table top (closed
    interval), one up to 0.55 does not:

    >>> import dataclasses
    >>> from .building import make_scene
    >>> boxes = np.array([[0.0, 0, -0.05, 1, 0.75, 0], [0.25, 0.25, 0, 0.5, 0.5, 0.5], [0.5, 0, 0.6, 1, 0.25, 0.7]])
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1), footprint=np.array([0.0, 0, 1, 0.75]),
    ...                             boxes=boxes, labels=("floor", "crate", "table_top"))
    >>> g = scene_geometry(scene, resolution=0.25, padding=0.25)
    >>> ground_truth_cells(scene, g, min_obstacle_height=0.1, max_obstacle_height=0.6)[1:4, 1:5].tolist()
    [[0, 0, 100, 100], [0, 100, 0, 0], [0, 0, 0, 0]]
    >>> int((ground_truth_cells(scene, g, min_obstacle_height=0.1, max_obstacle_height=0.55) == 100).sum())
    1
    """
    if not min_obstacle_height < max_obstacle_height:
        raise ValueError(f"min_obstacle_height ({min_obstacle_height}) must be < max_obstacle_height "
                         f"({max_obstacle_height})")
    g = geometry
    cells = np.full(g.shape, UNKNOWN, np.int8)
    f = scene.footprint
    x0, x1 = _cell_span(f[0], f[2], g.origin_x, g.resolution, g.width)
    y0, y1 = _cell_span(f[1], f[3], g.origin_y, g.resolution, g.height)
    cells[y0:y1, x0:x1] = FREE
    for box, label in zip(scene.boxes, scene.labels, strict=True):
        if label == "floor" or box[5] < min_obstacle_height or box[2] > max_obstacle_height:
            continue
        x0, x1 = _cell_span(box[0], box[3], g.origin_x, g.resolution, g.width)
        y0, y1 = _cell_span(box[1], box[4], g.origin_y, g.resolution, g.height)
        cells[y0:y1, x0:x1] = OCCUPIED
    return cells


def observable_cells(cells: np.ndarray) -> np.ndarray:
    """The obstacle surfaces a sensor can see: the solid footprint with its inside made unknown.

    An occupied cell stays occupied when it shares an edge with a free cell (it holds part of an
    obstacle's boundary with the free space, where a ray can end); the occupied cells inside a solid
    (the core of a thick wall, of a cabinet) become :data:`~stages.model.UNKNOWN`: no sensor sees them,
    so a map is neither right nor wrong there. Free and unknown cells are kept
    (:func:`stages.eval.shape.obstacle_surfaces`).

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN, e.g. :func:`ground_truth_cells` over the whole building.

    Returns
    -------
    (H, W) int8

    Examples
    --------
    >>> c = np.full((5, 5), 0, np.int8); c[1:4, 1:4] = 100
    >>> int((observable_cells(c) == 100).sum()), int(observable_cells(c)[2, 2])
    (8, -1)
    """
    return obstacle_surfaces(cells)


def ternary_of(cells: np.ndarray, geometry: GridGeometry, frame_xy: np.ndarray) -> TernaryGrid:
    """A TernaryGrid of ground-truth ``cells`` (p_free 1 / 0 / NaN).

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN on ``geometry``.
    geometry : GridGeometry
    frame_xy : (F, 2) float
        The trajectory it carries, metres.

    Returns
    -------
    TernaryGrid

    Examples
    --------
    >>> grid = ternary_of(np.array([[0, 100, -1]], np.int8), GridGeometry(0.0, 0.0, 1.0, 3, 1), np.zeros((1, 2)))
    >>> grid.p_free.tolist(), grid.frame_xy.tolist()
    ([[1.0, 0.0, nan]], [[0.0, 0.0]])
    """
    p_free = np.where(cells == FREE, 1.0, np.where(cells == OCCUPIED, 0.0, np.nan)).astype(np.float32)
    return TernaryGrid(geometry, cells, p_free, np.asarray(frame_xy, np.float64))


@dataclass
class ObservedArea:
    """Cells of the ground-truth grid the depth camera saw (see the module docs).

    Attributes
    ----------
    geometry : GridGeometry
    band : (float, float)
        The robot's height band, metres.
    mask : (H, W) bool
        True where observed.
    """

    geometry: GridGeometry
    band: tuple[float, float]
    mask: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.mask = np.zeros(self.geometry.shape, bool)

    def add(self, points: np.ndarray, on_floor: np.ndarray) -> None:
        """Mark the cells of depth hits ``points`` (N, 3) on the floor or within the band."""
        z = points[:, 2]
        use = on_floor | ((z >= self.band[0]) & (z <= self.band[1]))
        cells = self.geometry.cell_of(points[use, :2])
        cells = cells[self.geometry.inside(cells)]
        self.mask[cells[:, 1], cells[:, 0]] = True

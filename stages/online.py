"""Online mapping: integrate keyframes one at a time, read the map at any time, rebuild on pose changes.

:class:`IncrementalMapper` keeps the counter model of ``grid.counters`` up to date as keyframes arrive
(the source system's Monopub/Monosub nodes). Each keyframe's points are stored in its own sensor
frame, so when SLAM moves keyframes (a loop closure, or a periodic full update) the mapper resets the
counters and re-integrates every keyframe with its new pose: its points move with it, as they do when
ORB-SLAM corrects its map. The map after any sequence of ``integrate`` and rebuilds equals the batch
map of the same keyframes with their latest poses (``tests/test_online.py``).

The grid grows as keyframes arrive, in steps of whole blocks on the same lattice as
:func:`stages.grid.auto_geometry`, so :meth:`IncrementalMapper.counters` can return exactly the
geometry the batch stage would choose.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .grid._counter_kernels import END_VISIT, RAY_HIT, RAY_PASS, CounterBuffers, cast_frames_parallel
from .grid.geometry import auto_geometry
from .model import GROUND, IGNORED, CounterGrid, GridGeometry, PointMap

GROW_BLOCK = 64  # cells added at least on a side when the grid grows


@dataclass
class Keyframe:
    """One keyframe as the mapper keeps it: pose (sensor→world) and its points in the sensor frame."""

    time: float
    position: np.ndarray  # (3,)
    rotation: np.ndarray  # (3, 3)
    points_local: np.ndarray  # (k, 3)
    kinds: np.ndarray  # (k,) uint8 ray kinds

    def points_world(self) -> np.ndarray:
        """Return the keyframe's points in the map frame at its current pose, (k, 3) map units."""
        return self.points_local @ self.rotation.T + self.position


@dataclass(frozen=True)
class Update:
    """What one ``integrate`` did: its latency and whether it triggered a full rebuild."""

    index: int
    seconds: float
    rebuilt: bool
    grew: bool


def _ray_kinds(point_class: np.ndarray, ground_rays: bool) -> np.ndarray:
    kinds = np.full(point_class.shape, RAY_HIT, np.uint8)
    kinds[point_class == GROUND] = RAY_PASS if ground_rays else END_VISIT
    return kinds


class IncrementalMapper:
    """Counter-model occupancy grid updated keyframe by keyframe.

    Parameters
    ----------
    resolution : float
        Cell size, map units per cell.
    geometry : GridGeometry, optional
        A fixed extent (points outside it are skipped, as in ``grid.counters``); None grows the grid.
    padding : float
        Margin around the data for a growing grid, map units (as ``grid.counters``' ``padding``).
    local : bool
        Local counters (one vote per cell per keyframe, occupied wins).
    ground_rays : bool
        Ground points clear their ray (False: a visit at their own cell only).
    pose_tolerance : float
        :meth:`update_poses` rebuilds when a keyframe moved more than this (map units)...
    rotation_tolerance_deg : float
        ... or turned more than this (degrees).
    rebuild_every : int
        Also rebuild every this many keyframes (0: never), like the source's periodic full update.
    """

    def __init__(self, *, resolution: float, geometry: GridGeometry | None = None, padding: float = 1.0,
                 local: bool = True, ground_rays: bool = True, pose_tolerance: float = 0.05,
                 rotation_tolerance_deg: float = 1.0, rebuild_every: int = 0) -> None:
        if resolution <= 0:
            raise ValueError(f"resolution must be > 0 (got {resolution})")
        self.resolution = float(resolution)
        self.fixed = geometry
        self.padding = float(padding)
        self.local = bool(local)
        self.ground_rays = bool(ground_rays)
        self.pose_tolerance = float(pose_tolerance)
        self.rotation_tolerance = math.radians(rotation_tolerance_deg)
        self.rebuild_every = int(rebuild_every)
        self.keyframes: list[Keyframe] = []
        self.rebuilds = 0
        self._lo = np.full(2, np.inf)
        self._hi = np.full(2, -np.inf)
        self.geometry: GridGeometry | None = geometry
        self._buffers = CounterBuffers(geometry.width, geometry.height, local) if geometry else None

    # -- integrating ---------------------------------------------------------------------------

    def integrate(self, time_s: float, position: np.ndarray, rotation: np.ndarray, points: np.ndarray,
                  point_class: np.ndarray | None = None) -> Update:
        """Add one keyframe: its sensor pose (map frame, z up) and the world points it observes.

        Parameters
        ----------
        time_s : float
            The keyframe's timestamp (matches it in :meth:`update_poses`).
        position : (3,) float
            Sensor centre, map units.
        rotation : (3, 3) float
            Sensor→map rotation.
        points : (k, 3) float
            The observed points in the map frame, map units.
        point_class : (k,) uint8, optional
            OBSTACLE / GROUND / IGNORED per point (default all OBSTACLE).

        Returns
        -------
        Update
            Its latency (seconds) and whether it grew the grid or triggered a periodic rebuild.
        """
        start = time.perf_counter()
        position = np.asarray(position, np.float64).reshape(3)
        rotation = np.asarray(rotation, np.float64).reshape(3, 3)
        points = np.asarray(points, np.float64).reshape(-1, 3)
        if not (np.isfinite(position).all() and np.isfinite(rotation).all() and np.isfinite(points).all()):
            raise ValueError(f"keyframe {len(self.keyframes)} (t={time_s}) has a non-finite pose or point")
        cls = np.zeros(len(points), np.uint8) if point_class is None else np.asarray(point_class, np.uint8)
        keep = cls != IGNORED
        kf = Keyframe(float(time_s), position, rotation, (points[keep] - position) @ rotation, _ray_kinds(cls[keep],
                                                                                                   self.ground_rays))
        self.keyframes.append(kf)
        grew = self._cover(kf)
        index = len(self.keyframes) - 1
        periodic = self.rebuild_every > 0 and len(self.keyframes) % self.rebuild_every == 0
        if grew or periodic:
            self.rebuild(count=periodic)
        else:
            self._cast([kf])
        return Update(index, time.perf_counter() - start, periodic, grew)

    def update_poses(self, times: np.ndarray, positions: np.ndarray, rotations: np.ndarray) -> bool:
        """Give the keyframes new poses (matched by timestamp); rebuild if any moved beyond the tolerances.

        Parameters
        ----------
        times : (n,) float
            Timestamps of the keyframes the poses are for; keyframes not listed keep their pose.
        positions : (n, 3) float
            New sensor centres, map units.
        rotations : (n, 3, 3) float
            New sensor→map rotations.

        Returns
        -------
        bool
            Whether a rebuild happened (a loop closure, as far as the map is concerned).
        """
        lookup = {round(float(t), 9): k for k, t in enumerate(np.asarray(times, np.float64))}
        moved = False
        for kf in self.keyframes:
            k = lookup.get(round(kf.time, 9))
            if k is None:
                continue
            new_position = np.asarray(positions[k], np.float64)
            new_rotation = np.asarray(rotations[k], np.float64)
            shift = float(np.linalg.norm(new_position - kf.position))
            cos = np.clip((np.trace(new_rotation @ kf.rotation.T) - 1) / 2, -1.0, 1.0)
            if shift > self.pose_tolerance or math.acos(cos) > self.rotation_tolerance:
                moved = True
            kf.position, kf.rotation = new_position, new_rotation
        if moved:
            self._lo[:] = np.inf
            self._hi[:] = -np.inf
            for kf in self.keyframes:
                self._extend_bounds(kf)
            if self.fixed is None:
                self.geometry = None
                self._cover_bounds()
            self.rebuild()
        return moved

    def rebuild(self, *, count: bool = True) -> None:
        """Reset the counters and re-integrate every keyframe with its current pose (parallel kernel)."""
        if self.geometry is None:
            return
        origin_cells, indptr, end_cells, kinds = self._rays(self.keyframes)
        g = self.geometry
        visit, occupied = cast_frames_parallel(origin_cells, indptr, end_cells, kinds, g.width, g.height, self.local,
                                               max(1, min(2, len(self.keyframes))))
        self._buffers = CounterBuffers(g.width, g.height, self.local)
        self._buffers.set_counters(visit, occupied)
        if count:
            self.rebuilds += 1

    # -- reading -------------------------------------------------------------------------------

    def counters(self, *, tight: bool = True) -> CounterGrid:
        """Return the current counters.

        Parameters
        ----------
        tight : bool
            Crop them to the extent ``grid.counters`` (auto) would use for the same keyframes.

        Returns
        -------
        CounterGrid
            Visit and occupied votes and the keyframes' ground-plane positions.
        """
        if self.geometry is None:
            raise ValueError("no keyframe has been integrated yet")
        visit, occupied = self._buffers.counters()
        g = self.geometry
        frame_xy = np.array([kf.position[:2] for kf in self.keyframes]).reshape(-1, 2)
        if not tight or self.fixed is not None:
            return CounterGrid(g, visit, occupied, frame_xy)
        t = self.tight_geometry()
        ox = round((t.origin_x - g.origin_x) / g.resolution)
        oy = round((t.origin_y - g.origin_y) / g.resolution)
        window = (slice(oy, oy + t.height), slice(ox, ox + t.width))
        return CounterGrid(t, visit[window].copy(), occupied[window].copy(), frame_xy)

    def tight_geometry(self) -> GridGeometry:
        """Return the extent ``grid.counters`` (auto) would use for the keyframes so far."""
        return auto_geometry(np.stack([self._lo, self._hi]), self.resolution, self.padding)

    # -- internals -----------------------------------------------------------------------------

    def _extend_bounds(self, kf: Keyframe) -> None:
        xy = np.vstack([kf.position[None, :2], kf.points_world()[:, :2]])
        self._lo = np.minimum(self._lo, xy.min(axis=0))
        self._hi = np.maximum(self._hi, xy.max(axis=0))

    def _cover(self, kf: Keyframe) -> bool:
        """Extend the bounds by ``kf``; grow the grid if they left it. Returns whether it grew."""
        self._extend_bounds(kf)
        if self.fixed is not None:
            return False
        return self._cover_bounds()

    def _cover_bounds(self) -> bool:
        need = self.tight_geometry()
        g = self.geometry
        if g is not None and (need.origin_x >= g.origin_x - 1e-9 and need.origin_y >= g.origin_y - 1e-9
                              and need.origin_x + need.width * need.resolution
                              <= g.origin_x + g.width * g.resolution + 1e-9
                              and need.origin_y + need.height * need.resolution
                              <= g.origin_y + g.height * g.resolution + 1e-9):
            return False
        # grow by whole blocks (at least a quarter of the size) so that growth is rare
        margin_x = max(GROW_BLOCK, need.width // 4)
        margin_y = max(GROW_BLOCK, need.height // 4)
        res = self.resolution
        self.geometry = GridGeometry(need.origin_x - margin_x * res, need.origin_y - margin_y * res, res,
                                     need.width + 2 * margin_x, need.height + 2 * margin_y)
        return True

    def _rays(self, keyframes: list[Keyframe]):
        g = self.geometry
        origins, ends, kinds, counts = [], [], [], []
        for kf in keyframes:
            cells = g.cell_of(kf.points_world()[:, :2])
            inside = g.inside(cells)
            origins.append(g.cell_of(kf.position[None, :2])[0])
            ends.append(cells[inside])
            kinds.append(kf.kinds[inside])
            counts.append(int(inside.sum()))
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        end_cells = np.concatenate(ends) if ends else np.zeros((0, 2), np.int64)
        return (np.array(origins, np.int64).reshape(-1, 2), indptr, np.ascontiguousarray(end_cells, np.int64),
                np.concatenate(kinds).astype(np.uint8) if kinds else np.zeros(0, np.uint8))

    def _cast(self, keyframes: list[Keyframe]) -> None:
        origin_cells, indptr, end_cells, kinds = self._rays(keyframes)
        self._buffers.cast(origin_cells, indptr, end_cells, kinds, 0, len(keyframes))


def replay(cloud: PointMap, mapper: IncrementalMapper) -> Iterator[Update]:
    """Feed a z-up cloud's frames to ``mapper`` in time order.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud; each frame is one keyframe, with the points it observes.
    mapper : IncrementalMapper
        The mapper to integrate them into.

    Yields
    ------
    Update
        What each ``integrate`` did.

    Examples
    --------
    >>> from stages.model import OBSTACLE
    >>> eye = np.repeat(np.eye(3)[None], 2, axis=0)
    >>> cloud = PointMap(np.array([0.0, 1.0]), np.array([[0.0, 0, 0], [1, 0, 0]]), eye,
    ...                  np.array([[2.0, 0.0, 0.0]]), np.array([OBSTACLE], np.uint8), np.array([0, 1]),
    ...                  np.array([0, 0]), up="z")
    >>> mapper = IncrementalMapper(resolution=0.5, padding=0.5)
    >>> [u.index for u in replay(cloud, mapper)], int(mapper.counters().occupied.max())
    ([0, 1], 2)
    """
    order = np.argsort(cloud.frame_time, kind="stable")
    indptr = cloud.frame_indptr()
    for f in order:
        idx = cloud.obs_point[indptr[f]:indptr[f + 1]]
        yield mapper.integrate(cloud.frame_time[f], cloud.frame_position[f], cloud.frame_rotation[f],
                               cloud.points[idx], cloud.point_class[idx])

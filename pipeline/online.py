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
from dataclasses import dataclass

import numpy as np

from stages.grid import auto_geometry
from stages.raycast import END_VISIT, RAY_HIT, RAY_PASS, CounterBuffers, cast_frames_parallel
from stages.types import GROUND, IGNORED, CounterGrid, GridGeometry, PointMap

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
        """Add one keyframe: its sensor pose (map frame, z up) and the world points it observes."""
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
        """New poses for the keyframes (matched by timestamp); rebuild if any moved beyond the tolerances.

        Returns whether a rebuild happened (a loop closure, as far as the map is concerned).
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
        """The current counters; ``tight`` crops them to the extent ``grid.counters`` (auto) would use."""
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


def replay(cloud: PointMap, mapper: IncrementalMapper):
    """Feed a z-up cloud's frames to ``mapper`` in time order; yields each :class:`Update`."""
    order = np.argsort(cloud.frame_time, kind="stable")
    indptr = cloud.frame_indptr()
    for f in order:
        idx = cloud.obs_point[indptr[f]:indptr[f + 1]]
        yield mapper.integrate(cloud.frame_time[f], cloud.frame_position[f], cloud.frame_rotation[f],
                               cloud.points[idx], cloud.point_class[idx])


# --------------------------------------------------------------------------------------------------
# cloudgrid online: replay a pipeline's keyframes as a stream


def _split_at_grid(cfg):
    for k, sc in enumerate(cfg.stages):
        if sc.spec.name == "grid.counters":
            return cfg.stages[:k], sc, cfg.stages[k + 1:]
    raise ValueError("the config has no grid.counters stage to run online")


def _finish(counters: CounterGrid, grid_name: str, later, upstream: dict, *, snapshot_path=None) -> dict:
    """Run the stages downstream of the grid stage on ``counters``, following the config's wiring
    (``upstream``: the outputs of the stages before it, by stage name). Stages of other branches are
    left out. With ``snapshot_path`` only the map_server export runs, writing there. Returns the
    outputs by stage name."""
    outputs = {**upstream, grid_name: {"counters": counters}}
    downstream = {grid_name}
    for sc in later:
        sources = set(sc.inputs.values())
        if not (sources & downstream) or not sources <= outputs.keys():
            continue
        if sc.spec.sink and snapshot_path is not None and sc.spec.name != "export.map_server":
            continue
        params = sc.params
        if snapshot_path is not None and sc.spec.name == "export.map_server":
            params = params.model_copy(update={"path": str(snapshot_path)})
        inputs = {kind: outputs[src][sc.input_kinds.get(kind, kind)] for kind, src in sc.inputs.items()}
        outputs[sc.name] = sc.spec.run(inputs, params)
        downstream.add(sc.name)
    return outputs


def run_online(cfg, *, snapshot_every: int = 100, rebuild_every: int = 0, pose_tolerance: float = 0.05,
               echo=print) -> dict:
    """Replay the keyframes of a pipeline config through an :class:`IncrementalMapper`.

    The stages before ``grid.counters`` run as in batch (cached); its params set up the mapper; the
    stages downstream of it (other branches are left out) turn the counters into maps: every
    ``snapshot_every`` keyframes a map_server snapshot ``online/snapshot_<k>.yaml``, and at the end the
    config's own outputs. Per-keyframe latencies go to ``online/latency.csv``. Returns summary
    statistics.
    """
    import dataclasses

    from .runner import run_pipeline

    before, grid_stage, later = _split_at_grid(cfg)
    prefix = dataclasses.replace(cfg, stages=before)
    result = run_pipeline(prefix, echo=echo)
    cloud: PointMap = result.last("cloud")
    p = grid_stage.params
    geometry = None
    if p.extent == "fixed":
        from stages.grid import fixed_geometry

        geometry = fixed_geometry(p.x_min, p.x_max, p.y_min, p.y_max, p.resolution)
    mapper = IncrementalMapper(resolution=p.resolution, geometry=geometry, padding=p.padding,
                               local=p.local_counters, ground_rays=p.ground_rays, pose_tolerance=pose_tolerance,
                               rebuild_every=rebuild_every)
    online_dir = cfg.output_dir / "online"
    online_dir.mkdir(parents=True, exist_ok=True)
    latencies, rows = [], ["index,time,seconds,rebuilt,grew"]
    window: list[float] = []
    marks: list[str] = []
    if echo:
        echo(f"  online: replaying {cloud.n_frames} keyframes (snapshot every {snapshot_every}, "
             f"rebuild every {rebuild_every or 'never'})")
    for update in replay(cloud, mapper):
        latencies.append(update.seconds)
        window.append(update.seconds)
        rows.append(f"{update.index},{mapper.keyframes[-1].time!r},{update.seconds:.6f},{int(update.rebuilt)},"
                    f"{int(update.grew)}")
        if update.rebuilt:
            marks.append(f"REBUILD at keyframe {update.index + 1}")
        n = update.index + 1
        if snapshot_every and (n % snapshot_every == 0 or n == cloud.n_frames):
            path = online_dir / f"snapshot_{n:06d}.yaml"
            _finish(mapper.counters(), grid_stage.name, later, result.outputs, snapshot_path=path)
            if echo:
                w = np.array(window) * 1e3
                echo(f"    keyframe {n:>6}/{cloud.n_frames}  latency median {np.median(w):.2f} ms, "
                     f"p95 {np.percentile(w, 95):.2f} ms, max {w.max():.2f} ms  {'; '.join(marks)}".rstrip()
                     + f"  → {path.name}")
            window, marks = [], []
    from .fsutil import atomic_write_text

    atomic_write_text(online_dir / "latency.csv", "\n".join(rows) + "\n")
    start = time.perf_counter()
    mapper.rebuild(count=False)
    rebuild_seconds = time.perf_counter() - start
    board = _finish(mapper.counters(), grid_stage.name, later, result.outputs)
    lat = np.array(latencies) * 1e3
    stats = {"keyframes": len(latencies), "median_ms": float(np.median(lat)), "p95_ms": float(np.percentile(lat, 95)),
             "max_ms": float(lat.max()), "rebuilds": mapper.rebuilds, "full_rebuild_s": rebuild_seconds}
    if echo:
        echo(f"  online: {stats['keyframes']} keyframes, latency median {stats['median_ms']:.2f} ms, "
             f"p95 {stats['p95_ms']:.2f} ms; {stats['rebuilds']} rebuilds; a full rebuild takes "
             f"{rebuild_seconds:.3f} s")
    stats["board"] = board
    stats["mapper"] = mapper
    return stats

"""Log-odds occupancy with the inverse range sensor model, for laser scans and for 3D points.

The model is Thrun et al., *Probabilistic Robotics*, ch. 9; 3D points are projected to the ground.
Every frame (a scan, or a depth frame's points) updates each cell it sees **once**:
``l ← clamp(l + model − l0, l_min, l_max)``, where the model is ``l_occ`` at a return (within the
obstacle thickness α around it), ``l_free`` on the way to it, and nothing beyond. Readings at or beyond
``z_max``, and no-returns (``+inf``), clear free space up to ``clear_range`` and mark nothing occupied.
Within a frame, occupied wins over free (a beam grazing a wall another beam hit does not clear it).
The result is the probability p_free = 1 − p_occ = 1 / (1 + e^l), NaN where no frame ever updated the
cell.

Two variants:

- ``ray`` (default): each beam is traced on the grid (the Bresenham line of ``grid.counters``), from the
  sensor's cell to the return's cell; compiled with numba.
- ``beam``: the source system's per-cell cone model: every cell within range of a scan is given to the
  beam nearest in bearing, if that beam is within β/2 (β = the angle increment), and the model is
  evaluated at the cell's distance. A slower reference to compare against (scans only).

Plain functions: :func:`cast_logodds` (the ray kernel), :func:`beam_model_logodds`,
:func:`probability_from_logodds`, :func:`map_logodds`, :func:`logodds_geometry`; the beams come from
:mod:`stages.grid.beams`.
"""

from __future__ import annotations

import time

import numpy as np

from ..model import IGNORED, GridGeometry, LaserScans, PointMap
from ..progress import ProgressCallback, tracked
from ..transform.scan import scan_endpoints
from ._logodds_kernels import beam_kernel, frame_flags, logodds_band, logodds_bands
from .beams import beams_from_cloud, beams_from_scans, scan_beam_lengths
from .geometry import LOGODDS_MAX_CELLS, auto_geometry  # noqa: F401 (LOGODDS_MAX_CELLS: re-exported)
from .logodds_compact import CompactGrid, cast_logodds_compact, logodds_table
from .logodds_state import _band_bounds, _checked_beams, _flat_state, exact_in_float32, new_state


def cast_logodds(origin_cells: np.ndarray, indptr: np.ndarray, end_cells: np.ndarray, end_kind: np.ndarray, *,
                 logodds: np.ndarray, stamp: np.ndarray, cast: np.ndarray, frame_offset: int = 0,
                 l_occ: float = 1.0, l_free: float = -1.0, l0: float = 0.0, half_alpha_cells: float = 1.0,
                 l_min: float = -2.0, l_max: float = 3.5, threads: int | None = 1,
                 rows: tuple[int, int] | None = None) -> tuple[int, int]:
    """Ray-cast frames of beams into the log-odds grid ``logodds`` (updated in place).

    For frame ``f`` (beams ``indptr[f]:indptr[f + 1]``) from the sensor cell ``origin_cells[f]``:

    1. every return (``BEAM_HIT``) marks its end cell occupied, and the cells of the Bresenham line from
       the sensor cell to ``end + α/2·u`` (``u`` the beam's direction) whose distance from the sensor cell
       is within ``half_alpha_cells`` of the return's;
    2. every beam frees the cells of its Bresenham line from the sensor cell to its end cell that lie
       nearer than ``distance − α/2`` (a return), or all of them including the end (``BEAM_FREE``).

    A cell takes at most one update per frame, the first (so occupied wins); updates add ``l_occ − l0``
    or ``l_free − l0`` and clamp to ``[l_min, l_max]``. Frames are applied in order (with clamping the
    result depends on it). Threads split the grid into row bands of equal estimated work; each walks every
    beam in frame order but writes only its band, so the result is identical for any thread count.

    Parameters
    ----------
    origin_cells : (F, 2) int
        Sensor cell of each frame (may lie outside the grid).
    indptr : (F + 1,) int
        Beams of frame ``f`` are ``end_cells[indptr[f]:indptr[f + 1]]``.
    end_cells : (E, 2) int
        End cell of each beam (may lie outside the grid; cells outside are skipped).
    end_kind : (E,) uint8
        ``BEAM_HIT`` or ``BEAM_FREE``.
    logodds : (H, W) float64 or float32
        The grid, modified in place; start from ``l0`` everywhere (:func:`new_state`, any layout).
    stamp : (H, W) int
        Per-cell stamp, start at -1; ``stamp >= 0`` marks cells ever updated.
    cast : (H, W) int32
        Kept for compatibility and checked, no longer used: the identical beams of a frame are found with a
        per-call hash table (so concurrent ``rows`` calls may share one).
    frame_offset : int
        Index of frame 0 among all frames cast into this state (for casting in batches).
    l_occ, l_free, l0 : float
        Log-odds of the model at a return, on the way to it, and the prior.
    half_alpha_cells : float
        Half the obstacle thickness α, in cells.
    l_min, l_max : float
        Clamping bounds.
    threads : int, optional
        Row bands cast in parallel (None: :func:`~stages.grid.default_threads`).
    rows : (int, int), optional
        Update only the rows ``[lo, hi)`` (the counts are those of the band): for tiled schemes, one call
        per band concurrently on one state (each with its own ``cast``), the same map as one call.

    Returns
    -------
    n_occupied, n_free : int
        Number of occupied and free updates made.

    Examples
    --------
    >>> logodds, stamp, cast = new_state(GridGeometry(0.0, 0.0, 1.0, 4, 1), 0.0)
    >>> cast_logodds(np.array([[0, 0]]), np.array([0, 1]), np.array([[2, 0]]), np.array([0], np.uint8),
    ...              logodds=logodds, stamp=stamp, cast=cast, half_alpha_cells=0.0), logodds.tolist()
    ((1, 2), [[-1.0, -1.0, 1.0, 0.0]])
    """
    origin_cells, indptr, end_cells, end_kind = _checked_beams(origin_cells, indptr, end_cells, end_kind)
    if not (cast.dtype == np.int32 and cast.shape == logodds.shape):
        raise ValueError("cast must be an int32 grid of the shape of logodds")
    if not l_min <= l0 <= l_max:
        raise ValueError(f"need l_min <= l0 <= l_max (got {l_min}, {l0}, {l_max})")
    val, mark, m0, stride = _flat_state(logodds, stamp)
    height, width = logodds.shape
    bounds = _band_bounds(origin_cells, indptr, end_cells, rows, height, threads)
    flags = frame_flags(indptr, end_cells, end_kind, width, height)
    number = val.dtype.type
    model = (number(l_occ - l0), number(l_free - l0), float(half_alpha_cells), number(l_min), number(l_max))
    args = (origin_cells, indptr, end_cells, end_kind, flags, val, mark, m0, stride, width, height)
    if len(bounds) == 2:
        n_occ, n_free = logodds_band(*args, bounds[0], bounds[1], int(frame_offset), *model)
    else:
        n_occ, n_free = logodds_bands(*args, bounds, int(frame_offset), *model)
    return int(n_occ), int(n_free)


def beam_model_logodds(scans: LaserScans, geometry: GridGeometry, *, logodds: np.ndarray, stamp: np.ndarray,
                       z_max: float, clear_range: float, alpha: float, l_occ: float = 1.0, l_free: float = -1.0,
                       l0: float = 0.0, l_min: float = -2.0, l_max: float = 3.5, frame_offset: int = 0
                       ) -> tuple[int, int]:
    """Apply the source system's inverse range sensor model, cell by cell (Thrun, table 9.2), in place.

    For each scan and each grid cell within reach: ``r`` = distance from the sensor to the cell centre,
    ``k`` = the beam nearest in bearing; the cell is skipped when ``|φ − θ_k| > β/2`` (β = the scans'
    angle increment) or ``r > z_k + α/2`` (``r > z_k`` for a no-return, whose ``z_k`` is its cleared
    length); else it gets ``l_occ`` when ``k`` is a return and ``|r − z_k| < α/2``, ``l_free`` when
    ``r ≤ z_k``. Beams are projected on the map plane. Metres in, cells inside.

    Parameters
    ----------
    scans : LaserScans
        The scans (metres).
    geometry : GridGeometry
        The grid.
    logodds : (H, W) float64
        The grid, modified in place; start from ``l0`` everywhere.
    stamp : (H, W) int32
        Per-cell bookkeeping, start at -1 (:func:`new_state`); ``stamp >= 0`` marks cells ever updated.
    z_max, clear_range : float
        As :func:`~stages.grid.scan_beam_lengths`, metres.
    alpha : float
        Obstacle thickness α, metres.
    l_occ, l_free, l0 : float
        Log-odds of the model at a return, on the way to it, and the prior.
    l_min, l_max : float
        Clamping bounds.
    frame_offset : int
        Index of scan 0 among all scans applied to this state (for applying them in batches).

    Returns
    -------
    n_occupied, n_free : int
        Number of occupied and free updates made.

    Examples
    --------
    >>> scans = LaserScans(np.zeros(1), np.array([[0.5, 0.5, 0.0]]), np.eye(3)[None], np.array([[2.0]]), 0.0, 0.1,
    ...                    0.1, 10.0)  # one beam along +x, 2 m; cell 3 lies beyond z + α/2
    >>> geometry = GridGeometry(0.0, 0.0, 1.0, 4, 1); logodds, stamp, _ = new_state(geometry, 0.0)
    >>> beam_model_logodds(scans, geometry, logodds=logodds, stamp=stamp, z_max=10.0, clear_range=10.0,
    ...                    alpha=1.0), logodds.tolist()
    ((1, 2), [[-1.0, -1.0, 1.0, 0.0]])
    """
    length, hit = scan_beam_lengths(scans, z_max=z_max, clear_range=clear_range)
    ends = scan_endpoints(scans, np.where(np.isfinite(length), np.maximum(length, 1e-9), 1.0))
    d = ends[:, :, :2] - scans.sensor_position[:, None, :2]
    bearing = np.arctan2(d[..., 1], d[..., 0])
    flat_len = np.where(np.isfinite(length), np.hypot(d[..., 0], d[..., 1]), np.nan) / geometry.resolution
    sensor = (scans.sensor_position[:, :2] - [geometry.origin_x, geometry.origin_y]) / geometry.resolution
    n_occ, n_free = beam_kernel(np.ascontiguousarray(sensor), np.ascontiguousarray(bearing),
                                np.ascontiguousarray(flat_len), np.ascontiguousarray(hit),
                                float(abs(scans.angle_increment)), float(alpha / 2 / geometry.resolution),
                                logodds, stamp, int(frame_offset),
                                float(l_occ - l0), float(l_free - l0), float(l_min), float(l_max))
    return int(n_occ), int(n_free)


# -- probability and the whole map -----------------------------------------------------------------


def probability_from_logodds(logodds: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Turn log-odds into p_free = 1 − p_occ = 1 / (1 + e^l), NaN where not ``observed``.

    Parameters
    ----------
    logodds : (H, W) float
        Log-odds of occupancy.
    observed : (H, W) bool
        Cells some frame updated.

    Returns
    -------
    (H, W) float32
        The probability that each cell is free; NaN where not observed.

    Examples
    --------
    >>> probability_from_logodds(np.array([[0.0, np.log(3.0), 5.0]]), np.array([[True, True, False]]))
    array([[0.5 , 0.25,  nan]], dtype=float32)
    """
    p = np.full(logodds.shape, np.nan, np.float32)
    p[observed] = 1.0 / (1.0 + np.exp(logodds[observed]))
    return p


def _cast_rays(source: LaserScans | PointMap, geometry: GridGeometry, state: tuple | CompactGrid, *, n_frames: int,
               z_max: float, clear_range: float, alpha: float, model: dict,
               progress: ProgressCallback | None, threads: int | None = None) -> tuple[dict, int, int]:
    """Trace every frame's beams into ``state`` (the ``ray`` variant: a packed state or a compact grid).

    In batches of frames when ``progress`` is given. Returns the beam counts and the numbers of
    occupied and free updates.
    """
    beams = (beams_from_scans(source, geometry, z_max=z_max, clear_range=clear_range)
             if isinstance(source, LaserScans)
             else beams_from_cloud(source, geometry, z_max=z_max, clear_range=clear_range))
    n_occ = n_free = 0
    n_batches = 1 if progress is None else min(50, max(1, n_frames // 20))
    bounds = np.linspace(0, n_frames, n_batches + 1).astype(np.int64)
    half_alpha = alpha / 2 / geometry.resolution
    for b in tracked(range(n_batches), total=n_batches, description="log-odds", progress=progress):
        f0, f1 = bounds[b], bounds[b + 1]
        e0, e1 = beams.indptr[f0], beams.indptr[f1]
        frames = (beams.origin_cells[f0:f1], beams.indptr[f0:f1 + 1] - e0, beams.end_cells[e0:e1], beams.kind[e0:e1])
        if isinstance(state, CompactGrid):
            o, fr = cast_logodds_compact(*frames, state, frame_offset=int(f0), half_alpha_cells=half_alpha,
                                         threads=threads)
        else:
            o, fr = cast_logodds(*frames, logodds=state[0], stamp=state[1], cast=state[2], frame_offset=int(f0),
                                 half_alpha_cells=half_alpha, threads=threads, **model)
        n_occ += o
        n_free += fr
    return beams.counts, n_occ, n_free


def _apply_beam_model(scans: LaserScans, geometry: GridGeometry, state: tuple, *, z_max: float,
                      clear_range: float, alpha: float, model: dict,
                      progress: ProgressCallback | None) -> tuple[dict, int, int]:
    """Apply the per-cell model of every scan, in batches of scans (the ``beam`` variant).

    Returns the beam counts and the numbers of occupied and free updates.
    """
    logodds, stamp, _ = state
    n_frames = scans.n_scans
    length, hit = scan_beam_lengths(scans, z_max=z_max, clear_range=clear_range)
    counts = {"hits": int(hit.sum()), "clears": int((np.isfinite(length) & ~hit).sum()),
              "skipped": int((~np.isfinite(length)).sum())}
    n_occ = n_free = 0
    step = max(1, n_frames // 50)
    for f0 in tracked(range(0, n_frames, step), total=(n_frames + step - 1) // step, description="log-odds (beam)",
                      progress=progress):
        part = scans.replace(scan_time=scans.scan_time[f0:f0 + step],
                             sensor_position=scans.sensor_position[f0:f0 + step],
                             sensor_rotation=scans.sensor_rotation[f0:f0 + step],
                             ranges=scans.ranges[f0:f0 + step])
        o, fr = beam_model_logodds(part, geometry, logodds=logodds, stamp=stamp, z_max=z_max, clear_range=clear_range,
                                   alpha=alpha, frame_offset=f0, **model)
        n_occ += o
        n_free += fr
    return counts, n_occ, n_free


def _new_map_state(geometry: GridGeometry, variant: str, l0: float, l_occ: float, l_free: float, l_min: float,
                   l_max: float) -> tuple | CompactGrid:
    """The ray variant's state: a compact grid when the model reaches few values, else a packed one."""
    if variant != "ray":
        return new_state(geometry, l0)
    if not l_min <= l0 <= l_max:
        raise ValueError(f"need l_min <= l0 <= l_max (got {l_min}, {l0}, {l_max})")
    table = logodds_table(l0, l_occ, l_free, l_min, l_max)
    if table is not None:
        return CompactGrid(geometry, table)
    exact = exact_in_float32(l0, l_occ, l_free, l_min, l_max)
    return new_state(geometry, l0, layout="packed32" if exact else "packed64")


def map_logodds(source: LaserScans | PointMap, geometry: GridGeometry, *, variant: str = "ray", l_occ: float = 1.0,
                l_free: float = -1.0, l0: float = 0.0, alpha: float = 0.1, z_max: float = 6.0,
                clear_range: float | None = None, l_min: float = -2.0, l_max: float = 3.5,
                progress: ProgressCallback | None = None, threads: int | None = None
                ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Log-odds map of laser scans or a z-up point cloud on ``geometry``.

    Parameters
    ----------
    source : LaserScans or PointMap
        The scans, or a z-up cloud (metres).
    geometry : GridGeometry
        The grid.
    variant : {"ray", "beam"}
        Ray casting (:func:`cast_logodds`) or the per-cell model (:func:`beam_model_logodds`, scans only).
    l_occ, l_free, l0 : float
        Log-odds of the model at a return, on the way to it, and the prior.
    alpha : float
        Obstacle thickness α, metres.
    z_max : float
        Readings at or beyond this (metres; for points, the 3D distance) are not returns.
    clear_range : float, optional
        How far no-returns and readings beyond ``z_max`` clear (metres); default ``z_max``; 0 clears
        nothing.
    l_min, l_max : float
        Clamping bounds.
    progress : ProgressCallback, optional
        Told of the batches of frames applied.
    threads : int, optional
        Row bands of the ray kernel (:func:`cast_logodds`; default :func:`~stages.grid.default_threads`).
        The ray variant keeps a compact 2-byte cell (:mod:`~stages.grid.logodds_compact`) when the model
        reaches at most 255 values, else accumulates in float32 (a packed 8-byte cell) when
        :func:`exact_in_float32` says the model is exact in it, else in float64: in every case the map is
        the float64 one, bit for bit.

    Returns
    -------
    logodds : (H, W) float64
        The log-odds of occupancy (``l0`` where no frame updated the cell).
    observed : (H, W) bool
        Cells some frame updated.
    report : dict
        ``frames``, the beam counts (``hits``, ``clears``, ``skipped``, ...), ``occupied_updates``,
        ``free_updates``, ``known_cells``, ``grid`` (``"WxH"``) and ``fps`` (frames per second).

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.2, 0.2, 0.5]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> logodds, observed, report = map_logodds(cloud, GridGeometry(0.0, 0.0, 0.5, 3, 1), alpha=0.0)
    >>> logodds.tolist(), report["occupied_updates"], report["free_updates"]
    ([[-1.0, -1.0, 1.0]], 1, 2)
    """
    clear = z_max if clear_range is None else clear_range
    state = _new_map_state(geometry, variant, l0, l_occ, l_free, l_min, l_max)
    scans = isinstance(source, LaserScans)
    n_frames = source.n_scans if scans else source.n_frames
    if variant == "beam" and not scans:
        raise ValueError("variant 'beam' needs laser scans (the cone model needs beam angles)")
    if variant not in ("ray", "beam"):
        raise ValueError(f"variant must be 'ray' or 'beam' (got {variant!r})")
    model = {"l_occ": l_occ, "l_free": l_free, "l0": l0, "l_min": l_min, "l_max": l_max}
    start = time.perf_counter()
    if variant == "ray":
        counts, n_occ, n_free = _cast_rays(source, geometry, state, n_frames=n_frames, z_max=z_max,
                                           clear_range=clear, alpha=alpha, model=model, progress=progress,
                                           threads=threads)
    else:
        counts, n_occ, n_free = _apply_beam_model(source, geometry, state, z_max=z_max, clear_range=clear,
                                                  alpha=alpha, model=model, progress=progress)
    seconds = time.perf_counter() - start
    if isinstance(state, CompactGrid):
        logodds, observed = state.logodds(), state.observed()
    else:
        logodds = np.array(state[0], np.float64)  # exact: float32 values widen without rounding
        observed = state[1] >= 0
    report = {"frames": int(n_frames), **counts, "occupied_updates": n_occ, "free_updates": n_free,
              "known_cells": int(observed.sum()), "grid": f"{geometry.width}x{geometry.height}",
              "fps": round(n_frames / max(seconds, 1e-9), 1)}
    return logodds, observed, report


def logodds_geometry(source: LaserScans | PointMap, *, resolution: float, padding: float, z_max: float
                     ) -> GridGeometry:
    """Find the automatic extent of a log-odds map: the sensors and their returns, plus padding.

    Parameters
    ----------
    source : LaserScans or PointMap
        The scans (their returns nearer than ``z_max``), or a z-up cloud (its points not IGNORED).
    resolution : float
        Cell size, metres per cell.
    padding : float
        Margin around the bounds, metres.
    z_max : float
        Scan readings at or beyond this are not returns, metres.

    Returns
    -------
    GridGeometry
        On the lattice of whole cells (:func:`~stages.grid.auto_geometry`).

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.2, 0.2, 0.5]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> logodds_geometry(cloud, resolution=0.5, padding=0.0, z_max=6.0).shape
    (1, 3)
    """
    if isinstance(source, LaserScans):
        length, hit = scan_beam_lengths(source, z_max=z_max, clear_range=0.0)
        ends = scan_endpoints(source, np.where(hit, length, 0.0))[hit][:, :2]
        xy = np.vstack([source.sensor_position[:, :2], ends])
    else:
        used = np.zeros(source.n_points, bool)
        used[source.obs_point[source.point_class[source.obs_point] != IGNORED]] = True
        xy = np.vstack([source.frame_position[:, :2], source.points[used, :2]])
    return auto_geometry(xy, resolution, padding)

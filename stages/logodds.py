"""``grid.logodds``: log-odds occupancy with the inverse range sensor model (Thrun et al.,
*Probabilistic Robotics*, ch. 9), for laser scans and for 3D points projected to the ground.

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

Plain functions: :func:`beams_from_scans`, :func:`beams_from_cloud`, :func:`cast_logodds` (the ray
kernel), :func:`beam_model_logodds`, :func:`probability_from_logodds`, :func:`map_logodds`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from pydantic import model_validator

from pipeline.errors import StageError
from pipeline.progress import progress_enabled, track
from pipeline.registry import StageParams, param, stage

from .grid import auto_geometry, fixed_geometry
from .scan import scan_endpoints
from .types import GROUND, IGNORED, OBSTACLE, GridGeometry, LaserScans, PointMap, ProbabilityGrid

BEAM_HIT = 0  #: a return: free on the way, occupied within α/2 of it
BEAM_FREE = 1  #: free all the way to and including the end cell, nothing occupied (no return, ground point)

MAX_CELLS = 100_000_000  # 16 bytes per cell of kernel state


@dataclass(frozen=True)
class Beams:
    """Beams of every frame on a grid: sensor cell, end cell and kind, CSR by frame."""

    origin_cells: np.ndarray  # (F, 2) int64
    indptr: np.ndarray  # (F + 1,) int64
    end_cells: np.ndarray  # (E, 2) int64
    kind: np.ndarray  # (E,) uint8: BEAM_HIT / BEAM_FREE
    counts: dict  # hits, clears, skipped


# -- beams -----------------------------------------------------------------------------------------


def _csr(frame_of_beam: np.ndarray, n_frames: int) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(np.bincount(frame_of_beam, minlength=n_frames))]).astype(np.int64)


def scan_beam_lengths(scans: LaserScans, *, z_max: float, clear_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Per beam: the length to trace (metres along the beam; NaN = skip) and whether it is a return.

    A finite range in ``[range_min, z_max)`` is a return; ``+inf`` and ranges ``>= z_max`` are cleared
    for ``min(range, clear_range)`` without a return; NaN, ``-inf`` and ranges below ``range_min`` are
    skipped.
    """
    r = scans.ranges.astype(np.float64)
    with np.errstate(invalid="ignore"):
        hit = np.isfinite(r) & (r >= scans.range_min) & (r < z_max)
        clear = (np.isposinf(r) | (np.isfinite(r) & (r >= z_max))) & (clear_range > 0)
    length = np.full(r.shape, np.nan)
    length[hit] = r[hit]
    length[clear] = np.minimum(np.where(np.isfinite(r[clear]), r[clear], np.inf), clear_range)
    return length, hit


def beams_from_scans(scans: LaserScans, geometry: GridGeometry, *, z_max: float, clear_range: float) -> Beams:
    """The beams of ``scans`` on ``geometry``: each beam's end point projected on the map's x-y plane."""
    length, hit = scan_beam_lengths(scans, z_max=z_max, clear_range=clear_range)
    use = np.isfinite(length)
    ends = scan_endpoints(scans, np.where(use, length, 0.0))[use][:, :2]
    frame = np.broadcast_to(np.arange(scans.n_scans)[:, None], length.shape)[use]
    kind = np.where(hit[use], BEAM_HIT, BEAM_FREE).astype(np.uint8)
    counts = {"hits": int(hit.sum()), "clears": int((use & ~hit).sum()), "skipped": int((~use).sum())}
    return Beams(geometry.cell_of(scans.sensor_position[:, :2]), _csr(frame, scans.n_scans),
                 geometry.cell_of(ends), kind, counts)


@numba.njit(cache=True, nogil=True)
def _cloud_beams(frame_position, points, point_class, obs_frame, obs_point, origin_x, origin_y, resolution,
                 z_max, clear_range):
    n = obs_frame.shape[0]
    end_cells = np.empty((n, 2), np.int64)
    kind = np.empty(n, np.uint8)
    frame = np.empty(n, np.int64)
    counts = np.zeros(4, np.int64)  # hits, clears, ground, skipped
    m = 0
    for k in range(n):
        f = obs_frame[k]
        i = obs_point[k]
        cls = point_class[i]
        if cls == IGNORED:
            counts[3] += 1
            continue
        dx = points[i, 0] - frame_position[f, 0]
        dy = points[i, 1] - frame_position[f, 1]
        dz = points[i, 2] - frame_position[f, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        x = points[i, 0]
        y = points[i, 1]
        if dist >= z_max:
            if clear_range <= 0.0:
                counts[3] += 1
                continue
            scale = min(dist, clear_range) / dist
            x = frame_position[f, 0] + dx * scale
            y = frame_position[f, 1] + dy * scale
            kind[m] = BEAM_FREE
            counts[1] += 1
        elif cls == OBSTACLE:
            kind[m] = BEAM_HIT
            counts[0] += 1
        else:  # GROUND
            kind[m] = BEAM_FREE
            counts[1] += 1
        if cls == GROUND:
            counts[2] += 1
        end_cells[m, 0] = int(math.floor((x - origin_x) / resolution))
        end_cells[m, 1] = int(math.floor((y - origin_y) / resolution))
        frame[m] = f
        m += 1
    return end_cells[:m], kind[:m], frame[:m], counts


def beams_from_cloud(cloud: PointMap, geometry: GridGeometry, *, z_max: float, clear_range: float) -> Beams:
    """The beams of a z-up ``cloud``: one per observation, from the frame's sensor to the point.

    OBSTACLE points nearer than ``z_max`` (3D distance, metres) are returns; GROUND points clear free
    space up to and including their cell; points at or beyond ``z_max`` clear ``min(distance,
    clear_range)`` along their ray and mark nothing; IGNORED points are skipped.
    """
    ends, kind, frame, c = _cloud_beams(np.ascontiguousarray(cloud.frame_position, np.float64),
                                        np.ascontiguousarray(cloud.points, np.float64),
                                        np.ascontiguousarray(cloud.point_class, np.uint8),
                                        np.ascontiguousarray(cloud.obs_frame, np.int64),
                                        np.ascontiguousarray(cloud.obs_point, np.int64), float(geometry.origin_x),
                                        float(geometry.origin_y), float(geometry.resolution), float(z_max),
                                        float(clear_range))
    counts = {"hits": int(c[0]), "clears": int(c[1]), "ground": int(c[2]), "skipped": int(c[3])}
    return Beams(geometry.cell_of(cloud.frame_position[:, :2]), _csr(frame, cloud.n_frames), ends, kind, counts)


# -- the ray kernel --------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")
def _update(logodds, stamp, x, y, tag, occupied, delta, l_min, l_max):
    """Apply one update to cell (x, y) unless it was updated in this frame (stamp >> 1 == tag)."""
    v = stamp[y, x]
    if v >= 0 and (v >> 1) == tag:
        return 0
    stamp[y, x] = tag * 2 + (1 if occupied else 0)
    value = logodds[y, x] + delta
    if value < l_min:
        value = l_min
    elif value > l_max:
        value = l_max
    logodds[y, x] = value
    return 1


@numba.njit(cache=True, nogil=True)
def _logodds_kernel(origin_cells, indptr, end_cells, end_kind, logodds, stamp, cast, frame_offset,  # noqa: C901
                    d_occ, d_free, half_alpha, l_min, l_max):
    height, width = logodds.shape
    n_occ = 0
    n_free = 0
    for f in range(origin_cells.shape[0]):
        tag = frame_offset + f
        ox = origin_cells[f, 0]
        oy = origin_cells[f, 1]
        for p in range(2):  # pass 0: occupied cells of every return; pass 1: free cells
            for e in range(indptr[f], indptr[f + 1]):
                kind = end_kind[e]
                if p == 0 and kind != 0:
                    continue
                ex = end_cells[e, 0]
                ey = end_cells[e, 1]
                # identical beams (same frame, end cell, kind and pass) are traced once
                bit = 1 if p == 0 else (2 if kind == 0 else 4)
                if 0 <= ex < width and 0 <= ey < height:
                    v = cast[ey, ex]
                    if v >= 0 and (v >> 3) == tag:
                        if v & bit:
                            continue
                        cast[ey, ex] = v | bit
                    else:
                        cast[ey, ex] = tag * 8 + bit
                dxf = float(ex - ox)
                dyf = float(ey - oy)
                zc = math.sqrt(dxf * dxf + dyf * dyf)
                if p == 0:
                    if 0 <= ex < width and 0 <= ey < height:
                        n_occ += _update(logodds, stamp, ex, ey, tag, True, d_occ, l_min, l_max)
                    if half_alpha <= 0.0 or zc == 0.0:
                        continue
                    ux = dxf / zc
                    uy = dyf / zc
                    x0 = ox
                    y0 = oy
                    x1 = int(math.floor(ex + half_alpha * ux + 0.5))
                    y1 = int(math.floor(ey + half_alpha * uy + 0.5))
                else:
                    x0, y0, x1, y1 = ox, oy, ex, ey
                # the source system's Bresenham, as in grid.counters (steep lines swapped, drawn from the
                # left end); cell k of the line is at minor offset (2 dy k + dx) // (2 dx), exactly the
                # incremental error rule, so the occupied pass visits only the cells around the return
                steep = abs(y1 - y0) > abs(x1 - x0)
                if steep:
                    ax0, ay0, ax1, ay1 = y0, x0, y1, x1
                    a_end = ey
                else:
                    ax0, ay0, ax1, ay1 = x0, y0, x1, y1
                    a_end = ex
                if ax0 > ax1:
                    ax0, ax1 = ax1, ax0
                    ay0, ay1 = ay1, ay0
                ddx = ax1 - ax0
                ddy = abs(ay1 - ay0)
                ystep = 1 if ay0 < ay1 else -1
                a_lo, a_hi = ax0, ax1
                if p == 0:
                    reach = int(math.ceil(half_alpha)) + 2
                    a_lo = max(ax0, a_end - reach)
                    a_hi = min(ax1, a_end + reach)
                for a in range(a_lo, a_hi + 1):
                    minor = ay0 + ystep * ((2 * ddy * (a - ax0) + ddx) // (2 * ddx)) if ddx > 0 else ay0
                    if steep:
                        cx, cy = minor, a
                    else:
                        cx, cy = a, minor
                    if not (0 <= cx < width and 0 <= cy < height):
                        continue
                    if kind == 1:
                        n_free += _update(logodds, stamp, cx, cy, tag, False, d_free, l_min, l_max)
                        continue
                    if cx == ex and cy == ey:
                        continue
                    qx = float(cx - ox)
                    qy = float(cy - oy)
                    d = math.sqrt(qx * qx + qy * qy)
                    if p == 0:
                        if abs(d - zc) <= half_alpha:
                            n_occ += _update(logodds, stamp, cx, cy, tag, True, d_occ, l_min, l_max)
                    elif d < zc - half_alpha:
                        n_free += _update(logodds, stamp, cx, cy, tag, False, d_free, l_min, l_max)
    return n_occ, n_free


def new_state(geometry: GridGeometry, l0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fresh kernel state: log-odds (all ``l0``), the per-cell update stamp and the traced-beam stamp."""
    shape = geometry.shape
    return np.full(shape, l0, np.float64), np.full(shape, -1, np.int32), np.full(shape, -1, np.int32)


def cast_logodds(origin_cells: np.ndarray, indptr: np.ndarray, end_cells: np.ndarray, end_kind: np.ndarray, *,
                 logodds: np.ndarray, stamp: np.ndarray, cast: np.ndarray, frame_offset: int = 0,
                 l_occ: float = 1.0, l_free: float = -1.0, l0: float = 0.0, half_alpha_cells: float = 1.0,
                 l_min: float = -2.0, l_max: float = 3.5) -> tuple[int, int]:
    """Ray-cast frames of beams into the log-odds grid ``logodds`` (updated in place).

    For frame ``f`` (beams ``indptr[f]:indptr[f + 1]``) from the sensor cell ``origin_cells[f]``:

    1. every return (``BEAM_HIT``) marks its end cell occupied, and the cells of the Bresenham line from
       the sensor cell to ``end + α/2·u`` (``u`` the beam's direction) whose distance from the sensor cell
       is within ``half_alpha_cells`` of the return's;
    2. every beam frees the cells of its Bresenham line from the sensor cell to its end cell that lie
       nearer than ``distance − α/2`` (a return), or all of them including the end (``BEAM_FREE``).

    A cell takes at most one update per frame, the first (so occupied wins); updates add ``l_occ − l0``
    or ``l_free − l0`` and clamp to ``[l_min, l_max]``. Frames are applied in order: with clamping the
    result depends on the order, so the kernel is serial (it is memory-bound; a frame-parallel version
    would change results, and a cell-partitioned one would have to trace every beam in every thread).

    Parameters
    ----------
    origin_cells : (F, 2) int
        Sensor cell of each frame (may lie outside the grid).
    indptr : (F + 1,) int
    end_cells : (E, 2) int
        End cell of each beam (may lie outside the grid; cells outside are skipped).
    end_kind : (E,) uint8
    logodds : (H, W) float64
        The grid, modified in place; start from ``l0`` everywhere.
    stamp, cast : (H, W) int32
        Per-cell bookkeeping, start at -1 (:func:`new_state`); ``stamp >= 0`` marks cells ever updated.
    frame_offset : int
        Index of frame 0 among all frames cast into this state (for casting in batches).
    half_alpha_cells : float
        Half the obstacle thickness α, in cells.

    Returns
    -------
    n_occupied, n_free : int
        Number of occupied and free updates made.
    """
    origin_cells = np.ascontiguousarray(origin_cells, np.int64)
    end_cells = np.ascontiguousarray(end_cells, np.int64).reshape(-1, 2)
    end_kind = np.ascontiguousarray(end_kind, np.uint8)
    indptr = np.ascontiguousarray(indptr, np.int64)
    if len(indptr) != len(origin_cells) + 1 or indptr[-1] != len(end_cells) or len(end_kind) != len(end_cells):
        raise ValueError("indptr does not match origin_cells / end_cells / end_kind")
    if not (logodds.dtype == np.float64 and stamp.dtype == np.int32 and cast.dtype == np.int32
            and logodds.shape == stamp.shape == cast.shape):
        raise ValueError("logodds (float64), stamp and cast (int32) must be grids of one shape")
    if not l_min <= l0 <= l_max:
        raise ValueError(f"need l_min <= l0 <= l_max (got {l_min}, {l0}, {l_max})")
    n_occ, n_free = _logodds_kernel(origin_cells, indptr, end_cells, end_kind, logodds, stamp, cast,
                                    int(frame_offset), float(l_occ - l0), float(l_free - l0),
                                    float(half_alpha_cells), float(l_min), float(l_max))
    return int(n_occ), int(n_free)


# -- the beam (per-cell cone) model ----------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _beam_kernel(sensor, bearing, length, is_hit, beta, half_alpha, logodds, stamp, frame_offset,  # noqa: C901
                 d_occ, d_free, l_min, l_max):
    height, width = logodds.shape
    n_occ = 0
    n_free = 0
    for s in range(sensor.shape[0]):
        tag = frame_offset + s
        sx = sensor[s, 0]
        sy = sensor[s, 1]
        valid = np.flatnonzero(np.isfinite(length[s]))
        if valid.size == 0:
            continue
        ref = bearing[s, valid[0]]
        rel = np.empty(valid.size)
        reach = 0.0
        for i in range(valid.size):
            b = valid[i]
            rel[i] = (bearing[s, b] - ref + math.pi) % (2 * math.pi) - math.pi
            r = length[s, b] + (half_alpha if is_hit[s, b] else 0.0)
            if r > reach:
                reach = r
        order = np.argsort(rel)
        rel_sorted = rel[order]
        beam_sorted = valid[order]
        x_lo = max(0, int(math.floor(sx - reach)) - 1)
        x_hi = min(width - 1, int(math.floor(sx + reach)) + 1)
        y_lo = max(0, int(math.floor(sy - reach)) - 1)
        y_hi = min(height - 1, int(math.floor(sy + reach)) + 1)
        for iy in range(y_lo, y_hi + 1):
            for ix in range(x_lo, x_hi + 1):
                dx = ix + 0.5 - sx
                dy = iy + 0.5 - sy
                r = math.sqrt(dx * dx + dy * dy)
                if r > reach:
                    continue
                phi = (math.atan2(dy, dx) - ref + math.pi) % (2 * math.pi) - math.pi
                # the nearest beam in bearing: a neighbour in sorted order, wrapping around the circle
                k = np.searchsorted(rel_sorted, phi)
                best = -1
                gap = 1e300
                for c in ((k - 1) % rel_sorted.size, k % rel_sorted.size):
                    g = abs((phi - rel_sorted[c] + math.pi) % (2 * math.pi) - math.pi)
                    if g < gap:
                        gap = g
                        best = c
                if gap > beta / 2:
                    continue
                b = beam_sorted[best]
                z = length[s, b]
                hit = is_hit[s, b]
                if r > (z + half_alpha if hit else z):
                    continue
                if hit and abs(r - z) < half_alpha:
                    delta = d_occ
                    flag = 1
                    n_occ += 1
                elif r <= z:
                    delta = d_free
                    flag = 0
                    n_free += 1
                else:
                    continue
                stamp[iy, ix] = tag * 2 + flag
                value = logodds[iy, ix] + delta
                logodds[iy, ix] = min(max(value, l_min), l_max)
    return n_occ, n_free


def beam_model_logodds(scans: LaserScans, geometry: GridGeometry, *, logodds: np.ndarray, stamp: np.ndarray,
                       z_max: float, clear_range: float, alpha: float, l_occ: float = 1.0, l_free: float = -1.0,
                       l0: float = 0.0, l_min: float = -2.0, l_max: float = 3.5, frame_offset: int = 0
                       ) -> tuple[int, int]:
    """The source system's inverse range sensor model, cell by cell (Thrun, table 9.2), in place.

    For each scan and each grid cell within reach: ``r`` = distance from the sensor to the cell centre,
    ``k`` = the beam nearest in bearing; the cell is skipped when ``|φ − θ_k| > β/2`` (β = the scans'
    angle increment) or ``r > z_k + α/2`` (``r > z_k`` for a no-return, whose ``z_k`` is its cleared
    length); else it gets ``l_occ`` when ``k`` is a return and ``|r − z_k| < α/2``, ``l_free`` when
    ``r ≤ z_k``. Beams are projected on the map plane. Metres in, cells inside.
    """
    length, hit = scan_beam_lengths(scans, z_max=z_max, clear_range=clear_range)
    ends = scan_endpoints(scans, np.where(np.isfinite(length), np.maximum(length, 1e-9), 1.0))
    d = ends[:, :, :2] - scans.sensor_position[:, None, :2]
    bearing = np.arctan2(d[..., 1], d[..., 0])
    flat_len = np.where(np.isfinite(length), np.hypot(d[..., 0], d[..., 1]), np.nan) / geometry.resolution
    sensor = (scans.sensor_position[:, :2] - [geometry.origin_x, geometry.origin_y]) / geometry.resolution
    n_occ, n_free = _beam_kernel(np.ascontiguousarray(sensor), np.ascontiguousarray(bearing),
                                 np.ascontiguousarray(flat_len), np.ascontiguousarray(hit),
                                 float(abs(scans.angle_increment)), float(alpha / 2 / geometry.resolution),
                                 logodds, stamp, int(frame_offset),
                                 float(l_occ - l0), float(l_free - l0), float(l_min), float(l_max))
    return int(n_occ), int(n_free)


# -- probability and the whole map -----------------------------------------------------------------


def probability_from_logodds(logodds: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """p_free = 1 − p_occ = 1 / (1 + e^l) as float32, NaN where not ``observed``.

    >>> probability_from_logodds(np.array([[0.0, np.log(3.0), 5.0]]), np.array([[True, True, False]]))
    array([[0.5 , 0.25,  nan]], dtype=float32)
    """
    p = np.full(logodds.shape, np.nan, np.float32)
    p[observed] = 1.0 / (1.0 + np.exp(logodds[observed]))
    return p


def map_logodds(source: LaserScans | PointMap, geometry: GridGeometry, *, variant: str = "ray", l_occ: float = 1.0,
                l_free: float = -1.0, l0: float = 0.0, alpha: float = 0.1, z_max: float = 6.0,
                clear_range: float | None = None, l_min: float = -2.0, l_max: float = 3.5,
                progress: bool = False) -> tuple[np.ndarray, np.ndarray, dict]:
    """Log-odds map of laser scans or a z-up point cloud on ``geometry``.

    Parameters
    ----------
    source : LaserScans or PointMap
    geometry : GridGeometry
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

    Returns
    -------
    logodds : (H, W) float64
    observed : (H, W) bool
        Cells some frame updated.
    report : dict
    """
    clear = z_max if clear_range is None else clear_range
    logodds, stamp, cast = new_state(geometry, l0)
    scans = isinstance(source, LaserScans)
    n_frames = source.n_scans if scans else source.n_frames
    if variant == "beam" and not scans:
        raise ValueError("variant 'beam' needs laser scans (the cone model needs beam angles)")
    if variant not in ("ray", "beam"):
        raise ValueError(f"variant must be 'ray' or 'beam' (got {variant!r})")
    start = time.perf_counter()
    n_occ = n_free = 0
    if variant == "ray":
        beams = (beams_from_scans(source, geometry, z_max=z_max, clear_range=clear) if scans
                 else beams_from_cloud(source, geometry, z_max=z_max, clear_range=clear))
        counts = beams.counts
        n_batches = 1 if not (progress and progress_enabled()) else min(50, max(1, n_frames // 20))
        bounds = np.linspace(0, n_frames, n_batches + 1).astype(np.int64)
        for b in track(range(n_batches), total=n_batches, description="log-odds", enabled=progress):
            f0, f1 = bounds[b], bounds[b + 1]
            e0, e1 = beams.indptr[f0], beams.indptr[f1]
            o, fr = cast_logodds(beams.origin_cells[f0:f1], beams.indptr[f0:f1 + 1] - e0, beams.end_cells[e0:e1],
                                 beams.kind[e0:e1], logodds=logodds, stamp=stamp, cast=cast, frame_offset=int(f0),
                                 l_occ=l_occ, l_free=l_free, l0=l0, half_alpha_cells=alpha / 2 / geometry.resolution,
                                 l_min=l_min, l_max=l_max)
            n_occ += o
            n_free += fr
    else:
        length, hit = scan_beam_lengths(source, z_max=z_max, clear_range=clear)
        counts = {"hits": int(hit.sum()), "clears": int((np.isfinite(length) & ~hit).sum()),
                  "skipped": int((~np.isfinite(length)).sum())}
        step = max(1, n_frames // 50)
        for f0 in track(range(0, n_frames, step), total=(n_frames + step - 1) // step, description="log-odds (beam)",
                        enabled=progress):
            part = source.replace(scan_time=source.scan_time[f0:f0 + step],
                                  sensor_position=source.sensor_position[f0:f0 + step],
                                  sensor_rotation=source.sensor_rotation[f0:f0 + step],
                                  ranges=source.ranges[f0:f0 + step])
            o, fr = beam_model_logodds(part, geometry, logodds=logodds, stamp=stamp, z_max=z_max, clear_range=clear,
                                       alpha=alpha, l_occ=l_occ, l_free=l_free, l0=l0, l_min=l_min, l_max=l_max,
                                       frame_offset=f0)
            n_occ += o
            n_free += fr
    seconds = time.perf_counter() - start
    observed = stamp >= 0
    report = {"frames": int(n_frames), **counts, "occupied_updates": n_occ, "free_updates": n_free,
              "known_cells": int(observed.sum()), "grid": f"{geometry.width}x{geometry.height}",
              "fps": round(n_frames / max(seconds, 1e-9), 1)}
    return logodds, observed, report


# -- the stage -------------------------------------------------------------------------------------


class LogOddsParams(StageParams):
    source: Literal["auto", "scans", "cloud"] = param(
        "auto", description="map the laser scans or the 3D points (auto: scans when a stage made them)")
    variant: Literal["ray", "beam"] = param("ray", description="ray: ray casting (fast); beam: the source system's "
                                                               "per-cell cone model (slow reference, scans only)")
    resolution: float = param(0.05, unit="m/cell", gt=0, description="cell size")
    extent: Literal["auto", "fixed"] = param(
        "auto", description="auto: bounds of sensors and returns + padding; fixed: x/y min/max")
    padding: float = param(1.0, unit="m", ge=0, description="margin around the automatic bounds")
    x_min: float | None = param(None, unit="m", description="fixed extent")
    x_max: float | None = param(None, unit="m", description="fixed extent")
    y_min: float | None = param(None, unit="m", description="fixed extent")
    y_max: float | None = param(None, unit="m", description="fixed extent")
    l_occ: float = param(1.0, description="log-odds of the model at a return (the source system: +1)")
    l_free: float = param(-1.0, description="log-odds of the model before a return (the source system: -1)")
    l0: float = param(0.0, description="prior log-odds (0: p = 0.5)")
    alpha: float = param(0.1, unit="m", gt=0, description="obstacle thickness α around a return")
    z_max: float = param(6.0, unit="m", gt=0, description="readings at or beyond are not returns (Kinect system: 6)")
    clear_range: float | None = param(None, unit="m", ge=0,
                                      description="no-returns and readings >= z_max clear this far (default z_max)")
    l_min: float = param(-2.0, description="clamp: lowest log-odds (p_occ 0.12)")
    l_max: float = param(3.5, description="clamp: highest log-odds (p_occ 0.97)")

    @model_validator(mode="after")
    def _check(self) -> LogOddsParams:
        if not self.l_free < self.l0 < self.l_occ:
            raise ValueError(f"need l_free < l0 < l_occ (got l_free={self.l_free}, l0={self.l0}, l_occ={self.l_occ}): "
                             "a return must raise the occupancy and a pass lower it")
        if not self.l_min < self.l0 < self.l_max:
            raise ValueError(f"need l_min < l0 < l_max (got l_min={self.l_min}, l0={self.l0}, l_max={self.l_max})")
        bounds = {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max}
        if self.extent == "fixed":
            missing = [k for k, v in bounds.items() if v is None]
            if missing:
                raise ValueError(f"extent 'fixed' needs {', '.join(missing)}")
            if self.x_min >= self.x_max or self.y_min >= self.y_max:
                raise ValueError("fixed extent needs x_min < x_max and y_min < y_max")
            cells = (self.x_max - self.x_min) * (self.y_max - self.y_min) / self.resolution ** 2
            if cells > MAX_CELLS:
                raise ValueError(f"'resolution' {self.resolution} gives {cells:.3g} cells (max {MAX_CELLS:.3g})")
        elif any(v is not None for v in bounds.values()):
            raise ValueError("x/y min/max given but extent is 'auto' (set extent: fixed)")
        return self


def _check_finite(name: str, what: str, positions: np.ndarray, rotations: np.ndarray) -> None:
    bad = ~(np.isfinite(positions).all(axis=1) & np.isfinite(rotations).all(axis=(1, 2)))
    if bad.any():
        raise StageError(name, f"{what} {int(np.flatnonzero(bad)[0])} has a non-finite pose")


def logodds_geometry(source: LaserScans | PointMap, params: LogOddsParams) -> GridGeometry:
    """The grid: the fixed extent, or the bounds of the sensors and their returns (within ``z_max``)."""
    if params.extent == "fixed":
        return fixed_geometry(params.x_min, params.x_max, params.y_min, params.y_max, params.resolution)
    if isinstance(source, LaserScans):
        length, hit = scan_beam_lengths(source, z_max=params.z_max, clear_range=0.0)
        ends = scan_endpoints(source, np.where(hit, length, 0.0))[hit][:, :2]
        xy = np.vstack([source.sensor_position[:, :2], ends])
    else:
        used = np.zeros(source.n_points, bool)
        used[source.obs_point[source.point_class[source.obs_point] != IGNORED]] = True
        xy = np.vstack([source.frame_position[:, :2], source.points[used, :2]])
    return auto_geometry(xy, params.resolution, params.padding)


@stage("grid.logodds", version=1, params=LogOddsParams, optional_inputs=("scans", "cloud"),
       needs_one_of=("scans", "cloud"),
       outputs=("probability",),
       description="Log-odds occupancy, inverse range sensor model, of laser scans or 3D points (one update per "
                   "cell per frame, clamped)")
def run_logodds(inputs: dict, params: LogOddsParams) -> dict:
    name = "grid.logodds"
    scans: LaserScans | None = inputs.get("scans")
    cloud: PointMap | None = inputs.get("cloud")
    which = params.source
    if which == "auto":
        which = "scans" if scans is not None else "cloud"
    source = scans if which == "scans" else cloud
    if source is None:
        raise StageError(name, f"needs a {which!r} input but no earlier stage produces one "
                               "(add load.carmen or transform.depth_to_scan for scans, load.* for a cloud)")
    if which == "scans":
        if source.n_scans == 0:
            raise StageError(name, "no scans")
        _check_finite(name, "scan", source.sensor_position, source.sensor_rotation)
        frame_xy = source.sensor_position[:, :2].copy()
    else:
        if source.up != "+z":
            raise StageError(name, f"cloud is not in the z-up ground frame (up is {source.up!r}); "
                                   "add a transform.ground_frame stage before it")
        if source.n_frames == 0 or source.n_observations == 0:
            raise StageError(name, "cloud has no frames or no observed points (was load.rgbd's output 'depth'? "
                                   "then map its scans)")
        _check_finite(name, "frame", source.frame_position, source.frame_rotation)
        frame_xy = source.frame_position[:, :2].copy()
        if params.variant == "beam":
            raise StageError(name, "variant 'beam' needs laser scans (source 'scans'), not 3D points")
    geometry = logodds_geometry(source, params)
    if geometry.width * geometry.height > MAX_CELLS:
        raise StageError(name, f"the extent gives {geometry.width}x{geometry.height} cells (max {MAX_CELLS:.3g}); "
                               "raise 'resolution' or use a fixed extent")
    logodds, observed, report = map_logodds(source, geometry, variant=params.variant, l_occ=params.l_occ,
                                            l_free=params.l_free, l0=params.l0, alpha=params.alpha,
                                            z_max=params.z_max, clear_range=params.clear_range, l_min=params.l_min,
                                            l_max=params.l_max, progress=True)
    if report["known_cells"] == 0:
        raise StageError(name, "no beam reached the grid (every return beyond z_max, or outside a fixed extent)")
    p_free = probability_from_logodds(logodds, observed)
    return {"probability": ProbabilityGrid(geometry, p_free, frame_xy), "report": {"source": which, **report}}

"""The beams of the log-odds model on a grid: from laser scans or from a z-up cloud's observations.

A beam runs from its frame's sensor cell to an end cell and is a return (:data:`BEAM_HIT`: free on
the way, occupied within α/2 of it) or not (:data:`BEAM_FREE`: free up to and including its end).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import GridGeometry, LaserScans, PointMap
from ..transform.scan import scan_endpoints
from ._logodds_kernels import BEAM_FREE, BEAM_HIT, cloud_beams
from ._numba_blas import preload_blas_table

preload_blas_table()  # numba's first kernel load then skips `import scipy.linalg` (0.25 s)


@dataclass(frozen=True)
class Beams:
    """Beams of every frame on a grid: sensor cell, end cell and kind, CSR by frame.

    Attributes
    ----------
    origin_cells : (F, 2) int64
        Sensor cell of each frame (may lie outside the grid).
    indptr : (F + 1,) int64
        Beams of frame ``f`` are ``indptr[f]:indptr[f + 1]``.
    end_cells : (E, 2) int64
        End cell of each beam (may lie outside the grid).
    kind : (E,) uint8
        :data:`BEAM_HIT` or :data:`BEAM_FREE`.
    counts : dict
        ``hits``, ``clears``, ``skipped`` (and ``ground`` for a cloud).
    """

    origin_cells: np.ndarray  # (F, 2) int64
    indptr: np.ndarray  # (F + 1,) int64
    end_cells: np.ndarray  # (E, 2) int64
    kind: np.ndarray  # (E,) uint8: BEAM_HIT / BEAM_FREE
    counts: dict  # hits, clears, skipped


def _csr(frame_of_beam: np.ndarray, n_frames: int) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(np.bincount(frame_of_beam, minlength=n_frames))]).astype(np.int64)


def scan_beam_lengths(scans: LaserScans, *, z_max: float, clear_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Per beam: the length to trace and whether it is a return.

    A finite range in ``[range_min, z_max)`` is a return; ``+inf`` and ranges ``>= z_max`` are cleared
    for ``min(range, clear_range)`` without a return; NaN, ``-inf`` and ranges below ``range_min`` are
    skipped.

    Parameters
    ----------
    scans : LaserScans
        The scans (ranges in metres).
    z_max : float
        Readings at or beyond this are not returns, metres.
    clear_range : float
        How far no-returns and readings beyond ``z_max`` clear, metres (0: not at all).

    Returns
    -------
    length : (S, B) float64
        Metres along the beam to trace; NaN = skip the beam.
    hit : (S, B) bool
        Whether the beam is a return.

    Examples
    --------
    >>> scans = LaserScans(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None],
    ...                    np.array([[1.0, np.inf, 7.0, np.nan]], np.float32), 0.0, 0.1, 0.1, 8.0)
    >>> length, hit = scan_beam_lengths(scans, z_max=6.0, clear_range=2.0)
    >>> length.tolist(), hit.tolist()
    ([[1.0, 2.0, 2.0, nan]], [[True, False, False, False]])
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
    """Make the beams of ``scans`` on ``geometry``: each beam's end point projected on the map's x-y plane.

    Parameters
    ----------
    scans : LaserScans
        The scans (metres).
    geometry : GridGeometry
        The grid.
    z_max, clear_range : float
        As :func:`scan_beam_lengths`, metres.

    Returns
    -------
    Beams
        One beam per return or cleared reading; ``counts`` has ``hits``, ``clears``, ``skipped``.

    Examples
    --------
    Four beams a quarter turn apart from the centre of a 5 × 5 grid of 1 m cells: a return at 1 m
    (east), a no-return and a reading beyond ``z_max`` cleared for 2 m (north, west), a NaN skipped:

    >>> scans = LaserScans(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None],
    ...                    np.array([[1.0, np.inf, 7.0, np.nan]], np.float32), 0.0, np.pi / 2, 0.1, 8.0)
    >>> beams = beams_from_scans(scans, GridGeometry(-2.5, -2.5, 1.0, 5, 5), z_max=6.0, clear_range=2.0)
    >>> beams.origin_cells.tolist(), beams.end_cells.tolist(), beams.kind.tolist(), beams.indptr.tolist()
    ([[2, 2]], [[3, 2], [2, 4], [0, 2]], [0, 1, 1], [0, 3])
    """
    length, hit = scan_beam_lengths(scans, z_max=z_max, clear_range=clear_range)
    use = np.isfinite(length)
    ends = scan_endpoints(scans, np.where(use, length, 0.0))[use][:, :2]
    frame = np.broadcast_to(np.arange(scans.n_scans)[:, None], length.shape)[use]
    kind = np.where(hit[use], BEAM_HIT, BEAM_FREE).astype(np.uint8)
    counts = {"hits": int(hit.sum()), "clears": int((use & ~hit).sum()), "skipped": int((~use).sum())}
    return Beams(geometry.cell_of(scans.sensor_position[:, :2]), _csr(frame, scans.n_scans),
                 geometry.cell_of(ends), kind, counts)


def beams_from_cloud(cloud: PointMap, geometry: GridGeometry, *, z_max: float, clear_range: float) -> Beams:
    """Make the beams of a z-up ``cloud``: one per observation, from the frame's sensor to the point.

    OBSTACLE points nearer than ``z_max`` (3D distance, metres) are returns; GROUND points clear free
    space up to and including their cell; points at or beyond ``z_max`` clear ``min(distance,
    clear_range)`` along their ray and mark nothing; IGNORED points are skipped.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud (metres).
    geometry : GridGeometry
        The grid.
    z_max : float
        Points at or beyond this 3D distance from their sensor are not returns, metres.
    clear_range : float
        How far those points clear along their ray, metres (0: they are skipped).

    Returns
    -------
    Beams
        ``counts`` has ``hits``, ``clears``, ``ground`` (GROUND points among the clears) and ``skipped``.

    Examples
    --------
    >>> cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.2, 0.2, 0.5]]),
    ...                  np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32))
    >>> beams = beams_from_cloud(cloud, GridGeometry(0.0, 0.0, 0.5, 3, 1), z_max=6.0, clear_range=6.0)
    >>> beams.origin_cells.tolist(), beams.end_cells.tolist(), beams.kind.tolist(), beams.counts["hits"]
    ([[0, 0]], [[2, 0]], [0], 1)
    """
    ends, kind, frame, c = cloud_beams(np.ascontiguousarray(cloud.frame_position, np.float64),
                                       np.ascontiguousarray(cloud.points, np.float64),
                                       np.ascontiguousarray(cloud.point_class, np.uint8),
                                       np.ascontiguousarray(cloud.obs_frame, np.int64),
                                       np.ascontiguousarray(cloud.obs_point, np.int64), float(geometry.origin_x),
                                       float(geometry.origin_y), float(geometry.resolution), float(z_max),
                                       float(clear_range))
    counts = {"hits": int(c[0]), "clears": int(c[1]), "ground": int(c[2]), "skipped": int(c[3])}
    return Beams(geometry.cell_of(cloud.frame_position[:, :2]), _csr(frame, cloud.n_frames), ends, kind, counts)

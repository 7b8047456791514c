"""One long sequence across workers: the counter model cast in contiguous chunks of frames, then summed.

Counters add: the visit and occupied votes of a sequence are the sums of the votes of its frames (local
counters never span frames), so :func:`count_partitioned` gives the single-process map cell for cell.
The chunks run on a :class:`concurrent.futures.ProcessPoolExecutor` by default, or on any executor with
``submit`` (or ``map``) such as a ``dask.distributed.Client``.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from ..model import CounterGrid, GridGeometry, LaserScans, PointMap
from ..progress import ProgressCallback
from .beams import beams_from_cloud, beams_from_scans
from .counters import count_observations
from .logodds import cast_logodds
from .logodds_state import _row_bands, exact_in_float32, new_state


def frame_chunks(cloud: PointMap, chunks: int) -> np.ndarray:
    """Split the frames into at most ``chunks`` contiguous runs of about equal observation counts.

    Parameters
    ----------
    cloud : PointMap
        Its observations are sorted by frame.
    chunks : int
        Wanted number of chunks, at least 1.

    Returns
    -------
    (K + 1,) int64
        Frame bounds: chunk ``k`` is frames ``bounds[k]:bounds[k + 1]``; every chunk has a frame.

    Examples
    --------
    >>> cloud = PointMap(np.arange(3.0), np.zeros((3, 3)), np.repeat(np.eye(3)[None], 3, 0),
    ...                  np.array([[1.0, 0, 0], [2.0, 0, 0]]), np.zeros(2, np.uint8), np.array([0, 0, 1, 2], np.int32),
    ...                  np.array([0, 1, 1, 1], np.int32))
    >>> frame_chunks(cloud, 2).tolist()  # frame 0 has two observations, frames 1 and 2 one each
    [0, 1, 3]
    """
    if chunks < 1:
        raise ValueError(f"chunks must be at least 1, got {chunks}")
    counts = np.bincount(cloud.obs_frame, minlength=cloud.n_frames)
    cumulative = np.concatenate([[0], np.cumsum(counts)])
    targets = np.linspace(0, cumulative[-1], chunks + 1)[1:-1]
    inner = np.searchsorted(cumulative, targets, side="left")
    return np.unique(np.concatenate([[0], np.clip(inner, 1, cloud.n_frames), [cloud.n_frames]])).astype(np.int64)


def frame_slice(cloud: PointMap, f0: int, f1: int) -> PointMap:
    """The frames ``f0:f1`` of ``cloud``, their observations and only the points they observe.

    Parameters
    ----------
    cloud : PointMap
        Observations sorted by frame.
    f0, f1 : int
        Frame range.

    Returns
    -------
    PointMap
        Frames renumbered from 0, points renumbered in their original order.

    Examples
    --------
    >>> cloud = PointMap(np.arange(3.0), np.zeros((3, 3)), np.repeat(np.eye(3)[None], 3, 0),
    ...                  np.array([[1.0, 0, 0], [2.0, 0, 0]]), np.zeros(2, np.uint8), np.array([0, 0, 1, 2], np.int32),
    ...                  np.array([0, 1, 1, 1], np.int32))
    >>> part = frame_slice(cloud, 1, 3)
    >>> part.points.tolist(), part.obs_frame.tolist(), part.obs_point.tolist()
    ([[2.0, 0.0, 0.0]], [0, 1], [0, 0])
    """
    e0, e1 = np.searchsorted(cloud.obs_frame, [f0, f1], side="left")
    obs_point = cloud.obs_point[e0:e1]
    used = np.unique(obs_point)
    return PointMap(frame_time=cloud.frame_time[f0:f1], frame_position=cloud.frame_position[f0:f1],
                    frame_rotation=cloud.frame_rotation[f0:f1], points=cloud.points[used],
                    point_class=cloud.point_class[used],
                    obs_frame=(cloud.obs_frame[e0:e1] - f0).astype(np.int32),
                    obs_point=np.searchsorted(used, obs_point).astype(np.int32), up=cloud.up, units=cloud.units)


def _count_chunk(task: tuple) -> tuple[np.ndarray, np.ndarray, dict]:
    """Count one chunk (runs on a worker): its visit and occupied votes and its report."""
    chunk, geometry, kwargs = task
    counters, report = count_observations(chunk, geometry, **kwargs)
    return counters.visit, counters.occupied, report


def _run_tasks(function, tasks: list[tuple], executor) -> list:
    """Results of ``function`` over ``tasks``, in order, on ``executor`` (None: a process pool)."""
    if executor is None:
        # forkserver: a fork of a process whose numba threads are running is not safe
        with ProcessPoolExecutor(max_workers=len(tasks), mp_context=multiprocessing.get_context("forkserver")) as pool:
            return list(pool.map(function, tasks))
    if hasattr(executor, "submit"):
        futures = [executor.submit(function, task) for task in tasks]
        return [future.result() for future in futures]
    return list(executor.map(function, tasks))


def count_partitioned(cloud: PointMap, geometry: GridGeometry, *, chunks: int, executor=None,
                      progress: ProgressCallback | None = None, **count_kwargs) -> tuple[CounterGrid, dict]:
    """Cast the frames of ``cloud`` in ``chunks`` contiguous chunks on workers and sum their counters.

    Equals :func:`~stages.grid.count_observations` on the whole cloud cell for cell.

    Parameters
    ----------
    cloud : PointMap
        A z-up cloud.
    geometry : GridGeometry
        The grid every chunk is cast on.
    chunks : int
        Number of chunks (at least 1; at most one per frame).
    executor : optional
        Anything with ``submit`` (futures with ``result()``) or ``map``: a ``concurrent.futures`` executor or
        a ``dask.distributed.Client``. Default: a process pool of ``chunks`` workers, started and shut down here.
    progress : ProgressCallback, optional
        Told once, when every chunk has been summed.
    **count_kwargs
        ``local``, ``ground_rays``, ``threads`` of :func:`~stages.grid.count_observations` (``threads``
        defaults to 1 per worker here).

    Returns
    -------
    counters : CounterGrid
        The summed votes.
    report : dict
        ``rays``, ``skipped_outside`` and ``grid`` as :func:`~stages.grid.count_observations`, and the
        number of ``partitions`` used.

    Examples
    --------
    Three frames at the origin, looking at points in cells 1 and 2 (frame 0 sees both), in two chunks on
    two threads:

    >>> from concurrent.futures import ThreadPoolExecutor
    >>> cloud = PointMap(np.arange(3.0), np.zeros((3, 3)), np.repeat(np.eye(3)[None], 3, 0),
    ...                  np.array([[1.0, 0, 0], [2.0, 0, 0]]), np.zeros(2, np.uint8), np.array([0, 0, 1, 2], np.int32),
    ...                  np.array([0, 1, 1, 1], np.int32))
    >>> with ThreadPoolExecutor(2) as pool:
    ...     counters, report = count_partitioned(cloud, GridGeometry(0.0, 0.0, 1.0, 3, 1), chunks=2, executor=pool)
    >>> counters.visit.tolist(), counters.occupied.tolist(), report["rays"], report["partitions"]
    ([[3, 3, 3]], [[0, 1, 3]], 4, 2)
    """
    bounds = frame_chunks(cloud, chunks)
    kwargs = {"threads": 1, **count_kwargs}
    tasks = [(frame_slice(cloud, int(f0), int(f1)), geometry, kwargs)
             for f0, f1 in zip(bounds[:-1], bounds[1:], strict=True)]
    results = _run_tasks(_count_chunk, tasks, executor)
    visit = np.zeros(geometry.shape, np.int32)
    occupied = np.zeros(geometry.shape, np.int32)
    for v, o, _ in results:
        visit += v
        occupied += o
    if progress is not None:
        progress(len(tasks), len(tasks), "ray casting")
    counters = CounterGrid(geometry, visit, occupied, cloud.frame_position[:, :2].copy())
    report = {"rays": sum(r["rays"] for _, _, r in results),
              "skipped_outside": sum(r["skipped_outside"] for _, _, r in results),
              "grid": f"{geometry.width}x{geometry.height}", "partitions": len(tasks)}
    return counters, report


@contextlib.contextmanager
def partition_executor(kind: str, workers: int) -> Iterator[object | None]:
    """The executor for :func:`count_partitioned` of ``kind`` ``"local"`` or ``"dask"``.

    Parameters
    ----------
    kind : str
        ``"local"``: None (a process pool of ``workers``); ``"dask"``: inside a Dask task (a Dask batch),
        a ``worker_client`` (the task secedes while it waits); else the current ``dask.distributed`` client
        when there is one, else a ``LocalCluster`` of ``workers`` processes, closed on exit.
    workers : int
        Worker processes to start.

    Yields
    ------
    executor or None

    Examples
    --------
    >>> with partition_executor("local", 2) as executor:
    ...     print(executor)  # count_partitioned then starts its own process pool
    None
    >>> with partition_executor("ssh", 2):
    ...     pass
    Traceback (most recent call last):
    ValueError: partition executor must be 'local' or 'dask', got 'ssh'
    """
    if kind == "local":
        yield None
        return
    if kind != "dask":
        raise ValueError(f"partition executor must be 'local' or 'dask', got {kind!r}")
    try:
        import distributed
    except ImportError:
        raise ValueError("partition_executor dask needs Dask distributed: pip install 'cloudgrid[dask]'") from None
    try:
        distributed.get_worker()
        on_worker = True
    except ValueError:
        on_worker = False
    if on_worker:  # inside a Dask task: secede from the worker's thread pool while the chunks run (no deadlock)
        with distributed.worker_client() as client:
            yield client
        return
    try:
        current = distributed.get_client()
    except ValueError:  # no client in this process
        current = None
    if current is not None:
        yield current
        return
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, distributed.Client(cluster) as client:
        yield client


def _cast_tile(task: tuple) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Cast every beam, in frame order, into the rows ``[lo, hi)`` only (runs on a worker)."""
    beams, geometry, (lo, hi), layout, kwargs = task
    logodds, stamp, cast = new_state(geometry, kwargs["l0"], layout=layout)
    n_occ, n_free = cast_logodds(beams.origin_cells, beams.indptr, beams.end_cells, beams.kind, logodds=logodds,
                                 stamp=stamp, cast=cast, threads=1, rows=(lo, hi), **kwargs)
    return np.array(logodds[lo:hi], np.float64), stamp[lo:hi] >= 0, n_occ, n_free


def map_logodds_tiled(source: LaserScans | PointMap, geometry: GridGeometry, *, tiles: int, executor=None,
                      l_occ: float = 1.0, l_free: float = -1.0, l0: float = 0.0, alpha: float = 0.1,
                      z_max: float = 6.0, clear_range: float | None = None, l_min: float = -2.0,
                      l_max: float = 3.5) -> tuple[np.ndarray, np.ndarray, dict]:
    """The ``ray`` log-odds map of :func:`~stages.grid.map_logodds`, cast in row tiles on workers.

    With clamping the map depends on the order of the updates, so frames cannot be split. The grid is
    split instead into ``tiles`` bands of rows of about equal work; each worker traces every beam in
    frame order but writes only its tile, so every cell sees the same updates in the same order as the
    serial map, which this equals bit for bit.

    Parameters
    ----------
    source : LaserScans or PointMap
        The scans, or a z-up cloud (metres).
    geometry : GridGeometry
        The grid.
    tiles : int
        Number of row tiles (at least 1; fewer when the grid has fewer rows).
    executor : optional
        As :func:`count_partitioned` (default: a process pool of ``tiles`` workers).
    l_occ, l_free, l0, alpha, z_max, clear_range, l_min, l_max : float
        The model, as :func:`~stages.grid.map_logodds`.

    Returns
    -------
    logodds : (H, W) float64
        The log-odds of occupancy (``l0`` where no frame updated the cell).
    observed : (H, W) bool
        Cells some frame updated.
    report : dict
        ``tiles`` used, ``occupied_updates``, ``free_updates``, ``known_cells`` and ``grid``.

    Examples
    --------
    Three frames, one per row, each with a return three cells to its right, in two row tiles on two
    threads (α = 0: the end cell occupied, the cells before it free):

    >>> from concurrent.futures import ThreadPoolExecutor
    >>> rows = np.array([[0.5, 0.5, 0.0], [0.5, 1.5, 0.0], [0.5, 2.5, 0.0]])
    >>> cloud = PointMap(np.arange(3.0), rows, np.repeat(np.eye(3)[None], 3, 0), rows + [3.0, 0.0, 0.0],
    ...                  np.zeros(3, np.uint8), np.arange(3, dtype=np.int32), np.arange(3, dtype=np.int32))
    >>> with ThreadPoolExecutor(2) as pool:
    ...     logodds, observed, report = map_logodds_tiled(cloud, GridGeometry(0.0, 0.0, 1.0, 4, 3), tiles=2,
    ...                                                   executor=pool, alpha=0.0)
    >>> logodds.tolist(), int(observed.sum()), report["tiles"], report["free_updates"]
    ([[-1.0, -1.0, -1.0, 1.0], [-1.0, -1.0, -1.0, 1.0], [-1.0, -1.0, -1.0, 1.0]], 12, 2, 9)
    """
    if tiles < 1:
        raise ValueError(f"tiles must be at least 1, got {tiles}")
    clear = z_max if clear_range is None else clear_range
    beams = (beams_from_scans(source, geometry, z_max=z_max, clear_range=clear) if isinstance(source, LaserScans)
             else beams_from_cloud(source, geometry, z_max=z_max, clear_range=clear))
    origin, indptr, ends = (np.ascontiguousarray(a, np.int64) for a in (beams.origin_cells, beams.indptr,
                                                                         beams.end_cells))
    bounds = np.unique(_row_bands(origin, indptr, ends, 0, geometry.height, min(tiles, geometry.height)))
    layout = "packed32" if exact_in_float32(l0, l_occ, l_free, l_min, l_max) else "packed64"
    kwargs = {"l_occ": l_occ, "l_free": l_free, "l0": l0, "l_min": l_min, "l_max": l_max,
              "half_alpha_cells": alpha / 2 / geometry.resolution}
    tasks = [(beams, geometry, (int(lo), int(hi)), layout, kwargs)
             for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    results = _run_tasks(_cast_tile, tasks, executor)
    logodds = np.concatenate([r[0] for r in results])
    observed = np.concatenate([r[1] for r in results])
    report = {"tiles": len(tasks), "occupied_updates": sum(r[2] for r in results),
              "free_updates": sum(r[3] for r in results), "known_cells": int(observed.sum()),
              "grid": f"{geometry.width}x{geometry.height}"}
    return logodds, observed, report

"""One long sequence across workers: the partitioned counter map and the tiled log-odds map on 2 workers
against their serial maps, in one invocation.

    python bench/partition.py [--runs 3] [--workers 2]

Counters: W1 of bench/workloads.py (1000 keyframes x 1000 points, 5 cm cells) as a z-up PointMap, cast
serially by ``count_observations`` (1 kernel thread, and ``--workers`` kernel threads for reference), and
by ``count_partitioned`` in ``--workers`` chunks. Log-odds: the Intel CARMEN log (all scans, 5 cm cells)
by ``map_logodds`` (1 thread) and ``map_logodds_tiled`` in ``--workers`` row tiles (skipped when
/work/shared/data is absent). The worker pool is started once and warmed (numba loads its cached
kernels in every worker); the time of a cold pool started for one map is printed too. Every timing is
the median of ``--runs``; each partitioned map is checked equal to its serial map cell for cell.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import workloads

from stages.grid import count_observations, logodds_geometry, map_logodds
from stages.grid.partition import count_partitioned, map_logodds_tiled
from stages.model import GridGeometry, PointMap

CARMEN = Path("/work/shared/data/carmen/intel-corrected.log.gz")


def w1_cloud() -> tuple[PointMap, GridGeometry]:
    w = workloads.w1()
    n_frames, n_obs = len(w.origins_m), len(w.ends_m)
    frames = np.repeat(np.arange(n_frames, dtype=np.int32), np.diff(w.indptr))
    cloud = PointMap(frame_time=np.arange(n_frames, dtype=float),
                     frame_position=np.c_[w.origins_m, np.zeros(n_frames)],
                     frame_rotation=np.repeat(np.eye(3)[None], n_frames, axis=0),
                     points=np.c_[w.ends_m, np.full(n_obs, 0.5)], point_class=np.zeros(n_obs, np.uint8),
                     obs_frame=frames, obs_point=np.arange(n_obs, dtype=np.int32))
    x0, y0 = (np.minimum(w.origins_m.min(0), w.ends_m.min(0)) // w.resolution - 1) * w.resolution
    x1, y1 = np.maximum(w.origins_m.max(0), w.ends_m.max(0)) + 2 * w.resolution
    geometry = GridGeometry(float(x0), float(y0), w.resolution, int((x1 - x0) / w.resolution),
                            int((y1 - y0) / w.resolution))
    return cloud, geometry


def median_time(function, runs: int):
    times, result = [], None
    for _ in range(runs):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def bench_counters(pool, workers: int, runs: int) -> None:
    cloud, geometry = w1_cloud()
    print(f"counters: W1 {cloud.n_frames} frames, {cloud.n_observations} rays, grid {geometry.width}x{geometry.height}")
    serial_t, (serial, _) = median_time(lambda: count_observations(cloud, geometry, threads=1), runs)
    threads_t, _ = median_time(lambda: count_observations(cloud, geometry, threads=workers), runs)
    part_t, (part, _) = median_time(lambda: count_partitioned(cloud, geometry, chunks=workers, executor=pool), runs)
    cold_t, (cold, _) = median_time(lambda: count_partitioned(cloud, geometry, chunks=workers), 1)
    for other in (part, cold):
        assert np.array_equal(other.visit, serial.visit) and np.array_equal(other.occupied, serial.occupied)
    print(f"  serial, 1 thread                 {serial_t:7.3f} s")
    print(f"  serial, {workers} numba threads          {threads_t:7.3f} s   x{serial_t / threads_t:.2f}")
    print(f"  partitioned, {workers} warm workers      {part_t:7.3f} s   x{serial_t / part_t:.2f}   (equal: yes)")
    print(f"  partitioned, cold pool of {workers}      {cold_t:7.3f} s   x{serial_t / cold_t:.2f}")


def bench_logodds(pool, workers: int, runs: int) -> None:
    if not CARMEN.exists():
        print(f"log-odds: skipped ({CARMEN} absent)")
        return
    from stages.io.carmen import read_carmen

    scans, _ = read_carmen(CARMEN)
    model = {"z_max": 40.0, "alpha": 0.1}
    geometry = logodds_geometry(scans, resolution=0.05, padding=0.5, z_max=40.0)
    print(f"log-odds: {CARMEN.name}, {scans.n_scans} scans, grid {geometry.width}x{geometry.height}")
    serial_t, (serial, seen, _) = median_time(lambda: map_logodds(scans, geometry, threads=1, **model), runs)
    threads_t, _ = median_time(lambda: map_logodds(scans, geometry, threads=workers, **model), runs)
    tiled_t, (tiled, tiled_seen, _) = median_time(
        lambda: map_logodds_tiled(scans, geometry, tiles=workers, executor=pool, **model), runs)
    assert np.array_equal(tiled, serial) and np.array_equal(tiled_seen, seen)
    print(f"  serial, 1 thread                 {serial_t:7.3f} s")
    print(f"  serial, {workers} numba row bands        {threads_t:7.3f} s   x{serial_t / threads_t:.2f}")
    print(f"  tiled, {workers} warm workers            {tiled_t:7.3f} s   x{serial_t / tiled_t:.2f}   (equal: yes)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    print(f"cores: {os.cpu_count()}, workers: {args.workers}, median of {args.runs} runs")
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("forkserver")) as pool:
        cloud, geometry = w1_cloud()
        count_partitioned(cloud, geometry, chunks=args.workers, executor=pool)  # warm: numba loads its kernels
        bench_counters(pool, args.workers, args.runs)
        bench_logodds(pool, args.workers, args.runs)


if __name__ == "__main__":
    main()

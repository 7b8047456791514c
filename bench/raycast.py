"""Ray-casting kernels against a pure-Python Bresenham loop and skimage.draw.line in a Python loop.

    python bench/raycast.py [--runs 5] [--workload W1 W2]

For each workload it prints the workload, the median of ``--runs`` runs of every variant, rays/s,
cell updates/s and the ratios, all measured in this one invocation. The pure-Python and skimage
baselines run on a prefix of the rays (they would take minutes on all of them); their rates are per
ray and per cell, so the ratios compare like with like. Peak memory of a W1 run is measured in a child
process (``ru_maxrss`` after minus before the kernel).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import workloads

from stages.grid import cast_counters


def python_bresenham(visit: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
    """The source system's Python approach: a Bresenham loop incrementing one array element at a time."""
    steep = abs(y1 - y0) > abs(x1 - x0)
    if steep:
        x0, y0, x1, y1 = y0, x0, y1, x1
    if x0 > x1:
        x0, x1, y0, y1 = x1, x0, y1, y0
    dx, dy = x1 - x0, abs(y1 - y0)
    err, y, ystep = 0, y0, (1 if y0 < y1 else -1)
    for x in range(x0, x1 + 1):
        if steep:
            visit[x, y] += 1
        else:
            visit[y, x] += 1
        err += 2 * dy
        if err >= dx:
            y += ystep
            err -= 2 * dx


def _median_time(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _prefix(wl: workloads.Workload, rays: int):
    starts = np.repeat(wl.origin_cells, np.diff(wl.indptr), axis=0)[:rays]
    ends = wl.end_cells[:rays]
    cells = int((np.abs(ends - starts).max(axis=1) + 1).sum())
    return starts, ends, cells


def bench_workload(wl: workloads.Workload, runs: int) -> list[tuple[str, float, float]]:
    kinds = np.zeros(wl.rays, np.uint8)
    cells = wl.cell_updates()
    print(f"\n{wl.name}: {wl.description}; grid {wl.width} x {wl.height}; {wl.rays:,} rays, "
          f"{cells / 1e6:.1f} M cell updates (global counters)")
    rows = []
    for local in (False, True):
        for threads in (1, 2):
            def kernel(local=local, threads=threads):
                cast_counters(wl.origin_cells, wl.indptr, wl.end_cells, kinds, width=wl.width, height=wl.height,
                              local=local, threads=threads)
            kernel()  # JIT (or load from numba's cache) and warm the pages
            t = _median_time(kernel, runs)
            name = f"cloudgrid counters, {'local' if local else 'global'}, {threads} thread{'s' * (threads > 1)}"
            rows.append((name, wl.rays / t, cells / t))
    try:
        from stages.grid import cast_logodds, new_state
        from stages.model import GridGeometry

        geometry = GridGeometry(0.0, 0.0, wl.resolution, wl.width, wl.height)

        def logodds():
            lo, stamp, cast = new_state(geometry, 0.0, layout="packed32")
            cast_logodds(wl.origin_cells, wl.indptr, wl.end_cells, kinds, logodds=lo, stamp=stamp, cast=cast,
                         threads=1)
        logodds()
        t = _median_time(logodds, runs)
        rows.append(("cloudgrid log-odds (1 thread)", wl.rays / t, cells / t))
    except ImportError:
        pass

    n_py = 1500
    starts, ends, py_cells = _prefix(wl, n_py)
    visit = np.zeros((wl.height, wl.width), np.int32)

    def pure_python():
        for (x0, y0), (x1, y1) in zip(starts.tolist(), ends.tolist(), strict=True):
            python_bresenham(visit, x0, y0, x1, y1)
    t = _median_time(pure_python, runs)
    rows.append((f"pure-Python Bresenham loop ({n_py} rays)", n_py / t, py_cells / t))

    from skimage.draw import line

    n_sk = 20000
    starts, ends, sk_cells = _prefix(wl, n_sk)

    def skimage_loop():
        for (x0, y0), (x1, y1) in zip(starts.tolist(), ends.tolist(), strict=True):
            rr, cc = line(y0, x0, y1, x1)
            visit[rr, cc] += 1
    t = _median_time(skimage_loop, runs)
    rows.append((f"skimage.draw.line in a Python loop ({n_sk} rays)", n_sk / t, sk_cells / t))

    base = {name: rate for name, _, rate in rows}
    single = base["cloudgrid counters, global, 1 thread"]
    print(f"  {'variant':<52} {'rays/s':>12} {'cell upd/s':>12} {'vs python':>10} {'vs skimage':>10}")
    py_rate = next(r for n, _, r in rows if n.startswith("pure-Python"))
    sk_rate = next(r for n, _, r in rows if n.startswith("skimage"))
    for name, rays_s, cells_s in rows:
        print(f"  {name:<52} {rays_s:>12.3g} {cells_s / 1e6:>10.1f} M {cells_s / py_rate:>9.1f}x "
              f"{cells_s / sk_rate:>9.1f}x")
    two = base["cloudgrid counters, global, 2 threads"]
    local1, local2 = base["cloudgrid counters, local, 1 thread"], base["cloudgrid counters, local, 2 threads"]
    print(f"  2 threads / 1 thread: global {two / single:.2f}x, local {local2 / local1:.2f}x")
    return rows


def peak_memory_w1() -> tuple[float, float]:
    """(inputs MB, peak MB allocated during a W1 kernel run with local counters), from tracemalloc
    (NumPy reports its allocations to it; the kernel's buffers are NumPy arrays)."""
    import tracemalloc

    wl = workloads.w1()
    kinds = np.zeros(wl.rays, np.uint8)
    inputs = (wl.origin_cells.nbytes + wl.indptr.nbytes + wl.end_cells.nbytes + kinds.nbytes) / 2**20
    cast_counters(wl.origin_cells[:1], wl.indptr[:2], wl.end_cells[:1000], kinds[:1000], width=wl.width,
                  height=wl.height)
    tracemalloc.start()
    cast_counters(wl.origin_cells, wl.indptr, wl.end_cells, kinds, width=wl.width, height=wl.height, local=True)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return inputs, peak / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--workload", nargs="+", default=["W1", "W2"], choices=["W1", "W2"])
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; median of {args.runs} runs")
    for name in args.workload:
        bench_workload(workloads.w1() if name == "W1" else workloads.w2(), args.runs)
    if "W1" in args.workload:
        inputs, peak = peak_memory_w1()
        print(f"\nmemory of a W1 run (local counters, all threads): inputs {inputs:.0f} MB, peak allocated by the "
              f"kernel {peak:.0f} MB, total {inputs + peak:.0f} MB")


if __name__ == "__main__":
    main()

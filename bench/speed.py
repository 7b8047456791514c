"""Every figure of issue 13 in one invocation: the kernels against the C yardstick, start-up, end to end, memory.

    .venv/bin/python bench/speed.py [--reps 5] [--quick] [--yardstick ../shared/bench] [--no-e2e]

Kernels: the project's log-odds (``half_alpha_cells=0``, the default model in the compact 2-byte grid that
``map_logodds`` uses for it, 1 and 2 threads) and counter
kernels (global / local, 1 and 2 threads) run on the yardstick's W1 / W2 rays in this process, round by
round against its C -O3 kernels (``bench_raycast.impl_c``, called, not copied); each figure is the median
over ``--reps`` rounds of project time / C time (< 1: faster than C). Peak memory of each W1 kernel run is
measured in a child process (the growth of the peak RSS, VmHWM, over the run: the state it allocates and its
temporaries). End to end: the whole-process
rows of ``bench/end_to_end.py`` (whole processes, median of ``--reps``, wall and CPU seconds).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rays(w):
    origin = np.stack([w.sx, w.sy], 1).astype(np.int64)
    ends = np.stack([w.ex.ravel(), w.ey.ravel()], 1).astype(np.int64)
    return origin, np.arange(w.K + 1, dtype=np.int64) * w.N, ends, np.zeros(len(ends), np.uint8)


#: the log-odds model of the kernel runs: grid.logodds's defaults (map_logodds keeps it in a compact grid)
LOGODDS_MODEL = {"l0": 0.0, "l_occ": 1.0, "l_free": -1.0, "l_min": -2.0, "l_max": 3.5}


def project_kernel(w, what: str, threads: int):
    """A callable running the project's kernel ``what`` (logodds / global / local) on workload ``w``."""
    from stages.grid import cast_counters
    from stages.grid.logodds_compact import CompactGrid, cast_logodds_compact, logodds_table
    from stages.model import GridGeometry

    origin, indptr, ends, kind = rays(w)
    geometry = GridGeometry(0.0, 0.0, w.res, w.W, w.H)
    table = logodds_table(**LOGODDS_MODEL)  # what map_logodds casts this model into

    def logodds():
        grid = CompactGrid(geometry, table)  # allocated inside the timing (the C kernel's buffers are not)
        cast_logodds_compact(origin, indptr, ends, kind, grid, half_alpha_cells=0.0, threads=threads)

    def counters():
        cast_counters(origin, indptr, ends, kind, width=w.W, height=w.H, local=what == "local", threads=threads)
    return logodds if what == "logodds" else counters


def kernel_ratios(br, quick: bool, reps: int) -> list[tuple[str, float, float, float]]:
    """(name, C seconds, ratio 1 thread, ratio 2 threads) per workload and kernel, rounds interleaved."""
    out = []
    wls = br.workloads(quick)
    for name in ("W1", "W2"):
        w = wls[name]
        for what, variant in (("logodds", "C"), ("global", "A"), ("local", "B")):
            fns = {t: project_kernel(w, what, t) for t in (1, 2)}
            fns[1]()
            fns[2]()
            tc, r1, r2 = [], [], []
            for _ in range(reps):
                b = br.alloc_buffers(w, "C", variant)
                t0 = time.perf_counter()
                br.impl_c(w, variant, b)
                t_c = time.perf_counter() - t0
                times = {}
                for t in (1, 2):
                    t0 = time.perf_counter()
                    fns[t]()
                    times[t] = time.perf_counter() - t0
                tc.append(t_c)
                r1.append(times[1] / t_c)
                r2.append(times[2] / t_c)
            out.append((f"{name} {what}", statistics.median(tc), statistics.median(r1), statistics.median(r2)))
            print(f"  {out[-1][0]:<14} C {out[-1][1]:.3f} s   project/C 1 thread {out[-1][2]:.2f}   "
                  f"2 threads {out[-1][3]:.2f}   2-thread speed-up {out[-1][2] / out[-1][3]:.2f}x", flush=True)
    return out


MEMORY_CHILD = r"""
import sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {bench!r})
import bench_raycast as br
sys.path.insert(0, {here!r})
import speed
w = br.workloads({quick})["W1"]
fn = speed.project_kernel(w, {what!r}, 1)
fn()  # load the kernels from numba's cache, then measure a second run from a reset peak
del fn
fn = speed.project_kernel(w, {what!r}, 1)
br.reset_peak()
before = br.rss_kb()
fn()
print((br.hwm_kb() - before) / 1024)
"""


def peak_memory(bench: Path, quick: bool) -> dict[str, float]:
    """Peak RSS growth (MB) of one W1 run of each kernel, in a fresh child (kernels loaded from numba's cache)."""
    out = {}
    for what in ("logodds", "global", "local"):
        code = MEMORY_CHILD.format(root=str(ROOT), bench=str(bench), here=str(ROOT / "bench"), quick=quick, what=what)
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        out[what] = float(res.stdout.split()[-1])
        print(f"  W1 {what:<8} peak {out[what]:.0f} MB", flush=True)
    return out


def end_to_end(reps: int) -> dict[str, tuple[float, float]]:
    """The whole-process rows of ``bench/end_to_end.py`` (``--help``, ``stages``, ``validate``, KITTI 00 cold /
    first-ever / cached, the 10 CARMEN logs): name → (median wall s, median cpu s)."""
    from end_to_end import whole_process_table

    return whole_process_table(reps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="the yardstick's small workloads")
    ap.add_argument("--yardstick", type=Path, default=ROOT.parent / "shared" / "bench")
    ap.add_argument("--no-e2e", action="store_true")
    a = ap.parse_args()
    load = os.getloadavg()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {load[0]:.1f}; python {platform.python_version()}; reps {a.reps}")
    if (a.yardstick / "bench_raycast.py").is_file():
        sys.path.insert(0, str(a.yardstick))
        import bench_raycast as br
        print("kernels vs the C yardstick (ratio = project / C, median of rounds):")
        kernel_ratios(br, a.quick, a.reps)
        print("peak memory:")
        peak_memory(a.yardstick, a.quick)
    else:
        print(f"no C yardstick at {a.yardstick}: kernel ratios skipped")
    if not a.no_e2e:
        print("end to end (whole process):")
        end_to_end(a.reps)


if __name__ == "__main__":
    main()

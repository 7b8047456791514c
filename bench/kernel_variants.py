"""The kernel variants against the C yardstick, round by round in one process (issue 13's development tool).

    .venv/bin/python bench/kernel_variants.py [--full] [--reps 5] [--cpu] [--workload W1 W2] [--kernel ...]

Like ``bench/speed.py``'s kernel part (the same rays, the same C kernels, called, not copied), and also
the log-odds kernel on the packed float32 grid (``logodds-packed32``: the grid ``map_logodds`` uses when
the model reaches too many values for the compact one). ``--cpu`` times with the process's CPU time
instead of the wall clock: on a machine shared with other work a single-threaded ratio then measures the
kernels rather than the scheduler (2-thread figures are then the CPU time of both threads, not a speed-up).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
import speed  # noqa: E402

KERNELS = {"logodds": "C", "logodds-packed32": "C", "global": "A", "local": "B"}


def packed_kernel(w, threads: int):
    """The log-odds kernel on the packed float32 grid (``cast_logodds``)."""
    from stages.grid import cast_logodds, new_state
    from stages.model import GridGeometry

    origin, indptr, ends, kind = speed.rays(w)
    geometry = GridGeometry(0.0, 0.0, w.res, w.W, w.H)

    def run():
        lo, stamp, cast = new_state(geometry, 0.0, layout="packed32")
        cast_logodds(origin, indptr, ends, kind, logodds=lo, stamp=stamp, cast=cast, half_alpha_cells=0.0,
                     threads=threads, **speed.LOGODDS_MODEL)
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the full workloads (default: the yardstick's --quick ones)")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--cpu", action="store_true", help="CPU time of the process instead of wall time")
    ap.add_argument("--workload", nargs="+", default=["W1", "W2"])
    ap.add_argument("--kernel", nargs="+", default=list(KERNELS), choices=list(KERNELS))
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--yardstick", type=Path, default=ROOT.parent / "shared" / "bench")
    a = ap.parse_args()
    sys.path.insert(0, str(a.yardstick))
    import bench_raycast as br

    clock = time.process_time if a.cpu else time.perf_counter
    print(f"load average {os.getloadavg()[0]:.1f}; {'CPU' if a.cpu else 'wall'} time; reps {a.reps}; "
          f"{'full' if a.full else 'quick'} workloads")
    wls = br.workloads(not a.full)
    for name in a.workload:
        w = wls[name]
        for what in a.kernel:
            fns = {t: packed_kernel(w, t) if what == "logodds-packed32" else speed.project_kernel(w, what, t)
                   for t in a.threads}
            for fn in fns.values():
                fn()  # compile / load
            ratios = {t: [] for t in fns}
            c_times = []
            for _ in range(a.reps):
                b = br.alloc_buffers(w, "C", KERNELS[what])
                t0 = clock()
                br.impl_c(w, KERNELS[what], b)
                c_times.append(clock() - t0)
                for t, fn in fns.items():
                    t0 = clock()
                    fn()
                    ratios[t].append((clock() - t0) / c_times[-1])
            cols = "   ".join(f"{t} thread{'s' if t > 1 else ''} {statistics.median(r):.2f}" for t, r in ratios.items())
            print(f"  {name} {what:<17} C {statistics.median(c_times):.3f} s   project/C {cols}   "
                  f"(load {os.getloadavg()[0]:.1f})", flush=True)


if __name__ == "__main__":
    main()

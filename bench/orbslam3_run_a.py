"""ORB-SLAM3 run A with the defaults (issue 10's Must-show: under 10 s, under 2 GB), as a user runs it.

    python bench/orbslam3_run_a.py [--reps 3] [--baseline CHECKOUT]
    python bench/orbslam3_run_a.py --quality [--set stage.param=value ...]

Whole ``cloudgrid run configs/orbslam3_run_a.yaml`` processes with an empty pipeline cache each run (numba's
on-disk cache warm: one warm-up run of each checkout fills it), timed by ``time.perf_counter`` around
``subprocess.run`` with the child's CPU time from ``os.times`` (median wall and CPU seconds of ``--reps``
runs); the peak resident memory of a child process from ``getrusage``.

With ``--baseline`` (another copy of the project, e.g. ``git archive`` of the commit before a change,
unpacked beside a ``shared`` link to the data so that the config's relative paths resolve; it runs with
this checkout's ``.venv`` unless it has its own) the same config is also run there, the runs of the two
alternating, so that their ratio is measured under the same load. Then one cold run's stage times.
Needs ``../shared/data/orbslam3_kitti00_mono``.

``--quality`` instead runs the config once in this process (``--set`` overrides, as ``cloudgrid run --set``)
and prints the map's quality: the keyframes on free / occupied / unknown cells (the cell under each
keyframe), the driven path's occupied cells (``stages.eval.navigability.path_occupancy``), and
``stages.eval.compare_maps`` (``align: none``) against the fork's own counters of run A
(``kitti_filtered_0_scale_3_*_counter.txt``: its ``pointCloudToGridMap2D.py`` from the same run's dump, 3
cells per unit, rows along x, origin (-77, -44) cells; p_free = 1 - occupied / visit cut at 0.55 / 0.50).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from end_to_end import ROOT, load

CONFIG = "configs/orbslam3_run_a.yaml"
RUN_A = ROOT.parent / "shared" / "data" / "orbslam3_kitti00_mono" / "run_a"


def command(checkout: Path, tmp: str) -> list[str]:
    """``sh -c`` that empties the pipeline cache and runs the config in ``checkout`` with that checkout's code."""
    cli = checkout / ".venv" / "bin" / "cloudgrid"
    python = checkout / ".venv" / "bin" / "python" if cli.exists() else ROOT / ".venv" / "bin" / "python"
    return ["sh", "-c", f"rm -rf {tmp}/cache {tmp}/out && cd {checkout} && PYTHONPATH={checkout} exec {python} "
                        f"-m pipeline.cli run {CONFIG} --cache-dir {tmp}/cache -o {tmp}/out >/dev/null 2>&1"]


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall, cpu) seconds of one whole-process run."""
    before, t0 = os.times(), time.perf_counter()
    subprocess.run(cmd, check=True)
    wall, after = time.perf_counter() - t0, os.times()
    return wall, after.children_user + after.children_system - before.children_user - before.children_system


def stage_times(checkout: Path, tmp: str) -> str:
    """One cold run's per-stage lines."""
    out = subprocess.run(["sh", "-c", f"rm -rf {tmp}/cache && cd {checkout} && PYTHONPATH={checkout} "
                                      f"{ROOT / '.venv' / 'bin' / 'python'} -m pipeline.cli run {CONFIG} "
                                      f"--cache-dir {tmp}/cache -o {tmp}/out 2>/dev/null"],
                         capture_output=True, text=True, check=True).stdout
    return "\n".join(re.sub(r"(computed|written)\s+([\d.]+ s).*", r"\1 \2", line)
                     for line in out.splitlines() if re.match(r"\s*\[\s*\d+/\d+\]|\s*done in", line))


def fork_reference():
    """The fork's own map of run A (its visit and occupied counters) as a TernaryGrid in the trajectory's frame."""
    import numpy as np

    from stages.model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid

    occupied = np.loadtxt(RUN_A / "kitti_filtered_0_scale_3_occupied_counter.txt")
    visit = np.loadtxt(RUN_A / "kitti_filtered_0_scale_3_visit_counter.txt")
    with np.errstate(invalid="ignore", divide="ignore"):
        p_free = np.where(visit > 0, 1 - occupied / visit, np.nan)
    cells = np.full(visit.shape, UNKNOWN, np.int8)
    cells[(visit > 0) & (p_free >= 0.55)] = FREE
    cells[(visit > 0) & (p_free < 0.5)] = OCCUPIED
    geometry = GridGeometry(-77 / 3, -44 / 3, 1 / 3, visit.shape[0], visit.shape[1])
    return TernaryGrid(geometry, cells.T.copy(), p_free.T.astype(np.float32))


def quality(overrides: list[str]) -> None:
    """Run the config in this process and print the keyframes' cells, the path's and eval.compare's figures."""
    import warnings

    import numpy as np

    import pipeline
    from stages.eval import compare_maps, metrics_report
    from stages.eval.navigability import path_occupancy
    from stages.model import FREE, OCCUPIED, UNKNOWN

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.run(ROOT / CONFIG, overrides=overrides, output_dir=Path(tmp) / "out",
                              cache_dir=Path(tmp) / "cache")
    ternary = result.last("ternary")
    cells = ternary.geometry.cell_of(ternary.frame_xy)
    on = ternary.cells[cells[:, 1], cells[:, 0]]
    print("  keyframes on free / occupied / unknown: " + " / ".join(f"{100 * np.mean(on == value):.1f} %"
                                                                    for value in (FREE, OCCUPIED, UNKNOWN)))
    path = path_occupancy(ternary.cells, ternary.geometry, ternary.frame_xy)
    print(f"  path cells occupied: {path['path_occupied']} of {path['path_cells']}")
    scores = metrics_report(compare_maps(ternary, fork_reference(), align="none"))
    print("  vs the fork's counters: " + ", ".join(f"{key} {scores[key]:.3f}" for key in (
        "completeness", "accuracy", "precision", "recall", "f1", "f1_within", "false_free")))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--baseline", type=Path, help="another checkout to time the same config in")
    parser.add_argument("--quality", action="store_true", help="print the map's quality instead of timing it")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE",
                        help="--quality: override a param of the config")
    args = parser.parse_args()
    if args.quality:
        quality(args.overrides)
        return 0
    checkouts = [("this checkout", ROOT)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    with tempfile.TemporaryDirectory() as tmp:
        for _, checkout in checkouts:  # warm-up: numba's cache, the .pyc files
            timed(command(checkout, tmp))
        figures = {}
        for _ in range(args.reps):  # alternate the checkouts, one run each per round
            for name, checkout in checkouts:
                figures.setdefault(name, []).append(timed(command(checkout, tmp)))
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        for name, runs in figures.items():
            walls, cpus = sorted(w for w, _ in runs), sorted(c for _, c in runs)
            print(f"  {name:<14} wall {walls[len(walls) // 2]:6.2f} s  cpu {cpus[len(cpus) // 2]:6.2f} s  "
                  f"(median of {len(runs)}; load now {load()})")
        if args.baseline:
            ratio = [a[1] / b[1] for a, b in zip(figures["this checkout"], figures["baseline"], strict=True)]
            print(f"  cpu ratio this / baseline, per round: {', '.join(f'{r:.2f}' for r in ratio)}")
        print(f"  peak RSS of a child process: {peak_mb:.0f} MB")
        print(stage_times(ROOT, tmp))
    return 0


if __name__ == "__main__":
    sys.exit(main())

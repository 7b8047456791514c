"""ORB-SLAM3 run A with the defaults (issue 10's Must-show: under 10 s, under 2 GB), as a user runs it.

    python bench/orbslam3_run_a.py [--reps 3] [--baseline CHECKOUT]

Whole ``cloudgrid run configs/orbslam3_run_a.yaml`` processes with an empty pipeline cache each run (numba's
on-disk cache warm: one warm-up run of each checkout fills it), timed by ``time.perf_counter`` around
``subprocess.run`` with the child's CPU time from ``os.times`` (median wall and CPU seconds of ``--reps``
runs); the peak resident memory of a child process from ``getrusage``.

With ``--baseline`` (another copy of the project, e.g. ``git archive`` of the commit before a change,
unpacked beside a ``shared`` link to the data so that the config's relative paths resolve; it runs with
this checkout's ``.venv`` unless it has its own) the same config is also run there, the runs of the two
alternating, so that their ratio is measured under the same load. Then one cold run's stage times.
Needs ``../shared/data/orbslam3_kitti00_mono``.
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--baseline", type=Path, help="another checkout to time the same config in")
    args = parser.parse_args()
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

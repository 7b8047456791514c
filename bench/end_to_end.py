"""End to end, as a user runs it: whole ``cloudgrid`` processes, start-up and imports included.

    python bench/end_to_end.py [--reps 5] [--demo] [--rgbd] [--no-carmen] [--floors]

Every row is the median of ``--reps`` whole-process runs (after one warm-up run that is not counted), timed
by ``time.perf_counter`` around ``subprocess.run``, with the child's CPU time from ``os.times``; the
CPU seconds (user + system) are printed beside the wall seconds, since on a shared machine the wall time
says more about the other processes than about this one.

- ``cloudgrid --help``, ``cloudgrid stages``, ``cloudgrid validate configs/kitti00.yaml``: start-up.
- **KITTI 00 cold**: an empty pipeline cache each run, numba's on-disk cache warm (the warm-up filled it).
- **KITTI 00 first-ever**: the pipeline cache and numba's cache both empty each run: every kernel the run
  needs compiles. The difference to the cold row is the compile cost of a first run.
- **KITTI 00 cached**: every stage from the cache, the three exporters write.
- **demo** (``--demo``): the embedded default on its generated scene, cold and first-ever likewise.
- **7-Scenes** (``--rgbd``): redkitchen, depth → points → log-odds and depth → scan → log-odds, cold.
- **10 CARMEN logs**: ``configs/carmen_intel.yaml`` on every log in ``../shared/data/carmen``, one
  ``cloudgrid run`` per log with an empty cache, the total of the ten processes per run.

- **floors** (``--floors``, printed first): ``python -c pass`` and ``python -c "import X"`` for the libraries a
  command cannot do without (PyYAML and pydantic for ``validate``, NumPy for any run, numba for the kernels,
  Open3D for the normals): no command that needs a library can start faster than its floor.

Then one cold KITTI 00 run is broken down by stage (the stage times include the imports each stage makes:
Open3D in ``classify.slope``, numba and its kernels in ``grid.counters``). ``bench/speed.py`` prints these
rows too, after the kernel ratios. Needs ../shared/data for the KITTI and CARMEN rows.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = ROOT / ".venv" / "bin" / "cloudgrid"
DATA = ROOT.parent / "shared" / "data"
KITTI = "configs/kitti00.yaml"


def load() -> str:
    return f"{os.getloadavg()[0]:.1f}"


def whole_process(cmd: list[str], reps: int, env: dict | None = None) -> tuple[float, float]:
    """Median (wall, cpu) seconds of ``reps`` whole-process runs of ``cmd`` (after one warm-up run)."""
    env = {**os.environ, **(env or {})}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as installed: the warm-up writes the .pyc files the runs then read
    walls, cpus = [], []
    for i in range(reps + 1):
        before = os.times()
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, env=env, cwd=ROOT, check=True)
        wall, after = time.perf_counter() - t0, os.times()
        if i:  # the first run is the warm-up
            walls.append(wall)
            cpus.append(after.children_user + after.children_system - before.children_user - before.children_system)
    return statistics.median(walls), statistics.median(cpus)


#: (row name, the code ``python -c`` runs): the start-up floors
FLOORS = [("python -c pass", "pass"), ("python: import yaml", "import yaml"),
          ("python: from pydantic import BaseModel", "from pydantic import BaseModel"),
          ("python: import yaml, pydantic (validate's floor)", "import yaml; from pydantic import BaseModel"),
          ("python: import numpy", "import numpy"), ("python: import numba", "import numba"),
          ("python: import open3d", "import open3d"),
          ("python: import pipeline, numpy, numba, open3d (a cold run's)",
           "import pipeline, yaml, numpy, numba, open3d; from pydantic import BaseModel")]


def floors_table(reps: int) -> dict[str, tuple[float, float]]:
    """Print and return name → (median wall s, median cpu s) of the start-up floors."""
    python = str(ROOT / ".venv" / "bin" / "python")
    figures = {}
    for name, code in FLOORS:
        before = load()
        figures[name] = whole_process([python, "-c", code], reps)
        print(f"  {name:<60} wall {figures[name][0]:7.2f} s   cpu {figures[name][1]:7.2f} s   (median of {reps}; "
              f"load {before} → {load()})", flush=True)
    return figures


def fresh(tmp: str, run: str, *, numba: bool = False) -> list[str]:
    """``sh -c`` that empties the pipeline cache (and numba's, with ``numba``) and then runs ``cloudgrid RUN``."""
    clear = f"rm -rf {tmp}/cache {tmp}/out" + (f" {tmp}/numba" if numba else "")
    prefix = f"export NUMBA_CACHE_DIR={tmp}/numba && " if numba else ""
    return ["sh", "-c", f"{clear} && {prefix}exec {CLI} {run} --cache-dir {tmp}/cache -o {tmp}/out >/dev/null"]


def carmen_all(tmp: str) -> tuple[int, list[str]]:
    """(logs, one ``sh -c`` running the CARMEN config on every shared log: one process per log, cache empty)."""
    logs = sorted((DATA / "carmen").glob("*.log.gz"))
    runs = " && ".join(f"rm -rf {tmp}/cache && {CLI} run configs/carmen_intel.yaml --cache-dir {tmp}/cache "
                       f"-o {tmp}/carmen/{log.name.split('-corrected')[0]} --set load.carmen.path={log} >/dev/null"
                       for log in logs)
    return len(logs), ["sh", "-c", runs]


def rows(tmp: str, *, demo: bool, carmen: bool, rgbd: bool) -> list[tuple[str, list[str]]]:
    """(name, command) of every row, in the order they run."""
    out = [("cloudgrid --help", [str(CLI), "--help"]), ("cloudgrid stages", [str(CLI), "stages"])]
    if (DATA / "orbslam2_seed" / "kitti00").is_dir():
        out += [(f"cloudgrid validate {KITTI}", [str(CLI), "validate", KITTI]),
                ("KITTI 00 cold (cache empty, numba cache warm)", fresh(tmp, f"run {KITTI}")),
                ("KITTI 00 first-ever (cache and numba cache empty)", fresh(tmp, f"run {KITTI}", numba=True)),
                ("KITTI 00 cached (every stage cached)",
                 ["sh", "-c", f"exec {CLI} run {KITTI} --cache-dir {tmp}/kept -o {tmp}/out >/dev/null"])]
    else:
        print(f"  (no {DATA}/orbslam2_seed/kitti00: the KITTI rows are skipped)")
    if demo:
        out += [("demo cold (cache empty, numba cache warm)", fresh(tmp, "demo")),
                ("demo first-ever (cache and numba cache empty)", fresh(tmp, "demo", numba=True))]
    if rgbd and (DATA / "7scenes_redkitchen").is_dir():
        out += [(f"{name} cold (200 depth frames)", fresh(tmp, f"run configs/{name}.yaml"))
                for name in ("7scenes_redkitchen", "7scenes_scan")]
    if carmen:
        n, command = carmen_all(tmp)
        if n == 0:
            print(f"  (no CARMEN logs in {DATA}/carmen: that row is skipped)")
        else:
            out.append((f"{n} CARMEN logs, one process each (total)", command))
    return out


def whole_process_table(reps: int, *, demo: bool = False, carmen: bool = True,
                        rgbd: bool = False) -> dict[str, tuple[float, float]]:
    """Print and return name → (median wall s, median cpu s) of every row."""
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, cmd in rows(tmp, demo=demo, carmen=carmen, rgbd=rgbd):
            before = load()
            wall, cpu = whole_process(cmd, reps)
            figures[name] = (wall, cpu)
            print(f"  {name:<52} wall {wall:7.2f} s   cpu {cpu:7.2f} s   (median of {reps}; load {before} → {load()})",
                  flush=True)
    return figures


def cold_breakdown() -> None:
    """One cold KITTI 00 run, by stage (stage times include the imports the stage makes)."""
    if not (DATA / "orbslam2_seed" / "kitti00").is_dir():
        return
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = subprocess.run([str(CLI), "run", KITTI, "--cache-dir", f"{tmp}/cache", "-o", f"{tmp}/out"], cwd=ROOT,
                             capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    stages = re.findall(r"^\s+\[[ \d]+/\d+\] (\S+)\s+\w+\s+([\d.]+) s", res.stdout, flags=re.M)
    total = sum(float(s) for _, s in stages)
    top = sorted(stages, key=lambda kv: -float(kv[1]))[:4]
    print(f"  one cold KITTI 00 run: wall {wall:.2f} s = start-up and imports before the first stage "
          f"{wall - total:.2f} s + stages {total:.2f} s (" + ", ".join(f"{n} {float(s):.2f} s" for n, s in top) +
          "; classify.slope includes import open3d, grid.counters numba and its cached kernels)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--demo", action="store_true", help="also the demo, cold and first-ever (slow)")
    parser.add_argument("--rgbd", action="store_true", help="also 7-Scenes redkitchen, both ways (cold)")
    parser.add_argument("--no-carmen", action="store_true", help="skip the 10 CARMEN logs")
    parser.add_argument("--floors", action="store_true", help="first the floors: python -c pass and the imports")
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average {load()}; whole processes, median of {args.reps}")
    if args.floors:
        floors_table(args.reps)
    whole_process_table(args.reps, demo=args.demo, carmen=not args.no_carmen, rgbd=args.rgbd)
    cold_breakdown()


if __name__ == "__main__":
    sys.exit(main())

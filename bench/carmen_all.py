"""Map every CARMEN log in ../shared/data/carmen with configs/carmen_intel.yaml and print the run times.

    python bench/carmen_all.py [--data DIR] [--out DIR] [--set stage.param=value ...]

Each log is run as ``cloudgrid run configs/carmen_intel.yaml --set load.carmen.path=LOG`` would run it
(in this process, without the cache, so that the times are those of a fresh run; the numba kernels are
compiled once, on first use, and kept in numba's on-disk cache).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pipeline.runner import run

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "carmen_intel.yaml"
DATA = ROOT.parent / "shared" / "data" / "carmen"


def log_name(path: Path) -> str:
    return path.name.removesuffix(".gz").removesuffix(".log").removesuffix("-corrected")


def map_all(data: Path = DATA, out: Path = ROOT / "out" / "carmen", overrides: tuple[str, ...] = (),
            echo=print) -> dict:
    """Run the CARMEN config on every ``*.log`` / ``*.log.gz`` in ``data``; returns name → RunResult."""
    logs = sorted([*data.glob("*.log.gz"), *data.glob("*.log")])
    if not logs:
        raise SystemExit(f"no CARMEN logs in {data}")
    results = {}
    if echo:
        echo(f"{'log':<20} {'scans':>6} {'beams':>6} {'grid':>11} {'load s':>7} {'log-odds s':>10} {'total s':>8}")
    for log in logs:
        name = log_name(log)
        start = time.perf_counter()
        result = run(CONFIG, overrides=[f"load.carmen.path={log}", *overrides], output_dir=out / name,
                     use_cache=False)
        total = time.perf_counter() - start
        seconds = {r.name: r.seconds for r in result.records}
        report = {r.name: r.report for r in result.records}
        results[name] = result
        if echo:
            echo(f"{name:<20} {report['load.carmen']['scans']:>6} {report['load.carmen']['beams']:>6} "
                 f"{report['grid.logodds']['grid']:>11} {seconds['load.carmen']:>7.2f} "
                 f"{seconds['grid.logodds']:>10.2f} {total:>8.2f}")
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "carmen")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE")
    args = parser.parse_args()
    start = time.perf_counter()
    map_all(args.data, args.out, tuple(args.overrides))
    print(f"all logs in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()

"""Wall time of a batch with 1 worker, 2 local workers and a Dask LocalCluster of 2 workers, in one go.

    python bench/batch.py [--batch configs/batch_shared.yaml] [--out out/bench_batch] [--repeat N]
                          [--screenshot PNG]

First an untimed warm-up pass (2 local workers): numba compiles its kernels into its on-disk cache once,
and the pass's run times give the longest-first order the timed passes share. Then each timed pass runs
the whole batch from an empty stage cache of its own, so that every stage is computed (as on a first
run); the Dask pass includes starting and stopping its LocalCluster. The speed-up is the 1-worker wall
time over each pass's. The machine's load average is printed before and after: other work on the
machine makes the numbers meaningless (``--repeat N`` keeps the fastest of N interleaved rounds).
``--screenshot`` renders the 2-worker pass's report.html with headless Chromium.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.batch import load_batch  # noqa: E402
from pipeline.batch_exec import core_count, run_batch  # noqa: E402
from pipeline.batch_report import previous_times, write_reports  # noqa: E402

PASSES = (("1 worker", "local", 1), ("2 local workers", "local", 2), ("Dask LocalCluster, 2 workers", "dask", 2))
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def one_pass(batch_file: Path, out: Path, executor: str, workers: int, previous: dict[str, float],
             echo=print) -> tuple[float, list[dict], object]:
    """Run the batch from an empty cache; returns (wall seconds, outcomes, batch)."""
    cache = Path(tempfile.mkdtemp(prefix="cloudgrid-bench-cache-"))
    shown = os.path.relpath(batch_file) if Path(batch_file).resolve().is_relative_to(Path.cwd()) else batch_file
    try:
        batch = load_batch(shown, output_dir=out, cache_dir=cache)
        start = time.perf_counter()
        outcomes = run_batch(batch, executor=executor, workers=workers, previous=previous)
        wall = time.perf_counter() - start
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    counts = {s: sum(1 for o in outcomes if o["status"] == s) for s in ("ok", "failed", "cancelled")}
    write_reports(batch, outcomes, {"executor": executor, "scheduler": None, "workers": workers,
                                    "wall_seconds": round(wall, 3), "counts": counts,
                                    "created": time.strftime("%Y-%m-%d %H:%M:%S")})
    if echo:
        failed = [f"{o['id']}: {o['error']}" for o in outcomes if o["status"] != "ok"]
        busy = sum(o["seconds"] for o in outcomes)
        echo(f"  {executor} ×{workers}: {wall:.1f} s wall, {busy:.1f} s of runs, {counts['ok']} ok; load average "
             f"{os.getloadavg()[0]:.2f}" + "".join(f"\n    {f}" for f in failed))
    return wall, outcomes, batch


def screenshot(page: Path, png: Path) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("  no chromium: no screenshot (apt-get install chromium)")
        return
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--screenshot={png.resolve()}",
                        "--window-size=1400,1100", page.resolve().as_uri()], capture_output=True, timeout=120,
                       check=True)
    print(f"  screenshot of {page}: {png}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=Path, default=ROOT / "configs" / "batch_shared.yaml")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "bench_batch")
    parser.add_argument("--no-warmup", action="store_true", help="skip the untimed first pass")
    parser.add_argument("--screenshot", type=Path, help="save the 2-worker report's screenshot here")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="run the three passes N times, interleaved, and keep each one's fastest")
    args = parser.parse_args()
    print(f"batch {args.batch}; {core_count()} cores; load average {os.getloadavg()[0]:.2f} (1 min)")
    if not args.no_warmup:
        print("warm-up (untimed):")
        one_pass(args.batch, args.out / "warmup", "local", 2, {})
    previous = previous_times(args.out / "warmup")
    walls: dict[str, float] = {}
    print("timed passes, each from an empty cache:")
    for _ in range(max(1, args.repeat)):
        for label, executor, workers in PASSES:
            folder = args.out / label.split(",")[0].replace(" ", "_").lower()
            wall = one_pass(args.batch, folder, executor, workers, previous)[0]
            walls[label] = min(wall, walls.get(label, wall))
    if args.screenshot:
        screenshot(args.out / "2_local_workers" / "report.html", args.screenshot)
    base = walls[PASSES[0][0]]
    print("\n| executor | wall s | speed-up |\n|---|---|---|")
    for label, wall in walls.items():
        print(f"| {label} | {wall:.1f} | {base / wall:.2f}× |")
    print(f"\nload average after: {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()

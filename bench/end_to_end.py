"""End to end: configs/kitti00.yaml load → PGM, cold and cached; 7-Scenes in frames per second.

    python bench/end_to_end.py [--runs 5]

Every run is a fresh Python process (``python -c``), timed from just before ``pipeline.run`` to its
return, so interpreter start and imports are excluded (and printed separately).

- **first-ever JIT**: numba's cache pointed at an empty folder, so every kernel compiles.
- **cold**: an empty pipeline cache, numba's on-disk cache warm.
- **cached rerun**: the same pipeline cache, only ``export.map_server.occupied_thresh`` changed.

Each row is the median of ``--runs`` processes. Needs ../shared/data.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import pipeline
from pipeline.registry import load_builtin_stages
load_builtin_stages()
imports = time.perf_counter() - t0
config, cache, out, overrides = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
def once(extra=()):
    start = time.perf_counter()
    result = pipeline.run(config, cache_dir=cache, output_dir=out, overrides=[*overrides, *extra])
    return time.perf_counter() - start, result
first, result = once()
second, _ = once(("export.map_server.occupied_thresh=0.7",))
frames = result.last("cloud").n_frames if any("cloud" in o for o in result.outputs.values()) else None
print(json.dumps({"imports": imports, "first": first, "second": second, "frames": frames,
                  "stages": {r.name: [r.status, r.seconds] for r in result.records}}))
"""


def child(config: Path, *, numba_cache: str | None = None, overrides: tuple[str, ...] = ()) -> dict:
    env = dict(os.environ)
    if numba_cache is not None:
        env["NUMBA_CACHE_DIR"] = numba_cache
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        proc = subprocess.run([sys.executable, "-c", CHILD, str(config), cache, out, *overrides], env=env,
                              capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "child failed")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def median(rows: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"median of {args.runs} fresh processes per row")
    kitti = ROOT / "configs" / "kitti00.yaml"
    with tempfile.TemporaryDirectory() as jit:
        first_ever = child(kitti, numba_cache=jit)
    warm = [child(kitti) for _ in range(args.runs)]
    print("\nkitti00 (1439 keyframes, 84,053 map points, 446,080 observations; load → classify → grid → PGM)")
    print(f"  imports (not counted)                  {median(warm, 'imports'):6.2f} s")
    print(f"  first-ever run (every kernel compiles)  {first_ever['first']:6.2f} s  "
          f"(of which JIT ≈ {first_ever['first'] - median(warm, 'first'):.2f} s)")
    print(f"  cold (empty pipeline cache)             {median(warm, 'first'):6.2f} s   target < 3 s")
    print(f"  cached, export threshold changed        {median(warm, 'second'):6.3f} s   target < 0.5 s  "
          f"(ratio cold / cached {median(warm, 'first') / median(warm, 'second'):.0f}x)")
    slowest = sorted(warm[0]["stages"].items(), key=lambda kv: -kv[1][1])[:4]
    print("  slowest stages of a cold run: " + ", ".join(f"{n} {s:.2f} s" for n, (_, s) in slowest))

    for name in ("7scenes_redkitchen", "7scenes_scan"):
        rows = [child(ROOT / "configs" / f"{name}.yaml") for _ in range(args.runs)]
        frames = 200
        t = median(rows, "first")
        print(f"\n{name} ({frames} depth frames, cold): {t:.2f} s = {frames / t:.0f} frames/s end to end; "
              f"cached rerun {median(rows, 'second'):.3f} s")


if __name__ == "__main__":
    main()

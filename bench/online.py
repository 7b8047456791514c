"""Online mapping latency: replay the kitti00 seed dump keyframe by keyframe through IncrementalMapper.

    python bench/online.py [--runs 5]

Prints the per-keyframe update latency (median and p95 over all keyframes, median of ``--runs``
replays) and the time of a full rebuild (re-integrating every keyframe), with the batch
``count_observations`` of the same data as the baseline, all in this process. Needs ../shared/data.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import pipeline
from pipeline.online import IncrementalMapper, replay
from pipeline.runner import run_pipeline

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    config = ROOT / "configs" / "kitti00.yaml"
    if not (ROOT.parent / "shared" / "data").is_dir():
        print("../shared/data is absent")
        sys.exit(0)
    # the stages before the grid (load, ground frame, classification), as cloudgrid online runs them
    cfg = pipeline.load_config(config)
    before = cfg.stages[:[s.spec.name for s in cfg.stages].index("grid.counters")]
    cloud = run_pipeline(dataclasses.replace(cfg, stages=before), echo=None).last("cloud")
    from stages.grid import count_observations, fixed_geometry

    geometry = fixed_geometry(-25, 29, -12, 48, 0.1)  # the config's extent
    medians, p95s, rebuilds, batches = [], [], [], []
    for run in range(args.runs + 1):
        mapper = IncrementalMapper(resolution=0.1, geometry=geometry, local=True)
        latencies = np.array([u.seconds for u in replay(cloud, mapper)])
        start = time.perf_counter()
        mapper.rebuild()
        rebuild = time.perf_counter() - start
        start = time.perf_counter()
        count_observations(cloud, geometry, local=True)
        batch = time.perf_counter() - start
        if run == 0:
            continue  # the first replay loads the kernels
        medians.append(np.median(latencies) * 1e3)
        p95s.append(np.percentile(latencies, 95) * 1e3)
        rebuilds.append(rebuild)
        batches.append(batch)
    print(f"kitti00 replay: {cloud.n_frames} keyframes, {cloud.n_observations:,} observations, grid "
          f"{geometry.width} x {geometry.height}, local counters; median of {args.runs} replays")
    print(f"  per-keyframe update: median {statistics.median(medians):.3f} ms, p95 {statistics.median(p95s):.3f} ms"
          "   target median < 2 ms")
    rebuild, batch = statistics.median(rebuilds), statistics.median(batches)
    print(f"  full rebuild (all keyframes): {rebuild:.3f} s   target < 1 s; batch count_observations {batch:.3f} s "
          f"(ratio {rebuild / batch:.2f})")


if __name__ == "__main__":
    main()

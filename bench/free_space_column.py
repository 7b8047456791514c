"""Footprint, band and column free space on the same depth points of the demo's building, in one invocation.

    python bench/free_space_column.py [--pixel-stride 4] [--slabs 10] [--json FILE]

The embedded demo's synthetic building (``load.synthetic``, seed 0, 90 Kinect-like depth frames, band
0.10 … 0.60 m): every frame's depth pixels (every ``--pixel-stride``-th) are lifted to map points, classified
by the band, and mapped by ``grid.logodds`` (α 0.05, l_occ 0.85, l_free -0.4) with ``free_space: footprint``,
``band`` and ``column`` (``--slabs``). Each map is scored against the exact truth and the observable truth
(``truth: observable``) with ``eval.compare`` (``stages.eval.compare_maps``). Times are wall seconds of the
stage alone, after one warm-up run of each, in this one process; compare them as ratios.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from octomap_vs_band import KEYS, depth_points, run_stage


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pixel-stride", type=int, default=4)
    parser.add_argument("--slabs", type=int, default=10)
    parser.add_argument("--json", help="write the results here too")
    args = parser.parse_args()
    from stages.eval.metrics import compare_maps
    from stages.model import GROUND, IGNORED, OBSTACLE, PointMap

    band = (0.10, 0.60)
    scene = run_stage("load.synthetic", {}, min_obstacle_height=band[0], max_obstacle_height=band[1])
    observable = run_stage("load.synthetic", {}, min_obstacle_height=band[0], max_obstacle_height=band[1],
                           truth="observable")["reference"]
    truth, depth = scene["reference"], scene["depth"]
    points, frames = depth_points(depth, args.pixel_stride)
    z = points[:, 2]
    cls = np.where(z < band[0], GROUND, np.where(z <= band[1], OBSTACLE, IGNORED)).astype(np.uint8)
    cloud = PointMap(depth.frame_time, depth.frame_position, depth.frame_rotation, points, cls, frames,
                     np.arange(len(points), dtype=np.int32))
    results: dict = {"points": int(len(points)), "frames": int(depth.n_frames), "slabs": args.slabs}
    grid = {"source": "cloud", "resolution": 0.05, "padding": 0.5, "z_max": 6.0, "alpha": 0.05, "l_occ": 0.85,
            "l_free": -0.4, "min_obstacle_height": band[0], "max_obstacle_height": band[1],
            "height_reference": "map", "band_slabs": args.slabs}
    for free_space in ("footprint", "band", "column"):
        run_stage("grid.logodds", {"cloud": cloud}, **grid, free_space=free_space)  # compile / warm up
        start = time.perf_counter()
        out = run_stage("grid.logodds", {"cloud": cloud}, **grid, free_space=free_space)
        seconds = time.perf_counter() - start
        ternary = run_stage("post.threshold", out, free_thresh=0.75, occupied_thresh=0.25)["ternary"]
        row: dict = {"seconds": round(seconds, 2)}
        for name, reference in (("truth", truth), ("observable", observable)):
            m = compare_maps(ternary, reference).metrics
            row[name] = {k: round(float(m[k]), 4) for k in KEYS}
        results[free_space] = row
    for free_space in ("band", "column"):
        results[f"{free_space}_over_footprint_time"] = round(results[free_space]["seconds"]
                                                             / results["footprint"]["seconds"], 1)
    print(json.dumps(results, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()

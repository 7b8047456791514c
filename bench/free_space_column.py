"""Footprint, band and column free space on the same depth points of the demo's building, in one invocation.

    python bench/free_space_column.py [--pixel-stride 4] [--pixel-reduce sample] [--slabs 10] [--json FILE]

The embedded demo's synthetic building (``load.synthetic``, seed 0, 90 Kinect-like depth frames, band
0.10 … 0.60 m; :mod:`synthetic_depth`): every frame's depth pixels (every ``--pixel-stride``-th, or one per
block at its median depth with ``--pixel-reduce median``) are lifted to map points, classified by the band,
and mapped by ``grid.logodds`` (α 0.05, l_occ 0.85, l_free -0.4, cut 0.75 / 0.25) with ``free_space:
footprint``, ``band`` and ``column`` (``--slabs``). Each map is scored against the exact truth, solid and
observable (``reference_obstacles: surfaces``), with ``eval.compare`` (``stages.eval.compare_maps``). Times
are wall seconds of the stage alone, after one warm-up run of each, in this one process; compare them as
ratios. ``bench/octomap_vs_band.py`` adds OctoMap and the demo's map.
"""

from __future__ import annotations

import argparse
import json
import time

from synthetic_depth import BAND_PARAMS, GRID, depth_cloud, run_stage, scene, score


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pixel-stride", type=int, default=4)
    parser.add_argument("--pixel-reduce", choices=("sample", "median"), default="sample")
    parser.add_argument("--slabs", type=int, default=10)
    parser.add_argument("--json", help="write the results here too")
    args = parser.parse_args()
    out = scene()
    truth = out["reference"]
    cloud = depth_cloud(out["depth"], args.pixel_stride, args.pixel_reduce)
    results: dict = {"points": int(cloud.n_points), "frames": int(cloud.n_frames), "slabs": args.slabs}
    grid = {**GRID, **BAND_PARAMS, "band_slabs": args.slabs}
    for free_space in ("footprint", "band", "column"):
        run_stage("grid.logodds", {"cloud": cloud}, **grid, free_space=free_space)  # compile / warm up
        start = time.perf_counter()
        mapped = run_stage("grid.logodds", {"cloud": cloud}, **grid, free_space=free_space)
        seconds = time.perf_counter() - start
        ternary = run_stage("post.threshold", mapped, free_thresh=0.75, occupied_thresh=0.25)["ternary"]
        results[free_space] = {"seconds": round(seconds, 2), **score(ternary, truth)}
    for free_space in ("band", "column"):
        results[f"{free_space}_over_footprint_time"] = round(results[free_space]["seconds"]
                                                             / results["footprint"]["seconds"], 1)
    print(json.dumps(results, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()

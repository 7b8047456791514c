"""OctoMap projected map against cloudgrid's log-odds map, footprint and band free space, on the same frames.

    python bench/octomap_vs_band.py [--pixel-stride 4] [--resolution 0.05]

The embedded demo's synthetic building (``load.synthetic``, seed 0, 90 Kinect-like depth frames, band
0.10 … 0.60 m): every frame's depth pixels (every ``--pixel-stride``-th) are lifted to map points. OctoMap
(pyoctomap, optional: ``pip install pyoctomap``) inserts each frame with ``insertPointCloud(points,
sensor_origin)`` and is projected as octomap_server does: a cell is occupied if an occupied leaf lies in the
band above it, free if only free leaves do, else unknown. cloudgrid classifies the same points by the band
and runs ``grid.logodds`` (footprint, then ``free_space: band``). Every map is scored against the exact truth
with ``eval.compare`` (``stages.eval.compare_maps``); times are wall seconds of the map building alone, in this
one process, and the ratio is OctoMap / cloudgrid.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

KEYS = ("completeness", "accuracy", "precision", "recall", "f1", "f1_within", "false_free")


def run_stage(name: str, inputs: dict, **params):
    from pipeline.registry import get_stage, load_builtin_stages

    load_builtin_stages()
    spec = get_stage(name)
    return spec.run(inputs, spec.params(**params))


def depth_points(depth, stride: int):
    """Map points and their frame of every frame's depth pixels."""
    from stages.transform.depth import camera_pose, depth_to_points

    pts, frames = [], []
    for f in range(depth.n_frames):
        p, _, _ = depth_to_points(depth.depth[f], fx=depth.fx, fy=depth.fy, cx=depth.cx, cy=depth.cy,
                                  depth_scale=depth.depth_scale, depth_trunc=6.0, pixel_stride=stride,
                                  camera_to_map=camera_pose(depth.frame_rotation[f], depth.frame_position[f]))
        pts.append(p)
        frames.append(np.full(len(p), f, np.int32))
    return np.concatenate(pts), np.concatenate(frames)


def octomap_ternary(octomap, points, frames, depth, geometry, resolution, band):
    from stages.model import FREE, OCCUPIED, UNKNOWN, TernaryGrid

    tree = octomap.OcTree(resolution)
    for f in range(depth.n_frames):
        tree.insertPointCloud(np.ascontiguousarray(points[frames == f]), np.ascontiguousarray(depth.frame_position[f]))
    occupied, free = (np.asarray(a) for a in tree.extractPointCloud())
    cells = np.full(geometry.shape, UNKNOWN, np.int8)
    for pts, value in ((free, FREE), (occupied, OCCUPIED)):
        if len(pts):
            pts = pts[(pts[:, 2] >= band[0]) & (pts[:, 2] <= band[1])]
            c = geometry.cell_of(pts[:, :2])
            c = c[geometry.inside(c)]
            cells[c[:, 1], c[:, 0]] = value  # occupied last: any occupied leaf in the band wins
    return TernaryGrid(geometry, cells, np.where(cells == FREE, 1.0, np.where(cells == OCCUPIED, 0.0, np.nan))
                       .astype(np.float32), depth.frame_position[:, :2].copy())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pixel-stride", type=int, default=4)
    parser.add_argument("--resolution", type=float, default=0.05)
    parser.add_argument("--json", help="write the results here too")
    args = parser.parse_args()
    from stages.eval.metrics import compare_maps
    from stages.model import GROUND, IGNORED, OBSTACLE, PointMap

    band = (0.10, 0.60)
    scene = run_stage("load.synthetic", {}, min_obstacle_height=band[0], max_obstacle_height=band[1])
    truth, depth = scene["reference"], scene["depth"]
    points, frames = depth_points(depth, args.pixel_stride)
    z = points[:, 2]
    cls = np.where(z < band[0], GROUND, np.where(z <= band[1], OBSTACLE, IGNORED)).astype(np.uint8)
    cloud = PointMap(depth.frame_time, depth.frame_position, depth.frame_rotation, points, cls, frames,
                     np.arange(len(points), dtype=np.int32))
    results = {"points": int(len(points)), "frames": int(depth.n_frames)}
    grid = {"source": "cloud", "resolution": args.resolution, "padding": 0.5, "z_max": 6.0, "alpha": 0.05,
            "l_occ": 0.85, "l_free": -0.4}
    for free_space in ("footprint", "band"):
        extra = {"free_space": "band", "min_obstacle_height": band[0], "max_obstacle_height": band[1],
                 "height_reference": "map"} if free_space == "band" else {}
        run_stage("grid.logodds", {"cloud": cloud}, **grid, **extra)  # compile
        start = time.perf_counter()
        out = run_stage("grid.logodds", {"cloud": cloud}, **grid, **extra)
        seconds = time.perf_counter() - start
        ternary = run_stage("post.threshold", out, free_thresh=0.75, occupied_thresh=0.25)["ternary"]
        m = compare_maps(ternary, truth).metrics
        results[f"cloudgrid_{free_space}"] = {"seconds": round(seconds, 2), **{k: round(float(m[k]), 4) for k in KEYS}}
    try:
        import pyoctomap as octomap
    except ImportError:
        results["octomap"] = "pyoctomap is not installed (pip install pyoctomap)"
    else:
        geometry = ternary.geometry
        start = time.perf_counter()
        octo = octomap_ternary(octomap, points, frames, depth, geometry, args.resolution, band)
        seconds = time.perf_counter() - start
        m = compare_maps(octo, truth).metrics
        results["octomap"] = {"seconds": round(seconds, 2), **{k: round(float(m[k]), 4) for k in KEYS}}
        for free_space in ("footprint", "band"):
            results[f"speedup_{free_space}"] = round(seconds / results[f"cloudgrid_{free_space}"]["seconds"], 1)
    print(json.dumps(results, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()

"""cloudgrid against OctoMap on the same keyframes and points (optional: ``pip install pyoctomap``).

    python bench/octomap_compare.py [--runs 5] [--resolution 0.05] [--keyframes N]

The kitti00 seed dump in the z-up ground frame: every keyframe inserts the points it observes with
``OcTree.insertPointCloud(points, sensor_origin)`` (3D ray casting in the octree), and the tree is
projected to a 2D grid (occupied if any occupied leaf lies above a cell, free if a free one does and no
occupied). cloudgrid runs ``count_observations`` (2D ray casting, local counters) + p_free + ternary at
the same resolution. Both in this process; median of ``--runs`` runs; the ratio is OctoMap / cloudgrid.
``--keyframes`` limits the workload (OctoMap takes long on all of it at 5 cm). Needs ../shared/data.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DUMP = ROOT.parent / "shared" / "data" / "orbslam2_seed" / "kitti00"


def load_cloud():
    from stages.io.orbslam import load_orbslam_dump
    from stages.transform.frames import to_ground_frame

    cloud, _ = load_orbslam_dump(DUMP / "kitti_00_key_frame_trajectory.txt",
                                 DUMP / "kitti_00_map_pts_and_keyframes.txt")
    return to_ground_frame(cloud)


def octomap_2d(octomap, cloud, resolution: float, geometry):
    from stages.model import FREE, OCCUPIED, UNKNOWN

    tree = octomap.OcTree(resolution)
    indptr = cloud.frame_indptr()
    for f in range(cloud.n_frames):
        idx = cloud.obs_point[indptr[f]:indptr[f + 1]]
        if idx.size:
            tree.insertPointCloud(np.ascontiguousarray(cloud.points[idx]),
                                  np.ascontiguousarray(cloud.frame_position[f]))
    occupied, free = tree.extractPointCloud()
    cells = np.full(geometry.shape, UNKNOWN, np.int8)
    for points, value in ((np.asarray(free), FREE), (np.asarray(occupied), OCCUPIED)):
        if len(points):
            c = geometry.cell_of(points[:, :2])
            c = c[geometry.inside(c)]
            cells[c[:, 1], c[:, 0]] = value
    return cells


def cloudgrid_2d(cloud, geometry):
    from stages.grid import count_observations
    from stages.post import free_probability, ternary_from_p_free

    counters, _ = count_observations(cloud, geometry, local=True)
    return ternary_from_p_free(free_probability(counters.visit, counters.occupied), free_thresh=0.55,
                               occupied_thresh=0.5)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--resolution", type=float, default=0.05)
    parser.add_argument("--keyframes", type=int, default=0, help="use the first N keyframes (0 = all)")
    args = parser.parse_args()
    try:
        import pyoctomap
    except ImportError:
        print("pyoctomap is not installed (pip install pyoctomap); nothing to compare against")
        sys.exit(0)
    if not DUMP.is_dir():
        print(f"{DUMP} is absent")
        sys.exit(0)
    from stages.grid import auto_geometry
    from stages.model import FREE, OCCUPIED

    cloud = load_cloud()
    if args.keyframes:
        keep = cloud.obs_frame < args.keyframes
        cloud = cloud.replace(frame_time=cloud.frame_time[:args.keyframes],
                              frame_position=cloud.frame_position[:args.keyframes],
                              frame_rotation=cloud.frame_rotation[:args.keyframes],
                              obs_frame=cloud.obs_frame[keep], obs_point=cloud.obs_point[keep])
    used = np.unique(cloud.obs_point)
    geometry = auto_geometry(np.vstack([cloud.frame_position[:, :2], cloud.points[used, :2]]), args.resolution, 0.5)
    print(f"kitti00 seed dump: {cloud.n_frames} keyframes, {cloud.n_observations:,} rays, "
          f"{args.resolution} units per cell, grid {geometry.width} x {geometry.height}; median of {args.runs} runs")
    cloudgrid_2d(cloud, geometry)  # JIT / numba cache
    times = {"cloudgrid": [], "octomap": []}
    for _ in range(args.runs):
        start = time.perf_counter()
        ours = cloudgrid_2d(cloud, geometry)
        times["cloudgrid"].append(time.perf_counter() - start)
        start = time.perf_counter()
        theirs = octomap_2d(pyoctomap, cloud, args.resolution, geometry)
        times["octomap"].append(time.perf_counter() - start)
    t_ours, t_theirs = statistics.median(times["cloudgrid"]), statistics.median(times["octomap"])
    print(f"  cloudgrid (2D rays, local counters)   {t_ours:8.3f} s")
    print(f"  OctoMap insertPointCloud + 2D project {t_theirs:8.3f} s   ratio OctoMap / cloudgrid: "
          f"{t_theirs / t_ours:.1f}x")
    both_known = (ours != -1) & (theirs != -1)
    agree = float(np.mean(ours[both_known] == theirs[both_known])) if both_known.any() else float("nan")
    print(f"  cells known in both: {int(both_known.sum())}; they agree on {agree:.1%}; free/occupied cells: "
          f"cloudgrid {(ours == FREE).sum()}/{(ours == OCCUPIED).sum()}, OctoMap {(theirs == FREE).sum()}/"
          f"{(theirs == OCCUPIED).sum()}")


if __name__ == "__main__":
    main()

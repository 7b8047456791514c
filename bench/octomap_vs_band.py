"""OctoMap's projected map against cloudgrid's depth maps, on the same frames, in one invocation.

    python bench/octomap_vs_band.py [--pixel-stride 4] [--pixel-reduce median] [--resolution 0.05] [--no-octomap]
                                    [--json FILE]

The embedded demo's synthetic building (``load.synthetic``, seed 0, 90 Kinect-like depth frames, band
0.10 … 0.60 m; :mod:`synthetic_depth`): every frame's depth pixels are lifted to map points, one per block of
``--pixel-stride`` × ``--pixel-stride`` pixels at its median depth (``--pixel-reduce median``, as the demo's
``transform.depth_to_cloud``) or every ``--pixel-stride``-th pixel (``sample``). Both maps get the same points.

- **OctoMap** (pyoctomap, optional: ``pip install pyoctomap``; 0.05 m, the default sensor model: hit 0.7,
  miss 0.4, clamping 0.12 / 0.97, as octomap_server) inserts each frame with ``insertPointCloud(points,
  sensor_origin)`` and is projected as ``octomap_server`` does (``OctomapServer::publishAll`` /
  ``update2DMap``): every leaf whose z extent overlaps the band (``z + size/2 > min_z`` and ``z - size/2 <
  max_z``) covers **every 2D cell under it, at the leaf's size**; an occupied leaf makes those cells
  occupied, a free one makes them free if they are still unknown (occupied always overrides).
- **cloudgrid**: the same points classified by the band and mapped by ``grid.logodds`` (3D points:
  footprint, band, column and its variants, ``VARIANTS``), cut by ``post.threshold`` (the band-scan demo's
  0.75 / 0.25, or OctoMap's 0.5); and the demo's depth branch as it was (the depth frames →
  ``transform.depth_to_scan`` band scan → ``grid.logodds`` on the scans, 0.75 / 0.25).

Every map is scored with ``eval.compare`` (``stages.eval.compare_maps``) against the exact truth (observed
area), solid and observable (``reference_obstacles: surfaces``). Times are wall seconds of the map building
alone (cloudgrid: the stages, after one warm-up run; OctoMap: the insertion, and the projection separately),
wall and CPU (``time.process_time``, all threads of this process), in this one process; ``speedup_*`` is
OctoMap's insertion + projection over the cloudgrid map's time, wall and CPU.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from synthetic_depth import BAND, BAND_PARAMS, GRID, depth_cloud, run_stage, scene, score

#: cloudgrid's 3D-points maps: name → (``grid.logodds`` params on top of ``GRID``, ``post.threshold`` cut)
CUT_DEMO = {"free_thresh": 0.75, "occupied_thresh": 0.25}  # the band-scan demo's cut
CUT_HALF = {"free_thresh": 0.5, "occupied_thresh": 0.49}  # OctoMap's: occupied when p_occ > 0.5, else free (the
# log-odds here are multiples of 0.05, so p_free < 0.49 is l > 0)
COLUMN = {"free_space": "column", "band_slabs": 10, **BAND_PARAMS}
VARIANTS = {
    "footprint": ({}, CUT_DEMO),
    "band": ({"free_space": "band", **BAND_PARAMS}, CUT_DEMO),
    "column": (COLUMN, CUT_DEMO),
    "column, cut 0.5": (COLUMN, CUT_HALF),
    "column, bottom, cut 0.5": ({**COLUMN, "column_free": "bottom"}, CUT_HALF),
    "column, bottom, l_free -0.2, cut 0.5 (the demo)": ({**COLUMN, "column_free": "bottom", "l_free": -0.2}, CUT_HALF),
}
#: the demo's depth branch before this bench: ``transform.depth_to_scan`` (band) → ``grid.logodds`` (scans)
BAND_SCAN = {"method": "band", "min_obstacle_height": BAND[0], "max_obstacle_height": BAND[1],
             "height_reference": "map", "range_min": 0.4, "range_max": 6.0, "pixel_stride": 2, "angle_min": -0.65,
             "angle_max": 0.65, "angle_increment": 0.0017}


def octomap_tree(octomap, cloud, resolution: float):
    """An ``OcTree`` of every frame's points, each inserted from its sensor (``insertPointCloud``)."""
    tree = octomap.OcTree(resolution)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cloud.obs_frame, minlength=cloud.n_frames))])
    for f in range(cloud.n_frames):
        idx = cloud.obs_point[indptr[f]:indptr[f + 1]]
        tree.insertPointCloud(np.ascontiguousarray(cloud.points[idx], np.float64),
                              np.ascontiguousarray(cloud.frame_position[f], np.float64))
    return tree


def octomap_projection(tree, geometry, band: tuple[float, float]):
    """octomap_server's projected 2D map of ``tree`` on ``geometry`` (a :class:`~stages.model.TernaryGrid`).

    Each leaf overlapping the band in z covers all the cells under its square; occupied leaves win, free
    leaves mark the cells they cover that no occupied leaf does. The grid's lattice must be OctoMap's
    (cell borders at multiples of the resolution), as the synthetic truth's is.
    """
    from stages.model import FREE, OCCUPIED, UNKNOWN, TernaryGrid

    res = geometry.resolution
    squares = {True: [], False: []}  # (first column, first row, cells across)
    for leaf in tree.begin_leafs():
        x, y, z = leaf.getCoordinate()
        half = leaf.getSize() / 2.0
        if not (z + half > band[0] and z - half < band[1]):
            continue
        squares[bool(tree.isNodeOccupied(leaf.current_node))].append(
            (round((x - half - geometry.origin_x) / res), round((y - half - geometry.origin_y) / res),
             round(2 * half / res)))
    paint = np.full(geometry.shape, -1, np.int8)  # -1 unknown, 0 free, 1 occupied
    for occupied in (False, True):  # occupied last: it overrides
        for i, j, n in squares[occupied]:
            i0, j0 = max(i, 0), max(j, 0)
            i1, j1 = min(i + n, geometry.width), min(j + n, geometry.height)
            if i0 < i1 and j0 < j1:
                paint[j0:j1, i0:i1] = 1 if occupied else 0
    cells = np.where(paint == 1, OCCUPIED, np.where(paint == 0, FREE, UNKNOWN)).astype(np.int8)
    p_free = np.where(paint == 0, 1.0, np.where(paint == 1, 0.0, np.nan)).astype(np.float32)
    return TernaryGrid(geometry, cells, p_free, np.zeros((0, 2)))


def timed(fn, warm_up: bool = True):
    """``fn()``, its wall seconds and its CPU seconds (this process, all threads), after one untimed warm-up
    call (the numba kernels compiled). On a shared machine the CPU seconds are the steadier measure."""
    if warm_up:
        fn()
    start, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - start, time.process_time() - cpu


def cloudgrid_maps(cloud, depth, truth, resolution: float) -> dict:
    """Every cloudgrid map of ``VARIANTS`` and the band-scan branch: seconds and scores."""
    results = {}
    grid = {**GRID, "resolution": resolution}
    for name, (params, cut) in VARIANTS.items():
        def build(params=params, cut=cut):
            out = run_stage("grid.logodds", {"cloud": cloud}, **{**grid, **params})
            return run_stage("post.threshold", out, **cut)["ternary"]
        ternary, seconds, cpu = timed(build)
        results[name] = {"seconds": round(seconds, 3), "cpu_seconds": round(cpu, 3), **score(ternary, truth)}

    def band_scan():
        scans = run_stage("transform.depth_to_scan", {"depth": depth}, **BAND_SCAN)
        grid_scans = {**grid, "source": "scans"}
        out = run_stage("grid.logodds", scans, **grid_scans)
        return run_stage("post.threshold", out, **CUT_DEMO)["ternary"]
    ternary, seconds, cpu = timed(band_scan)
    results["band_scan (the demo before)"] = {"seconds": round(seconds, 3), "cpu_seconds": round(cpu, 3),
                                              **score(ternary, truth)}
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pixel-stride", type=int, default=4)
    parser.add_argument("--pixel-reduce", choices=("sample", "median"), default="median",
                        help="the strided pixels, or each block's median depth (transform.depth_to_cloud)")
    parser.add_argument("--resolution", type=float, default=0.05)
    parser.add_argument("--no-octomap", action="store_true", help="only cloudgrid's maps")
    parser.add_argument("--json", help="write the results here too")
    args = parser.parse_args()
    out = scene()
    truth, depth = out["reference"], out["depth"]
    cloud = depth_cloud(depth, args.pixel_stride, args.pixel_reduce)
    results: dict = {"points": int(cloud.n_points), "frames": int(cloud.n_frames), "pixel_stride": args.pixel_stride,
                     "pixel_reduce": args.pixel_reduce}
    results.update(cloudgrid_maps(cloud, depth, truth, args.resolution))
    try:
        import pyoctomap as octomap
    except ImportError:
        octomap = None
        results["octomap"] = "pyoctomap is not installed (pip install pyoctomap)"
    if octomap is not None and not args.no_octomap:
        tree, insert, insert_cpu = timed(lambda: octomap_tree(octomap, cloud, args.resolution), warm_up=False)
        octo, project, project_cpu = timed(lambda: octomap_projection(tree, truth.geometry, BAND), warm_up=False)
        total, total_cpu = insert + project, insert_cpu + project_cpu
        results["octomap"] = {"seconds": round(total, 2), "cpu_seconds": round(total_cpu, 2),
                              "insert_seconds": round(insert, 2), "project_seconds": round(project, 2),
                              "leaves": int(tree.getNumLeafNodes()), **score(octo, truth)}
        for name, row in list(results.items()):
            if isinstance(row, dict) and name != "octomap" and "seconds" in row:
                results[f"speedup_{name}"] = {"wall": round(total / row["seconds"], 1),
                                              "cpu": round(total_cpu / row["cpu_seconds"], 1)}
    print(json.dumps(results, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()

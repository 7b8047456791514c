"""Evaluation: compare a map with a reference, and score how navigable it is. Two maps are put on one
lattice (:mod:`~stages.eval.resample`) in one frame (:mod:`~stages.eval.align`: matched trajectories or
image alignment, with :mod:`~stages.eval.scale_search` when the scale is unknown), scored
(:mod:`~stages.eval.metrics`: completeness, accuracy, occupied P/R/F1/IoU, ADNN, the share of obstacles
called free, P/R/F1 within k cells) and drawn (:mod:`~stages.eval.files`: metrics JSON + overlay PNG,
and :func:`compare_map_files` on two map_server maps); :mod:`~stages.eval.navigability` plans between
trajectory waypoints on a map (drawn and written by :mod:`~stages.eval.navigability_files`). Maps on
disk are read by :mod:`stages.io.map_reader`. Every transform is a 3 × 3 homogeneous matrix on
map-plane points ``(x, y, 1)``; "map → reference" takes a point of the evaluated map into the
reference's frame.

Every name below can be imported from here (``from stages.eval import compare_maps``); each loads its
module on first use, so that importing the package (the CLI, the registry scan) costs no OpenCV.
"""

from __future__ import annotations

from .._lazy import lazy_names

_MODULES = {
    "align": ("align_by_image", "similarity_from_trajectories"),
    "files": ("OVERLAY_COLOURS", "compare_map_files", "comparison_record", "overlay_image", "write_comparison"),
    "metrics": ("REPORTED_METRICS", "Comparison", "compare_maps", "map_metrics", "metrics_report", "safety_metrics"),
    "navigability": ("Navigability", "inflate_obstacles", "navigability", "path_occupancy", "trajectory_cells",
                     "waypoint_indices"),
    "navigability_files": ("BLOCKED_BGR", "INFLATED_BGR", "PATH_BGR", "navigability_image", "navigability_record",
                           "write_navigability"),
    "resample": ("MAX_EVAL_CELLS", "known_bounds", "lattice_covering", "resample_cells", "transform_scale"),
    "scale_search": ("align_by_image_scale",),
}

__all__, __getattr__, __dir__ = lazy_names(__name__, _MODULES, globals())

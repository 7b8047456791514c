"""Evaluation: compare a map with a reference, and score how navigable it is. Two maps are put on one
lattice (:mod:`~stages.eval.resample`) in one frame (:mod:`~stages.eval.align`: matched trajectories or
image alignment, with :mod:`~stages.eval.scale_search` when the scale is unknown), scored
(:mod:`~stages.eval.metrics`: completeness, accuracy, occupied P/R/F1/IoU, ADNN, the share of obstacles
called free, P/R/F1 within k cells) and drawn (:mod:`~stages.eval.files`: metrics JSON + overlay PNG,
and :func:`compare_map_files` on two map_server maps); :mod:`~stages.eval.navigability` plans between
trajectory waypoints on a map. Maps on disk are read by :mod:`stages.io.map_reader`. Every transform is
a 3 × 3 homogeneous matrix on map-plane points ``(x, y, 1)``; "map → reference" takes a point of the
evaluated map into the reference's frame.
"""

from .align import align_by_image, similarity_from_trajectories
from .files import OVERLAY_COLOURS, compare_map_files, comparison_record, overlay_image, write_comparison
from .metrics import REPORTED_METRICS, Comparison, compare_maps, map_metrics, metrics_report, safety_metrics
from .navigability import (
    BLOCKED_BGR,
    INFLATED_BGR,
    PATH_BGR,
    Navigability,
    inflate_obstacles,
    navigability,
    navigability_image,
    navigability_record,
    path_occupancy,
    trajectory_cells,
    waypoint_indices,
    write_navigability,
)
from .resample import MAX_EVAL_CELLS, known_bounds, lattice_covering, resample_cells, transform_scale
from .scale_search import align_by_image_scale

__all__ = [
    "BLOCKED_BGR", "INFLATED_BGR", "MAX_EVAL_CELLS", "OVERLAY_COLOURS", "PATH_BGR", "REPORTED_METRICS",
    "Comparison", "Navigability", "align_by_image", "align_by_image_scale", "compare_map_files", "compare_maps",
    "comparison_record",
    "inflate_obstacles", "known_bounds", "lattice_covering", "map_metrics", "metrics_report", "navigability",
    "navigability_image", "navigability_record", "overlay_image", "path_occupancy", "resample_cells",
    "safety_metrics", "similarity_from_trajectories", "trajectory_cells", "transform_scale", "waypoint_indices",
    "write_comparison", "write_navigability",
]

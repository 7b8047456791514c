"""``eval.*`` stages: score a map against a reference, and how navigable it is.

The algorithms are plain functions of :mod:`stages.eval` (:func:`stages.eval.compare_maps`,
:func:`stages.eval.navigability`); these wrappers write their JSON and PNG files.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pipeline.params import OutputPath, StageParams, param
from pipeline.registry import stage

if TYPE_CHECKING:
    from stages.model import TernaryGrid

# stages.eval (OpenCV, scikit-image) is imported inside the run wrappers: listing or validating stages loads neither


class CompareParams(StageParams):
    align: Literal["none", "similarity", "image"] = param(
        "none", description="none: shared frame; similarity: Umeyama on the two trajectories (frame by frame); "
                            "image: OpenCV ECC on the occupied cells")
    resolution: float | None = param(None, unit="units", gt=0,
                                     description="common cell size (default: the coarser of the two maps')")
    image_motion: Literal["euclidean", "affine"] = param("euclidean", description="ECC motion model (image)")
    estimate_scale: bool = param(True, description="similarity: estimate the scale (monocular maps)")
    image_scale: Literal["fixed", "search"] = param(
        "fixed", description="image: fixed: the maps share their units; search: find the scale too (a reference "
                             "picture of unknown resolution, load.reference_image); reports align_ref_pixel_size")
    tolerance: int = param(1, unit="cells", ge=0, le=50,
                           description="slack of precision/recall/f1_within: an obstacle found within this many "
                                       "cells (Chebyshev) counts")
    reference_obstacles: Literal["solid", "surfaces"] = param(
        "solid", description="solid: every obstacle cell of the reference; surfaces: only those beside a free "
                             "reference cell, the inside of solids unknown (the observable truth)")
    metrics: OutputPath = param("compare.json", description="metrics JSON to write, relative to output_dir")
    overlay: OutputPath = param("compare.png", description="overlay PNG (agree / missed / extra / unknown)")


@stage("eval.compare", version=3, params=CompareParams, inputs=("ternary", "reference"), outputs=("files",),
       sink=True, description="Score a map against a reference (completeness, accuracy, ratio correct, "
                              "occupied P/R/F1/IoU, ADNN, false free, P/R/F1 within k cells, wall thickness) "
                              "after aligning them; JSON + overlay PNG")
def run_compare(inputs: dict, params: CompareParams) -> dict:
    from stages.eval.files import write_comparison
    from stages.eval.metrics import compare_maps, metrics_report
    from stages.model import FileSet

    try:
        comparison = compare_maps(inputs["ternary"], inputs["reference"], align=params.align,
                                  resolution=params.resolution, image_motion=params.image_motion,
                                  estimate_scale=params.estimate_scale, tolerance=params.tolerance,
                                  image_scale=params.image_scale,
                                  reference_obstacles=params.reference_obstacles)
    except ValueError as exc:
        empty = "no known cells" in str(exc)
        raise ValueError(str(exc) if empty else f"param 'align' ({params.align}): {exc}") from None
    metrics_path, overlay_path = write_comparison(comparison, params.metrics, params.overlay)
    return {"files": FileSet({"metrics": str(metrics_path), "overlay": str(overlay_path)}),
            "report": metrics_report(comparison)}


class NavigabilityParams(StageParams):
    robot_radius: float = param(0.3, unit="units", ge=0, description="radius of the round robot (obstacles are "
                                                                      "inflated by it)")
    spacing: float = param(5.0, unit="units", gt=0, description="distance between waypoints along the trajectory")
    unknown_is_obstacle: bool = param(True, description="inflate unknown cells too (false: plan through them)")
    max_detour: float = param(1.5, ge=1, description="a path longer than this × the driven stretch is blocked")
    length_units: Literal["map", "m"] = param(
        "map", description="units of robot_radius and spacing: map (the map's own units: SLAM units for a "
                           "monocular map) or m (metres, converted with the map's metric scale; an error when "
                           "it is unknown)")
    image: OutputPath = param("navigability.png", description="PNG of the planned paths, relative to output_dir")
    metrics: OutputPath = param("navigability.json", description="JSON of the result, relative to output_dir")


@stage("eval.navigability", version=2, params=NavigabilityParams, inputs=("ternary",), outputs=("files",),
       sink=True, description="Plan paths (skimage MCP) between trajectory waypoints around obstacles inflated "
                              "by the robot radius; the traversable fraction of the trajectory + PNG")
def run_navigability(inputs: dict, params: NavigabilityParams) -> dict:
    from stages.eval.navigability import navigability
    from stages.eval.navigability_files import write_navigability
    from stages.model import FileSet
    from stages.transform.observation_range import lengths_in_map_units

    ternary: TernaryGrid = inputs["ternary"]
    scale = ternary.geometry.metres_per_unit
    lengths = lengths_in_map_units({"robot_radius": params.robot_radius, "spacing": params.spacing},
                                   units=params.length_units, metres_per_unit=scale,
                                   context=": give load.orbslam its 'scale', or align the cloud to metric poses "
                                           "with transform.align_trajectory")
    settings = {**lengths, "unknown_is_obstacle": params.unknown_is_obstacle, "max_detour": params.max_detour}
    result = navigability(ternary.cells, ternary.geometry, ternary.frame_xy, **settings)
    image_path, metrics_path = write_navigability(ternary, result, params.image, params.metrics, **settings)
    report = {**result.report, "robot_radius": round(lengths["robot_radius"], 6),
              "metres_per_unit": "unknown" if scale is None else round(scale, 6)}
    return {"files": FileSet({"image": str(image_path), "metrics": str(metrics_path)}), "report": report}

"""Map-quality metrics: score a ternary map against a reference once both lie on one lattice.

:func:`map_metrics` computes completeness, accuracy, ratio of correct cells, occupied precision / recall /
F1 / IoU and the symmetric ADNN of two maps on one lattice (``../shared/docs/reference.md`` §5), and
:func:`safety_metrics` the share of obstacles called free and the occupied scores within ``k`` cells;
:func:`compare_maps` aligns a map to its reference (:mod:`stages.eval.align`), resamples both onto one
lattice (:mod:`stages.eval.resample`) and scores it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid
from .align import align_by_image, similarity_from_trajectories
from .resample import _apply, axis_aligned, known_bounds, lattice_covering, resample_cells, transform_scale
from .shape import obstacle_surfaces, wall_thickness

#: the headline metrics: the runner's metrics table and ``cloudgrid compare`` print these
REPORTED_METRICS = ("completeness", "accuracy", "ratio_correct", "precision", "recall", "f1", "iou", "adnn",
                    "f1_within", "false_free", "thickness", "ref_thickness")


def _mean_distance(from_mask: np.ndarray, to_mask: np.ndarray, resolution: float) -> float:
    """Mean distance (units) from each cell of ``from_mask`` to the nearest cell of ``to_mask``."""
    if not from_mask.any() or not to_mask.any():
        return math.nan
    distance = cv2.distanceTransform(np.where(to_mask, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return float(distance[from_mask].mean() * resolution)


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b else math.nan


def _near(mask: np.ndarray, cells: int) -> np.ndarray:
    """Cells within ``cells`` cells of ``mask`` (Chebyshev distance: a (2k+1)² square, ``cv2.dilate``)."""
    if cells == 0:
        return mask
    kernel = np.ones((2 * cells + 1, 2 * cells + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def safety_metrics(map_cells: np.ndarray, ref_cells: np.ndarray, *, tolerance: int = 1) -> dict:
    """The safety score and the occupied precision / recall / F1 within ``tolerance`` cells.

    Parameters
    ----------
    map_cells, ref_cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN, on the same cells.
    tolerance : int
        ``k``: an occupied cell counts as found when an occupied cell of the other map lies within ``k``
        cells of it (Chebyshev distance: the ``(2k+1) × (2k+1)`` square around it). 0 gives the strict
        precision and recall.

    Returns
    -------
    dict
        - ``false_free``: reference obstacle cells the map calls free / reference obstacle cells (the
          share of obstacles a planner would drive into; unknown map cells do not count);
        - ``precision_within``: occupied map cells the reference knows that lie within ``k`` cells of a
          reference obstacle / occupied map cells the reference knows;
        - ``recall_within``: reference obstacle cells within ``k`` cells of an occupied map cell /
          reference obstacle cells;
        - ``f1_within``: their harmonic mean; ``within_cells``: ``k``; ``false_free_cells``: the count.
          Undefined ratios are NaN.

    Examples
    --------
    >>> ref = np.array([[100, 0, 0], [100, 0, 0]], np.int8)
    >>> m = safety_metrics(np.array([[0, 100, 0], [-1, 0, 0]], np.int8), ref, tolerance=1)
    >>> m["false_free"], m["precision_within"], m["recall_within"]
    (0.5, 1.0, 1.0)
    """
    if isinstance(tolerance, bool) or not isinstance(tolerance, int | np.integer) or tolerance < 0:
        raise ValueError(f"tolerance must be a whole number of cells >= 0 (got {tolerance!r})")
    if map_cells.shape != ref_cells.shape:
        raise ValueError(f"the maps must be on one lattice (shapes {map_cells.shape} and {ref_cells.shape})")
    map_occ, ref_occ = map_cells == OCCUPIED, ref_cells == OCCUPIED
    n_ref_occ = int(ref_occ.sum())
    false_free = int((ref_occ & (map_cells == FREE)).sum())
    scored = map_occ & (ref_cells != UNKNOWN)
    precision = _ratio(int((scored & _near(ref_occ, int(tolerance))).sum()), int(scored.sum()))
    recall = _ratio(int((ref_occ & _near(map_occ, int(tolerance))).sum()), n_ref_occ)
    if precision > 0 and recall > 0:  # False when either is NaN
        f1 = 2 * precision * recall / (precision + recall)
    else:  # as the strict F1: 0 when either map has an obstacle, NaN when neither has one
        f1 = 0.0 if scored.any() or n_ref_occ else math.nan
    return {"false_free": _ratio(false_free, n_ref_occ), "precision_within": precision,
            "recall_within": recall, "f1_within": f1, "within_cells": int(tolerance),
            "false_free_cells": false_free}


def map_metrics(map_cells: np.ndarray, ref_cells: np.ndarray, resolution: float, *, tolerance: int = 1) -> dict:
    """Map-quality metrics of ``map_cells`` against ``ref_cells`` on one lattice (reference.md §5).

    The cells scored are those the reference knows (free or occupied): a reference that knows every
    cell (a floor plan) makes these the source systems' definitions exactly.

    Parameters
    ----------
    map_cells, ref_cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN, on the same cells.
    resolution : float
        Cell size, units per cell (distances are reported in these units: metres for metric maps).
    tolerance : int
        Cells of slack of the ``*_within`` scores (:func:`safety_metrics`).

    Returns
    -------
    dict
        - ``completeness``: reference-known cells the map knows / reference-known cells (ORB system);
        - ``accuracy``: of those, the cells of the same class / the cells both know (ORB system);
        - ``ratio_correct``: reference-known cells of the same class in the map / reference-known cells
          (Kinect system; an unknown map cell counts as wrong, so it equals completeness × accuracy);
        - ``precision``, ``recall``, ``f1``, ``iou`` of the occupied cells: TP = occupied in both,
          FP = occupied in the map and free in the reference, FN = occupied in the reference and not in the
          map (free or unknown); IoU = TP / (TP + FP + FN);
        - ``adnn_map_to_ref`` (from each occupied map cell the reference knows to the nearest occupied
          reference cell), ``adnn_ref_to_map`` (the other way), and ``adnn``, their mean (units; the
          symmetric average distance to the nearest neighbour, via ``cv2.distanceTransform``);
        - the cell counts behind them. Undefined ratios (a zero denominator) are NaN;
        - :func:`safety_metrics`: ``false_free`` and ``precision_within``, ``recall_within``,
          ``f1_within`` (within ``tolerance`` cells);
        - ``thickness``, ``ref_thickness``: the mean thickness in cells
          (:func:`~stages.eval.shape.wall_thickness`) of the map's occupied cells the reference knows,
          and of the reference's occupied cells.

    Examples
    --------
    >>> ref = np.array([[0, 100], [0, 0]], np.int8)
    >>> m = map_metrics(np.array([[0, 100], [-1, 100]], np.int8), ref, 0.05)
    >>> m["completeness"], m["accuracy"], m["precision"], m["recall"]
    (0.75, 0.6666666666666666, 0.5, 1.0)
    """
    if map_cells.shape != ref_cells.shape:
        raise ValueError(f"the maps must be on one lattice (shapes {map_cells.shape} and {ref_cells.shape})")
    ref_known = ref_cells != UNKNOWN
    map_known = map_cells != UNKNOWN
    both = ref_known & map_known
    same = both & (map_cells == ref_cells)
    map_occ, ref_occ = map_cells == OCCUPIED, ref_cells == OCCUPIED
    tp = int((map_occ & ref_occ).sum())
    fp = int((map_occ & (ref_cells == FREE)).sum())
    fn = int((ref_occ & ~map_occ).sum())
    n_ref, n_both, n_same = int(ref_known.sum()), int(both.sum()), int(same.sum())
    precision, recall = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
    f1 = _ratio(2 * precision * recall, precision + recall) if tp else (0.0 if tp + fp + fn else math.nan)
    a = _mean_distance(map_occ & ref_known, ref_occ, resolution)
    b = _mean_distance(ref_occ, map_occ, resolution)
    return {"completeness": _ratio(n_both, n_ref), "accuracy": _ratio(n_same, n_both),
            "ratio_correct": _ratio(n_same, n_ref), "precision": precision, "recall": recall, "f1": f1,
            "iou": _ratio(tp, tp + fp + fn), "adnn": (a + b) / 2, "adnn_map_to_ref": a, "adnn_ref_to_map": b,
            "ref_known_cells": n_ref, "map_known_cells": int(map_known.sum()), "both_known_cells": n_both,
            "correct_cells": n_same, "true_positive": tp, "false_positive": fp, "false_negative": fn,
            **safety_metrics(map_cells, ref_cells, tolerance=tolerance),
            "thickness": wall_thickness(map_occ & ref_known), "ref_thickness": wall_thickness(ref_occ)}


@dataclass(frozen=True)
class Comparison:
    """Two maps on one lattice of the reference's frame, the transform that put them there, and the scores.

    Attributes
    ----------
    geometry : GridGeometry
        The common lattice (reference frame, evaluation resolution).
    map_cells, ref_cells : (H, W) int8
    transform : (3, 3) float64
        Map → reference.
    metrics : dict
        :func:`map_metrics`, plus ``overlap`` (share of the map's known cells the reference knows) and
        ``reference_obstacles`` (``solid`` or ``surfaces``: what the reference's obstacles were).
    alignment : dict
        ``method`` and what it found (``scale``, ``rotation_deg``, ``translation``, ``rmse`` / ``score``).
    """

    geometry: GridGeometry
    map_cells: np.ndarray
    ref_cells: np.ndarray
    transform: np.ndarray
    metrics: dict
    alignment: dict = field(default_factory=dict)


def _alignment(map_grid: TernaryGrid, reference: TernaryGrid, align: str, resolution: float | None,
               image_motion: str, estimate_scale: bool, image_scale: str) -> tuple[np.ndarray, dict]:
    """The transform map → reference of the ``align`` method, and what the method found."""
    if image_scale not in ("fixed", "search"):
        raise ValueError(f"unknown image_scale {image_scale!r} (expected 'fixed' or 'search')")
    if image_scale == "search" and align != "image":
        raise ValueError(f"image_scale 'search' needs align 'image' (got {align!r})")
    if align == "image" and image_scale == "search":
        from .scale_search import align_by_image_scale

        return align_by_image_scale(map_grid, reference, motion=image_motion)
    if align == "none":
        return np.eye(3), {}
    if align == "similarity":
        return similarity_from_trajectories(map_grid.frame_xy, reference.frame_xy, estimate_scale=estimate_scale)
    if align == "image":
        return align_by_image(map_grid, reference, resolution=resolution, motion=image_motion)
    raise ValueError(f"unknown alignment {align!r} (expected 'none', 'similarity' or 'image')")


def _no_overlap(align: str, corners: np.ndarray, ref_lo: np.ndarray, ref_hi: np.ndarray) -> ValueError:
    """The error of two maps that share no known cell once aligned."""
    box = (f"the map's known cells span x [{corners[:, 0].min():.4g}, {corners[:, 0].max():.4g}], "
           f"y [{corners[:, 1].min():.4g}, {corners[:, 1].max():.4g}]; the reference's x "
           f"[{ref_lo[0]:.4g}, {ref_hi[0]:.4g}], y [{ref_lo[1]:.4g}, {ref_hi[1]:.4g}]")
    if align == "none":
        return ValueError(f"the maps do not overlap, so they are not in one frame ({box}); "
                          "align them with 'similarity' (matched trajectories) or 'image'")
    return ValueError(f"the aligned maps do not overlap ({box})")


def compare_maps(map_grid: TernaryGrid, reference: TernaryGrid, *,
                 align: Literal["none", "similarity", "image"] = "none", resolution: float | None = None,
                 image_motion: Literal["euclidean", "affine"] = "euclidean", estimate_scale: bool = True,
                 tolerance: int = 1, image_scale: Literal["fixed", "search"] = "fixed",
                 reference_obstacles: Literal["solid", "surfaces"] = "solid") -> Comparison:
    """Align ``map_grid`` to ``reference``, resample both onto one lattice and score the map.

    Parameters
    ----------
    map_grid, reference : TernaryGrid
        The map scored and the map it is scored against.
    align : {"none", "similarity", "image"}
        ``none``: the maps share their frame (same poses, e.g. a map and its ground truth);
        ``similarity``: Umeyama on the two maps' trajectories, frame by frame (``frame_xy``; monocular
        scale); ``image``: :func:`~stages.eval.align.align_by_image` on the occupied cells.
    resolution : float, optional
        Cell size of the common lattice, reference units; default the coarser of the reference's and
        the (aligned) map's.
    image_motion : {"euclidean", "affine"}
        ECC motion model (``align="image"``).
    estimate_scale : bool
        Estimate the scale (``align="similarity"``; False: a rigid transform).
    tolerance : int
        Cells of slack of the ``*_within`` occupied scores (:func:`safety_metrics`).
    image_scale : {"fixed", "search"}
        ``align="image"``: ``fixed``: the maps share their units; ``search``: find the scale too
        (:func:`~stages.eval.scale_search.align_by_image_scale`; a published picture of unknown
        resolution).
    reference_obstacles : {"solid", "surfaces"}
        ``solid``: score against every obstacle cell of the reference; ``surfaces``: only against those
        beside a free reference cell, the inside of solids unknown
        (:func:`~stages.eval.shape.obstacle_surfaces` on the common lattice, after the alignment: the
        observable truth of a ground truth that fills its solids).

    Returns
    -------
    Comparison

    Raises
    ------
    ValueError
        An empty map or reference (no known cell), trajectories that cannot be matched, a failed image
        alignment, or maps that do not overlap once aligned (with ``align="none"``: not one frame).

    Examples
    --------
    >>> run, ref = (TernaryGrid(GridGeometry(0, 0, 1.0, 3, 1), np.int8([c]), np.zeros((1, 3)))
    ...             for c in ([-1, 100, 0], [0, 100, 100]))
    >>> [round(compare_maps(run, ref).metrics[k], 4) for k in ("completeness", "recall", "overlap")]
    [0.6667, 0.5, 1.0]
    """
    map_grid, reference = axis_aligned(map_grid), axis_aligned(reference)  # a rotated origin (yaw) applied
    for name, grid in (("the map", map_grid), ("the reference", reference)):
        if not (grid.cells != UNKNOWN).any():
            raise ValueError(f"{name} has no known cells (every cell is unknown): nothing to compare")
    transform, alignment = _alignment(map_grid, reference, align, resolution, image_motion, estimate_scale,
                                      image_scale)
    alignment = {"method": align, **alignment}
    mg, rg = map_grid.geometry, reference.geometry
    res = resolution or max(rg.resolution, mg.resolution * transform_scale(transform))
    map_lo, map_hi = known_bounds(map_grid.cells, mg)
    corners = _apply(transform, np.array([map_lo, [map_hi[0], map_lo[1]], [map_lo[0], map_hi[1]], map_hi]))
    ref_lo, ref_hi = known_bounds(reference.cells, rg)
    lattice = lattice_covering(np.minimum(corners.min(axis=0), ref_lo), np.maximum(corners.max(axis=0), ref_hi),
                               res, anchor=(rg.origin_x, rg.origin_y))
    map_cells = resample_cells(map_grid.cells, mg, lattice, transform=transform)
    ref_cells = resample_cells(reference.cells, rg, lattice)
    if reference_obstacles == "surfaces":
        ref_cells = obstacle_surfaces(ref_cells)
    elif reference_obstacles != "solid":
        raise ValueError(f"unknown reference_obstacles {reference_obstacles!r} (expected 'solid' or 'surfaces')")
    map_known = map_cells != UNKNOWN
    overlap = int((map_known & (ref_cells != UNKNOWN)).sum())
    if overlap == 0:
        raise _no_overlap(align, corners, ref_lo, ref_hi)
    metrics = map_metrics(map_cells, ref_cells, res, tolerance=tolerance)
    metrics["overlap"] = overlap / int(map_known.sum())
    metrics["reference_obstacles"] = reference_obstacles
    return Comparison(lattice, map_cells, ref_cells, transform, metrics, alignment)


def metrics_report(comparison: Comparison) -> dict:
    """The headline numbers, rounded, for the runner's line (NaN where undefined).

    Parameters
    ----------
    comparison : Comparison

    Returns
    -------
    dict
        :data:`REPORTED_METRICS` rounded to 4 decimals, and ``align_scale``, ``align_rotation_deg``,
        ``align_score``, ``align_rmse`` where the alignment found them.

    Examples
    --------
    >>> g = GridGeometry(0.0, 0.0, 1.0, 3, 1)
    >>> ref = TernaryGrid(g, np.array([[0, 100, 100]], np.int8), np.zeros((1, 3), np.float32))
    >>> run = TernaryGrid(g, np.array([[-1, 100, 0]], np.int8), np.zeros((1, 3), np.float32))
    >>> report = metrics_report(compare_maps(run, ref))
    >>> report["completeness"], report["accuracy"], report["recall"], report["f1"], report["false_free"]
    (0.6667, 0.5, 0.5, 0.6667, 0.5)
    """
    report = {k: round(float(comparison.metrics[k]), 4) for k in REPORTED_METRICS}
    for key in ("scale", "rotation_deg", "score", "rmse", "ref_pixel_size"):
        if key in comparison.alignment:
            report[f"align_{key}"] = round(float(comparison.alignment[key]), 4)
    return report

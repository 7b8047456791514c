"""The map-quality metrics of ``stages.eval.metrics`` on maps small enough to score by hand (issue 16).

Each expected number below is counted by hand from the cells drawn in the test, with the definitions of
``map_metrics``'s docstring (reference.md §5): the cells scored are those the reference knows;
TP = occupied in both, FP = occupied in the map and free in the reference, FN = occupied in the reference
and not in the map; undefined ratios are NaN. These tests keep the mutation run (docs/mutation.md) fast:
they call the functions directly, without a pipeline.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stages.eval.metrics import (
    REPORTED_METRICS,
    Comparison,
    compare_maps,
    map_metrics,
    metrics_report,
    safety_metrics,
)
from stages.model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid

F, O, U = FREE, OCCUPIED, UNKNOWN

# reference (row 0 first)     map
#   F F O U                     F O O F
#   O F O U                     U F F O
REF = np.array([[F, F, O, U], [O, F, O, U]], np.int8)
MAP = np.array([[F, O, O, F], [U, F, F, O]], np.int8)


def test_map_metrics_counted_by_hand() -> None:
    m = map_metrics(MAP, REF, 0.5, tolerance=0)
    # the reference knows 6 cells (columns 0-2); the map knows 7 (all but (1, 0)); both know 5 of them,
    # and 3 of those agree: (0, 0) free, (0, 2) occupied, (1, 1) free
    assert (m["ref_known_cells"], m["map_known_cells"], m["both_known_cells"], m["correct_cells"]) == (6, 7, 5, 3)
    assert m["completeness"] == 5 / 6 and m["accuracy"] == 3 / 5 and m["ratio_correct"] == 3 / 6
    # TP (0, 2); FP (0, 1) (the map's obstacle (1, 3) lies where the reference knows nothing: not scored);
    # FN (1, 0) (unknown in the map) and (1, 2) (free in the map)
    assert (m["true_positive"], m["false_positive"], m["false_negative"]) == (1, 1, 2)
    assert m["precision"] == 0.5 and m["recall"] == 1 / 3 and m["iou"] == 0.25
    assert m["f1"] == pytest.approx(0.4, abs=1e-12)  # 2 * 1/2 * 1/3 / (1/2 + 1/3)
    # ADNN in units (0.5 per cell): map obstacles the reference knows, (0, 1) and (0, 2), lie 1 and 0 cells
    # from a reference obstacle; reference obstacles (0, 2), (1, 0), (1, 2) lie 0, √2 and 1 cells from a map one
    assert m["adnn_map_to_ref"] == pytest.approx(0.5 * (1 + 0) / 2, rel=1e-6)
    assert m["adnn_ref_to_map"] == pytest.approx(0.5 * (0 + math.sqrt(2) + 1) / 3, rel=1e-6)
    assert m["adnn"] == pytest.approx((m["adnn_map_to_ref"] + m["adnn_ref_to_map"]) / 2, rel=1e-12)
    # tolerance 0: the "within" scores are the strict ones; (1, 2) is an obstacle the map calls free
    assert m["precision_within"] == 0.5 and m["recall_within"] == 1 / 3
    assert m["f1_within"] == pytest.approx(0.4, abs=1e-12)
    assert m["false_free"] == 1 / 3 and m["false_free_cells"] == 1 and m["within_cells"] == 0


def test_map_metrics_default_tolerance_is_one_cell() -> None:
    m = map_metrics(MAP, REF, 0.5)
    # every obstacle of either map lies within one cell (Chebyshev) of one of the other
    assert m["within_cells"] == 1
    assert (m["precision_within"], m["recall_within"], m["f1_within"]) == (1.0, 1.0, 1.0)


@pytest.mark.parametrize(("tolerance", "found"), [(0, 0.0), (1, 0.0), (2, 1.0), (3, 1.0)])
def test_within_means_a_square_of_2k_plus_1_cells(tolerance: int, found: float) -> None:
    # rule: an occupied cell counts as found when an occupied cell of the other map lies within k cells
    # (Chebyshev); here the two obstacles are 2 cells apart, diagonally
    ref = np.full((3, 3), F, np.int8)
    ref[0, 0] = O
    cells = np.full((3, 3), F, np.int8)
    cells[2, 2] = O
    s = safety_metrics(cells, ref, tolerance=tolerance)
    assert s["precision_within"] == found and s["recall_within"] == found
    # F1 when either score is 0: 0 (an obstacle exists), not NaN
    assert s["f1_within"] == found
    assert s["false_free"] == 1.0 and s["false_free_cells"] == 1


@pytest.mark.parametrize("k", [1, 2])
def test_within_is_k_cells_along_each_axis_both_ways(k: int) -> None:
    # rule: within k cells means the (2k+1) x (2k+1) square centred on the cell, whichever side
    for axis in (0, 1):
        for sign in (-1, 1):
            for offset, found in ((k, 1.0), (k + 1, 0.0)):
                ref = np.full((9, 9), F, np.int8)
                ref[4, 4] = O
                cells = np.full((9, 9), F, np.int8)
                at = [4, 4]
                at[axis] += sign * offset
                cells[tuple(at)] = O
                s = safety_metrics(cells, ref, tolerance=k)
                assert (s["precision_within"], s["recall_within"]) == (found, found), (axis, sign, offset)
    # the default tolerance is one cell
    ref = np.full((1, 5), F, np.int8)
    ref[0, 0] = O
    cells = np.full((1, 5), F, np.int8)
    cells[0, 2] = O
    assert safety_metrics(cells, ref)["within_cells"] == 1 and safety_metrics(cells, ref)["recall_within"] == 0.0


def test_safety_metrics_without_obstacles() -> None:
    free = np.full((2, 2), F, np.int8)
    s = safety_metrics(free, free, tolerance=1)
    # no obstacle in either map: every ratio is undefined
    assert all(math.isnan(s[k]) for k in ("false_free", "precision_within", "recall_within", "f1_within"))
    assert s["false_free_cells"] == 0
    # an obstacle only in the map: precision 0 (reference knows the cell), recall undefined, F1 0
    cells = free.copy()
    cells[0, 0] = O
    s = safety_metrics(cells, free, tolerance=1)
    assert s["precision_within"] == 0.0 and math.isnan(s["recall_within"]) and s["f1_within"] == 0.0
    # an obstacle only in the reference, which the map does not know: false_free counts only free map cells
    ref = free.copy()
    ref[0, 0] = O
    unknown = np.full((2, 2), U, np.int8)
    s = safety_metrics(unknown, ref, tolerance=1)
    assert s["false_free"] == 0.0 and s["recall_within"] == 0.0 and math.isnan(s["precision_within"])
    assert s["f1_within"] == 0.0


def test_map_metrics_undefined_ratios_are_nan() -> None:
    unknown = np.full((2, 2), U, np.int8)
    m = map_metrics(MAP[:, :2], unknown, 1.0)
    # the reference knows no cell and has no obstacle
    assert all(math.isnan(m[k]) for k in ("completeness", "ratio_correct", "accuracy", "recall", "iou",
                                          "adnn_ref_to_map", "adnn_map_to_ref", "adnn"))
    assert math.isnan(m["precision"])  # the map's obstacle (0, 1) lies where the reference knows nothing
    free = np.full((2, 2), F, np.int8)
    m = map_metrics(free, free, 1.0)
    # no obstacle anywhere: precision, recall, F1, IoU undefined; everything else perfect
    assert all(math.isnan(m[k]) for k in ("precision", "recall", "f1", "iou", "adnn"))
    assert m["completeness"] == m["accuracy"] == m["ratio_correct"] == 1.0
    # obstacles but no true positive: F1 is 0, not NaN
    cells = free.copy()
    cells[0, 0] = O
    m = map_metrics(cells, free, 1.0)
    assert m["f1"] == 0.0 and m["precision"] == 0.0 and m["iou"] == 0.0 and math.isnan(m["recall"])
    # the reference has no obstacle to measure a distance to
    assert math.isnan(m["adnn_map_to_ref"]) and math.isnan(m["adnn_ref_to_map"])
    # one false positive and one false negative, no true positive: F1 is 0
    ref = free.copy()
    ref[1, 1] = O
    m = map_metrics(cells, ref, 1.0)
    assert (m["true_positive"], m["false_positive"], m["false_negative"]) == (0, 1, 1)
    assert m["f1"] == 0.0 and m["iou"] == 0.0


@pytest.mark.parametrize("tolerance", [-1, 1.0, True, "1"])
def test_bad_tolerance_is_refused(tolerance) -> None:
    with pytest.raises(ValueError, match=r"^tolerance must be a whole number of cells >= 0 \(got "):
        safety_metrics(MAP, REF, tolerance=tolerance)


def test_maps_on_different_lattices_are_refused() -> None:
    for fn in (map_metrics, safety_metrics):
        args = (MAP, REF[:, :3], 1.0) if fn is map_metrics else (MAP, REF[:, :3])
        with pytest.raises(ValueError, match=r"^the maps must be on one lattice \(shapes \(2, 4\) and \(2, 3\)\)$"):
            fn(*args)


def test_metrics_report_rounds_the_headline_numbers() -> None:
    metrics = {k: 0.123456 for k in REPORTED_METRICS} | {"extra": 5.0}
    alignment = {"method": "image", "scale": 2.000049, "rotation_deg": -10.55555, "score": 0.99999,
                 "rmse": 1 / 3, "ref_pixel_size": 0.05, "other": 1.0}
    comparison = Comparison(GridGeometry(0, 0, 1, 1, 1), MAP, REF, np.eye(3), metrics, alignment)
    assert metrics_report(comparison) == {**{k: 0.1235 for k in REPORTED_METRICS}, "align_scale": 2.0,
                                          "align_rotation_deg": -10.5556, "align_score": 1.0,
                                          "align_rmse": 0.3333, "align_ref_pixel_size": 0.05}
    plain = Comparison(GridGeometry(0, 0, 1, 1, 1), MAP, REF, np.eye(3), metrics, {"method": "none"})
    assert metrics_report(plain) == {k: 0.1235 for k in REPORTED_METRICS}
    # NaN where undefined
    assert math.isnan(metrics_report(Comparison(GridGeometry(0, 0, 1, 1, 1), MAP, REF, np.eye(3),
                                                {k: math.nan for k in REPORTED_METRICS}))["f1"])


def _grid(cells: np.ndarray, origin=(0.0, 0.0), resolution: float = 1.0, frame_xy=None) -> TernaryGrid:
    g = GridGeometry(origin[0], origin[1], resolution, cells.shape[1], cells.shape[0])
    p_free = np.where(cells == F, 1.0, 0.0).astype(np.float32)
    return TernaryGrid(g, cells, p_free, np.zeros((0, 2)) if frame_xy is None else np.asarray(frame_xy, float))


def test_compare_maps_in_one_frame_scores_on_the_reference_lattice() -> None:
    c = compare_maps(_grid(MAP), _grid(REF), align="none", tolerance=0)
    assert c.alignment == {"method": "none"} and np.array_equal(c.transform, np.eye(3))
    # the common lattice covers the known cells of both (columns 0-3, rows 0-1) on the reference's anchor
    assert (c.geometry.origin_x, c.geometry.origin_y, c.geometry.resolution) == (0.0, 0.0, 1.0)
    assert np.array_equal(c.map_cells, MAP) and np.array_equal(c.ref_cells, REF)
    expected = map_metrics(MAP, REF, 1.0, tolerance=0)
    assert {k: c.metrics[k] for k in ("completeness", "accuracy", "precision", "recall", "true_positive")} == \
        {k: expected[k] for k in ("completeness", "accuracy", "precision", "recall", "true_positive")}
    # overlap: the map's known cells the reference knows, 5 of 7
    assert c.metrics["overlap"] == 5 / 7


def test_compare_maps_resolution_defaults_to_the_coarser_map() -> None:
    fine = np.full((4, 8), F, np.int8)
    fine[0, 0] = O
    ref = np.full((2, 4), F, np.int8)
    c = compare_maps(_grid(fine, resolution=0.5), _grid(ref), align="none")
    assert c.geometry.resolution == 1.0
    c = compare_maps(_grid(fine, resolution=0.5), _grid(ref), align="none", resolution=0.5)
    assert c.geometry.resolution == 0.5


def test_compare_maps_with_similarity_alignment() -> None:
    # the map is the reference shifted by (+2, +1) cells, and so is its trajectory
    traj = np.array([[0.5, 0.5], [3.5, 0.5], [3.5, 1.5], [0.5, 1.5]])
    c = compare_maps(_grid(REF, origin=(2.0, 1.0), frame_xy=traj + [2.0, 1.0]), _grid(REF, frame_xy=traj),
                     align="similarity", estimate_scale=False)
    assert c.alignment["method"] == "similarity"
    assert np.allclose(c.transform, [[1, 0, -2], [0, 1, -1], [0, 0, 1]], atol=1e-9)
    assert c.metrics["accuracy"] == 1.0 and c.metrics["completeness"] == 1.0


def test_compare_maps_refuses_what_cannot_be_scored() -> None:
    empty = np.full((2, 2), U, np.int8)
    with pytest.raises(ValueError, match=r"^the map has no known cells \(every cell is unknown\): nothing to compare$"):
        compare_maps(_grid(empty), _grid(REF))
    with pytest.raises(ValueError, match=r"^the reference has no known cells"):
        compare_maps(_grid(REF), _grid(empty))
    with pytest.raises(ValueError, match=r"^unknown alignment 'magic' \(expected 'none', 'similarity' or 'image'\)$"):
        compare_maps(_grid(REF), _grid(REF), align="magic")
    with pytest.raises(ValueError, match=r"^unknown image_scale 'big' \(expected 'fixed' or 'search'\)$"):
        compare_maps(_grid(REF), _grid(REF), image_scale="big")
    with pytest.raises(ValueError, match=r"^image_scale 'search' needs align 'image' \(got 'none'\)$"):
        compare_maps(_grid(REF), _grid(REF), image_scale="search")


def test_maps_that_do_not_overlap_say_where_each_lies() -> None:
    far = _grid(REF, origin=(10.0, 20.0))
    box = ("the map's known cells span x [10, 13], y [20, 22]; the reference's x [1, 4], y [5, 7]")
    with pytest.raises(ValueError) as info:
        compare_maps(far, _grid(REF, origin=(1.0, 5.0)), align="none")
    assert str(info.value) == (f"the maps do not overlap, so they are not in one frame ({box}); "
                               "align them with 'similarity' (matched trajectories) or 'image'")
    traj = np.array([[0.5, 0.5], [3.5, 0.5], [3.5, 1.5]])
    # a "similarity" of trajectories that puts the map beside the reference
    far = _grid(REF, origin=(10.0, 20.0), frame_xy=traj + [1.0, 5.0])
    with pytest.raises(ValueError) as info:
        compare_maps(far, _grid(REF, origin=(1.0, 5.0), frame_xy=traj + [1.0, 5.0]), align="similarity",
                     estimate_scale=False)
    assert str(info.value) == f"the aligned maps do not overlap ({box})"


def test_f1_within_is_zero_when_the_map_has_obstacles_only_where_the_reference_is_unknown() -> None:
    # documented: undefined ratios are NaN, and F1 is 0 when either map has an obstacle. The map's one
    # obstacle lies on a cell the reference does not know (precision NaN) beside the reference's obstacle
    # (recall 1): F1 is 0, not the NaN the harmonic mean of NaN and 1 would give
    ref = np.array([[OCCUPIED, UNKNOWN]], np.int8)
    m = safety_metrics(np.array([[UNKNOWN, OCCUPIED]], np.int8), ref, tolerance=1)
    assert math.isnan(m["precision_within"]) and m["recall_within"] == 1.0 and m["f1_within"] == 0.0


def test_the_default_tolerance_is_one_cell() -> None:
    # documented default k = 1: an obstacle two cells from the reference's is not found, one cell is
    ref = np.array([[OCCUPIED, FREE, FREE, FREE]], np.int8)
    two_off = np.array([[FREE, FREE, OCCUPIED, FREE]], np.int8)
    one_off = np.array([[FREE, OCCUPIED, FREE, FREE]], np.int8)
    assert safety_metrics(two_off, ref)["within_cells"] == 1
    assert safety_metrics(two_off, ref)["precision_within"] == 0.0
    assert safety_metrics(one_off, ref)["precision_within"] == 1.0
    scores = compare_maps(_grid(two_off), _grid(ref)).metrics
    assert scores["within_cells"] == 1 and scores["f1_within"] == 0.0

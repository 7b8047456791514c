"""Safety and tolerance metrics of eval.compare: ``false_free`` (reference obstacles the map calls free) and
occupied precision / recall / F1 within k cells, on hand-made grids with known answers; the old metric values
stay as they were; the stage's ``tolerance`` param reaches the JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.runner import run
from stages.eval import safety_metrics
from stages.eval.metrics import map_metrics
from stages.model import FREE, OCCUPIED, UNKNOWN

RES = 0.05


def room(n: int = 40) -> np.ndarray:
    """A free square with a one-cell wall ring and a 4 × 4 box in the middle."""
    c = np.full((n, n), FREE, np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = OCCUPIED
    c[18:22, 18:22] = OCCUPIED
    return c


def test_false_free_counts_reference_obstacles_called_free_not_unknown() -> None:
    ref = room()
    n_occ = int((ref == OCCUPIED).sum())
    mine = ref.copy()
    mine[18:22, 18:22] = FREE      # the box reads as free floor: 16 obstacle cells a robot drives into
    mine[0, 5:15] = UNKNOWN        # 10 wall cells not seen: not free, so not counted
    m = map_metrics(mine, ref, RES)
    assert m["false_free_cells"] == 16
    assert m["false_free"] == pytest.approx(16 / n_occ)
    # recall counts the unknown wall cells as missed too; false_free does not
    assert m["false_negative"] == 26


def test_a_perfect_map_has_no_false_free_and_full_scores() -> None:
    ref = room()
    m = map_metrics(ref, ref, RES)
    assert m["false_free"] == 0.0
    assert m["precision_within"] == m["recall_within"] == m["f1_within"] == 1.0


def test_walls_shifted_one_cell_are_wrong_strictly_and_right_within_one_cell() -> None:
    ref = np.full((30, 30), FREE, np.int8)
    ref[:, 10] = OCCUPIED
    mine = np.full((30, 30), FREE, np.int8)
    mine[:, 11] = OCCUPIED
    m = map_metrics(mine, ref, RES)
    assert m["precision"] == m["recall"] == 0.0
    assert m["precision_within"] == m["recall_within"] == m["f1_within"] == 1.0
    assert m["false_free"] == 1.0  # the reference wall column is free in the map
    shifted2 = np.full((30, 30), FREE, np.int8)
    shifted2[:, 12] = OCCUPIED
    assert map_metrics(shifted2, ref, RES)["f1_within"] == 0.0
    assert map_metrics(shifted2, ref, RES, tolerance=2)["f1_within"] == 1.0


def test_diagonal_neighbours_are_within_one_cell() -> None:
    ref = np.full((9, 9), FREE, np.int8)
    ref[4, 4] = OCCUPIED
    mine = np.full((9, 9), FREE, np.int8)
    mine[5, 5] = OCCUPIED
    assert safety_metrics(mine, ref, tolerance=1)["recall_within"] == 1.0


def test_tolerance_zero_gives_the_strict_scores() -> None:
    rng = np.random.default_rng(3)
    ref = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], np.int8), size=(50, 60), p=[0.6, 0.3, 0.1])
    mine = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], np.int8), size=(50, 60), p=[0.5, 0.3, 0.2])
    m = map_metrics(mine, ref, RES, tolerance=0)
    assert m["precision_within"] == pytest.approx(m["precision"])
    assert m["recall_within"] == pytest.approx(m["recall"])
    assert m["f1_within"] == pytest.approx(m["f1"])
    assert m["within_cells"] == 0
    tol = map_metrics(mine, ref, RES, tolerance=1)
    assert tol["precision_within"] > m["precision"] and tol["recall_within"] > m["recall"]


def test_extra_obstacles_far_from_the_reference_lower_precision_within() -> None:
    ref = room()
    mine = ref.copy()
    mine[8, 8:12] = OCCUPIED   # 4 cells, 7+ cells from any reference obstacle
    m = map_metrics(mine, ref, RES)
    n = int((ref == OCCUPIED).sum())
    assert m["precision_within"] == pytest.approx(n / (n + 4))
    assert m["recall_within"] == 1.0


def test_occupied_map_cells_the_reference_does_not_know_are_not_scored() -> None:
    ref = room()
    ref[:, 30:] = UNKNOWN
    mine = room()
    mine[10, 32:38] = OCCUPIED
    assert map_metrics(mine, ref, RES)["precision_within"] == 1.0


def test_no_obstacles_anywhere_gives_nan_and_an_empty_map_zero() -> None:
    free = np.full((5, 5), FREE, np.int8)
    m = safety_metrics(free, free)
    assert math.isnan(m["false_free"]) and math.isnan(m["f1_within"])
    ref = room(10)
    m = safety_metrics(np.full(ref.shape, UNKNOWN, np.int8), ref)
    assert m["false_free"] == 0.0 and m["recall_within"] == 0.0 and m["f1_within"] == 0.0


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1"])
def test_a_bad_tolerance_is_named(bad) -> None:
    with pytest.raises(ValueError, match="tolerance must be a whole number of cells >= 0"):
        safety_metrics(room(10), room(10), tolerance=bad)


def test_the_old_metrics_are_unchanged_by_the_new_keys() -> None:
    ref = np.array([[0, 100], [0, 0]], np.int8)
    m = map_metrics(np.array([[0, 100], [-1, 100]], np.int8), ref, RES)
    assert (m["completeness"], m["accuracy"], m["precision"], m["recall"]) == (0.75, 2 / 3, 0.5, 1.0)


def test_eval_compare_writes_the_new_metrics_with_its_tolerance(tmp_path) -> None:
    config = {"output_dir": str(tmp_path), "stages": [
        {"stage": "load.synthetic", "name": "scene",
         "params": {"frames": 8, "keyframes": 4, "width": 64, "height": 48, "fx": 52.5, "fy": 52.5,
                    "cx": 31.5, "cy": 23.5, "make_scans": False, "make_cloud": False}},
        {"stage": "eval.compare", "name": "score", "inputs": {"ternary": "scene", "reference": "scene"},
         "params": {"tolerance": 2, "metrics": "self.json", "overlay": "self.png"}}]}
    result = run(config, use_cache=False)
    record = json.loads((tmp_path / "self.json").read_text())["metrics"]
    assert record["within_cells"] == 2 and record["false_free"] == 0.0 and record["f1_within"] == 1.0
    report = next(r.report for r in result.records if r.name == "score")
    assert report["false_free"] == 0.0 and report["f1_within"] == 1.0


def test_observable_truth_keeps_the_surfaces_and_makes_solid_insides_unknown() -> None:
    from stages.synthetic.truth import observable_cells

    solid = np.full((20, 20), FREE, np.int8)
    solid[5:10, 5:12] = OCCUPIED                      # a 5 x 7 solid cabinet
    seen = observable_cells(solid)
    assert (seen[6:9, 6:11] == UNKNOWN).all()         # its inside: no sensor sees it
    assert int((seen == OCCUPIED).sum()) == 5 * 7 - 3 * 5
    assert (seen[solid == FREE] == FREE).all()
    # a ray-casting map marks only the surfaces: full recall against the observable truth, not the solid one
    surface_map = seen.copy()
    assert map_metrics(surface_map, seen, RES)["recall"] == 1.0
    assert map_metrics(surface_map, solid, RES)["recall"] == pytest.approx(20 / 35)


def test_generate_offers_the_observable_truth_beside_the_solid_one() -> None:
    from stages.synthetic import generate

    out = generate(frames=4, keyframes=2, make_depth=False, make_scans=False, make_cloud=False)
    solid, seen = out.truth.cells, out.observable.cells
    assert 0 < (seen == OCCUPIED).sum() < (solid == OCCUPIED).sum()
    assert ((seen == OCCUPIED) <= (solid == OCCUPIED)).all()
    assert out.report["truth_observable_occupied"] == int((seen == OCCUPIED).sum())

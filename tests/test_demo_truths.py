"""Issue 10: the demo scores its maps against the solid and the observable truth, and eval.compare reports how
thick the map draws its walls (stages.eval.shape)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.cli import demo_config
from pipeline.stages.eval import CompareParams
from pipeline.stages.load.synthetic import SyntheticParams, run_synthetic
from stages.eval.metrics import compare_maps
from stages.eval.shape import obstacle_surfaces, wall_thickness
from stages.model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid


def _grid(cells: np.ndarray) -> TernaryGrid:
    g = GridGeometry(0.0, 0.0, 0.05, cells.shape[1], cells.shape[0])
    return TernaryGrid(g, cells.astype(np.int8), np.where(cells == FREE, 1.0, 0.0).astype(np.float32))


def test_wall_thickness_counts_cells_across_a_wall() -> None:
    wall = np.zeros((20, 60), bool)
    wall[8:10, 5:55] = True
    assert wall_thickness(wall) == pytest.approx(2.0, abs=0.1)  # the skeleton stops short of the ends
    wall[7:11, 5:55] = True  # the same wall drawn 4 cells thick
    assert wall_thickness(wall) == pytest.approx(4.0, abs=0.4)
    ring = np.zeros((40, 40), bool)  # a room's walls, one cell thick, around a corner
    ring[5:35, 5] = ring[5:35, 34] = ring[5, 5:35] = ring[34, 5:35] = True
    assert wall_thickness(ring) == pytest.approx(1.0, abs=0.05)  # 116 cells, skeleton 112
    assert math.isnan(wall_thickness(np.zeros((4, 4), bool)))


def test_surfaces_keep_the_cells_beside_free_space_only() -> None:
    cells = np.full((9, 9), FREE, np.int8)
    cells[2:7, 2:7] = OCCUPIED  # a 5 x 5 cabinet: its ring of 16 cells is what a sensor sees
    cells[0, :] = UNKNOWN
    cells[1, 4] = OCCUPIED  # beside free cells (left, right) and unknown (up): kept; it hides the cell below it
    out = obstacle_surfaces(cells)
    assert (out[3:6, 3:6] == UNKNOWN).all() and out[1, 4] == OCCUPIED and out[2, 4] == UNKNOWN
    assert (out == OCCUPIED).sum() == 16
    assert (out[cells == FREE] == FREE).all() and (out[0] == UNKNOWN).all()


def test_compare_scores_the_observable_truth_and_reports_the_thickness() -> None:
    ref = np.full((30, 30), FREE, np.int8)
    ref[10:20, 10:20] = OCCUPIED  # a solid block: only its outline can be seen
    found = np.full((30, 30), FREE, np.int8)
    found[10:20, 10:20] = UNKNOWN  # the map saw the outline, not the inside
    found[10, 10:20] = found[19, 10:20] = found[10:20, 10] = found[10:20, 19] = OCCUPIED
    solid = compare_maps(_grid(found), _grid(ref)).metrics
    surfaces = compare_maps(_grid(found), _grid(ref), reference_obstacles="surfaces").metrics
    assert solid["recall"] == pytest.approx(36 / 100) and surfaces["recall"] == 1.0
    assert surfaces["precision"] == 1.0 and surfaces["completeness"] == 1.0
    assert solid["reference_obstacles"] == "solid" and surfaces["reference_obstacles"] == "surfaces"
    assert surfaces["thickness"] == surfaces["ref_thickness"] == pytest.approx(1.0, abs=0.15)  # 36 cells, 32 long
    assert solid["ref_thickness"] > 2  # the filled block
    with pytest.raises(ValueError, match="reference_obstacles"):
        compare_maps(_grid(found), _grid(ref), reference_obstacles="inside")


def test_load_synthetic_offers_the_observable_truth() -> None:
    kw = {"rooms_x": 1, "rooms_y": 1, "frames": 4, "keyframes": 2, "width": 32, "height": 24, "fx": 26.25,
          "fy": 26.25, "cx": 15.5, "cy": 11.5, "reference_area": "building", "make_depth": False,
          "make_scans": False, "make_cloud": False}
    solid = run_synthetic({}, SyntheticParams(**kw))["reference"].cells
    seen = run_synthetic({}, SyntheticParams(**kw, truth="observable"))["reference"].cells
    assert np.array_equal(seen, obstacle_surfaces(solid))
    assert 0 < (seen == OCCUPIED).sum() < (solid == OCCUPIED).sum()
    assert ((seen == UNKNOWN) & (solid == OCCUPIED)).any()  # the inside of walls and furniture


def test_the_demo_scores_both_maps_against_both_truths() -> None:
    stages = {s.get("name"): s for s in demo_config()["stages"]}
    for name in ("sparse", "depth"):
        solid, seen = stages[f"score.{name}_vs_truth"], stages[f"score.{name}_vs_observable"]
        assert solid["inputs"] == seen["inputs"] == {"ternary": f"{name}.map", "reference": "scene"}
        assert CompareParams(**solid["params"]).reference_obstacles == "solid"
        assert CompareParams(**seen["params"]).reference_obstacles == "surfaces"

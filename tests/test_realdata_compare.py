"""configs/compare_7scenes.yaml on 7-Scenes redkitchen: the sparse ORB-keypoint map against the dense depth map.

Skipped, with the reason, when ../shared/data is absent.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import pipeline

pytestmark = pytest.mark.realdata
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "compare_7scenes.yaml"


def test_compare_7scenes_scores_the_sparse_map_against_the_dense_one(shared_data, tmp_path, capsys):
    out = tmp_path / "out"
    result = pipeline.run(CONFIG, output_dir=out, cache_dir=tmp_path / "cache")
    keypoints = result["sparse.keypoints"]["report"]
    dense = result["dense.depth"]["report"]
    assert keypoints["frames"] == 200 and keypoints["map_points"] > 5000
    assert keypoints["observations"] >= 2 * keypoints["map_points"]  # every point is seen by two frames or more
    assert abs(keypoints["floor_height"] - dense["floor_height"]) < 0.05  # one floor for both maps
    sparse_map, dense_map = result["sparse.map"]["ternary"], result["dense.map"]["ternary"]
    assert sparse_map.geometry == dense_map.geometry  # one fixed extent
    metrics = json.loads((out / "sparse_vs_dense.json").read_text())["metrics"]
    with capsys.disabled():
        print("\n  7-Scenes sparse vs dense: " + " ".join(
            f"{k}={metrics[k]:.3f}" for k in ("completeness", "accuracy", "ratio_correct", "precision", "recall",
                                              "f1", "iou", "adnn")))
    # what the keypoints call occupied is occupied in the dense map; they miss most of the obstacles' area
    # (features sit on edges). Issue 10's target: free space a robot can trust (band free space, free_margin
    # 0.20, occupied once hit; measured 0.485 / 0.980 / 0.004): the island top no longer reads as free floor,
    # at the cost of completeness (0.890 before: the rays cleared the island top, false_free 0.637)
    assert metrics["completeness"] > 0.4
    assert metrics["precision"] > 0.9 and 0.05 < metrics["recall"] < 0.6
    assert metrics["accuracy"] >= 0.90 and metrics["false_free"] <= 0.10
    assert metrics["adnn"] < 0.2  # metres
    for name in ("sparse_vs_dense.png", "sparse_map.yaml", "sparse_map.pgm", "sparse_map.png", "dense_map.yaml",
                 "dense_map.png"):
        assert (out / name).is_file(), name

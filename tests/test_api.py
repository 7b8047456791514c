"""The Python API: pipeline.run on a dict, and the same map from the plain stage functions."""

from __future__ import annotations

import json

import numpy as np

import pipeline
from pipeline.cli import main
from stages.grid import count_observations
from stages.io.orbslam import load_orbslam_dump
from stages.model import FREE, OCCUPIED, UNKNOWN
from stages.transform.frames import to_ground_frame, up_axis_basis

# A tiny ORB-SLAM scene whose counters are written out by hand. 1 m cells, a fixed 5 x 3 extent, every ray
# along a grid row (so the cells a ray crosses are not a matter of Bresenham's tie-breaking). Map (x, y) at
# height 0.5 is world (x, -0.5, y) for ORB-SLAM's up = -y.
KEYFRAMES = [(1.0, 0.5, 0.5), (2.0, 0.5, 1.5), (3.0, 0.5, 0.5)]  # t, map x, map y: keyframe 3 revisits row 0
POINTS = [  # map x, map y, the keyframes (by timestamp) that observe it
    (2.5, 0.5, (1.0, 3.0)), (4.5, 0.5, (1.0,)), (1.5, 0.5, (3.0,)), (3.5, 0.5, (3.0,)),
    (2.5, 1.5, (2.0,)), (4.5, 1.5, (2.0,)), (1.5, 1.5, (2.0,)), (3.5, 1.5, (2.0,)),
    (4.5, 0.5, (3.0,)), (4.5, 1.5, (2.0,)),  # a second point in an already hit cell, same frame: one vote
]
# Rules (grid.counters, local counters): a frame's ray visits every cell from its own cell to the point's
# cell; the point's cell gets an occupied vote; each frame votes at most once per cell, occupied wins.
#   row 0: keyframe 1 (points at x 2.5, 4.5) and keyframe 3 (1.5, 2.5, 3.5, 4.5) both cross cells 0..4
#   row 1: keyframe 2 (1.5, 2.5, 3.5, 4.5, 4.5) crosses cells 0..4 once
#   row 2: nothing
VISIT = [[2, 2, 2, 2, 2],
         [1, 1, 1, 1, 1],
         [0, 0, 0, 0, 0]]
OCCUPIED_VOTES = [[0, 1, 2, 1, 2],   # cell 1: keyframe 3 only; cell 2: both; cell 3: keyframe 3; cell 4: both
                  [0, 1, 1, 1, 1],   # cell 4 holds two points seen by keyframe 2: still one vote
                  [0, 0, 0, 0, 0]]


def _write_tiny_dump(folder):
    folder.mkdir()
    traj = folder / "KeyFrameTrajectory.txt"
    traj.write_text("".join(f"{t} {x} -0.5 {y} 0 0 0 1\n" for t, x, y in KEYFRAMES))
    pts = folder / "MapPoints.txt"
    pts.write_text("".join(f"{x} -0.5 {y} {' '.join(map(str, seen))}\n" for x, y, seen in POINTS))
    return traj, pts


def test_pipeline_counters_match_hand_computed_counts(tmp_path):
    traj, pts = _write_tiny_dump(tmp_path / "dump")
    config = {
        "output_dir": str(tmp_path / "out"),
        "cache_dir": str(tmp_path / "cache"),
        "stages": [
            {"stage": "load.orbslam", "params": {"trajectory": str(traj), "map_points": str(pts), "units": "m"}},
            {"stage": "transform.ground_frame"},
            {"stage": "grid.counters", "params": {"resolution": 1.0, "extent": "fixed", "x_min": 0.0, "x_max": 5.0,
                                                  "y_min": 0.0, "y_max": 3.0}},
            {"stage": "post.probability"},
            {"stage": "post.threshold"},
            {"stage": "export.map_server"},
        ],
    }
    result = pipeline.run(config)
    counters = result.last("counters")
    assert counters.geometry.shape == (3, 5)
    assert counters.visit.tolist() == VISIT
    assert counters.occupied.tolist() == OCCUPIED_VOTES
    # p_free = 1 - occupied / visit, NaN where never visited
    p = result.last("probability").p_free
    assert np.array_equal(p, np.array([[1, 0.5, 0, 0.5, 0], [1, 0, 0, 0, 0], [np.nan] * 5], np.float32),
                          equal_nan=True)
    # defaults: free >= 0.55, occupied < 0.5; p_free 0.5 (2 visits, 1 hit) is unknown
    U = UNKNOWN
    assert result.last("ternary").cells.tolist() == [[FREE, U, OCCUPIED, U, OCCUPIED],
                                                     [FREE, OCCUPIED, OCCUPIED, OCCUPIED, OCCUPIED],
                                                     [U, U, U, U, U]]
    assert (tmp_path / "out" / "map.yaml").is_file() and (tmp_path / "out" / "map.pgm").is_file()
    # the plain library gives the same counters
    cloud = to_ground_frame(load_orbslam_dump(traj, pts)[0], up="-y")
    plain, _ = count_observations(cloud, counters.geometry)
    assert np.array_equal(plain.visit, counters.visit) and np.array_equal(plain.occupied, counters.occupied)


def test_ground_frame_is_right_handed_with_map_x_world_x():
    for up in ("+x", "-x", "+y", "-y", "+z", "-z"):
        basis = up_axis_basis(up)
        assert np.allclose(basis @ basis.T, np.eye(3)) and np.isclose(np.linalg.det(basis), 1.0)
        world_up = np.zeros(3)
        world_up["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
        assert np.allclose(basis @ world_up, [0, 0, 1])
        if up[1] != "x":
            assert np.allclose(basis[0], [1, 0, 0])
    # ORB-SLAM: map y is world z (forward), so the ground plane is the SLAM world's XZ plane
    assert np.allclose(up_axis_basis("-y") @ [0, 0, 1], [0, 1, 0])


def test_demo_maps_scores_and_writes_everything(tmp_path, capsys, nav2):
    code = main(["demo", "-o", str(tmp_path / "demo"), "--cache-dir", str(tmp_path / "cache")])
    assert code == 0
    out = tmp_path / "demo"
    expected = {f"{m}_map.{ext}" for m in ("sparse", "depth") for ext in ("yaml", "pgm", "png")}
    expected |= {f"{a}_vs_{b}.{ext}" for a, b in (("sparse", "truth"), ("depth", "truth"), ("sparse", "observable"),
                                                  ("depth", "observable"), ("sparse", "depth"))
                 for ext in ("json", "png")}
    expected |= {"truth.png", "metrics.md"}
    assert {p.name for p in out.iterdir()} == expected
    printed = capsys.readouterr().out
    assert "| score.depth_vs_truth |" in printed  # the metrics table
    depth = json.loads((out / "depth_vs_truth.json").read_text())["metrics"]
    assert depth["accuracy"] >= 0.95 and depth["completeness"] >= 0.90
    for name in ("sparse_map", "depth_map"):
        loaded = nav2.load_map(out / f"{name}.yaml")
        assert (loaded.data == 0).sum() > 1000 and (loaded.data == 100).sum() > 50
    assert main(["run", "-o", str(tmp_path / "again"), "--cache-dir", str(tmp_path / "cache")]) == 0
    assert (tmp_path / "again" / "depth_map.pgm").read_bytes() == (out / "depth_map.pgm").read_bytes()

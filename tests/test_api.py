"""The Python API: pipeline.run on a dict, and the same map from the plain stage functions."""

from __future__ import annotations

import json

import numpy as np

import pipeline
from pipeline.cli import main
from stages.grid import auto_geometry, count_observations
from stages.io.orbslam import load_orbslam_dump
from stages.model import FREE, OCCUPIED
from stages.post import free_probability, ternary_from_p_free
from stages.synthetic.room import make_room_dump, write_orbslam_dump
from stages.transform.frames import to_ground_frame, up_axis_basis


def test_pipeline_run_matches_plain_functions(tmp_path):
    dump = make_room_dump(seed=3, n_keyframes=16, n_points=1500)
    traj, pts = write_orbslam_dump(dump, tmp_path / "dump")
    config = {
        "output_dir": str(tmp_path / "out"),
        "cache_dir": str(tmp_path / "cache"),
        "stages": [
            {"stage": "load.orbslam", "params": {"trajectory": str(traj), "map_points": str(pts), "units": "m"}},
            {"stage": "transform.ground_frame"},
            {"stage": "grid.counters", "params": {"resolution": 0.1, "padding": 0.5}},
            {"stage": "post.probability", "params": {"visit_thresh": 1}},
            {"stage": "post.threshold"},
            {"stage": "export.map_server"},
        ],
    }
    result = pipeline.run(config)
    ternary = result.last("ternary")
    assert (tmp_path / "out" / "map.yaml").is_file() and (tmp_path / "out" / "map.pgm").is_file()

    cloud, _ = load_orbslam_dump(traj, pts)
    cloud = to_ground_frame(cloud, up="-y")
    xy = np.vstack([cloud.frame_position[:, :2], cloud.points[np.unique(cloud.obs_point), :2]])
    counters, _ = count_observations(cloud, auto_geometry(xy, 0.1, 0.5))
    cells = ternary_from_p_free(free_probability(counters.visit, counters.occupied, visit_thresh=1))
    assert counters.geometry == ternary.geometry
    assert np.array_equal(cells, ternary.cells)
    assert (cells == FREE).sum() > 100 and (cells == OCCUPIED).sum() > 50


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
    expected |= {f"{a}_vs_{b}.{ext}" for a, b in (("sparse", "truth"), ("depth", "truth"), ("sparse", "depth"))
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

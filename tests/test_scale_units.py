"""Issue 10 item 3: the metric scale travels with the cloud; params given in metres are converted, never used as
SLAM units silently; load.orbslam's max_range is derived from the data and printed."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import pipeline
from pipeline.errors import StageError
from pipeline.stages.load.orbslam import OrbslamParams, run_orbslam
from stages.model import PointMap
from stages.synthetic import make_room_dump
from stages.transform.frames import to_ground_frame
from stages.transform.observation_range import lengths_in_map_units, limit_range, metres_per_unit, observation_distances

SLAM_UNIT = 4.0  # metres per SLAM unit of the dump written below


@pytest.fixture(scope="module")
def dump(tmp_path_factory) -> tuple[Path, Path]:
    """A room dump in ORB-SLAM2's text format, its coordinates divided by SLAM_UNIT (a monocular map)."""
    d = make_room_dump(seed=1, n_keyframes=24, n_points=1500)
    folder = tmp_path_factory.mktemp("dump")
    quat = Rotation.from_matrix(d.rotations).as_quat()  # x y z w
    rows = [f"{t:.6f} " + " ".join(f"{v:.9g}" for v in (*p / SLAM_UNIT, *q))
            for t, p, q in zip(d.times, d.positions, quat, strict=True)]
    (folder / "kf.txt").write_text("\n".join(rows) + "\n")
    observers: list[list[float]] = [[] for _ in range(len(d.points))]
    for f, p in zip(d.obs_frame, d.obs_point, strict=True):
        observers[p].append(d.times[f])
    lines = [" ".join(f"{v:.9g}" for v in (*pt / SLAM_UNIT, *ts)) for pt, ts in zip(d.points, observers, strict=True)
             if ts]
    (folder / "pts.txt").write_text("\n".join(lines) + "\n")
    return folder / "kf.txt", folder / "pts.txt"


def test_lengths_in_metres_need_a_known_scale() -> None:
    assert lengths_in_map_units({"a": 0.3, "b": None}, units="m", metres_per_unit=15.0) == {"a": 0.02, "b": None}
    assert lengths_in_map_units({"a": 0.3}, units="map", metres_per_unit=None) == {"a": 0.3}
    with pytest.raises(ValueError, match="'a' given in metres .* metric scale is unknown"):
        lengths_in_map_units({"a": 0.3}, units="m", metres_per_unit=None)


def test_the_scale_follows_the_coordinates() -> None:
    cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.array([[1.0, 2.0, 3.0]]),
                     np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.int32), up="-y", units="slam",
                     scale=16.0)
    assert metres_per_unit(cloud) == 16.0 and metres_per_unit(cloud.replace(units="m")) == 1.0
    assert metres_per_unit(to_ground_frame(cloud, scale=4.0)) == 4.0  # coordinates x4: 4 m per new unit
    assert metres_per_unit(cloud.replace(scale=None)) is None


def test_range_cut_drops_the_far_observations_only() -> None:
    cloud = PointMap(np.zeros(2), np.zeros((2, 3)), np.repeat(np.eye(3)[None], 2, 0),
                     np.array([[1.0, 0, 0], [0, 5.0, 0]]), np.zeros(2, np.uint8), np.array([0, 0, 1], np.int32),
                     np.array([0, 1, 1], np.int32))
    near, dropped = limit_range(cloud, 2.0)
    assert dropped == 2 and near.obs_frame.tolist() == [0] and near.obs_point.tolist() == [0]
    assert observation_distances(cloud).tolist() == [1.0, 5.0, 5.0]


def test_dump_max_range_is_derived_and_printed(dump) -> None:
    kf, pts = dump
    full = run_orbslam({}, OrbslamParams(trajectory=str(kf), map_points=str(pts)))
    d = observation_distances(full["cloud"])
    assert full["report"]["max_range"] == pytest.approx(d.max(), rel=1e-5)  # range_percentile 100: all kept
    assert full["report"]["far_observations"] == 0 and "percentile 100" in full["report"]["max_range_rule"]
    assert full["report"]["metres_per_unit"] == "unknown"
    half = run_orbslam({}, OrbslamParams(trajectory=str(kf), map_points=str(pts), range_percentile=50))
    assert half["report"]["max_range"] == pytest.approx(np.percentile(d, 50), rel=1e-5)
    assert half["cloud"].n_observations == pytest.approx(d.size / 2, abs=d.size * 0.01)
    metric = run_orbslam({}, OrbslamParams(trajectory=str(kf), map_points=str(pts), scale=SLAM_UNIT,
                                           length_units="m", max_range=2.0))  # 2 m = 0.5 SLAM units
    assert metric["report"]["max_range"] == pytest.approx(0.5) and metres_per_unit(metric["cloud"]) == SLAM_UNIT
    assert (observation_distances(metric["cloud"]) <= 0.5).all()


def test_metres_on_an_unscaled_dump_are_refused_before_anything_runs(dump) -> None:
    kf, pts = dump
    with pytest.raises(ValueError, match="needs its metric 'scale'"):
        OrbslamParams(trajectory=str(kf), map_points=str(pts), length_units="m", max_range=2.0)
    with pytest.raises(ValueError, match="'scale' .* with units 'm'"):
        OrbslamParams(trajectory=str(kf), map_points=str(pts), units="m", scale=2.0)


def test_many_observations_warn_and_name_the_param(dump, monkeypatch) -> None:
    import stages.io.orbslam as orbslam_io

    kf, pts = dump
    monkeypatch.setattr(orbslam_io, "MANY_OBSERVATIONS", 10)
    with pytest.warns(UserWarning, match="lower 'max_range'"):
        run_orbslam({}, OrbslamParams(trajectory=str(kf), map_points=str(pts)))


def _config(kf: Path, pts: Path, out: Path, loader: dict, nav: dict) -> dict:
    return {"output_dir": str(out), "stages": [
        {"stage": "load.orbslam", "params": {"trajectory": str(kf), "map_points": str(pts), **loader}},
        {"stage": "transform.ground_frame"},
        {"stage": "grid.counters", "params": {"resolution": 0.025}},
        {"stage": "post.probability"},
        {"stage": "post.threshold"},
        {"stage": "eval.navigability", "params": {"spacing": 0.5, **nav}}]}


def test_navigability_in_metres_uses_the_scale_that_travelled(dump, tmp_path) -> None:
    kf, pts = dump
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.run(_config(kf, pts, tmp_path / "a", {"scale": SLAM_UNIT},
                                      {"robot_radius": 0.3, "length_units": "m"}), cache_dir=tmp_path / "cache")
    report = next(r.report for r in result.records if r.name == "eval.navigability")
    assert result.last("ternary").geometry.metres_per_unit == SLAM_UNIT
    assert report["robot_radius"] == pytest.approx(0.3 / SLAM_UNIT) and report["metres_per_unit"] == SLAM_UNIT
    with pytest.raises(StageError, match="eval.navigability.*metric scale is unknown.*'scale'"):
        pipeline.run(_config(kf, pts, tmp_path / "b", {}, {"robot_radius": 0.3, "length_units": "m"}),
                     cache_dir=tmp_path / "cache")


def test_band_heights_and_slope_lengths_in_metres_are_converted() -> None:
    from pipeline.stages.classify import HeightParams, SlopeParams, run_height, run_slope
    from stages.model import GROUND, IGNORED, OBSTACLE

    z = np.array([0.01, 0.02, 0.10, 0.12, 0.30])  # SLAM units; 10 m each: 0.1, 0.2, 1.0, 1.2, 3.0 m
    cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.c_[np.arange(5.0), np.zeros(5), z],
                     np.zeros(5, np.uint8), np.zeros(5, np.int32), np.arange(5, dtype=np.int32), units="slam",
                     scale=10.0)
    metres = HeightParams(min_obstacle_height=0.15, max_obstacle_height=1.1, length_units="m")
    classes = run_height({"cloud": cloud}, metres)["cloud"].point_class
    assert classes.tolist() == [GROUND, OBSTACLE, OBSTACLE, IGNORED, IGNORED]
    units = run_height({"cloud": cloud}, HeightParams(min_obstacle_height=0.015, max_obstacle_height=0.11))
    assert np.array_equal(units["cloud"].point_class, classes)
    with pytest.raises(ValueError, match="'min_obstacle_height', 'max_obstacle_height', 'floor_height' given in "
                                         "metres.*'scale'"):
        run_height({"cloud": cloud.replace(scale=None)}, metres)
    with pytest.raises(ValueError, match="'radius', 'ground_tolerance', 'floor_height' given in metres"):
        run_slope({"cloud": cloud.replace(scale=None)}, SlopeParams(length_units="m"))


def test_grid_band_heights_in_metres_are_converted(dump) -> None:
    from pipeline.stages.grid import CountersParams, run_counters

    kf, pts = dump
    cloud = to_ground_frame(run_orbslam({}, OrbslamParams(trajectory=str(kf), map_points=str(pts),
                                                          scale=SLAM_UNIT))["cloud"])
    common = {"resolution": 0.05, "free_space": "band", "height_reference": "map"}
    metres = CountersParams(**common, min_obstacle_height=0.2, max_obstacle_height=1.2, length_units="m")
    units = CountersParams(**common, min_obstacle_height=0.2 / SLAM_UNIT, max_obstacle_height=1.2 / SLAM_UNIT)
    a, b = run_counters({"cloud": cloud}, metres), run_counters({"cloud": cloud}, units)
    assert a["counters"].visit.sum() > 0 and np.array_equal(a["counters"].visit, b["counters"].visit)
    assert a["counters"].geometry.metres_per_unit == SLAM_UNIT
    with pytest.raises(ValueError, match="'min_obstacle_height'.* given in metres.*'scale'"):
        run_counters({"cloud": cloud.replace(scale=None)}, metres)

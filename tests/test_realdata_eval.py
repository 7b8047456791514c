"""configs/kitti00_eval.yaml on the real KITTI 00 dump (skipped when ../shared/data is absent): the
ORB-SLAM2 map aligned to the KITTI ground truth is metric and KITTI-sized, its trajectory lies on the
ground-truth one, and the navigability of a 0.3 m robot along it is reported."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from stages.eval.files import compare_map_files
from stages.io.map_reader import read_map_server
from stages.io.trajectory import match_timestamps, read_trajectory
from stages.model import UNKNOWN
from stages.transform.similarity import read_ground_truth

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="module")
def kitti00_eval(tmp_path_factory) -> tuple[Path, str]:
    """Run the config once for the module: ``(output folder, what it printed)``."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent")
    tmp = tmp_path_factory.mktemp("kitti00_eval")
    out = tmp / "out"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["run", str(CONFIGS / "kitti00_eval.yaml"), "-o", str(out), "--cache-dir", str(tmp / "cache")])
    assert code == 0
    return out, printed.getvalue()


def _report(printed: str, stage: str) -> dict[str, float]:
    line = next(li for li in printed.splitlines() if f"] {stage} " in li)
    return {k: float(v) for k, v in re.findall(r"(\w+)=(-?[\d.]+(?:e-?\d+)?)\b", line)}


def test_alignment_puts_the_monocular_map_in_metres(shared_data, kitti00_eval) -> None:
    out, printed = kitti00_eval
    align = _report(printed, "transform.align_trajectory")
    print(f"kitti00_eval: scale {align['scale']:.3f} m per SLAM unit, ATE RMSE {align['ate_rmse']:.2f} m "
          f"over {int(align['matched'])} keyframes")
    assert align["matched"] == 1439 and align["unmatched"] == 0
    assert 12 < align["scale"] < 22  # the camera rides ~0.1 units = 1.65 m above the road
    assert align["ate_rmse"] < 15  # ORB-SLAM2 monocular on KITTI 00 with its loop closures: a few metres


def test_map_is_kitti_sized_and_on_the_ground_truth(shared_data, kitti00_eval, nav2) -> None:
    out, _ = kitti00_eval
    loaded = nav2.load_map(out / "kitti00_eval.yaml")
    assert loaded.resolution == 0.5
    grid = read_map_server(out / "kitti00_eval.yaml")
    assert np.array_equal(grid.cells, loaded.data)
    iy, ix = np.nonzero(grid.cells != UNKNOWN)
    span = ((ix.max() - ix.min() + 1) * 0.5, (iy.max() - iy.min() + 1) * 0.5)
    print(f"kitti00_eval: the known map spans {span[0]:.0f} x {span[1]:.0f} m")
    assert 540 < span[0] < 660 and 460 < span[1] < 580  # KITTI 00's drive spans 563 x 497 m
    # the keyframes sit on the ground-truth path: map (x, y) = KITTI camera-0 (x, z)
    frame_xy = np.load(out / "kitti00_eval.npz")["frame_xy"]
    kf_times, _, _ = read_trajectory(shared_data / "orbslam2_seed/kitti00/kitti_00_key_frame_trajectory.txt")
    gt_times, gt_pos = read_ground_truth(str(shared_data / "trajectories/kitti_gt_poses/00.txt"))
    index = match_timestamps(kf_times, gt_times, 0.01)
    assert (index >= 0).all()
    distance = np.linalg.norm(frame_xy - gt_pos[index][:, [0, 2]], axis=1)
    assert np.median(distance) < 10 and distance.max() < 25
    length = float(np.linalg.norm(np.diff(gt_pos[:, [0, 2]], axis=0), axis=1).sum())
    assert length == pytest.approx(3724, rel=0.01)


def test_navigability_is_reported(shared_data, kitti00_eval) -> None:
    out, printed = kitti00_eval
    nav = _report(printed, "eval.navigability")
    record = json.loads((out / "kitti00_eval_navigability.json").read_text())
    print(f"kitti00_eval: a 0.3 m robot can follow {record['traversable_fraction']:.1%} of the "
          f"{record['trajectory_length']:.0f} m trajectory ({record['blocked_segments']} of "
          f"{record['segments']} 5 m segments blocked)")
    assert nav["traversable_fraction"] == record["traversable_fraction"]
    assert record["robot_radius"] == 0.3
    assert record["trajectory_length"] == pytest.approx(3724, rel=0.03)  # the scaled keyframe path
    assert record["traversable_fraction"] > 0.9
    assert (out / "kitti00_eval_navigability.png").stat().st_size > 10_000


def test_compare_the_map_with_itself_after_an_image_alignment(shared_data, kitti00_eval, tmp_path) -> None:
    out, _ = kitti00_eval
    comparison, metrics_path, _ = compare_map_files(out / "kitti00_eval.yaml", out / "kitti00_eval.yaml",
                                                    output_dir=tmp_path, align="image")
    assert comparison.metrics["iou"] > 0.99 and abs(comparison.alignment["rotation_deg"]) < 0.5
    assert json.loads(metrics_path.read_text())["metrics"]["accuracy"] > 0.99

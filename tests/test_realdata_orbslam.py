"""The shipped ORB-SLAM configs on the real seed dumps in ../shared/data (skipped when absent)."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.cli import main
from stages.model import FREE, UNKNOWN

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _run(config: str, tmp_path: Path, *extra: str) -> Path:
    out = tmp_path / "out"
    code = main(["run", str(CONFIGS / config), "--output-dir", str(out), "--cache-dir", str(tmp_path / "cache"),
                 *extra])
    assert code == 0
    return out


def test_kitti00_map_is_nav2_loadable_and_road_is_free(shared_data, tmp_path, nav2, capsys):
    out = _run("kitti00.yaml", tmp_path)
    printed = capsys.readouterr().out
    assert "culled_observations=" in printed and "computed" in printed
    loaded = nav2.load_map(out / "kitti00.yaml")
    # the report's extent x[-25, 29] z[-12, 48] at 10 cells per unit: 540 x 600, not square
    assert (loaded.width, loaded.height) == (540, 600)
    assert loaded.origin == (-25.0, -12.0, 0.0) and loaded.resolution == 0.1
    data = np.load(out / "kitti00.npz")
    assert np.array_equal(loaded.data, data["ternary"])
    # the preview keeps the aspect ratio of the extent
    png = cv2.imread(str(out / "kitti00.png"))
    assert png.shape[0] * 540 == png.shape[1] * 600
    # the road along the driven trajectory is free: sample the keyframe path densely
    xy = data["frame_xy"]
    path = np.concatenate([np.linspace(a, b, 10, endpoint=False) for a, b in zip(xy[:-1], xy[1:], strict=True)])
    cells = np.floor((path - data["origin"]) / data["resolution"]).astype(int)
    along = loaded.data[cells[:, 1], cells[:, 0]]
    free_fraction = float(np.mean(along == FREE))
    print(f"kitti00: {free_fraction:.1%} of the trajectory is free")
    assert free_fraction > 0.9
    # and the map is not trivially free: most of the extent was never seen
    assert np.mean(loaded.data == UNKNOWN) > 0.5


def test_kitti00_rerun_with_export_change_uses_cache(shared_data, tmp_path, capsys):
    _run("kitti00.yaml", tmp_path)
    capsys.readouterr()
    out = _run("kitti00.yaml", tmp_path, "--set", "export.map_server.occupied_thresh=0.7")
    lines = capsys.readouterr().out.splitlines()
    rows = [re.match(r"\s*\[\s*\d+/\d+\]\s+(\S+)\s+(\S+)", line) for line in lines]
    status = {m.group(1): m.group(2) for m in rows if m}
    assert status["load.orbslam"] == status["grid.counters"] == status["post.threshold"] == "cached"
    assert status["export.map_server"] == "written"
    assert "occupied_thresh: 0.7\n" in (out / "kitti00.yaml").read_text()


@pytest.mark.parametrize("config,stem", [("tum_fr3.yaml", "tum_fr3"), ("csc_cam.yaml", "csc_cam")])
def test_small_dumps_run(shared_data, tmp_path, nav2, config, stem):
    out = _run(config, tmp_path)
    loaded = nav2.load_map(out / f"{stem}.yaml")
    assert (loaded.data == FREE).sum() > 100 and (loaded.data == 100).sum() > 50


def test_kitti00_height_and_slope_clear_the_driven_path(shared_data, tmp_path, capsys):
    import pipeline
    from stages.eval.navigability import path_occupancy

    def occupied_on_path(height: bool, slope: bool) -> int:
        sets = [f"classify.height.enabled={str(height).lower()}", f"classify.slope.enabled={str(slope).lower()}",
                "post.smooth.enabled=false"]
        result = pipeline.run(CONFIGS / "kitti00.yaml", overrides=sets, output_dir=tmp_path / "out",
                              cache_dir=tmp_path / "cache")
        t = result.last("ternary")
        return path_occupancy(t.cells, t.geometry, t.frame_xy)["path_occupied"]

    none, height, slope, both = (occupied_on_path(h, s) for h, s in
                                 ((False, False), (True, False), (False, True), (True, True)))
    print(f"kitti00 occupied cells on the driven path: none {none}, height {height}, slope {slope}, both {both}")
    assert height < none and slope < none and both < 0.5 * none

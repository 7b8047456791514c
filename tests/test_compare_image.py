"""Comparing a map with a published map picture of unknown scale: the grey-level reader, the scale search
(a picture made from a known map at a known scale must give that scale back), the ``cloudgrid compare
--ref-image`` command and its one-line errors, the ``load.reference_image`` stage, and the real Intel log
against its published ``intel-corrected.png`` (accuracy >= 0.90)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import ConfigError
from pipeline.runner import run
from stages.errors import InputFileError
from stages.eval import compare_maps
from stages.io.map_image import grey_classes, read_map_image
from stages.io.map_writer import write_map_server
from stages.model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid

RES = 0.05
ROOT = Path(__file__).resolve().parents[1]


def building() -> np.ndarray:
    """An asymmetric floor: rooms, a corridor, boxes (no rotational symmetry), cells of 0.05 m."""
    c = np.full((300, 400), UNKNOWN, np.int8)
    c[20:280, 20:380] = FREE
    c[20:23, 20:380] = c[277:280, 20:380] = OCCUPIED
    c[20:280, 20:23] = c[20:280, 377:380] = OCCUPIED
    c[150:153, 20:250] = OCCUPIED          # corridor wall with a gap
    c[150:153, 290:380] = OCCUPIED
    c[20:150, 200:203] = OCCUPIED
    c[60:100, 60:120] = OCCUPIED
    c[200:230, 300:340] = OCCUPIED
    c[180:260, 120:123] = OCCUPIED
    return c


def grid(cells: np.ndarray, res: float = RES) -> TernaryGrid:
    p = np.where(cells == UNKNOWN, np.nan, np.where(cells == OCCUPIED, 0.0, 1.0)).astype(np.float32)
    return TernaryGrid(GridGeometry(0.0, 0.0, res, cells.shape[1], cells.shape[0]), cells, p)


def thumbnail(cells: np.ndarray, shrink: float, angle_deg: float = 0.0) -> np.ndarray:
    """A Radish-like picture of ``cells``: free 255, unknown 230, walls 0, turned and shrunk (anti-aliased)."""
    grey = np.select([cells == FREE, cells == OCCUPIED], [255, 0], 230).astype(np.uint8)[::-1]
    h, w = grey.shape
    turn = cv2.getRotationMatrix2D((w / 2, h / 2), angle_deg, 1.0)
    grey = cv2.warpAffine(grey, turn, (w, h), flags=cv2.INTER_NEAREST, borderValue=230)
    return cv2.resize(grey, (0, 0), fx=1 / shrink, fy=1 / shrink, interpolation=cv2.INTER_AREA)


def test_grey_classes_fit_radish_and_map_server_pictures() -> None:
    grey = np.array([[0, 100, 191, 192, 205, 230, 234, 235, 254, 255]], np.uint8)
    assert grey_classes(grey).tolist() == [[100, 100, 100, -1, -1, -1, -1, 0, 0, 0]]
    assert grey_classes(grey, occupied_max=99, free_min=250).tolist() == [[100, -1, -1, -1, -1, -1, -1, -1, 0, 0]]
    with pytest.raises(ValueError, match="occupied_max < free_min"):
        grey_classes(grey, occupied_max=200, free_min=200)


def test_read_map_image_flips_rows_and_reads_16_bit_colour_and_alpha(tmp_path) -> None:
    grey = np.array([[0, 255], [230, 255]], np.uint8)        # row 0 = top of the map
    cv2.imwrite(str(tmp_path / "g.png"), grey)
    g = read_map_image(tmp_path / "g.png")
    assert g.cells.tolist() == [[UNKNOWN, FREE], [OCCUPIED, FREE]]  # row 0 = bottom of the grid
    assert g.geometry.resolution == 1.0 and (g.geometry.width, g.geometry.height) == (2, 2)
    rgba = np.zeros((2, 2, 4), np.uint16)
    rgba[..., :3] = grey[..., None].astype(np.uint16) * 257
    rgba[..., 3] = 65535
    rgba[0, 1, 3] = 0                                          # transparent: unknown
    cv2.imwrite(str(tmp_path / "c.png"), rgba)
    c = read_map_image(tmp_path / "c.png", resolution=0.1, origin=(2.0, 3.0))
    assert c.cells.tolist() == [[UNKNOWN, FREE], [OCCUPIED, UNKNOWN]]
    assert (c.geometry.origin_x, c.geometry.origin_y, c.geometry.resolution) == (2.0, 3.0, 0.1)


def test_a_file_that_is_no_picture_is_named(tmp_path) -> None:
    bad = tmp_path / "map.png"
    bad.write_text("resolution: 0.05\n")
    with pytest.raises(InputFileError, match="map.png: cannot read the map image"):
        read_map_image(bad)
    with pytest.raises(InputFileError, match="no such map image"):
        read_map_image(tmp_path / "missing.png")


@pytest.mark.parametrize(("shrink", "angle"), [(4.37, 0.0), (3.1, 7.0), (5.6, -120.0)])
def test_the_scale_of_a_picture_made_at_a_known_scale_is_found(shrink: float, angle: float) -> None:
    cells = building()
    picture = thumbnail(cells, shrink, angle)
    ref = grid(grey_classes(picture)[::-1].copy(), res=1.0)
    c = compare_maps(grid(cells), ref, align="image", image_scale="search")
    assert c.alignment["ref_pixel_size"] == pytest.approx(RES * shrink, rel=0.02)  # 1 px of 70-90
    turned = (c.alignment["rotation_deg"] - angle + 180) % 360 - 180
    assert abs(turned) < 1.0
    assert c.metrics["accuracy"] > 0.95
    # with the scale fixed (metres taken for pixels) the same pair does not line up
    try:
        fixed = compare_maps(grid(cells), ref, align="image").metrics["accuracy"]
    except ValueError:
        fixed = 0.0
    assert fixed < 0.9


def test_image_scale_search_needs_image_alignment() -> None:
    with pytest.raises(ValueError, match="image_scale 'search' needs align 'image'"):
        compare_maps(grid(building()), grid(building()), align="none", image_scale="search")


def write_map(tmp_path: Path, cells: np.ndarray) -> Path:
    write_map_server(grid(cells), tmp_path / "map.yaml")
    return tmp_path / "map.yaml"


def test_cloudgrid_compare_ref_image_reports_the_scale(tmp_path, capsys) -> None:
    cells = building()
    map_yaml = write_map(tmp_path, cells)
    cv2.imwrite(str(tmp_path / "published.png"), thumbnail(cells, 4.0))
    assert main(["compare", str(map_yaml), "--ref-image", str(tmp_path / "published.png"), "--align", "image",
                 "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "scale found: 0.2" in out
    record = json.loads((tmp_path / "map_vs_published.json").read_text())
    assert record["alignment"]["ref_pixel_size"] == pytest.approx(0.2, rel=0.02)
    assert record["metrics"]["accuracy"] > 0.95 and record["metrics"]["false_free"] < 0.05


@pytest.mark.parametrize(("args", "message"), [
    (["--ref-image", "P"], "--ref-image without --ref-resolution has no scale: use --align image"),
    ([], "compare needs a reference: a map_server YAML or --ref-image FILE"),
    (["--ref-image", "P", "--align", "image", "--occupied-max", "240"], "--occupied-max and --free-min"),
    (["--ref-image", "P", "--align", "image", "--ref-resolution", "-1"], "--ref-resolution must be > 0"),
    (["--ref-image", "P", "--align", "similarity", "--ref-resolution", "0.1"], "a map picture carries none"),
])
def test_cloudgrid_compare_ref_image_errors_are_one_line(tmp_path, capsys, args, message) -> None:
    map_yaml = write_map(tmp_path, building())
    cv2.imwrite(str(tmp_path / "p.png"), thumbnail(building(), 4.0))
    args = [str(tmp_path / "p.png") if a == "P" else a for a in args]
    assert main(["compare", str(map_yaml), *args]) == 1
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_load_reference_image_stage_scores_with_scale_search(tmp_path) -> None:
    cells = building()
    map_yaml = write_map(tmp_path, cells)
    cv2.imwrite(str(tmp_path / "published.png"), thumbnail(cells, 5.0))
    config = {"output_dir": str(tmp_path / "out"), "stages": [
        {"stage": "load.map", "params": {"path": str(map_yaml)}},
        {"stage": "load.reference_image", "params": {"path": str(tmp_path / "published.png")}},
        {"stage": "eval.compare", "inputs": {"ternary": "load.map", "reference": "load.reference_image"},
         "params": {"align": "image", "image_scale": "search"}}]}
    result = run(config, use_cache=False)
    report = next(r.report for r in result.records if r.stage == "eval.compare")
    assert report["align_ref_pixel_size"] == pytest.approx(0.25, rel=0.02)
    assert report["accuracy"] > 0.95


def test_load_reference_image_rejects_crossed_grey_levels(tmp_path) -> None:
    cv2.imwrite(str(tmp_path / "p.png"), thumbnail(building(), 4.0))
    config = {"output_dir": str(tmp_path), "stages": [
        {"stage": "load.reference_image", "params": {"path": str(tmp_path / "p.png"), "occupied_max": 240}}]}
    with pytest.raises(ConfigError, match="'occupied_max' \\(240\\) must be < 'free_min' \\(235\\)"):
        run(config, use_cache=False)


def test_intel_against_its_published_picture_scale_unknown(shared_data, tmp_path) -> None:
    log = shared_data / "carmen" / "intel-corrected.log.gz"
    result = run(ROOT / "configs" / "carmen_intel.yaml", overrides=[f"load.carmen.path={log}"], output_dir=tmp_path)
    reference = read_map_image(shared_data / "carmen" / "intel-corrected.png")
    c = compare_maps(result["post.threshold"]["ternary"], reference, align="image", image_scale="search")
    assert c.metrics["accuracy"] >= 0.90
    # the picture is 199 px across the ~29 m building: about 0.145 m per pixel
    assert 0.13 < c.alignment["ref_pixel_size"] < 0.16
    assert math.isfinite(c.metrics["false_free"])

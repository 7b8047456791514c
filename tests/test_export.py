"""map_server export: our PGM/PNG + YAML must load back, under Nav2 map_io's rules, as what we wrote."""

from __future__ import annotations

import numpy as np
import pytest

from stages.io import map_writer
from stages.io.map_writer import check_trinary_thresholds, write_map_server
from stages.io.png import preview_image
from stages.model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid
from stages.post import ternary_from_p_free


def _ternary(width=7, height=4, seed=0, origin=(-3.25, 12.5), resolution=0.05):
    rng = np.random.default_rng(seed)
    p_free = rng.random((height, width)).astype(np.float32)
    p_free[rng.random((height, width)) < 0.25] = np.nan
    p_free[0, 0] = 1.0
    p_free[0, 1] = 0.0
    cells = ternary_from_p_free(p_free, free_thresh=0.55, occupied_thresh=0.5)
    g = GridGeometry(origin[0], origin[1], resolution, width, height)
    return TernaryGrid(g, cells, p_free, np.array([[origin[0] + 0.1, origin[1] + 0.1]]))


@pytest.mark.parametrize("negate", [False, True])
def test_trinary_round_trip_under_nav2_rules(tmp_path, nav2, negate):
    ternary = _ternary()
    assert {FREE, OCCUPIED, UNKNOWN} <= set(np.unique(ternary.cells))
    yaml_path, image_path = write_map_server(ternary, tmp_path / "m.yaml", negate=negate)
    assert image_path.name == "m.pgm" and image_path.read_bytes()[:2] == b"P5"
    loaded = nav2.load_map(yaml_path)
    # same ternary grid (Nav2's data[] is bottom row first, like ours), same origin and resolution
    assert loaded.data.shape == ternary.cells.shape
    assert np.array_equal(loaded.data, ternary.cells)
    assert loaded.origin == (-3.25, 12.5, 0.0)
    assert loaded.resolution == 0.05
    assert loaded.mode == "trinary" and loaded.negate is negate


def test_rows_are_flipped_in_the_image(tmp_path):
    ternary = _ternary()
    _, image_path = write_map_server(ternary, tmp_path / "m.yaml")
    raw = image_path.read_bytes()
    pixels = np.frombuffer(raw[-ternary.cells.size:], np.uint8).reshape(ternary.cells.shape)
    # our row 0 is the bottom of the map; the image's last row is the bottom
    assert pixels[-1, 0] == 254 and pixels[-1, 1] == 0


def test_image_path_is_relative_to_yaml(tmp_path):
    ternary = _ternary()
    yaml_path, _ = write_map_server(ternary, tmp_path / "sub" / "map.yaml")
    text = yaml_path.read_text()
    assert "image: map.pgm\n" in text
    assert "origin: [-3.25, 12.5, 0.0]" in text


def test_scale_mode_keeps_probabilities(tmp_path, nav2):
    ternary = _ternary()
    yaml_path, image_path = write_map_server(ternary, tmp_path / "m.yaml", mode="scale",
                                             occupied_thresh=0.65, free_thresh=0.25)
    assert image_path.suffix == ".png"
    loaded = nav2.load_map(yaml_path)
    p = ternary.p_free
    known = np.isfinite(p)
    assert (loaded.data[~known] == -1).all()
    occ = 1.0 - np.rint(p[known] * 255) / 255
    expected = np.where(occ > 0.65, 100, np.where(occ < 0.25, 0, np.rint((occ - 0.25) / 0.4 * 100)))
    assert np.array_equal(loaded.data[known], expected.astype(np.int8))
    assert loaded.data[0, 0] == 0 and loaded.data[0, 1] == 100


def test_nav2_default_free_thresh_would_make_unknown_free(tmp_path, nav2):
    # the pitfall: with free_thresh 0.25 the unknown grey 205 loads as free. We refuse to write that.
    with pytest.raises(ValueError, match="free_thresh"):
        check_trinary_thresholds(0.25, 0.65)
    ternary = _ternary()
    yaml_path, _ = write_map_server(ternary, tmp_path / "m.yaml")
    yaml_path.write_text(yaml_path.read_text().replace("free_thresh: 0.196", "free_thresh: 0.25"))
    loaded = nav2.load_map(yaml_path)
    assert (loaded.data[ternary.cells == UNKNOWN] == FREE).all()


@pytest.mark.parametrize("free,occ", [(0.0, 0.65), (0.196, 0.1), (0.1, 1.0), (0.5, 0.4)])
def test_thresholds_that_break_the_round_trip_are_refused(free, occ):
    with pytest.raises(ValueError):
        check_trinary_thresholds(free, occ)


def test_failed_export_leaves_no_files(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(map_writer, "map_server_yaml", broken)
    with pytest.raises(RuntimeError):
        write_map_server(_ternary(), tmp_path / "m.yaml")
    assert list(tmp_path.iterdir()) == []


def test_preview_keeps_aspect_and_draws_trajectory():
    ternary = _ternary(width=9, height=3)
    traj = np.array([[-3.2, 12.55], [-3.25 + 0.4, 12.5 + 0.1]])
    ternary = TernaryGrid(ternary.geometry, ternary.cells, ternary.p_free, traj)
    img = preview_image(ternary, upscale=8)
    assert img.shape == (3 * 8, 9 * 8, 3)
    red = (img[:, :, 2] > 150) & (img[:, :, 1] < 100) & (img[:, :, 0] < 100)
    assert red.any()
    # without the trajectory, every pixel is one of the three map colours
    plain = preview_image(ternary, upscale=8, draw_trajectory=False)
    colours = {tuple(c) for c in plain.reshape(-1, 3)}
    assert colours <= {(255, 255, 255), (205, 205, 205), (0, 0, 0)}
    # north up: the bottom-left cell (row 0 of the grid) is the bottom-left block of the picture
    bottom_left = tuple(plain[-1, 0])
    assert bottom_left == (255, 255, 255)  # ternary.cells[0, 0] is free

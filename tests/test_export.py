"""map_server export: our PGM/PNG + YAML must load back, under Nav2 map_io's rules, as what we wrote."""

from __future__ import annotations

import dataclasses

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


def _classes(data, nav2, version):
    cls = nav2.static_layer_class(data, version)
    return np.where(cls == "unknown", UNKNOWN, np.where((cls == "lethal") | (cls == "inscribed"), OCCUPIED, FREE))


@pytest.mark.parametrize("negate", [False, True])
@pytest.mark.parametrize("free,occ", [(0.25, 0.65), (0.196, 0.65), (0.1, 0.9), (0.45, 0.5)])
def test_scale_mode_every_cell_loads_back_with_its_class(tmp_path, nav2, negate, free, occ):
    ternary = _ternary(width=40, height=30, seed=1)
    # cells whose p_free disagrees with their class (boundary marking): occupied at p_free 1, free at p_free 0
    cells = ternary.cells.copy()
    cells[5, :10] = OCCUPIED
    cells[6, :10] = FREE
    p = ternary.p_free.copy()
    p[5, :10], p[6, :10] = 1.0, 0.0
    ternary = TernaryGrid(ternary.geometry, cells, p, ternary.frame_xy)
    yaml_path, image_path = write_map_server(ternary, tmp_path / "m.yaml", mode="scale", negate=negate,
                                             occupied_thresh=occ, free_thresh=free)
    assert image_path.suffix == ".png"
    for version in ("jazzy", "humble"):
        loaded = nav2.load_map(yaml_path, version)
        assert np.array_equal(_classes(loaded.data, nav2, version), cells), version
    loaded = nav2.load_map(yaml_path)
    is_free = cells == FREE
    wanted = np.clip(np.floor((1.0 - np.nan_to_num(p, nan=1.0)) * 100 + 0.5), 0, 98)
    got = loaded.data.astype(int)
    assert (got[cells == OCCUPIED] == 100).all()
    # Nav2's value for p_free wherever 8-bit greys can give it (wide thresholds: everywhere)
    exact = got[is_free] == wanted[is_free]
    if occ - free >= 0.4:
        assert exact.all()
    else:
        assert exact.mean() > 0.1 and (np.abs(got[is_free] - wanted[is_free]) <= 10).all()


def test_scale_mode_reader_reads_back_the_value(tmp_path):
    from stages.io.map_reader import read_map_server

    ternary = _ternary(width=40, height=30, seed=2)
    yaml_path, _ = write_map_server(ternary, tmp_path / "m.yaml", mode="scale", free_thresh=0.25)
    loaded = read_map_server(yaml_path)
    assert np.array_equal(loaded.cells, ternary.cells)
    free = ternary.cells == FREE
    want = 1 - np.clip(np.floor((1 - ternary.p_free[free]) * 100 + 0.5), 0, 98) / 100
    assert np.allclose(loaded.p_free[free], want, atol=1e-6)


def test_zero_thresholds_are_nav2_saver_defaults(tmp_path):
    ternary = _ternary()
    yaml_path, _ = write_map_server(ternary, tmp_path / "t.yaml", free_thresh=0.0, occupied_thresh=0.0)
    assert "occupied_thresh: 0.65\nfree_thresh: 0.196\n" in yaml_path.read_text()
    yaml_path, _ = write_map_server(ternary, tmp_path / "s.yaml", mode="scale", free_thresh=0, occupied_thresh=0)
    assert "occupied_thresh: 0.65\nfree_thresh: 0.25\n" in yaml_path.read_text()


def test_empty_map_is_refused(tmp_path):
    empty = TernaryGrid(GridGeometry(0, 0, 0.1, 0, 0), np.zeros((0, 0), np.int8), np.zeros((0, 0), np.float32))
    with pytest.raises(ValueError, match="empty map"):
        write_map_server(empty, tmp_path / "e.yaml")
    assert list(tmp_path.iterdir()) == []


def test_missing_output_folder_is_created(tmp_path, nav2):
    yaml_path, _ = write_map_server(_ternary(), tmp_path / "a" / "b" / "m.yaml")
    assert nav2.load_map(yaml_path).data.shape == (4, 7)


@pytest.mark.parametrize("name", ["map #1", "&anchor", "*alias", "a: b", "- list", "[x]", "{y}", "%pct", "@at",
                                  "`tick", "!tag", "|pipe", ">fold", "'q", '"dq', "yes", "null", "~", "1.5",
                                  "tab\tname", "é", "back\\slash"])
def test_yaml_special_image_names_round_trip(tmp_path, nav2, name):
    from stages.io.map_yaml import read_map_yaml

    yaml_path, image_path = write_map_server(_ternary(), tmp_path / f"{name}.yaml")
    assert image_path.name == f"{name}.pgm"
    assert read_map_yaml(yaml_path)["image"] == str(image_path)
    assert nav2.load_map_yaml(yaml_path)["image"] == str(image_path)
    assert nav2.load_map(yaml_path).data.shape == (4, 7)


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


def test_compare_applies_a_rotated_origin(tmp_path):
    from stages.eval import compare_maps
    from stages.eval.resample import axis_aligned
    from stages.io.map_reader import read_map_server

    c = np.full((30, 50), FREE, np.int8)
    c[5:25, 10] = OCCUPIED
    c[20, 10:40] = OCCUPIED
    grid = TernaryGrid(GridGeometry(1.0, 2.0, 0.1, 50, 30, yaw=0.7), c, np.where(c == FREE, 1.0, 0.0))
    yaml_path, _ = write_map_server(grid, tmp_path / "r.yaml")
    assert "origin: [1.0, 2.0, 0.7]" in yaml_path.read_text()
    rotated = read_map_server(yaml_path)
    assert rotated.geometry.yaw == 0.7 and np.array_equal(rotated.cells, c)  # kept as Nav2 keeps it
    reference = axis_aligned(rotated)  # the same map drawn on the world's axes
    assert reference.geometry.yaw == 0.0 and reference.geometry.width > 50
    assert compare_maps(rotated, reference).metrics["iou"] == 1.0
    ignored = TernaryGrid(dataclasses.replace(rotated.geometry, yaw=0.0), c, rotated.p_free)
    assert compare_maps(ignored, reference).metrics["iou"] < 0.2  # the yaw matters

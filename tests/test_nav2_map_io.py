"""Tests for the Nav2 map_io re-implementation in ``tests/nav2_map_io.py`` (our load judge), both versions."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest


def _import_judge():
    name = "nav2_map_io"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("nav2_map_io.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses need the module registered while it executes
    spec.loader.exec_module(module)
    return module


nav2 = _import_judge()


def write_pgm(path: Path, rows: list[list[int]]) -> Path:
    h, w = len(rows), len(rows[0])
    path.write_bytes(f"P5\n{w} {h}\n255\n".encode() + bytes(v for row in rows for v in row))
    return path


def write_rgba_png(path: Path, rgba_rows: list[list[tuple[int, int, int, int]]]) -> Path:
    rgba = np.array(rgba_rows, dtype=np.uint8)
    assert cv2.imwrite(str(path), rgba[:, :, [2, 1, 0, 3]])  # OpenCV wants BGRA
    return path


def write_yaml(
    tmp_path: Path,
    image: str = "map.pgm",
    *,
    occupied: str = "0.65",
    free: str = "0.196",
    negate: str = "0",
    mode: str | None = None,
    origin: str = "[-1.5, 2.0, 0.25]",
    resolution: str = "0.05",
    drop: str | None = None,
    name: str = "map.yaml",
) -> Path:
    fields = {
        "image": image,
        "resolution": resolution,
        "origin": origin,
        "negate": negate,
        "occupied_thresh": occupied,
        "free_thresh": free,
    }
    if mode is not None:
        fields["mode"] = mode
    if drop is not None:
        del fields[drop]
    path = tmp_path / name
    path.write_text("".join(f"{k}: {v}\n" for k, v in fields.items()))
    return path


# ------------------------------------------------------------------------------ trinary


def test_trinary_2x3_exact_grid_with_row_flip(tmp_path):
    rows = [[0, 205, 254], [254, 254, 0]]  # image row 0 = top
    write_pgm(tmp_path / "map.pgm", rows)
    m = nav2.load_map(write_yaml(tmp_path))
    assert (m.width, m.height) == (3, 2)
    assert m.data.dtype == np.int8 and m.data.shape == (2, 3)
    # 0 -> occ 1.0 > 0.65 -> 100; 205 -> occ 0.19608, not < 0.196 -> -1; 254 -> occ 0.0039 -> 0.
    # Row 0 of the result is the BOTTOM image row.
    assert m.data.tolist() == [[0, 0, 100], [100, -1, 0]]
    # The same thing written with map_io's own index formula data[w*(h-y-1)+x]:
    flat = m.data.ravel()
    per_pixel = {0: 100, 205: -1, 254: 0}
    for y in range(2):
        for x in range(3):
            assert flat[3 * (2 - y - 1) + x] == per_pixel[rows[y][x]]
    assert m.mode == "trinary" and m.negate is False
    assert m.resolution == 0.05 and m.origin == (-1.5, 2.0, 0.25)
    assert (m.occupied_thresh, m.free_thresh) == (0.65, 0.196)


def test_pitfall_unknown_205_loads_as_free_with_free_thresh_025(tmp_path):
    write_pgm(tmp_path / "map.pgm", [[205, 205]])
    assert nav2.load_map(write_yaml(tmp_path, free="0.25")).data.tolist() == [[0, 0]]
    assert nav2.load_map(write_yaml(tmp_path, free="0.196")).data.tolist() == [[-1, -1]]


def test_trinary_comparisons_are_strict_humble(tmp_path):
    # 255 -> shade exactly 1.0 -> occ exactly 0.0; 0 -> occ exactly 1.0.
    write_pgm(tmp_path / "map.pgm", [[255, 0]])
    # occ == free_thresh (0.0) is NOT free; occ == occupied_thresh (1.0) is NOT occupied.
    m = nav2.load_map(write_yaml(tmp_path, free="0.0", occupied="1.0"), "humble")
    assert m.data.tolist() == [[-1, -1]]
    m = nav2.load_map(write_yaml(tmp_path, free="0.001", occupied="0.999"), "humble")
    assert m.data.tolist() == [[0, 100]]


def test_negate_flips_meaning(tmp_path):
    write_pgm(tmp_path / "map.pgm", [[0, 205, 254]])
    plain = nav2.load_map(write_yaml(tmp_path, negate="0"))
    neg = nav2.load_map(write_yaml(tmp_path, negate="1"))
    assert plain.data.tolist() == [[100, -1, 0]]
    # negate: occ = shade. 0 -> 0.0 free; 205 -> 0.804 > 0.65 occupied; 254 -> 0.996 occupied.
    assert neg.data.tolist() == [[0, 100, 100]]
    assert neg.negate is True
    assert nav2.load_map(write_yaml(tmp_path, negate="true")).data.tolist() == [[0, 100, 100]]


def test_trinary_averages_alpha_as_fourth_channel_humble(tmp_path):
    # opaque grey 205: (3*205 + 255) / 4 / 255 = 0.853 -> occ 0.147 < 0.196 -> FREE (grey PGM: unknown);
    # transparent white: (3*255 + 0) / 4 / 255 = 0.75 -> occ 0.25 -> unknown;
    # opaque black: (0 + 255) / 4 / 255 = 0.25 -> occ 0.75 -> occupied.
    write_rgba_png(tmp_path / "map.png", [[(205, 205, 205, 255), (255, 255, 255, 0), (0, 0, 0, 255)]])
    m = nav2.load_map(write_yaml(tmp_path, image="map.png"), "humble")
    assert m.data.tolist() == [[0, -1, 100]]


# ------------------------------------------------------------------------------ scale / raw


def test_scale_mode_linear_value_and_alpha_humble(tmp_path):
    write_rgba_png(
        tmp_path / "map.png",
        [
            [(120, 120, 120, 255), (140, 140, 140, 255), (120, 120, 120, 0), (120, 120, 120, 254)],
            [(0, 0, 0, 255), (254, 254, 254, 255), (255, 255, 255, 0), (64, 64, 64, 255)],
        ],
    )
    m = nav2.load_map(write_yaml(tmp_path, image="map.png", mode="scale", free="0.25", occupied="0.65"), "humble")
    assert m.mode == "scale"
    # 120: occ = 1 - 120/255 = 0.52941; (0.52941 - 0.25) / 0.4 * 100 = 69.85 -> rint 70 (truncation: 69)
    # 140: occ = 0.45098 -> 50.245 -> 50; any alpha != 255 -> unknown, whatever the colour.
    # 64: occ = 0.749 > 0.65 -> 100; 0 -> 100; 254 -> occ 0.0039 < 0.25 -> 0.
    assert m.data.tolist() == [[100, 0, -1, 100], [70, 50, -1, -1]]


def test_scale_mode_grey_pgm_has_no_alpha_so_all_opaque_humble(tmp_path):
    write_pgm(tmp_path / "map.pgm", [[205, 128]])
    m = nav2.load_map(write_yaml(tmp_path, mode="Scale", free="0.1", occupied="0.9"), "humble")
    # 205 -> occ 0.19608 -> (0.09608 / 0.8) * 100 = 12.01 -> 12; 128 -> occ 0.49804 -> 49.75 -> 50
    assert m.data.tolist() == [[12, 50]]


def test_raw_mode_uses_shade_ignores_negate(tmp_path):
    write_pgm(tmp_path / "map.pgm", [[0, 50, 100, 101, 255]])
    for negate in ("0", "1"):
        m = nav2.load_map(write_yaml(tmp_path, mode="raw", negate=negate))
        assert m.data.tolist() == [[0, 50, 100, -1, -1]]


def test_round_half_away_differs_from_rint():
    x = np.array([0.5, 1.5, 2.5, -0.5, 2.4999999999999996, 100.5])
    assert nav2._round_half_away(x).tolist() == [1.0, 2.0, 3.0, -1.0, 2.0, 101.0]


# ------------------------------------------------------------------------------ YAML validation


@pytest.mark.parametrize("key", ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"])
def test_missing_required_key_raises(tmp_path, key):
    write_pgm(tmp_path / "map.pgm", [[0]])
    y = write_yaml(tmp_path, drop=key)
    with pytest.raises(ValueError, match=key):
        nav2.load_map_yaml(y)
    with pytest.raises(ValueError, match=key):
        nav2.load_map(y)


@pytest.mark.parametrize("origin", ["[0.0, 0.0]", "[0, 0, 0, 0]", "0.0", "[0, zero, 0]"])
def test_origin_must_be_three_numbers(tmp_path, origin):
    with pytest.raises(ValueError, match="origin"):
        nav2.load_map_yaml(write_yaml(tmp_path, origin=origin))


def test_origin_with_two_numbers_message(tmp_path):
    with pytest.raises(ValueError, match="should have 3 elements, not 2"):
        nav2.load_map_yaml(write_yaml(tmp_path, origin="[1.0, 2.0]"))


def test_bad_image_path_raises_on_load(tmp_path):
    y = write_yaml(tmp_path, image="does_not_exist.pgm")
    # loadMapYaml itself does not check that the file exists; loading the image fails.
    assert nav2.load_map_yaml(y)["image"] == str(tmp_path / "does_not_exist.pgm")
    with pytest.raises(ValueError, match="does_not_exist.pgm"):
        nav2.load_map(y)


def test_empty_image_tag_raises(tmp_path):
    with pytest.raises(ValueError, match="image tag was empty"):
        nav2.load_map_yaml(write_yaml(tmp_path, image='""'))
    with pytest.raises(ValueError, match="image"):
        nav2.load_map_yaml(write_yaml(tmp_path, image=""))  # YAML null is not a string


def test_image_path_relative_to_yaml_dir_unless_absolute(tmp_path):
    sub = tmp_path / "maps"
    sub.mkdir()
    write_pgm(sub / "a.pgm", [[0]])
    p = nav2.load_map_yaml(write_yaml(sub, image="a.pgm"))
    assert p["image"] == f"{sub}/a.pgm"
    absolute = write_yaml(tmp_path, image=str(sub / "a.pgm"), name="abs.yaml")
    assert nav2.load_map_yaml(absolute)["image"] == str(sub / "a.pgm")
    assert nav2.load_map(absolute).data.tolist() == [[100]]
    assert nav2._posix_dirname("map.yaml") == "."


def test_mode_handling(tmp_path):
    assert nav2.load_map_yaml(write_yaml(tmp_path))["mode"] == "trinary"
    assert nav2.load_map_yaml(write_yaml(tmp_path, mode="RAW"))["mode"] == "raw"
    with pytest.raises(ValueError, match="mode"):
        nav2.load_map_yaml(write_yaml(tmp_path, mode="probabilistic"))
    with pytest.raises(ValueError, match="mode"):
        nav2.load_map_yaml(write_yaml(tmp_path, mode="~"))


@pytest.mark.parametrize(
    ("text", "expected"),
    [("0", False), ("1", True), ("2", True), ("0x0", False), ("true", True), ("No", False), ("ON", True)],
)
def test_negate_accepts_int_then_bool(tmp_path, text, expected):
    assert nav2.load_map_yaml(write_yaml(tmp_path, negate=text))["negate"] is expected


@pytest.mark.parametrize("text", ["1.0", "tRUE", "maybe", "08", "[1]", "~"])
def test_negate_rejects_what_yaml_cpp_rejects(tmp_path, text):
    with pytest.raises(ValueError, match="negate"):
        nav2.load_map_yaml(write_yaml(tmp_path, negate=text))


@pytest.mark.parametrize("text", ["abc", "1,5", "~", "[0.05]", "1e999", "0x10"])
def test_numeric_fields_reject_non_numbers(tmp_path, text):
    with pytest.raises(ValueError, match="resolution"):
        nav2.load_map_yaml(write_yaml(tmp_path, resolution=text))


def test_thresholds_are_not_range_checked_on_load(tmp_path):
    # map_io only checks threshold ranges when SAVING (checkSaveParameters); loadMapYaml accepts these.
    write_pgm(tmp_path / "map.pgm", [[0, 254]])
    p = nav2.load_map_yaml(write_yaml(tmp_path, free="0.9", occupied="0.1"))
    assert (p["free_thresh"], p["occupied_thresh"]) == (0.9, 0.1)
    # occ 1.0 > 0.1 -> occupied; occ 0.0039 < 0.9 -> free
    assert nav2.load_map(write_yaml(tmp_path, free="0.9", occupied="0.1")).data.tolist() == [[100, 0]]


def test_unsupported_pgm_maxval_fails_closed(tmp_path):
    (tmp_path / "map.pgm").write_bytes(b"P5\n2 1\n100\n" + bytes([50, 100]))
    with pytest.raises(ValueError, match="maxval"):
        nav2.load_map(write_yaml(tmp_path))


# ------------------------------------------------------------------------------ jazzy (current Nav2)


def test_jazzy_comparisons_are_inclusive_and_free_wins(tmp_path):
    write_pgm(tmp_path / "map.pgm", [[255, 0, 128]])
    # occ 0.0 <= free 0.0 -> free; occ 1.0 >= occupied 1.0 -> occupied (humble: both unknown)
    assert nav2.load_map(write_yaml(tmp_path, free="0.0", occupied="1.0")).data.tolist() == [[0, 100, -1]]
    # overlapping thresholds 0.9 / 0.1: grey 128 (occ 0.498) is both, and free is applied last
    assert nav2.load_map(write_yaml(tmp_path, free="0.9", occupied="0.1")).data.tolist() == [[0, 100, 0]]
    assert nav2.load_map(write_yaml(tmp_path, free="0.9", occupied="0.1"), "humble").data.tolist() == [[0, 100, 100]]


def test_jazzy_alpha_below_255_is_unknown_in_trinary_too(tmp_path):
    write_rgba_png(tmp_path / "map.png", [[(0, 0, 0, 0), (0, 0, 0, 254), (0, 0, 0, 255), (254, 254, 254, 255)]])
    assert nav2.load_map(write_yaml(tmp_path, image="map.png")).data.tolist() == [[-1, -1, 100, 0]]


def test_jazzy_grey_is_graphicsmagick_luma_truncated():
    # pure green: 0.587f * 65535 = 38469.05 -> 38469 // 257 = 149 (OpenCV's BGR2GRAY would give 150)
    rgb = np.array([[[0, 255 * 257, 0], [255 * 257] * 3, [205 * 257] * 3]], np.float64)
    assert nav2._gm_gray_char(rgb).tolist() == [[149, 255, 205]]
    grey = np.arange(65536, dtype=np.float64)[None, :, None].repeat(3, axis=2)
    assert (nav2._gm_gray_char(grey) == np.arange(65536) // 257).all()  # grey stays grey, 16 -> 8 bits


def test_jazzy_scale_is_float32_and_rounds_half_away(tmp_path):
    write_pgm(tmp_path / "map.pgm", [[153, 205, 128]])
    m = nav2.load_map(write_yaml(tmp_path, mode="scale", free="0.25", occupied="0.65"))
    # 153: occ 0.4 -> (0.15 / 0.4) * 100 = 37.4999 in float32 -> 37 (humble's float64 rint: 38)
    assert m.data.tolist() == [[37, 0, 62]]
    assert nav2.load_map(write_yaml(tmp_path, mode="scale", free="0.25", occupied="0.65"),
                         "humble").data.tolist()[0][0] == 38


def test_static_layer_classes():
    data = np.array([-1, 0, 50, 98, 99, 100])
    assert nav2.static_layer_class(data).tolist() == ["unknown", "free", "free", "free", "inscribed", "lethal"]
    assert nav2.static_layer_class(data, "humble").tolist()[4] == "free"

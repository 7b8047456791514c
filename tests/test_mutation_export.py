"""The scale-mode greys and values of the map_server export, pinned by their documented rules (issue 16).

``scale_greys`` is checked against a brute force over all 256 greys written as plain loops, with the
rule of its docstring: the occupied grey loads as 100 in both Nav2 versions; the grey of free value
``v`` loads under jazzy as the reachable value nearest ``v`` (0..98) and under humble as a free value
(0..99) nearest ``v``; among equals the grey nearest the continuous inverse of Nav2's scaling. Fast
direct tests, so that the mutation run (docs/mutation.md) stays short.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from stages.io.map_pixels import map_server_occupancy
from stages.io.map_thresholds import (
    MAX_FREE_VALUE,
    SCALE_DEFAULTS,
    TRINARY_DEFAULTS,
    check_scale_thresholds,
    check_trinary_thresholds,
    saver_thresholds,
    scale_greys,
)
from stages.io.map_writer import (
    _free_values,
    map_server_image,
    map_server_yaml,
    pgm_bytes,
    write_map_npz,
    write_map_server,
    write_pgm,
    yaml_string,
)
from stages.model import FREE, OCCUPIED, UNKNOWN, CounterGrid, GridGeometry, TernaryGrid


def _loaded(free: float, occupied: float, negate: bool, nav2: str) -> list[int]:
    greys = np.arange(256, dtype=np.uint8)[None, :]
    return map_server_occupancy(greys, mode="scale", negate=negate, free_thresh=free, occupied_thresh=occupied,
                                nav2=nav2)[0].astype(int).tolist()


@pytest.mark.parametrize("negate", [False, True])
# the four rows after the first three are thresholds on a grey's own occupancy (k / 255), where jazzy's float32 and
# humble's float64 disagree on up to 79 greys: there the humble term of the rule decides; at the two after them, a
# grey that loads as free in one version only would be chosen if the rule's both-versions test were loosened.
# (2.5 / 255, 102.5 / 255): one value a grey, every grey's exact value a half, so jazzy (float32, halves away from
# zero) and humble (float64, halves to even) disagree on most greys (jazzy / humble): the jazzy term comes first
# (value 2: grey 250 loads 2 / 3, 251 1 / 2), the humble term counts (value 4: 249 loads 3 / 4, 248 5 / 5), and
# humble's 99 is free (value 98: 154 loads 98 / 99, the only grey jazzy loads as 98). (30 / 255, float32
# 0.28087986): jazzy's float32 puts grey 184 just under 98.5, humble just over: 98 / 99, jazzy's only 98 again.
# The last two: bands of 1e-7 around grey 67's occupancy 188 / 255, where float32 and float64 disagree by tens:
# grey 67 loads 66 / 100 (humble's lethal is no free grey) and 30 / 50 (value 15: humble decides between it
# and grey 68, 0 / 0, though 67 is nearer the inverse)
@pytest.mark.parametrize(("free", "occupied"), [(0.25, 0.65), (0.1, 0.9), (0.45, 0.5), (4 / 255, 204 / 255),
                                                (50 / 255, 130 / 255), (14 / 255, 88 / 255), (160 / 255, 184 / 255),
                                                (2.5 / 255, 102.5 / 255), (30 / 255, 0.2808798551559448),
                                                (188 / 255 - 1e-7, 188 / 255 - 1e-8),
                                                (188 / 255 - 1e-7, 188 / 255 + 1e-7)])
def test_scale_greys_follow_the_documented_rule(free: float, occupied: float, negate: bool) -> None:
    jazzy, humble = _loaded(free, occupied, negate, "jazzy"), _loaded(free, occupied, negate, "humble")
    occupied_grey, free_greys = scale_greys(free, occupied, negate)
    # the occupied grey is map_saver's: 0 (255 negated), lethal in both versions
    assert occupied_grey == (255 if negate else 0)
    assert jazzy[occupied_grey] == 100 and humble[occupied_grey] == 100
    assert free_greys.dtype == np.uint8 and free_greys.shape == (MAX_FREE_VALUE + 1,)
    usable = [g for g in range(256) if 0 <= jazzy[g] <= MAX_FREE_VALUE and 0 <= humble[g] <= 99]
    for v in range(MAX_FREE_VALUE + 1):
        best_jazzy = min(abs(jazzy[g] - v) for g in usable)
        candidates = [g for g in usable if abs(jazzy[g] - v) == best_jazzy]
        best_humble = min(abs(humble[g] - v) for g in candidates)
        candidates = [g for g in candidates if abs(humble[g] - v) == best_humble]
        occupancy = free + v / 100.0 * (occupied - free)
        ideal = 255.0 * (occupancy if negate else 1.0 - occupancy)
        # the nearest, up to the inverse's rounding: an exact half (14/255, 88/255, v = 75: 185.5, computed as
        # 185.50000000000003) may go either way; of greys exactly as near, the lowest (np.argmin's first)
        best = min(abs(g - ideal) for g in candidates)
        g = int(free_greys[v])
        assert g in candidates and abs(g - ideal) <= best + 1e-9, (v, g, candidates, ideal)
        exact = [c for c in candidates if abs(c - ideal) == best]
        assert len(exact) == 1 or g == min(exact)


def test_scale_greys_of_wide_thresholds_give_every_value_exactly() -> None:
    _, free_greys = scale_greys(0.1, 0.9)
    jazzy, humble = _loaded(0.1, 0.9, False, "jazzy"), _loaded(0.1, 0.9, False, "humble")
    assert [jazzy[g] for g in free_greys] == list(range(MAX_FREE_VALUE + 1))
    assert all(0 <= humble[g] <= 99 for g in free_greys)


def test_scale_greys_refuse_thresholds_out_of_order() -> None:
    with pytest.raises(ValueError, match=r"^need 0 <= free_thresh < occupied_thresh <= 1"):
        scale_greys(0.7, 0.65)


@pytest.mark.parametrize("negate", [False, True])
def test_scale_greys_refuse_thresholds_no_grey_loads_as_lethal_in_both(negate: bool) -> None:
    # free_thresh just under 1: jazzy's float32 rounds it to 1, so its free test (applied last) takes every
    # grey, even the one at occupancy 1 that humble loads as 100: no grey is lethal in both versions
    jazzy, humble = _loaded(0.99999999, 1.0, negate, "jazzy"), _loaded(0.99999999, 1.0, negate, "humble")
    assert set(jazzy) == {0} and 100 in humble
    with pytest.raises(ValueError, match=r"^no grey loads as occupied and free in both Nav2 versions with "
                                         r"free_thresh=0\.99999999, occupied_thresh=1\.0$"):
        scale_greys(0.99999999, 1.0, negate)


@pytest.mark.parametrize(("p_free", "value"), [
    # rule: Nav2's value round(100 * (1 - p_free)) (halves up), capped at 98; NaN gives 0
    (1.0, 0), (0.75, 25), (0.5, 50), (0.25, 75), (0.625, 38), (0.375, 63), (0.0, 98), (0.01, 98),
    (0.02, 98), (0.03, 97), (np.nan, 0), (1.5, 0), (-0.5, 98)])
def test_free_values(p_free: float, value: int) -> None:
    got = _free_values(np.array([p_free], np.float32))
    assert got.tolist() == [value] and got.dtype == np.int64


@pytest.mark.parametrize("negate", [False, True])
def test_scale_image_greys_and_alpha(negate: bool) -> None:
    cells = np.array([[FREE, UNKNOWN, OCCUPIED]], np.int8)
    p_free = np.array([[0.5, np.nan, 0.0]], np.float32)
    image = map_server_image(TernaryGrid(GridGeometry(0, 0, 1, 3, 1), cells, p_free), mode="scale",
                             negate=negate, free_thresh=0.25, occupied_thresh=0.65)
    occupied_grey, free_greys = scale_greys(0.25, 0.65, negate)
    assert image.dtype == np.uint8 and image.shape == (1, 3, 4)
    # BGRA: grey in the three colour channels; unknown is transparent, with the unknown grey (negated: 50)
    assert image[0, :, 0].tolist() == [int(free_greys[50]), 50 if negate else 205, occupied_grey]
    assert (image[..., 0] == image[..., 1]).all() and (image[..., 0] == image[..., 2]).all()
    assert image[0, :, 3].tolist() == [255, 0, 255]


def test_write_pgm_writes_the_pgm_bytes(tmp_path) -> None:
    image = np.array([[0, 205], [254, 255]], np.uint8)
    assert write_pgm(tmp_path / "m.pgm", image, "hi") == tmp_path / "m.pgm"
    assert (tmp_path / "m.pgm").read_bytes() == pgm_bytes(image, "hi") == b"P5\n# hi\n2 2\n255\n\x00\xcd\xfe\xff"
    write_pgm(tmp_path / "n.pgm", image)
    assert (tmp_path / "n.pgm").read_bytes() == b"P5\n2 2\n255\n\x00\xcd\xfe\xff"


def test_write_map_npz_names_every_array(tmp_path) -> None:
    # rule (write_map_npz): p_free, ternary, frame_xy, origin (x, y), resolution; with counters, visit and occupied
    g = GridGeometry(-1.5, 2.5, 0.25, 2, 1)
    cells = np.array([[FREE, OCCUPIED]], np.int8)
    ternary = TernaryGrid(g, cells, np.array([[1.0, 0.0]], np.float32), np.array([[0.5, 0.75]]))
    path = write_map_npz(tmp_path / "m.npz", ternary)
    assert path == tmp_path / "m.npz"
    with np.load(path) as npz:
        assert sorted(npz.files) == ["frame_xy", "origin", "p_free", "resolution", "ternary"]
        assert npz["p_free"].tolist() == [[1.0, 0.0]] and npz["ternary"].tolist() == [[FREE, OCCUPIED]]
        assert npz["frame_xy"].tolist() == [[0.5, 0.75]] and npz["origin"].tolist() == [-1.5, 2.5]
        assert float(npz["resolution"]) == 0.25
    counters = CounterGrid(g, np.array([[3, 4]], np.int32), np.array([[0, 4]], np.int32), np.zeros((0, 2)))
    with np.load(write_map_npz(tmp_path / "c.npz", ternary, counters)) as npz:
        assert sorted(npz.files) == ["frame_xy", "occupied", "origin", "p_free", "resolution", "ternary", "visit"]
        assert npz["visit"].tolist() == [[3, 4]] and npz["occupied"].tolist() == [[0, 4]]


# -- thresholds ------------------------------------------------------------------------------------------
_SAFE = ("keep 0.004 <= free_thresh <= 0.196 < occupied_thresh <= 0.999 (strictly inside 1/255, 50/255 and 1, "
         "the occupancies of the greys 254, 205 and 0)")


@pytest.mark.parametrize(("mode", "given", "used"), [
    # rule (saver_thresholds): a threshold of 0 is Nav2's saver default, each on its own; others are kept
    ("trinary", (0.0, 0.0), TRINARY_DEFAULTS), ("scale", (0.0, 0.0), SCALE_DEFAULTS),
    ("raw", (0.0, 0.0), SCALE_DEFAULTS),
    ("trinary", (0.1, 0.0), (0.1, 0.65)), ("trinary", (0.0, 0.7), (0.196, 0.7)), ("scale", (0.0, 0.7), (0.25, 0.7)),
    ("scale", (0.3, 0.9), (0.3, 0.9))])
def test_saver_thresholds(mode: str, given: tuple, used: tuple) -> None:
    assert saver_thresholds(mode, *given) == used
    assert TRINARY_DEFAULTS == (0.196, 0.65) and SCALE_DEFAULTS == (0.25, 0.65)


@pytest.mark.parametrize(("free", "occupied", "ok"), [
    # rule: 0 <= free_thresh < occupied_thresh <= 1, both ends allowed
    (0.0, 1.0, True), (0.0, 0.5, True), (0.5, 1.0, True), (0.5, 0.5, False), (0.6, 0.5, False), (-0.25, 0.5, False),
    (0.25, 1.25, False)])
def test_scale_thresholds_order(free: float, occupied: float, ok: bool) -> None:
    if ok:
        check_scale_thresholds(free, occupied)
        return
    with pytest.raises(ValueError, match=rf"^need 0 <= free_thresh < occupied_thresh <= 1 on occupancy "
                                         rf"\(got free_thresh={free}, occupied_thresh={occupied}\)$"):
        check_scale_thresholds(free, occupied)


@pytest.mark.parametrize(("free", "occupied", "message"), [
    # rule: each of the greys 254 (occupancy 1/255), 205 (50/255) and 0 (1) loads back as itself in both
    # Nav2 versions (jazzy: free <=, occupied >=, float32; humble: free <, occupied >, float64)
    (0.004, 0.65, None), (0.196, 0.999, None), (0.1, 0.5, None),
    (0.0039, 0.65, "'free_thresh' 0.0039 is unsafe: the free grey 254 would load as unknown in Nav2 jazzy"),
    (0.001, 0.003, "'free_thresh' 0.001 is unsafe: the free grey 254 would load as occupied in Nav2 jazzy"),
    (0.25, 0.65, "'free_thresh' 0.25 is unsafe: the unknown grey 205 would load as free in Nav2 jazzy"),
    (0.1, 0.19, "'occupied_thresh' 0.19 is unsafe: the unknown grey 205 would load as occupied in Nav2 jazzy"),
    (0.196, 1.0, "'occupied_thresh' 1.0 is unsafe: the occupied grey 0 would load as unknown in Nav2 humble"),
    # the float32 just below 1/255 (the free grey's occupancy): in jazzy 254 loads as free, but the negated
    # grey 1 with negate 1 as unknown (x and 1 - x round differently in float32)
    (0.003921568393707275, 0.65, "'free_thresh' 0.003921568393707275 is unsafe: the free grey 254 would load as "
                                 "unknown in Nav2 jazzy (negate 1)"),
    (0.5, 0.5, "need 0 <= free_thresh < occupied_thresh <= 1")])
def test_trinary_thresholds(free: float, occupied: float, message: str | None) -> None:
    if message is None:
        check_trinary_thresholds(free, occupied)
        return
    end = re.escape(f"; {_SAFE}") if "unsafe" in message else r" on occupancy \(got .*\)"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}{end}$"):
        check_trinary_thresholds(free, occupied)


# -- images, PGM, YAML ------------------------------------------------------------------------------------


def _ternary() -> TernaryGrid:
    cells = np.array([[FREE, UNKNOWN], [OCCUPIED, FREE]], np.int8)
    return TernaryGrid(GridGeometry(0.5, -1.0, 0.05, 2, 2), cells, np.array([[1.0, np.nan], [0.0, 0.75]], np.float32))


def test_map_server_image_modes() -> None:
    t = _ternary()
    # row 0 = top (the map's last row); trinary greys 254 / 205 / 0, negated 1 / 50 / 255; raw: the value, unknown 255
    assert map_server_image(t).tolist() == [[0, 254], [254, 205]]
    assert map_server_image(t, negate=True).tolist() == [[255, 1], [1, 50]]
    assert map_server_image(t, mode="raw").tolist() == [[100, 25], [0, 255]]
    # scale: the default thresholds are 0.25 / 0.65
    assert map_server_image(t, mode="scale").tolist() == \
        map_server_image(t, mode="scale", free_thresh=0.25, occupied_thresh=0.65).tolist()
    with pytest.raises(ValueError, match=r"^unknown map_server mode 'tri' \(expected 'trinary', 'scale' or 'raw'\)$"):
        map_server_image(t, mode="tri")


@pytest.mark.parametrize("image", [np.zeros((2, 2), np.int16), np.zeros((2, 2, 1), np.uint8), np.zeros(2, np.uint8)])
def test_pgm_needs_a_2d_uint8_image(image: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"^PGM needs a 2-D uint8 image$"):
        pgm_bytes(image)


@pytest.mark.parametrize(("text", "scalar"), [
    # rule: plain when safe (letters, digits, _ . + -, not a YAML 1.1 number / bool / null), else double-quoted
    # with \" \\ escaped, printable ASCII (0x20..0x7e) as it is, others as \uXXXX (BMP) or \UXXXXXXXX
    ("map.pgm", "map.pgm"), ("a_b-c+1.png", "a_b-c+1.png"), ("1.5", '"1.5"'), ("yes", '"yes"'), ("null", '"null"'),
    ("~", '"~"'), ("-a", '"-a"'), ("", '""'), ("a b", '"a b"'), ('X "q" \\', '"X \\"q\\" \\\\"'), ("\x7f", '"\\u007f"'),
    ("\x1f", '"\\u001f"'), ("~\x7e", '"~~"'), ("é.pgm", '"\\u00e9.pgm"'), ("\uffff", '"\\uffff"'),
    ("\U00010000", '"\\U00010000"'), ("\U0001f600", '"\\U0001f600"')])
def test_yaml_string(text: str, scalar: str) -> None:
    import yaml

    assert yaml_string(text) == scalar
    assert yaml.safe_load(f"image: {scalar}") == {"image": text}


def test_map_server_yaml_defaults_and_every_key() -> None:
    g = GridGeometry(-1.5, -0.0, 0.05, 10, 10)
    assert map_server_yaml("m.pgm", g) == ("image: m.pgm\nmode: trinary\nresolution: 0.05\norigin: [-1.5, 0.0, 0.0]\n"
                                           "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    text = map_server_yaml("a b.png", g, mode="scale", negate=True, occupied_thresh=0.7, free_thresh=0.0,
                           yaw=0.25, comment="one\ntwo")
    assert text == ('# one\n# two\nimage: "a b.png"\nmode: scale\nresolution: 0.05\norigin: [-1.5, 0.0, 0.25]\n'
                    "negate: 1\noccupied_thresh: 0.7\nfree_thresh: 0.0\n")


def test_write_map_server_files_names_and_comments(tmp_path) -> None:
    t = _ternary()
    yaml_path, image_path = write_map_server(t, tmp_path / "new" / "map")
    assert (yaml_path, image_path) == (tmp_path / "new" / "map.yaml", tmp_path / "new" / "map.pgm")
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["map.pgm", "map.yaml"]
    assert not yaml_path.read_text().startswith("#")  # no comment by default
    assert image_path.read_bytes() == pgm_bytes(map_server_image(t), "cloudgrid map_server export")
    # .yml is kept; the comments go where they are asked to; 0 thresholds are the saver's, others kept
    yaml_path, image_path = write_map_server(t, tmp_path / "m.yml", comment="c", pgm_comment="", free_thresh=0.0,
                                             occupied_thresh=0.7)
    assert (yaml_path.name, image_path.name) == ("m.yml", "m.pgm")
    assert image_path.read_bytes() == pgm_bytes(map_server_image(t))
    assert yaml_path.read_text() == map_server_yaml("m.pgm", t.geometry, comment="c", free_thresh=0.196,
                                                    occupied_thresh=0.7)
    yaml_path, image_path = write_map_server(t, tmp_path / "s.yaml", mode="scale", pgm_comment="x")
    assert image_path.name == "s.png" and image_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "free_thresh: 0.196" in yaml_path.read_text() and "mode: scale" in yaml_path.read_text()


def test_write_map_server_refusals(tmp_path) -> None:
    t = _ternary()
    with pytest.raises(ValueError, match=r"^unknown map_server mode 'tri' \(expected 'trinary', 'scale' or 'raw'\)$"):
        write_map_server(t, tmp_path / "m", mode="tri")
    empty = TernaryGrid(GridGeometry(0, 0, 1, 0, 3), np.zeros((3, 0), np.int8), np.zeros((3, 0), np.float32))
    with pytest.raises(ValueError, match=r"^cannot write an empty map \(0 x 3 cells\): Nav2 cannot load it$"):
        write_map_server(empty, tmp_path / "m")
    with pytest.raises(ValueError, match="unknown grey 205 would load as free"):
        write_map_server(t, tmp_path / "m", free_thresh=0.25)
    with pytest.raises(ValueError, match=r"^need 0 <= free_thresh"):
        write_map_server(t, tmp_path / "m", mode="scale", free_thresh=0.7, occupied_thresh=0.6)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("width", "height", "upscale", "scale"), [
    # rule (export.png's upscale): 0 = enough pixels a cell for a ~1000 px image, 1000 // the longer side,
    # at least 1 and at most 16; any other value is the pixels a cell
    (2, 2, 0, 16), (62, 3, 0, 16), (63, 3, 0, 15), (3, 100, 0, 10), (1000, 1, 0, 1), (1001, 1, 0, 1),
    (2, 2, 3, 3), (1001, 1, 2, 2)])
def test_png_export_default_upscale(tmp_path, width: int, height: int, upscale: int, scale: int) -> None:
    import cv2

    from pipeline.stages.export import PngParams, run_png

    cells = np.full((height, width), FREE, np.int8)
    ternary = TernaryGrid(GridGeometry(0, 0, 1, width, height), cells, np.ones((height, width), np.float32))
    files = run_png({"ternary": ternary}, PngParams(path=str(tmp_path / "map.png"), upscale=upscale,
                                                    trajectory=False))
    assert cv2.imread(files["files"].paths["png"]).shape == (height * scale, width * scale, 3)

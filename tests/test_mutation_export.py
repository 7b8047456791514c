"""The scale-mode greys and values of the map_server export, pinned by their documented rules (issue 16).

``scale_greys`` is checked against a brute force over all 256 greys written as plain loops, with the
rule of its docstring: the occupied grey loads as 100 in both Nav2 versions; the grey of free value
``v`` loads under jazzy as the reachable value nearest ``v`` (0..98) and under humble as a free value
(0..99) nearest ``v``; among equals the grey nearest the continuous inverse of Nav2's scaling. Fast
direct tests, so that the mutation run (docs/mutation.md) stays short.
"""

from __future__ import annotations

import numpy as np
import pytest

from stages.io.map_pixels import map_server_occupancy
from stages.io.map_thresholds import MAX_FREE_VALUE, scale_greys
from stages.io.map_writer import _free_values, map_server_image, pgm_bytes, write_map_npz, write_pgm
from stages.model import FREE, OCCUPIED, UNKNOWN, CounterGrid, GridGeometry, TernaryGrid


def _loaded(free: float, occupied: float, negate: bool, nav2: str) -> list[int]:
    greys = np.arange(256, dtype=np.uint8)[None, :]
    return map_server_occupancy(greys, mode="scale", negate=negate, free_thresh=free, occupied_thresh=occupied,
                                nav2=nav2)[0].astype(int).tolist()


@pytest.mark.parametrize("negate", [False, True])
@pytest.mark.parametrize(("free", "occupied"), [(0.25, 0.65), (0.1, 0.9), (0.45, 0.5)])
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
        best = min(abs(g - ideal) for g in candidates)
        g = int(free_greys[v])
        assert g in candidates and abs(g - ideal) == best, (v, g, candidates, ideal)
        # the lowest of equally near greys (np.argmin's first)
        assert g == min(c for c in candidates if abs(c - ideal) == best)


def test_scale_greys_of_wide_thresholds_give_every_value_exactly() -> None:
    _, free_greys = scale_greys(0.1, 0.9)
    jazzy, humble = _loaded(0.1, 0.9, False, "jazzy"), _loaded(0.1, 0.9, False, "humble")
    assert [jazzy[g] for g in free_greys] == list(range(MAX_FREE_VALUE + 1))
    assert all(0 <= humble[g] <= 99 for g in free_greys)


def test_scale_greys_refuse_thresholds_out_of_order() -> None:
    with pytest.raises(ValueError, match=r"^need 0 <= free_thresh < occupied_thresh <= 1"):
        scale_greys(0.7, 0.65)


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

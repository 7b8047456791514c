"""The exhaustive one-pixel table: every grey × alpha × mode × negate × threshold pair, for each Nav2 version.

One 16 × 16 image holds the 256 greys; it is written without alpha (a PGM) and with each alpha of
:data:`ALPHAS` (a BGRA PNG). Every image is loaded under every mode, negate and threshold pair of
:data:`THRESHOLDS` by :func:`stages.io.map_reader.read_map_server` (the reader under test) and by
``tests/nav2_map_io.py`` (the judge, written separately from ``map_io.cpp``), for each Nav2 version. The
reader's classes must be the static layer's classes of the judge's values, and its ``p_free`` Nav2's value.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from stages.io.map_reader import read_map_server
from stages.model import FREE, OCCUPIED, UNKNOWN

ALPHAS = (None, 0, 1, 128, 254, 255)
# (free_thresh, occupied_thresh): the defaults, Nav2's pitfall, the extremes, exact pixel fractions
# (occupancies k/255 landing on a threshold), overlapping and equal thresholds
THRESHOLDS = ((0.196, 0.65), (0.25, 0.65), (0.0, 1.0), (0.1, 0.9), (0.9, 0.1), (50 / 255, 205 / 255),
              (1 / 255, 254 / 255), (0.4, 0.6), (102 / 255, 153 / 255), (0.5, 0.5))
MODES = ("trinary", "scale", "raw")
GREYS = np.arange(256, dtype=np.uint8).reshape(16, 16)


def _images(folder: Path) -> dict:
    paths = {}
    for alpha in ALPHAS:
        if alpha is None:
            path = folder / "g.pgm"
            assert cv2.imwrite(str(path), GREYS)
        else:
            path = folder / f"a{alpha}.png"
            assert cv2.imwrite(str(path), np.dstack([GREYS, GREYS, GREYS, np.full_like(GREYS, alpha)]))
        paths[alpha] = path
    return paths


def _classes(nav2, data: np.ndarray, version: str) -> np.ndarray:
    cls = nav2.static_layer_class(data, version)
    return np.where(cls == "unknown", UNKNOWN, np.where((cls == "lethal") | (cls == "inscribed"), OCCUPIED, FREE))


@pytest.mark.parametrize("version", ["jazzy", "humble"])
@pytest.mark.parametrize("mode", MODES)
def test_one_pixel_table(tmp_path, nav2, version, mode):
    images = _images(tmp_path)
    checked = undefined = 0
    for alpha, image in images.items():
        for negate in (0, 1):
            for free, occ in THRESHOLDS:
                yaml_path = tmp_path / "m.yaml"
                yaml_path.write_text(f"image: {image.name}\nresolution: 0.1\norigin: [0, 0, 0]\nmode: {mode}\n"
                                     f"negate: {negate}\nfree_thresh: {free!r}\noccupied_thresh: {occ!r}\n")
                case = (version, mode, alpha, negate, free, occ)
                try:
                    judge = nav2.load_map(yaml_path, version).data
                except ValueError:  # humble scale with free == occupied: undefined behaviour in C++
                    with pytest.raises(ValueError):
                        read_map_server(yaml_path, nav2=version)
                    undefined += 1
                    continue
                grid = read_map_server(yaml_path, nav2=version)
                assert np.array_equal(grid.cells, _classes(nav2, judge, version)), case
                values = np.where(np.isnan(grid.p_free), -1, np.rint(100 * (1 - grid.p_free.astype(np.float64))))
                assert np.array_equal(values, judge.astype(np.int64)), case
                checked += 1
    assert checked + undefined == len(ALPHAS) * 2 * len(THRESHOLDS)
    assert undefined == 0  # no grey lands exactly on the equal thresholds 0.5 / 0.5 (k/255 != 1/2)


def test_versions_differ_where_issue_15_says(tmp_path, nav2):
    """The table is not vacuous: the two versions disagree exactly on the cases the issue measured."""
    assert cv2.imwrite(str(tmp_path / "p.pgm"), np.array([[255, 128, 153]], np.uint8))
    for text, jazzy, humble in [("free_thresh: 0.0\noccupied_thresh: 0.65\n", 0, -1),  # pixel 255, free 0
                                ("free_thresh: 0.9\noccupied_thresh: 0.1\n", 0, 100)]:  # grey 128, overlap
        (tmp_path / "m.yaml").write_text(f"image: p.pgm\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\n{text}")
        cell = 0 if "0.0\n" in text else 1
        assert read_map_server(tmp_path / "m.yaml").p_free[0, cell] == (1.0 if jazzy == 0 else 0.0)
        assert nav2.load_map(tmp_path / "m.yaml").data[0, cell] == jazzy
        assert nav2.load_map(tmp_path / "m.yaml", "humble").data[0, cell] == humble
    (tmp_path / "m.yaml").write_text("image: p.pgm\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\nmode: scale\n"
                                     "free_thresh: 0.25\noccupied_thresh: 0.65\n")
    assert nav2.load_map(tmp_path / "m.yaml").data[0, 2] == 37  # grey 153: float32, half away from zero
    assert nav2.load_map(tmp_path / "m.yaml", "humble").data[0, 2] == 38

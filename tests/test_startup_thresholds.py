"""Issue 13 item 3: map_server's threshold check in plain Python gives what the NumPy loader gives.

``check_trinary_thresholds`` runs when a config is validated, so it loads each trinary grey with a
one-pixel loader written without NumPy (``_grey_loads_as``: float32 emulated by rounding). It must agree
with ``map_server_occupancy`` on every grey, both Nav2 versions, both ``negate``, at thresholds on and
next to the greys' occupancies (where float32 rounding decides).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from stages.io import map_pixels, map_thresholds
from stages.io.map_thresholds import _grey_loads_as, check_trinary_thresholds

GREYS = np.arange(256, dtype=np.uint8)


def _thresholds() -> list[float]:
    """Each grey's occupancy k/255 and the floats beside it (below and above), and a few others."""
    out = {0.0, 1.0, 0.196, 0.65, 0.25, 0.004, 0.999}
    for k in range(0, 256, 3):
        p = k / 255.0
        out |= {p, float(np.nextafter(p, 0.0)), float(np.nextafter(p, 1.0)),
                float(np.float32(p)), float(np.nextafter(np.float32(p), np.float32(1.0)))}
    return sorted(t for t in out if 0.0 <= t <= 1.0)


@pytest.mark.parametrize("nav2", map_pixels.NAV2_VERSIONS)
@pytest.mark.parametrize("negate", [False, True])
def test_one_grey_loader_is_map_server_occupancy(nav2, negate):
    thresholds = _thresholds()
    for t in thresholds:  # each threshold in each role; the other at its far end (then it decides nothing)
        near = sorted({min(255, max(0, c + d)) for c in (round(t * 255), 255 - round(t * 255)) for d in range(-2, 3)})
        for free, occupied in ((t, 1.0 + 1e-9), (-1e-9, t)):
            expected = map_server_occupancy_row(free, occupied, negate, nav2)
            got = [_grey_loads_as(g, negate=negate, nav2=nav2, free_thresh=free, occupied_thresh=occupied)
                   for g in near]
            assert got == [expected[g] for g in near], (free, occupied)
    rng = np.random.default_rng(0)
    for free, occupied in rng.choice(thresholds, size=(40, 2)):  # every grey; overlaps too (free is applied last)
        expected = map_server_occupancy_row(free, occupied, negate, nav2)
        assert [_grey_loads_as(int(g), negate=negate, nav2=nav2, free_thresh=float(free),
                               occupied_thresh=float(occupied)) for g in GREYS] == expected


def map_server_occupancy_row(free: float, occupied: float, negate: bool, nav2: str) -> list[int]:
    return map_pixels.map_server_occupancy(GREYS[None, :], mode="trinary", negate=negate, nav2=nav2,
                                           free_thresh=free, occupied_thresh=occupied)[0].tolist()


def test_the_version_list_is_map_pixels():
    assert map_thresholds._NAV2_VERSIONS == map_pixels.NAV2_VERSIONS


@pytest.mark.parametrize("free, occupied, message", [
    (0.196, 0.65, None), (0.004, 0.999, None),
    (0.25, 0.65, "'free_thresh' 0.25 is unsafe: the unknown grey 205 would load as free in Nav2 jazzy"),
    (0.196, 0.19, "need 0 <= free_thresh < occupied_thresh <= 1"),
    (0.196, 1.0, "'occupied_thresh' 1.0 is unsafe: the occupied grey 0 would load as unknown in Nav2 humble"),
    (0.003, 0.65, "'free_thresh' 0.003 is unsafe: the free grey 254 would load as unknown in Nav2 jazzy"),
    (0.196, 0.19607843137254902, "'occupied_thresh' 0.19607843137254902 is unsafe: the unknown grey 205 would "
                                 "load as occupied in Nav2 jazzy"),
])
def test_trinary_checks_as_before(free, occupied, message):
    if message is None:
        check_trinary_thresholds(free, occupied)
    else:
        with pytest.raises(ValueError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
            check_trinary_thresholds(free, occupied)


def test_checking_thresholds_loads_no_numpy():
    code = ("import sys\nfrom stages.io.map_thresholds import check_trinary_thresholds, saver_thresholds\n"
            "check_trinary_thresholds(*saver_thresholds('trinary', 0.0, 0.0))\nprint('numpy' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

"""The thresholds and greys of a map_server export, chosen so that every cell loads back as its class in Nav2.

Trinary mode writes map_saver's greys (free 254, unknown 205, occupied 0; inverted with ``negate``);
:func:`check_trinary_thresholds` accepts the thresholds only if each of them loads back as itself in
both Nav2 versions (``jazzy``'s float32 ``>=`` / ``<=`` and ``humble``'s float64 ``>`` / ``<``). Scale
mode writes, for each cell, a grey that Nav2's scaling maps back to the cell's value (the inverse of
``loadMapFromFile``'s scaling, :func:`scale_greys`). Nav2's saver reads a threshold of 0 as "the
default" (:func:`saver_thresholds`).
"""

from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

# NumPy (and map_pixels, which imports it) only in scale_greys: the threshold checks are plain Python, so
# that validating a config loads no NumPy (issue 13). tests/test_startup_thresholds.py checks that the
# one-grey loader below gives map_server_occupancy's values.

#: :data:`stages.io.map_pixels.NAV2_VERSIONS`
_NAV2_VERSIONS = ("jazzy", "humble")

FREE_GREY, UNKNOWN_GREY, OCCUPIED_GREY = 254, 205, 0  # map_saver's trinary values (negate 0)
#: (free_thresh, occupied_thresh) for a 0 threshold: what Nav2's saver writes in a trinary YAML
TRINARY_DEFAULTS = (0.196, 0.65)
#: (free_thresh, occupied_thresh) for a 0 threshold in scale mode: Nav2's ``checkSaveParameters`` defaults
SCALE_DEFAULTS = (0.25, 0.65)
#: the highest value a free cell is written with in scale mode (99 is Nav2's inscribed, 100 lethal)
MAX_FREE_VALUE = 98
_SAFE = ("keep 0.004 <= free_thresh <= 0.196 < occupied_thresh <= 0.999 (strictly inside 1/255, 50/255 "
         "and 1, the occupancies of the greys 254, 205 and 0)")


def saver_thresholds(mode: str, free_thresh: float, occupied_thresh: float) -> tuple[float, float]:
    """Replace a threshold of 0 by Nav2's saver default, as ``checkSaveParameters`` does.

    Parameters
    ----------
    mode : {"trinary", "scale"}
        The export mode.
    free_thresh, occupied_thresh : float
        The requested thresholds; 0 means "the default".

    Returns
    -------
    (float, float)
        ``(free_thresh, occupied_thresh)``: 0 became :data:`TRINARY_DEFAULTS` (trinary: the thresholds
        Nav2's saver writes for the fixed greys) or :data:`SCALE_DEFAULTS` (scale).

    Examples
    --------
    >>> saver_thresholds("trinary", 0.0, 0.0), saver_thresholds("scale", 0.0, 0.7)
    ((0.196, 0.65), (0.25, 0.7))
    """
    free_default, occupied_default = TRINARY_DEFAULTS if mode == "trinary" else SCALE_DEFAULTS
    return (free_thresh or free_default), (occupied_thresh or occupied_default)


def _f32(x: float) -> float:
    """``x`` rounded to float32 (an operation on float32 values done in float64 and then rounded this way
    gives the float32 result: float64 has more than twice float32's precision).
    """
    return struct.unpack("f", struct.pack("f", x))[0]


def _grey_loads_as(grey: int, *, negate: bool, nav2: str, free_thresh: float, occupied_thresh: float) -> int:
    """:func:`~stages.io.map_pixels.map_server_occupancy` of one grey pixel of a trinary map, in plain Python."""
    q = grey * 257.0  # 16-bit quanta
    if nav2 == "humble":
        shade = (q + q + q) / 3.0 / 65535.0
        occ = shade if negate else 1.0 - shade
        return 100 if occupied_thresh < occ else 0 if occ < free_thresh else -1
    c = _f32(q)  # GraphicsMagick's float32 luma, then /257 truncated, then Nav2's float32 tests
    y = _f32(_f32(_f32(_f32(0.299) * c) + _f32(_f32(0.587) * c)) + _f32(_f32(0.114) * c))
    grey8 = min(max(math.floor(y + 0.5), 0), 65535) // 257
    n = _f32(grey8 / 255.0)
    if not negate:
        n = _f32(1.0 - n)
    value = 100 if n >= _f32(occupied_thresh) else -1
    return 0 if n <= _f32(free_thresh) else value


def _check_order(free_thresh: float, occupied_thresh: float) -> None:
    if not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise ValueError(f"need 0 <= free_thresh < occupied_thresh <= 1 on occupancy "
                         f"(got free_thresh={free_thresh}, occupied_thresh={occupied_thresh})")


def check_trinary_thresholds(free_thresh: float, occupied_thresh: float) -> None:
    """Raise ValueError unless both Nav2 versions read the free / unknown / occupied greys back unchanged.

    Each grey (and its negated grey) is loaded as :func:`~stages.io.map_pixels.map_server_occupancy`
    under ``jazzy`` and ``humble``; unknown 205 must stay unknown, free 254 free, occupied 0 occupied.

    Parameters
    ----------
    free_thresh, occupied_thresh : float
        The map YAML's thresholds, occupancies in [0, 1].

    Raises
    ------
    ValueError
        One line naming the threshold at fault, the Nav2 version that misreads a grey, and the safe range.

    Examples
    --------
    >>> check_trinary_thresholds(0.196, 0.65)
    >>> check_trinary_thresholds(0.25, 0.65)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: 'free_thresh' 0.25 is unsafe: the unknown grey 205 would load as free in Nav2 jazzy; ...
    """
    _check_order(free_thresh, occupied_thresh)
    for nav2 in _NAV2_VERSIONS:
        for negate in (False, True):
            free, unknown, occupied = (
                _grey_loads_as(255 - g if negate else g, negate=negate, nav2=nav2, free_thresh=float(free_thresh),
                               occupied_thresh=float(occupied_thresh))
                for g in (FREE_GREY, UNKNOWN_GREY, OCCUPIED_GREY))
            how = f"in Nav2 {nav2}{' (negate 1)' if negate else ''}"
            if free != 0:
                raise ValueError(f"'free_thresh' {free_thresh} is unsafe: the free grey {FREE_GREY} would load as "
                                 f"{'unknown' if free == -1 else 'occupied'} {how}; {_SAFE}")
            if unknown == 0:
                raise ValueError(f"'free_thresh' {free_thresh} is unsafe: the unknown grey {UNKNOWN_GREY} would "
                                 f"load as free {how}; {_SAFE}")
            if unknown == 100:
                raise ValueError(f"'occupied_thresh' {occupied_thresh} is unsafe: the unknown grey {UNKNOWN_GREY} "
                                 f"would load as occupied {how}; {_SAFE}")
            if occupied != 100:
                raise ValueError(f"'occupied_thresh' {occupied_thresh} is unsafe: the occupied grey {OCCUPIED_GREY} "
                                 f"would load as unknown {how}; {_SAFE}")


def check_scale_thresholds(free_thresh: float, occupied_thresh: float) -> None:
    """Raise ValueError unless ``0 <= free_thresh < occupied_thresh <= 1`` (scale mode).

    Parameters
    ----------
    free_thresh, occupied_thresh : float
        The map YAML's thresholds.

    Examples
    --------
    The bounds 0 and 1 are allowed; equal thresholds are not:

    >>> check_scale_thresholds(0.0, 1.0)
    >>> check_scale_thresholds(0.5, 0.5)
    Traceback (most recent call last):
    ...
    ValueError: need 0 <= free_thresh < occupied_thresh <= 1 on occupancy (got free_thresh=0.5, occupied_thresh=0.5)
    """
    _check_order(free_thresh, occupied_thresh)


def scale_greys(free_thresh: float, occupied_thresh: float, negate: bool = False) -> tuple[int, np.ndarray]:
    """The greys a scale-mode export writes: one for occupied cells, one per free value 0..98.

    Each grey is chosen by loading all 256 greys under both Nav2 versions: the occupied grey loads as
    100 (lethal) in both; the grey of free value ``v`` loads under ``jazzy`` as the reachable value
    nearest ``v`` in 0..:data:`MAX_FREE_VALUE` (``v`` itself when some grey gives it), and under
    ``humble`` as a free value too (0..99, the nearest to ``v``); among equals, the grey nearest the
    continuous inverse of the scaling.

    Parameters
    ----------
    free_thresh, occupied_thresh : float
        The YAML's thresholds (``0 <= free < occupied <= 1``).
    negate : bool
        The YAML's ``negate``.

    Returns
    -------
    occupied_grey : int
    free_greys : (99,) uint8
        ``free_greys[v]`` is the grey written for a free cell of value ``v`` (``100 * (1 - p_free)``).

    Examples
    --------
    >>> occupied, free = scale_greys(0.25, 0.65)
    >>> occupied, int(free[0]), int(free[50])
    (0, 191, 140)
    """
    import numpy as np

    from .map_pixels import NAV2_VERSIONS, map_server_occupancy

    check_scale_thresholds(free_thresh, occupied_thresh)
    greys = np.arange(256, dtype=np.uint8)[None, :]
    loaded = {nav2: map_server_occupancy(greys, mode="scale", negate=negate, free_thresh=free_thresh,
                                         occupied_thresh=occupied_thresh, nav2=nav2)[0].astype(np.int64)
              for nav2 in NAV2_VERSIONS}
    jazzy, humble = loaded["jazzy"], loaded["humble"]
    lethal = np.nonzero((jazzy == 100) & (humble == 100))[0]
    ok = (jazzy >= 0) & (jazzy <= MAX_FREE_VALUE) & (humble >= 0) & (humble <= 99)
    if not lethal.size or not ok.any():
        raise ValueError(f"no grey loads as occupied and free in both Nav2 versions with free_thresh="
                         f"{free_thresh}, occupied_thresh={occupied_thresh}")
    occupied_grey = int(lethal[-1] if negate else lethal[0])
    targets = np.arange(MAX_FREE_VALUE + 1)[:, None]
    occupancy = free_thresh + targets / 100.0 * (occupied_thresh - free_thresh)  # the continuous inverse
    ideal = 255.0 * (occupancy if negate else 1.0 - occupancy)
    cost = (np.abs(jazzy[None, :] - targets) * 1e6 + np.abs(humble[None, :] - targets) * 1e3
            + np.abs(np.arange(256)[None, :] - ideal))
    cost[:, ~ok] = np.inf
    return occupied_grey, np.argmin(cost, axis=1).astype(np.uint8)

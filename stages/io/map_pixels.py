"""The pixels of a map_server image as Nav2's ``loadMapFromFile`` turns them into occupancy values.

Two versions of ``nav2_map_server/src/map_io.cpp`` are followed (see ``docs/nav2.md``):

- ``jazzy`` (the default; jazzy, kilted and rolling since Nav2 PR #5071): the image is made grey with
  GraphicsMagick (Rec. 601 luma on 16-bit quanta, then ``/ 257`` truncated to 8 bits), every test is in
  float32, ``occ >= occupied_thresh`` is occupied and ``occ <= free_thresh`` free (free applied last, so
  it wins where the thresholds overlap), scale values are rounded half away from zero, and any pixel
  with alpha < 255 is unknown, in every mode but raw;
- ``humble``: the channel mean in float64 (alpha averaged in, in trinary mode only), strict tests with
  occupied first, ``rint`` in scale mode, and only scale mode honours alpha.
"""

from __future__ import annotations

import numpy as np

#: the Nav2 versions whose loader :func:`map_server_occupancy` follows (the first is the default)
NAV2_VERSIONS = ("jazzy", "humble")
MAP_MODES = ("trinary", "scale", "raw")


def check_nav2_version(nav2: str) -> str:
    """Return ``nav2`` if it is one of :data:`NAV2_VERSIONS`; ValueError naming it otherwise.

    Parameters
    ----------
    nav2 : str
        ``"jazzy"`` or ``"humble"``.

    Returns
    -------
    str
        ``nav2``.

    Examples
    --------
    >>> check_nav2_version("humble")
    'humble'
    >>> check_nav2_version("iron")
    Traceback (most recent call last):
    ...
    ValueError: 'nav2' must be one of ('jazzy', 'humble') (got 'iron')
    """
    if nav2 not in NAV2_VERSIONS:
        raise ValueError(f"'nav2' must be one of {NAV2_VERSIONS} (got {nav2!r})")
    return nav2


def _quanta(image: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """16-bit quanta (GraphicsMagick Q16): ``(H, W, 3)`` RGB float64 and ``(H, W)`` alpha or None."""
    if image.dtype == np.uint8:
        q = image.astype(np.float64) * 257.0
    elif image.dtype == np.uint16:
        q = image.astype(np.float64)
    else:
        raise ValueError(f"unsupported image sample type {image.dtype} (expected 8 or 16 bit)")
    if q.ndim == 2:
        q = q[:, :, None]
    channels = q.shape[2]
    if channels in (1, 2):
        return q[:, :, :1].repeat(3, axis=2), (q[:, :, 1] if channels == 2 else None)
    if channels in (3, 4):  # OpenCV order: B, G, R (, A)
        return q[:, :, 2::-1], (q[:, :, 3] if channels == 4 else None)
    raise ValueError(f"unsupported image with {channels} channels")


def _grey8(rgb: np.ndarray) -> np.ndarray:
    """GraphicsMagick's grey: float32 Rec. 601 luma tables, ``floor(y + 0.5)``, then ``/ 257`` truncated."""
    r, g, b = (rgb[:, :, i].astype(np.float32) for i in range(3))
    y = (np.float32(0.299) * r + np.float32(0.587) * g) + np.float32(0.114) * b
    y16 = np.clip(np.floor(y.astype(np.float64) + 0.5), 0, 65535)
    return (y16 // 257).astype(np.int64)


def _round_half_away(x: np.ndarray) -> np.ndarray:
    return np.trunc(x.astype(np.float64) + np.copysign(0.5, x))


def _jazzy(image: np.ndarray, mode: str, negate: bool, free: float, occupied: float) -> np.ndarray:
    rgb, alpha = _quanta(image)
    grey = _grey8(rgb)
    if mode == "raw":
        return np.where(grey <= 100, grey, -1).astype(np.int8)
    n = grey.astype(np.float32) / np.float32(255.0)
    if not negate:
        n = np.float32(1.0) - n
    f32_free, f32_occ = np.float32(free), np.float32(occupied)
    out = np.full(n.shape, -1, np.int16)
    out[n >= f32_occ] = 100
    out[n <= f32_free] = 0
    if mode == "scale":
        between = (n > f32_free) & (n < f32_occ)
        if between.any():
            scaled = ((n - f32_free) / np.float32(occupied - free)) * np.float32(100.0)
            out[between] = _round_half_away(scaled[between]).astype(np.int16)
    if alpha is not None:
        out[alpha // 257 < 255] = -1
    return out.astype(np.int8)


def _humble(image: np.ndarray, mode: str, negate: bool, free: float, occupied: float) -> np.ndarray:
    rgb, alpha = _quanta(image)
    total, n = rgb.sum(axis=2), 3.0
    if mode == "trinary" and alpha is not None:  # the matte joins the mean in trinary mode only
        total, n = total + alpha, 4.0
    shade = total / n / 65535.0
    occ = shade if negate else 1.0 - shade
    if mode == "raw":
        p = _round_half_away(shade * 255.0)
        return np.where((p >= 0) & (p <= 100), p, -1).astype(np.int8)
    if mode == "trinary":
        return np.where(occupied < occ, 100, np.where(occ < free, 0, -1)).astype(np.int8)
    opaque = np.ones(occ.shape, bool) if alpha is None else alpha >= 65535
    out = np.full(occ.shape, -1, np.int16)
    is_occ = opaque & (occupied < occ)
    is_free = opaque & ~is_occ & (occ < free)
    middle = opaque & ~is_occ & ~is_free
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.rint((occ - free) / (occupied - free) * 100.0)
    if np.any(middle & ~np.isfinite(scaled)):
        raise ValueError("scale mode with free_thresh == occupied_thresh leaves some pixels undefined")
    out[middle] = scaled[middle].astype(np.int16)
    out[is_occ], out[is_free] = 100, 0
    return out.astype(np.int8)


def map_server_occupancy(image: np.ndarray, *, mode: str, negate: bool, free_thresh: float,
                         occupied_thresh: float, nav2: str = "jazzy") -> np.ndarray:
    """Compute the int8 ``nav_msgs/OccupancyGrid`` values map_io makes of an image (**row 0 = top**, as read).

    Parameters
    ----------
    image : (H, W) or (H, W, C) uint8 / uint16
        As decoded by OpenCV (BGR / BGRA channel order).
    mode : str
        One of ``trinary``, ``scale``, ``raw``.
    negate : bool
        The YAML's ``negate``: a pixel's occupancy is its shade (True) or one minus it (False).
    free_thresh, occupied_thresh : float
        The YAML's thresholds (occupancy, 0..1).
    nav2 : {"jazzy", "humble"}
        Which Nav2 loader to follow (module docstring).

    Returns
    -------
    (H, W) int8
        100 occupied, 0 free, -1 unknown; 1..99 in ``scale`` mode and 0..100 in ``raw`` mode.

    Examples
    --------
    >>> grey = np.array([[0, 205, 254, 255]], np.uint8)
    >>> map_server_occupancy(grey, mode="trinary", negate=False, free_thresh=0.0, occupied_thresh=0.65)
    array([[100,  -1,  -1,   0]], dtype=int8)
    >>> map_server_occupancy(grey, mode="trinary", negate=False, free_thresh=0.0, occupied_thresh=0.65,
    ...                      nav2="humble")
    array([[100,  -1,  -1,  -1]], dtype=int8)
    """
    check_nav2_version(nav2)
    if mode not in MAP_MODES:
        raise ValueError(f"unknown map mode {mode!r} (expected one of {MAP_MODES})")
    step = _jazzy if nav2 == "jazzy" else _humble
    return step(image, mode, bool(negate), float(free_thresh), float(occupied_thresh))


def occupancy_classes(values: np.ndarray, *, nav2: str = "jazzy") -> np.ndarray:
    """Class occupancy values as Nav2's static costmap layer does (``trinary_costmap: true``).

    -1 is unknown; 100 (``lethal_cost_threshold``) is lethal; 99 is *inscribed*
    (``inscribed_obstacle_cost_value``, rolling's static layer) under ``jazzy``, and an obstacle here
    too; every other value is free.

    Parameters
    ----------
    values : int array
        OccupancyGrid values (-1..100).
    nav2 : {"jazzy", "humble"}
        ``humble`` has no inscribed value: 99 is free.

    Returns
    -------
    int8 array
        ``stages.model`` FREE (0) / OCCUPIED (100) / UNKNOWN (-1).

    Examples
    --------
    >>> occupancy_classes(np.array([-1, 0, 98, 99, 100]))
    array([ -1,   0,   0, 100, 100], dtype=int8)
    >>> occupancy_classes(np.array([-1, 0, 98, 99, 100]), nav2="humble")
    array([ -1,   0,   0,   0, 100], dtype=int8)
    """
    check_nav2_version(nav2)
    values = np.asarray(values)
    cells = np.zeros(values.shape, np.int8)
    cells[values == -1] = -1
    cells[values >= 100] = 100
    if nav2 == "jazzy":
        cells[values == 99] = 100
    return cells

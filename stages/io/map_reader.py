"""Read a ROS map_server / Nav2 map (a YAML and the image it names) exactly as Nav2 loads it.

The YAML is checked as ``loadMapYaml`` checks it (:func:`~stages.io.map_yaml.read_map_yaml`), the pixels
become occupancy as in ``loadMapFromFile`` (:func:`map_server_occupancy`), both in ``nav2_map_server/src/map_io.cpp``;
:func:`read_map_server` puts them together into a :class:`~stages.model.TernaryGrid`.
:func:`read_map_trajectory` reads the trajectory that ``export.npz`` stores beside a map.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid
from .map_yaml import MAP_MODES, read_map_yaml


def _rgb_alpha(image: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Scale the samples to [0, 1]: ``(H, W, 3)`` colour (grey repeated) and ``(H, W)`` alpha or None."""
    if image.dtype == np.uint8:
        q = image.astype(np.float64) / 255.0
    elif image.dtype == np.uint16:
        q = image.astype(np.float64) / 65535.0
    else:
        raise ValueError(f"unsupported image sample type {image.dtype} (expected 8 or 16 bit)")
    if q.ndim == 2:
        q = q[:, :, None]
    channels = q.shape[2]
    if channels in (1, 2):
        return q[:, :, :1].repeat(3, axis=2), (q[:, :, 1] if channels == 2 else None)
    if channels in (3, 4):
        return q[:, :, :3], (q[:, :, 3] if channels == 4 else None)
    raise ValueError(f"unsupported image with {channels} channels")


def _scale_values(occ: np.ndarray, alpha: np.ndarray | None, free_thresh: float,
                  occupied_thresh: float) -> np.ndarray:
    """``scale`` mode: 100 / 0 beyond the thresholds, 1..99 between them, -1 where transparent."""
    opaque = np.ones(occ.shape, bool) if alpha is None else alpha >= 1.0
    out = np.full(occ.shape, -1, np.int16)
    occupied = opaque & (occupied_thresh < occ)
    free = opaque & ~occupied & (occ < free_thresh)
    middle = opaque & ~occupied & ~free
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
    if np.any(middle & ~np.isfinite(scaled)):
        raise ValueError("scale mode with free_thresh == occupied_thresh leaves some pixels undefined")
    out[middle] = scaled[middle].astype(np.int16)
    out[occupied], out[free] = 100, 0
    return out.astype(np.int8)


def _raw_values(shade: np.ndarray) -> np.ndarray:
    """``raw`` mode: the pixel value itself (``std::round`` of it), -1 outside 0..100."""
    v = shade * 255.0
    p = np.trunc(v) + np.where(np.abs(v - np.trunc(v)) >= 0.5, np.sign(v), 0.0)  # std::round
    return np.where((p >= 0) & (p <= 100), p, -1).astype(np.int8)


def map_server_occupancy(image: np.ndarray, *, mode: str, negate: bool, free_thresh: float,
                         occupied_thresh: float) -> np.ndarray:
    """Compute the int8 ``nav_msgs/OccupancyGrid`` values map_io makes of an image (**row 0 = top**, as read).

    Parameters
    ----------
    image : (H, W) or (H, W, C) uint8 / uint16
        As decoded by OpenCV (BGR / BGRA channel order; the mean does not depend on it).
    mode : str
        One of :data:`MAP_MODES`.
    negate : bool
        The YAML's ``negate``: a pixel's occupancy is its shade (True) or one minus it (False).
    free_thresh, occupied_thresh : float
        Occupancy (0..1) below which a pixel is free, above which it is occupied.

    Returns
    -------
    (H, W) int8
        100 occupied, 0 free, -1 unknown; 1..99 in ``scale`` mode and 0..100 in ``raw`` mode.

    Examples
    --------
    >>> grey = np.array([[0, 205, 254]], np.uint8)
    >>> map_server_occupancy(grey, mode="trinary", negate=False, free_thresh=0.196, occupied_thresh=0.65)
    array([[100,  -1,   0]], dtype=int8)
    """
    rgb, alpha = _rgb_alpha(image)
    total, n = rgb.sum(axis=2), 3.0
    if mode == "trinary" and alpha is not None:  # GraphicsMagick's matte joins the mean in trinary mode only
        total, n = total + alpha, 4.0
    shade = total / n
    occ = shade if negate else 1.0 - shade
    if mode == "trinary":
        return np.where(occupied_thresh < occ, 100, np.where(occ < free_thresh, 0, -1)).astype(np.int8)
    if mode == "scale":
        return _scale_values(occ, alpha, free_thresh, occupied_thresh)
    if mode == "raw":
        return _raw_values(shade)
    raise ValueError(f"unknown map mode {mode!r} (expected one of {MAP_MODES})")


def _read_values(yaml_path: str | Path, meta: dict) -> np.ndarray:
    """Read the occupancy values of the image a map YAML names (row 0 = top); errors name the file."""
    import cv2  # (lazy: importing stages.io stays light)

    image_path = Path(meta["image"])
    if not image_path.is_file():
        raise InputFileError(yaml_path, f"image {image_path.name!r} not found "
                                        f"(looked for {os.path.abspath(image_path)})")
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InputFileError(image_path, "cannot decode the map image (not a PGM/PNG/... OpenCV reads)")
    try:
        return map_server_occupancy(image, mode=meta["mode"], negate=meta["negate"],
                                    free_thresh=meta["free_thresh"], occupied_thresh=meta["occupied_thresh"])
    except ValueError as exc:
        raise InputFileError(image_path, str(exc)) from None


def _apply(transform: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return xy @ transform[:2, :2].T + transform[:2, 2]


def _unrotate(cells: np.ndarray, geometry: GridGeometry, yaw: float) -> tuple[np.ndarray, np.ndarray, GridGeometry]:
    """Resample a map rotated by ``yaw`` about its lower-left corner onto the lattice that covers it.

    Returns ``(cells, p_free, geometry)`` on the axis-aligned lattice.
    """
    from ..eval.resample import lattice_covering, resample_cells  # (stages.eval reads maps through here)

    ox, oy = geometry.origin_x, geometry.origin_y
    width, height = geometry.width, geometry.height
    c, s = math.cos(yaw), math.sin(yaw)
    rotate = np.array([[c, -s, ox - (c * ox - s * oy)], [s, c, oy - (s * ox + c * oy)], [0, 0, 1.0]])
    corners = np.array([[ox, oy], [ox + width * geometry.resolution, oy],
                        [ox, oy + height * geometry.resolution],
                        [ox + width * geometry.resolution, oy + height * geometry.resolution]])
    corners = _apply(rotate, corners)
    target = lattice_covering(corners.min(axis=0), corners.max(axis=0), geometry.resolution, anchor=(ox, oy))
    cells = resample_cells(cells, geometry, target, transform=rotate)
    p_free = np.where(cells == UNKNOWN, np.nan, np.where(cells == OCCUPIED, 0.0, 1.0)).astype(np.float32)
    return cells, p_free, target


def read_map_server(yaml_path: str | Path, *, frame_xy: np.ndarray | None = None) -> TernaryGrid:
    """Read a map_server YAML + image into a ternary map, exactly as Nav2 loads it.

    The YAML follows ``loadMapYaml`` (:func:`read_map_yaml`), the pixels ``loadMapFromFile``
    (:func:`map_server_occupancy`); rows are flipped so that row 0 is the bottom. The three classes are
    those of Nav2's static costmap layer (``trinary_costmap``): -1 unknown, 100 occupied, every other
    value (scale / raw modes) free. ``p_free`` is ``1 - value/100`` where known. A non-zero origin yaw is
    honoured by resampling the image onto the axis-aligned lattice that covers it.

    Parameters
    ----------
    yaml_path : str or Path
        The map YAML.
    frame_xy : (F, 2) float, optional
        The sensor trajectory to attach to the map (map units), e.g. :func:`read_map_trajectory`'s.

    Returns
    -------
    TernaryGrid
        The map; its geometry's resolution is in the YAML's units per cell.

    Raises
    ------
    InputFileError
        Naming the YAML (or the image) and what is wrong: a missing key, a missing or undecodable image.
    """
    meta = read_map_yaml(yaml_path)
    values = _read_values(yaml_path, meta)
    values = np.ascontiguousarray(values[::-1])  # map_io: data[w * (h - y - 1) + x]
    cells = np.full(values.shape, FREE, np.int8)
    cells[values == -1] = UNKNOWN
    cells[values == 100] = OCCUPIED
    p_free = np.where(values >= 0, 1.0 - values.astype(np.float32) / 100.0, np.nan).astype(np.float32)
    ox, oy, yaw = meta["origin"]
    height, width = cells.shape
    geometry = GridGeometry(float(ox), float(oy), float(meta["resolution"]), int(width), int(height))
    xy = np.zeros((0, 2)) if frame_xy is None else np.asarray(frame_xy, np.float64).reshape(-1, 2)
    if abs(yaw) > 1e-12:  # the image is rotated about its lower-left corner
        cells, p_free, geometry = _unrotate(cells, geometry, yaw)
    return TernaryGrid(geometry, cells, p_free, xy)


def map_trajectory_path(yaml_path: str | Path) -> Path:
    """Name the NPZ that holds a map's trajectory: ``<stem>.npz`` beside the YAML (it may not exist).

    Parameters
    ----------
    yaml_path : str or Path
        The map YAML (or the NPZ itself).

    Returns
    -------
    Path
        ``yaml_path`` with the suffix ``.npz``: ``out/room.yaml`` → ``out/room.npz``.
    """
    return Path(yaml_path).with_suffix(".npz")


def read_map_trajectory(yaml_path: str | Path) -> np.ndarray | None:
    """Read the trajectory ``frame_xy`` stored beside a map: ``<stem>.npz`` as ``export.npz`` writes it.

    Parameters
    ----------
    yaml_path : str or Path
        The map YAML (or the NPZ itself); the NPZ read is :func:`map_trajectory_path` of it.

    Returns
    -------
    (F, 2) float64 or None
        The sensor positions in the map plane (map units); None if there is no NPZ or it has no
        ``frame_xy``.

    Raises
    ------
    InputFileError
        Naming the NPZ, if it cannot be read or ``frame_xy`` is not (F, 2).
    """
    npz = map_trajectory_path(yaml_path)
    if not npz.is_file():
        return None
    try:
        with np.load(npz, allow_pickle=False) as data:
            if "frame_xy" not in data.files:
                return None
            xy = np.asarray(data["frame_xy"], np.float64)
    except (OSError, ValueError) as exc:
        raise InputFileError(npz, f"cannot read the map's NPZ: {exc}") from None
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise InputFileError(npz, f"'frame_xy' must be (F, 2), got {xy.shape}")
    return xy

"""``eval.*`` stages: compare a map with a reference, and score how navigable it is; ``load.map`` reads a
stored map_server map back.

Plain functions (no pipeline needed):

- :func:`read_map_server`: a map_server YAML + image → :class:`~stages.types.TernaryGrid`, read as Nav2's
  ``map_io`` reads it;
- :func:`resample_cells`, :func:`similarity_from_trajectories`, :func:`align_by_image`: put two maps on
  one lattice (same resolution and origin) in one frame;
- :func:`map_metrics`: completeness, accuracy, ratio of correct cells, occupied precision / recall / F1 /
  IoU and the symmetric ADNN of two maps on one lattice (``../shared/docs/reference.md`` §5);
- :func:`compare_maps` (all of the above) and :func:`overlay_image`;
- :func:`inflate_obstacles`, :func:`navigability`: plan between trajectory waypoints on a map.

Conventions: every transform is a 3 × 3 homogeneous matrix acting on map-plane points ``(x, y, 1)``, in the
maps' own units; "map → reference" takes a point of the evaluated map into the reference's frame.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml
from pydantic import computed_field

from pipeline.errors import InputFileError, StageError
from pipeline.fsutil import atomic_path
from pipeline.registry import InputPath, OutputPath, StageParams, param, stage

from .types import FREE, OCCUPIED, UNKNOWN, FileSet, GridGeometry, TernaryGrid


def trajectory_cells(geometry: GridGeometry, frame_xy: np.ndarray, *, samples_per_segment: int = 10) -> np.ndarray:
    """The distinct grid cells ``(ix, iy)`` the sensor path passes, sampling each segment between
    consecutive frames ``samples_per_segment`` times; cells outside the grid are dropped."""
    xy = np.asarray(frame_xy, np.float64)
    if len(xy) == 0:
        return np.zeros((0, 2), np.int64)
    if len(xy) == 1:
        path = xy
    else:
        t = np.arange(samples_per_segment) / samples_per_segment
        path = (xy[:-1, None, :] + t[None, :, None] * (xy[1:] - xy[:-1])[:, None, :]).reshape(-1, 2)
        path = np.vstack([path, xy[-1:]])
    cells = np.unique(geometry.cell_of(path), axis=0)
    return cells[geometry.inside(cells)]


def path_occupancy(cells: np.ndarray, geometry: GridGeometry, frame_xy: np.ndarray) -> dict:
    """How the driven path looks in a ternary map: its cells, and how many are occupied and free.

    A map the robot could follow its own trajectory in has no occupied cell on that path.
    """
    path = trajectory_cells(geometry, frame_xy)
    values = cells[path[:, 1], path[:, 0]]
    return {"path_cells": int(len(path)), "path_occupied": int((values == OCCUPIED).sum()),
            "path_free": int((values == FREE).sum())}


# --------------------------------------------------------------------------------------------------
# reading a map_server map as Nav2 does (nav2_map_server/src/map_io.cpp, loadMapYaml + loadMapFromFile)

_DOUBLE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\s*\Z")
_INT = re.compile(r"(?P<sign>[+-]?)(?:0[xX](?P<hex>[0-9a-fA-F]+)|(?P<oct>0[0-7]*)|(?P<dec>[1-9][0-9]*))\s*\Z")
_SPECIAL_DOUBLES = {".inf": math.inf, ".Inf": math.inf, ".INF": math.inf, "+.inf": math.inf, "+.Inf": math.inf,
                    "+.INF": math.inf, "-.inf": -math.inf, "-.Inf": -math.inf, "-.INF": -math.inf,
                    ".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan}
_BOOLS = {"y": True, "n": False, "yes": True, "no": False, "true": True, "false": False, "on": True, "off": False}
MAP_MODES = ("trinary", "scale", "raw")


def _scalar_text(node: yaml.Node | None, key: str) -> str:
    """yaml-cpp's view of a scalar: its text, whatever its quoting or tag; nulls and collections fail."""
    if node is None:
        raise ValueError(f"missing key '{key}'")
    if not isinstance(node, yaml.ScalarNode) or (node.style is None and node.tag == "tag:yaml.org,2002:null"
                                                 and node.value in ("", "~", "null", "Null", "NULL")):
        raise ValueError(f"'{key}' must be a scalar")
    return node.value


def _double(node: yaml.Node | None, key: str) -> float:
    text = _scalar_text(node, key)
    if _DOUBLE.match(text):
        value = float(text)
        if math.isinf(value):
            raise ValueError(f"'{key}' is out of range ({text!r})")
        return value
    if text in _SPECIAL_DOUBLES:
        return _SPECIAL_DOUBLES[text]
    raise ValueError(f"'{key}' must be a number (got {text!r})")


def _negate(node: yaml.Node | None) -> bool:
    text = _scalar_text(node, "negate")
    m = _INT.match(text)
    if m:  # yaml-cpp reads it as an int first (decimal, 0x hex or leading-0 octal), then != 0
        digits = m["hex"] or m["oct"] or m["dec"]
        return int(digits, 16 if m["hex"] else 8 if m["oct"] else 10) != 0
    if text.lower() in _BOOLS and (text.islower() or text.isupper() or text[1:].islower()):
        return _BOOLS[text.lower()]
    raise ValueError(f"'negate' must be 0/1 or a bool (got {text!r})")


def read_map_yaml(yaml_path: str | Path) -> dict:
    """The keys of a map_server YAML, checked as Nav2's ``loadMapYaml`` checks them.

    Returns ``image`` (resolved against the YAML's folder), ``resolution``, ``origin`` (x, y, yaw),
    ``free_thresh``, ``occupied_thresh``, ``mode`` and ``negate``. A malformed file raises
    :class:`~pipeline.errors.InputFileError` naming it. Unlike Nav2 (which checks nothing there), a
    resolution that is not a positive finite number is an error too: nothing can be measured on it.
    """
    path = Path(yaml_path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(path, "map YAML not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read the map YAML: {exc}") from None
    try:
        doc = next(iter(yaml.compose_all(text, Loader=yaml.SafeLoader)), None)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputFileError(path, f"invalid YAML: {getattr(exc, 'problem', None) or exc}",
                             mark.line + 1 if mark is not None else None) from None
    if not isinstance(doc, yaml.MappingNode):
        raise InputFileError(path, "a map YAML must be a mapping (image, resolution, origin, ...)")
    nodes: dict[str, tuple[yaml.Node, int]] = {}
    for k, v in doc.value:  # the first matching key wins, as in yaml-cpp
        if isinstance(k, yaml.ScalarNode) and k.value not in nodes:
            nodes[k.value] = (v, k.start_mark.line + 1)

    def get(key: str, convert):
        node, line = nodes.get(key, (None, None))
        try:
            return convert(node, key)
        except ValueError as exc:
            raise InputFileError(path, f"map_server key {exc}", line) from None

    image = get("image", _scalar_text)
    if not image:
        raise InputFileError(path, "'image' is empty", nodes["image"][1])
    resolution = get("resolution", _double)
    if not (math.isfinite(resolution) and resolution > 0):
        raise InputFileError(path, f"'resolution' must be a positive number (got {resolution})", nodes["resolution"][1])
    origin_node, origin_line = nodes.get("origin", (None, None))
    if not isinstance(origin_node, yaml.SequenceNode) or len(origin_node.value) != 3:
        raise InputFileError(path, "'origin' must be exactly 3 numbers [x, y, yaw]", origin_line)
    origin = [get("origin", lambda _n, _k, item=item: _double(item, "origin")) for item in origin_node.value]
    if not all(math.isfinite(v) for v in origin):
        raise InputFileError(path, f"'origin' must be finite (got {origin})", origin_line)
    free_thresh = get("free_thresh", _double)
    occupied_thresh = get("occupied_thresh", _double)
    mode = "trinary"
    if "mode" in nodes:
        mode = get("mode", _scalar_text).lower()
        if mode not in MAP_MODES:
            raise InputFileError(path, f"'mode' must be trinary, scale or raw (got {mode!r})", nodes["mode"][1])
    negate = get("negate", lambda n, _k: _negate(n))
    # POSIX dirname of the YAML path, as map_io does (an absolute image path is taken as it is)
    image_path = image if image.startswith("/") else os.path.join(os.path.dirname(str(path)) or ".", image)
    return {"image": image_path, "resolution": resolution, "origin": tuple(origin), "free_thresh": free_thresh,
            "occupied_thresh": occupied_thresh, "mode": mode, "negate": negate}


def map_server_occupancy(image: np.ndarray, *, mode: str, negate: bool, free_thresh: float,
                         occupied_thresh: float) -> np.ndarray:
    """The int8 ``nav_msgs/OccupancyGrid`` values map_io makes of an image (**row 0 = top**, as read).

    Parameters
    ----------
    image : (H, W) or (H, W, C) uint8 / uint16
        As decoded by OpenCV (BGR / BGRA channel order; the mean does not depend on it).

    Returns
    -------
    (H, W) int8
        100 occupied, 0 free, -1 unknown; 1..99 in ``scale`` mode and 0..100 in ``raw`` mode.
    """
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
        rgb, alpha = q[:, :, :1].repeat(3, axis=2), (q[:, :, 1] if channels == 2 else None)
    elif channels in (3, 4):
        rgb, alpha = q[:, :, :3], (q[:, :, 3] if channels == 4 else None)
    else:
        raise ValueError(f"unsupported image with {channels} channels")
    total, n = rgb.sum(axis=2), 3.0
    if mode == "trinary" and alpha is not None:  # GraphicsMagick's matte joins the mean in trinary mode only
        total, n = total + alpha, 4.0
    shade = total / n
    occ = shade if negate else 1.0 - shade
    if mode == "trinary":
        return np.where(occupied_thresh < occ, 100, np.where(occ < free_thresh, 0, -1)).astype(np.int8)
    if mode == "scale":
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
    if mode == "raw":
        v = shade * 255.0
        p = np.trunc(v) + np.where(np.abs(v - np.trunc(v)) >= 0.5, np.sign(v), 0.0)  # std::round
        return np.where((p >= 0) & (p <= 100), p, -1).astype(np.int8)
    raise ValueError(f"unknown map mode {mode!r} (expected one of {MAP_MODES})")


def read_map_server(yaml_path: str | Path, *, frame_xy: np.ndarray | None = None) -> TernaryGrid:
    """Read a map_server YAML + image into a ternary map, exactly as Nav2 loads it.

    The YAML follows ``loadMapYaml`` (:func:`read_map_yaml`), the pixels ``loadMapFromFile``
    (:func:`map_server_occupancy`); rows are flipped so that row 0 is the bottom. The three classes are
    those of Nav2's static costmap layer (``trinary_costmap``): -1 unknown, 100 occupied, every other
    value (scale / raw modes) free. ``p_free`` is ``1 - value/100`` where known. A non-zero origin yaw is
    honoured by resampling the image onto the axis-aligned lattice that covers it.

    Raises
    ------
    InputFileError
        Naming the YAML (or the image) and what is wrong: a missing key, a missing or undecodable image.
    """
    meta = read_map_yaml(yaml_path)
    image_path = Path(meta["image"])
    if not image_path.is_file():
        raise InputFileError(yaml_path, f"image {image_path.name!r} not found "
                                        f"(looked for {os.path.abspath(image_path)})")
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InputFileError(image_path, "cannot decode the map image (not a PGM/PNG/... OpenCV reads)")
    try:
        values = map_server_occupancy(image, mode=meta["mode"], negate=meta["negate"],
                                      free_thresh=meta["free_thresh"], occupied_thresh=meta["occupied_thresh"])
    except ValueError as exc:
        raise InputFileError(image_path, str(exc)) from None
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
        c, s = math.cos(yaw), math.sin(yaw)
        rotate = np.array([[c, -s, ox - (c * ox - s * oy)], [s, c, oy - (s * ox + c * oy)], [0, 0, 1.0]])
        corners = np.array([[ox, oy], [ox + width * geometry.resolution, oy],
                            [ox, oy + height * geometry.resolution],
                            [ox + width * geometry.resolution, oy + height * geometry.resolution]])
        corners = _apply(rotate, corners)
        target = lattice_covering(corners.min(axis=0), corners.max(axis=0), geometry.resolution,
                                  anchor=(ox, oy))
        cells = resample_cells(cells, geometry, target, transform=rotate)
        p_free = np.where(cells == UNKNOWN, np.nan, np.where(cells == OCCUPIED, 0.0, 1.0)).astype(np.float32)
        geometry = target
    return TernaryGrid(geometry, cells, p_free, xy)


def read_map_trajectory(yaml_path: str | Path) -> np.ndarray | None:
    """The trajectory ``frame_xy`` stored beside a map: ``<stem>.npz`` as ``export.npz`` writes it, or None."""
    npz = Path(yaml_path).with_suffix(".npz")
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


# --------------------------------------------------------------------------------------------------
# lattices and resampling

MAX_EVAL_CELLS = 60_000_000
_RANK = np.zeros(256, np.uint8)  # priority when several cells merge: occupied > free > unknown
_RANK[FREE], _RANK[OCCUPIED & 0xFF] = 1, 2
_FROM_RANK = np.array([UNKNOWN, FREE, OCCUPIED], np.int8)


def _apply(transform: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return xy @ transform[:2, :2].T + transform[:2, 2]


def _pixel_matrix(geometry: GridGeometry) -> np.ndarray:
    """Homogeneous map-plane point → continuous cell coordinates whose integers are cell centres."""
    r = geometry.resolution
    return np.array([[1 / r, 0, -geometry.origin_x / r - 0.5], [0, 1 / r, -geometry.origin_y / r - 0.5],
                     [0, 0, 1.0]])


def transform_scale(transform: np.ndarray) -> float:
    """The scale of a 2D similarity / affine (``sqrt |det A|``)."""
    return float(math.sqrt(abs(np.linalg.det(transform[:2, :2]))))


def lattice_covering(lo: np.ndarray, hi: np.ndarray, resolution: float, *, anchor: tuple[float, float] = (0.0, 0.0)
                     ) -> GridGeometry:
    """The smallest grid of cells ``resolution`` wide, on the lattice through ``anchor``, covering ``[lo, hi]``."""
    ax, ay = anchor
    kx0 = math.floor((lo[0] - ax) / resolution + 1e-9)
    ky0 = math.floor((lo[1] - ay) / resolution + 1e-9)
    kx1 = max(kx0 + 1, math.ceil((hi[0] - ax) / resolution - 1e-9))
    ky1 = max(ky0 + 1, math.ceil((hi[1] - ay) / resolution - 1e-9))
    width, height = kx1 - kx0, ky1 - ky0
    if width * height > MAX_EVAL_CELLS:
        raise ValueError(f"the common lattice would be {width} x {height} cells at resolution {resolution:g} "
                         f"(max {MAX_EVAL_CELLS:.3g}): the maps are far apart or of very different units")
    return GridGeometry(ax + kx0 * resolution, ay + ky0 * resolution, float(resolution), int(width), int(height))


def known_bounds(cells: np.ndarray, geometry: GridGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Map-plane corners ``(lo, hi)`` of the box of the known cells (ValueError if there are none)."""
    iy, ix = np.nonzero(cells != UNKNOWN)
    if ix.size == 0:
        raise ValueError("no known cells")
    r = geometry.resolution
    lo = np.array([geometry.origin_x + ix.min() * r, geometry.origin_y + iy.min() * r])
    hi = np.array([geometry.origin_x + (ix.max() + 1) * r, geometry.origin_y + (iy.max() + 1) * r])
    return lo, hi


def resample_cells(cells: np.ndarray, geometry: GridGeometry, target: GridGeometry, *,
                   transform: np.ndarray | None = None) -> np.ndarray:
    """Resample a ternary map onto another lattice, optionally through a 2D similarity / affine.

    Each target cell takes the class of the source cell under its centre (nearest neighbour). When the
    target cells are larger than the (transformed) source cells, a target cell also takes the strongest
    class of the source cells whose centres fall in it, in the order occupied > free > unknown, so that
    a one-cell wall survives down-sampling.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN on ``geometry``.
    geometry, target : GridGeometry
        Source and target lattices (any resolutions and origins).
    transform : (3, 3) float, optional
        Source map-plane point → target map-plane point (identity when None), units of each map.

    Returns
    -------
    (target.height, target.width) int8
        Cells outside the source are UNKNOWN.
    """
    transform = np.eye(3) if transform is None else np.asarray(transform, np.float64)
    rank = _RANK[cells.view(np.uint8)]
    # target cell coordinates → source cell coordinates, for warpAffine's inverse map
    to_source = _pixel_matrix(geometry) @ np.linalg.inv(transform) @ np.linalg.inv(_pixel_matrix(target))
    out = cv2.warpAffine(rank, to_source[:2], (target.width, target.height),
                         flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)
    if geometry.resolution * transform_scale(transform) < target.resolution * (1 - 1e-9):
        for value in (1, 2):  # free first, then occupied over it
            iy, ix = np.nonzero(rank == value)
            if ix.size == 0:
                continue
            centres = geometry.cell_centres(np.stack([ix, iy], axis=1))
            tc = target.cell_of(_apply(transform, centres))
            keep = target.inside(tc)
            tx, ty = tc[keep, 0], tc[keep, 1]
            out[ty, tx] = np.maximum(out[ty, tx], value)
    return _FROM_RANK[out]


# --------------------------------------------------------------------------------------------------
# alignment


def similarity_from_trajectories(map_xy: np.ndarray, ref_xy: np.ndarray, *, estimate_scale: bool = True
                                 ) -> tuple[np.ndarray, dict]:
    """The 2D similarity map → reference from two trajectories matched frame by frame (Umeyama).

    Parameters
    ----------
    map_xy, ref_xy : (F, 2) float
        Sensor positions of the same F frames, in the map's and in the reference's frame and units.
    estimate_scale : bool
        Estimate the scale (a monocular map); False: a rigid transform.

    Returns
    -------
    transform : (3, 3) float64
    report : dict
        ``scale``, ``rotation_deg``, ``translation`` and ``rmse`` (reference units) of the fit.
    """
    from .transform import umeyama

    a, b = np.asarray(map_xy, np.float64), np.asarray(ref_xy, np.float64)
    if len(a) == 0 or len(b) == 0:
        raise ValueError("similarity alignment needs both maps' trajectories (frame_xy), and "
                         f"{'the map' if len(a) == 0 else 'the reference'} carries none")
    if a.shape != b.shape:
        raise ValueError(f"similarity alignment matches the trajectories frame by frame, but the map has "
                         f"{len(a)} frames and the reference {len(b)}: build both from the same frames, or "
                         "align the cloud with transform.align_trajectory (by timestamp) and compare with "
                         "align none")
    scale, rotation, translation = umeyama(a, b, with_scale=estimate_scale)
    transform = np.eye(3)
    transform[:2, :2] = scale * rotation
    transform[:2, 2] = translation
    rmse = float(np.sqrt(np.mean(np.sum((_apply(transform, a) - b) ** 2, axis=1))))
    return transform, {"scale": scale, "rotation_deg": float(np.degrees(np.arctan2(rotation[1, 0], rotation[0, 0]))),
                       "translation": [float(translation[0]), float(translation[1])], "rmse": rmse}


def _structure_image(cells: np.ndarray) -> np.ndarray:
    """What image alignment matches: the occupied cells, as float32."""
    return (cells == OCCUPIED).astype(np.float32)


def _ecc(template: np.ndarray, image: np.ndarray, warp: np.ndarray, motion: int, iterations: int,
         sigma: float) -> tuple[float, np.ndarray] | None:
    t = cv2.GaussianBlur(template, (0, 0), sigma)
    i = cv2.GaussianBlur(image, (0, 0), sigma)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-5)
    try:
        score, warp = cv2.findTransformECC(t, i, warp.astype(np.float32), motion, criteria, None, 1)
    except cv2.error:
        return None
    return float(score), warp


def _quarter_turn_matrix(shape: tuple[int, int], quarter: int) -> np.ndarray:
    """Pixel ``(x, y)`` of an image → its pixel in ``np.rot90(image, quarter)`` (3 × 3)."""
    q, (h, w) = np.eye(3), shape
    for _ in range(quarter % 4):  # one turn: x' = y, y' = w - 1 - x, and the width becomes the height
        q = np.array([[0, 1, 0], [-1, 0, w - 1], [0, 0, 1.0]]) @ q
        h, w = w, h
    return q


def _ecc_turned(template: np.ndarray, image: np.ndarray, warp: np.ndarray, quarter: int, motion: int,
                iterations: int, sigma: float) -> tuple[float, np.ndarray] | None:
    """:func:`_ecc` on ``image`` turned by ``quarter`` × 90° first (exactly, ``np.rot90``), ``warp`` in and
    out in the unturned image's pixels. OpenCV's Euclidean ECC recovers its angle with ``asin``, so it
    only converges for rotations within ±90°: the quarter turns bring the rest within ±45°."""
    q = _quarter_turn_matrix(image.shape, quarter)
    turned_warp = (q @ np.vstack([warp, [0, 0, 1]]))[:2]
    found = _ecc(template, np.ascontiguousarray(np.rot90(image, quarter)), turned_warp, motion, iterations, sigma)
    if found is None:
        return None
    return found[0], (np.linalg.inv(q) @ np.vstack([found[1].astype(np.float64), [0, 0, 1]]))[:2]


def align_by_image(map_grid: TernaryGrid, reference: TernaryGrid, *, resolution: float | None = None,
                   motion: Literal["euclidean", "affine"] = "euclidean", angle_step_deg: float = 10.0,
                   min_score: float = 0.2) -> tuple[np.ndarray, dict]:
    """The transform map → reference that best overlays their occupied cells (OpenCV ECC).

    Both maps are resampled to ``resolution`` (default: the coarser of the two) on their own lattices.
    ECC (``cv2.findTransformECC``) is a local method, so it starts from rotations every
    ``angle_step_deg`` about the occupied cells' centroids on an image of at most ~160 cells, keeps the
    start of highest correlation, and refines it level by level up to full resolution. The maps must
    share their units (a metric map and a metric reference); ``affine`` also absorbs a moderate scale.

    Returns
    -------
    transform : (3, 3) float64
        Map-plane point of the map → map-plane point of the reference.
    report : dict
        ``score`` (the enhanced correlation coefficient, 1 = identical), ``scale``, ``rotation_deg``,
        ``translation``.
    """
    res = resolution or max(map_grid.geometry.resolution, reference.geometry.resolution)
    grids = []
    for grid in (map_grid, reference):
        g = grid.geometry
        lo, hi = known_bounds(grid.cells, g)
        lattice = lattice_covering(lo - 4 * res, hi + 4 * res, res, anchor=(g.origin_x, g.origin_y))
        grids.append((lattice, _structure_image(resample_cells(grid.cells, g, lattice))))
    (map_lattice, map_img), (ref_lattice, ref_img) = grids
    if map_img.sum() < 3 or ref_img.sum() < 3:
        raise ValueError("image alignment needs occupied cells in both maps (one has fewer than 3)")
    motion_type = {"euclidean": cv2.MOTION_EUCLIDEAN, "affine": cv2.MOTION_AFFINE}[motion]
    levels = max(0, math.ceil(math.log2(max(*map_img.shape, *ref_img.shape) / 160)))

    def pyramid(img: np.ndarray) -> list[np.ndarray]:
        out = [img]
        for _ in range(levels):
            out.append(cv2.resize(out[-1], ((out[-1].shape[1] + 1) // 2, (out[-1].shape[0] + 1) // 2),
                                  interpolation=cv2.INTER_AREA))
        return out

    map_pyr, ref_pyr = pyramid(map_img), pyramid(ref_img)

    def centroid(img: np.ndarray) -> np.ndarray:
        iy, ix = np.nonzero(img > 0)
        w = img[iy, ix]
        return np.array([np.average(ix, weights=w), np.average(iy, weights=w)])

    c_map, c_ref = centroid(map_pyr[-1]), centroid(ref_pyr[-1])
    best: tuple[float, np.ndarray, int] | None = None
    for angle in np.arange(0.0, 360.0, angle_step_deg):
        c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
        rot = np.array([[c, -s], [s, c]])
        warp = np.hstack([rot, (c_map - rot @ c_ref)[:, None]])  # reference pixel → map pixel
        quarter = int(round(angle / 90.0)) % 4
        found = _ecc_turned(ref_pyr[-1], map_pyr[-1], warp, quarter, cv2.MOTION_EUCLIDEAN, 60, 2.0)
        if found is not None and (best is None or found[0] > best[0]):
            best = (*found, quarter)
    if best is None:
        raise ValueError("image alignment failed: ECC converged from no starting rotation")
    score, warp, quarter = best
    for level in range(levels - 1, -1, -1):
        warp = warp.copy()
        warp[:, 2] = (warp[:, 2] + 0.5) * 2 - 0.5  # cell centres of the finer level
        found = _ecc_turned(ref_pyr[level], map_pyr[level], warp, quarter,
                            motion_type if level == 0 else cv2.MOTION_EUCLIDEAN, 100, 1.5 if level else 1.0)
        if found is not None:
            score, warp = found
    if motion_type != cv2.MOTION_EUCLIDEAN and levels == 0:
        found = _ecc_turned(ref_pyr[0], map_pyr[0], warp, quarter, motion_type, 100, 1.0)
        if found is not None:
            score, warp = found
    if score < min_score:
        raise ValueError(f"image alignment failed: the best overlay correlates only {score:.2f} "
                         f"(< {min_score}); the maps share too little structure")
    w3 = np.vstack([warp.astype(np.float64), [0, 0, 1]])
    ref_to_map = np.linalg.inv(_pixel_matrix(map_lattice)) @ w3 @ _pixel_matrix(ref_lattice)
    transform = np.linalg.inv(ref_to_map)
    a = transform[:2, :2]
    return transform, {"score": score, "scale": transform_scale(transform),
                       "rotation_deg": float(np.degrees(math.atan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1]))),
                       "translation": [float(transform[0, 2]), float(transform[1, 2])]}


# --------------------------------------------------------------------------------------------------
# metrics


def _mean_distance(from_mask: np.ndarray, to_mask: np.ndarray, resolution: float) -> float:
    """Mean distance (units) from each cell of ``from_mask`` to the nearest cell of ``to_mask``."""
    if not from_mask.any() or not to_mask.any():
        return math.nan
    distance = cv2.distanceTransform(np.where(to_mask, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return float(distance[from_mask].mean() * resolution)


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b else math.nan


def map_metrics(map_cells: np.ndarray, ref_cells: np.ndarray, resolution: float) -> dict:
    """Map-quality metrics of ``map_cells`` against ``ref_cells`` on one lattice (reference.md §5).

    The cells scored are those the reference knows (free or occupied): a reference that knows every
    cell (a floor plan) makes these the source systems' definitions exactly.

    Parameters
    ----------
    map_cells, ref_cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN, on the same cells.
    resolution : float
        Cell size, units per cell (distances are reported in these units: metres for metric maps).

    Returns
    -------
    dict
        - ``completeness``: reference-known cells the map knows / reference-known cells (ORB system);
        - ``accuracy``: of those, the cells of the same class / the cells both know (ORB system);
        - ``ratio_correct``: reference-known cells of the same class in the map / reference-known cells
          (Kinect system; an unknown map cell counts as wrong, so it equals completeness × accuracy);
        - ``precision``, ``recall``, ``f1``, ``iou`` of the occupied cells: TP = occupied in both,
          FP = occupied in the map and free in the reference, FN = occupied in the reference and not in the
          map (free or unknown); IoU = TP / (TP + FP + FN);
        - ``adnn_map_to_ref`` (from each occupied map cell the reference knows to the nearest occupied
          reference cell), ``adnn_ref_to_map`` (the other way), and ``adnn``, their mean (units; the
          symmetric average distance to the nearest neighbour, via ``cv2.distanceTransform``);
        - the cell counts behind them. Undefined ratios (a zero denominator) are NaN.
    """
    if map_cells.shape != ref_cells.shape:
        raise ValueError(f"the maps must be on one lattice (shapes {map_cells.shape} and {ref_cells.shape})")
    ref_known = ref_cells != UNKNOWN
    map_known = map_cells != UNKNOWN
    both = ref_known & map_known
    same = both & (map_cells == ref_cells)
    map_occ, ref_occ = map_cells == OCCUPIED, ref_cells == OCCUPIED
    tp = int((map_occ & ref_occ).sum())
    fp = int((map_occ & (ref_cells == FREE)).sum())
    fn = int((ref_occ & ~map_occ).sum())
    n_ref, n_both, n_same = int(ref_known.sum()), int(both.sum()), int(same.sum())
    precision, recall = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
    f1 = _ratio(2 * precision * recall, precision + recall) if tp else (0.0 if tp + fp + fn else math.nan)
    a = _mean_distance(map_occ & ref_known, ref_occ, resolution)
    b = _mean_distance(ref_occ, map_occ, resolution)
    return {"completeness": _ratio(n_both, n_ref), "accuracy": _ratio(n_same, n_both),
            "ratio_correct": _ratio(n_same, n_ref), "precision": precision, "recall": recall, "f1": f1,
            "iou": _ratio(tp, tp + fp + fn), "adnn": (a + b) / 2, "adnn_map_to_ref": a, "adnn_ref_to_map": b,
            "ref_known_cells": n_ref, "map_known_cells": int(map_known.sum()), "both_known_cells": n_both,
            "correct_cells": n_same, "true_positive": tp, "false_positive": fp, "false_negative": fn}


@dataclass(frozen=True)
class Comparison:
    """Two maps on one lattice of the reference's frame, the transform that put them there, and the scores.

    Attributes
    ----------
    geometry : GridGeometry
        The common lattice (reference frame, evaluation resolution).
    map_cells, ref_cells : (H, W) int8
    transform : (3, 3) float64
        Map → reference.
    metrics : dict
        :func:`map_metrics`, plus ``overlap`` (share of the map's known cells the reference knows).
    alignment : dict
        ``method`` and what it found (``scale``, ``rotation_deg``, ``translation``, ``rmse`` / ``score``).
    """

    geometry: GridGeometry
    map_cells: np.ndarray
    ref_cells: np.ndarray
    transform: np.ndarray
    metrics: dict
    alignment: dict = field(default_factory=dict)


def compare_maps(map_grid: TernaryGrid, reference: TernaryGrid, *,
                 align: Literal["none", "similarity", "image"] = "none", resolution: float | None = None,
                 image_motion: Literal["euclidean", "affine"] = "euclidean", estimate_scale: bool = True
                 ) -> Comparison:
    """Align ``map_grid`` to ``reference``, resample both onto one lattice and score the map.

    Parameters
    ----------
    align : {"none", "similarity", "image"}
        ``none``: the maps share their frame (same poses, e.g. a map and its ground truth);
        ``similarity``: Umeyama on the two maps' trajectories, frame by frame (``frame_xy``; monocular
        scale); ``image``: :func:`align_by_image` on the occupied cells.
    resolution : float, optional
        Cell size of the common lattice, reference units; default the coarser of the reference's and
        the (aligned) map's.

    Raises
    ------
    ValueError
        An empty map or reference (no known cell), trajectories that cannot be matched, a failed image
        alignment, or maps that do not overlap once aligned (with ``align="none"``: not one frame).
    """
    for name, grid in (("the map", map_grid), ("the reference", reference)):
        if not (grid.cells != UNKNOWN).any():
            raise ValueError(f"{name} has no known cells (every cell is unknown): nothing to compare")
    if align == "none":
        transform, alignment = np.eye(3), {}
    elif align == "similarity":
        transform, alignment = similarity_from_trajectories(map_grid.frame_xy, reference.frame_xy,
                                                            estimate_scale=estimate_scale)
    elif align == "image":
        transform, alignment = align_by_image(map_grid, reference, resolution=resolution, motion=image_motion)
    else:
        raise ValueError(f"unknown alignment {align!r} (expected 'none', 'similarity' or 'image')")
    alignment = {"method": align, **alignment}
    mg, rg = map_grid.geometry, reference.geometry
    res = resolution or max(rg.resolution, mg.resolution * transform_scale(transform))
    map_lo, map_hi = known_bounds(map_grid.cells, mg)
    corners = _apply(transform, np.array([map_lo, [map_hi[0], map_lo[1]], [map_lo[0], map_hi[1]], map_hi]))
    ref_lo, ref_hi = known_bounds(reference.cells, rg)
    lattice = lattice_covering(np.minimum(corners.min(axis=0), ref_lo), np.maximum(corners.max(axis=0), ref_hi),
                               res, anchor=(rg.origin_x, rg.origin_y))
    map_cells = resample_cells(map_grid.cells, mg, lattice, transform=transform)
    ref_cells = resample_cells(reference.cells, rg, lattice)
    map_known = map_cells != UNKNOWN
    overlap = int((map_known & (ref_cells != UNKNOWN)).sum())
    if overlap == 0:
        box = (f"the map's known cells span x [{corners[:, 0].min():.4g}, {corners[:, 0].max():.4g}], "
               f"y [{corners[:, 1].min():.4g}, {corners[:, 1].max():.4g}]; the reference's x "
               f"[{ref_lo[0]:.4g}, {ref_hi[0]:.4g}], y [{ref_lo[1]:.4g}, {ref_hi[1]:.4g}]")
        if align == "none":
            raise ValueError(f"the maps do not overlap, so they are not in one frame ({box}); "
                             "align them with 'similarity' (matched trajectories) or 'image'")
        raise ValueError(f"the aligned maps do not overlap ({box})")
    metrics = map_metrics(map_cells, ref_cells, res)
    metrics["overlap"] = overlap / int(map_known.sum())
    return Comparison(lattice, map_cells, ref_cells, transform, metrics, alignment)


# BGR colours of the comparison overlay
OVERLAY_COLOURS = {
    "agree_free": (255, 255, 255),      # both free
    "agree_occupied": (0, 0, 0),        # both occupied
    "missed": (40, 40, 220),            # occupied in the reference, not in the map (red)
    "extra": (220, 120, 20),            # occupied in the map, free in the reference (blue)
    "unknown": (80, 190, 240),          # free in the reference, unknown in the map (amber)
    "outside": (205, 205, 205),         # the reference does not know the cell (grey)
    "outside_occupied": (235, 200, 170),  # occupied in the map where the reference knows nothing
}


def overlay_image(comparison: Comparison, *, upscale: int = 1) -> np.ndarray:
    """A BGR picture (row 0 = top) of where the map agrees with the reference, in four colours.

    **agree** (white where both are free, black where both are occupied), **missed** (red: an obstacle of
    the reference the map lacks), **extra** (blue: an obstacle of the map where the reference is free),
    **unknown** (amber: the reference knows the cell, the map does not). Cells the reference does not know
    are grey; an obstacle of the map there is a pale blue.
    """
    m, r = comparison.map_cells, comparison.ref_cells
    img = np.empty((*m.shape, 3), np.uint8)
    img[:] = OVERLAY_COLOURS["outside"]
    ref_known = r != UNKNOWN
    img[(r == FREE) & (m == FREE)] = OVERLAY_COLOURS["agree_free"]
    img[(r == OCCUPIED) & (m == OCCUPIED)] = OVERLAY_COLOURS["agree_occupied"]
    img[(r == OCCUPIED) & (m != OCCUPIED)] = OVERLAY_COLOURS["missed"]
    img[(r == FREE) & (m == OCCUPIED)] = OVERLAY_COLOURS["extra"]
    img[ref_known & (m == UNKNOWN) & (r == FREE)] = OVERLAY_COLOURS["unknown"]
    img[~ref_known & (m == OCCUPIED)] = OVERLAY_COLOURS["outside_occupied"]
    img = np.ascontiguousarray(img[::-1])
    if upscale > 1:
        img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    return img


def _auto_upscale(geometry: GridGeometry) -> int:
    return max(1, min(16, 1000 // max(geometry.width, geometry.height)))


def _json_value(v):
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_value(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    return v


def comparison_record(comparison: Comparison, **about: object) -> dict:
    """What the metrics JSON holds: the metrics, the alignment, the lattice and anything in ``about``."""
    g = comparison.geometry
    return _json_value({
        **about,
        "metrics": comparison.metrics,
        "alignment": {**comparison.alignment, "matrix": comparison.transform.tolist()},
        "lattice": {"resolution": g.resolution, "origin": [g.origin_x, g.origin_y], "width": g.width,
                    "height": g.height},
        "overlay_colours_bgr": {k: list(v) for k, v in OVERLAY_COLOURS.items()},
    })


def write_comparison(comparison: Comparison, metrics_path: str | Path, overlay_path: str | Path,
                     **about: object) -> tuple[Path, Path]:
    """Write the metrics JSON and the overlay PNG, both atomically (both or neither)."""
    record = comparison_record(comparison, **about)
    ok, png = cv2.imencode(".png", overlay_image(comparison, upscale=_auto_upscale(comparison.geometry)))
    if not ok:
        raise RuntimeError("OpenCV could not encode the overlay PNG")
    metrics_path, overlay_path = Path(metrics_path), Path(overlay_path)
    with atomic_path(metrics_path) as tmp_json, atomic_path(overlay_path) as tmp_png:
        tmp_json.write_text(json.dumps(record, indent=1) + "\n")
        tmp_png.write_bytes(png.tobytes())
    return metrics_path, overlay_path


REPORTED_METRICS = ("completeness", "accuracy", "ratio_correct", "precision", "recall", "f1", "iou", "adnn")


def metrics_report(comparison: Comparison) -> dict:
    """The headline numbers, rounded, for the runner's line (NaN where undefined)."""
    report = {k: round(float(comparison.metrics[k]), 4) for k in REPORTED_METRICS}
    for key in ("scale", "rotation_deg", "score", "rmse"):
        if key in comparison.alignment:
            report[f"align_{key}"] = round(float(comparison.alignment[key]), 4)
    return report


# --------------------------------------------------------------------------------------------------
# navigability


def inflate_obstacles(cells: np.ndarray, resolution: float, robot_radius: float, *,
                      unknown_is_obstacle: bool = True) -> np.ndarray:
    """Cells where a round robot's centre cannot be: within ``robot_radius`` of an obstacle cell.

    An obstacle cell is a square; a centre at distance ``d`` from the obstacle cell's centre clears it
    when ``d - resolution / 2 >= robot_radius`` (exact along the axes), so a corridor ``w`` wide is
    passable exactly when ``w >= 2 * robot_radius``.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN.
    resolution : float
        Units per cell.
    robot_radius : float
        Units (metres for metric maps); 0 blocks the obstacle cells only.
    unknown_is_obstacle : bool
        Treat unknown cells as obstacles too (a cautious planner).

    Returns
    -------
    (H, W) bool
        True where the robot's centre may not go.
    """
    if robot_radius < 0 or not math.isfinite(robot_radius):
        raise ValueError(f"robot_radius must be >= 0 (got {robot_radius})")
    obstacle = cells == OCCUPIED
    if unknown_is_obstacle:
        obstacle |= cells == UNKNOWN
    if not obstacle.any():
        return obstacle
    distance = cv2.distanceTransform(np.where(obstacle, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return obstacle | (distance * resolution - resolution / 2 < robot_radius - 1e-9)


def waypoint_indices(frame_xy: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of trajectory frames about ``spacing`` apart along the path (first and last included)."""
    xy = np.asarray(frame_xy, np.float64)
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    if spacing <= 0:
        return np.arange(len(xy))
    marks = np.searchsorted(arc, np.arange(0.0, arc[-1], spacing))
    return np.unique(np.concatenate([marks, [len(xy) - 1]])).astype(np.int64)


@dataclass(frozen=True)
class Navigability:
    """Planned paths between trajectory waypoints on a map.

    Attributes
    ----------
    fraction : float
        Length of the trajectory between waypoints joined by a planned path / its whole length.
    waypoints : (K, 2) float
        Map-plane positions of the waypoints.
    traversable : (K-1,) bool
        Segment k (waypoint k → k+1) was reached by a path no longer than ``max_detour`` × its length.
    driven_length : (K-1,) float
        Trajectory length of each segment, units.
    planned_length : (K-1,) float
        Length of its planned path, units (inf when none was found).
    paths : list of (N, 2) int arrays
        Cells ``(ix, iy)`` of each traversable segment's path.
    blocked : (H, W) bool
        The inflated obstacles the planner avoided.
    report : dict
    """

    fraction: float
    waypoints: np.ndarray
    traversable: np.ndarray
    driven_length: np.ndarray
    planned_length: np.ndarray
    paths: list
    blocked: np.ndarray
    report: dict


def navigability(cells: np.ndarray, geometry: GridGeometry, frame_xy: np.ndarray, *, robot_radius: float,
                 spacing: float, unknown_is_obstacle: bool = True, max_detour: float = 1.5) -> Navigability:
    """How much of the driven trajectory a round robot could follow on the map.

    The trajectory is cut into waypoints ``spacing`` apart (:func:`waypoint_indices`). Between each pair
    of consecutive waypoints a shortest path is planned over the cells outside the inflated obstacles
    (:func:`inflate_obstacles`), 8-connected, with scikit-image's ``MCP_Geometric``. A segment is
    traversable if a path exists that is at most ``max_detour`` times as long as the segment's stretch of
    trajectory (plus two cells); a waypoint outside the map or inside an inflated obstacle blocks its
    segments.

    Parameters
    ----------
    cells : (H, W) int8
        FREE / OCCUPIED / UNKNOWN on ``geometry``.
    frame_xy : (F, 2) float
        The trajectory, map-plane units.
    robot_radius, spacing : float
        Units (metres for metric maps).
    max_detour : float
        A path longer than this many times the driven length counts as blocked (the map closed the road).

    Returns
    -------
    Navigability
    """
    from skimage.graph import MCP_Geometric

    if spacing <= 0 or not math.isfinite(spacing):
        raise ValueError(f"spacing must be > 0 (got {spacing})")
    if max_detour < 1:
        raise ValueError(f"max_detour must be >= 1 (got {max_detour})")
    xy = np.asarray(frame_xy, np.float64).reshape(-1, 2)
    if len(xy) < 2:
        raise ValueError(f"the map carries {len(xy)} trajectory frames (frame_xy); navigability needs at least 2")
    res = geometry.resolution
    blocked = inflate_obstacles(cells, res, robot_radius, unknown_is_obstacle=unknown_is_obstacle)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    idx = waypoint_indices(xy, spacing)
    wp = xy[idx]
    wp_cells = geometry.cell_of(wp)
    inside = geometry.inside(wp_cells)
    ok_cell = inside.copy()
    ok_cell[inside] = ~blocked[wp_cells[inside, 1], wp_cells[inside, 0]]
    n_seg = len(idx) - 1
    driven = np.diff(arc[idx])
    planned = np.full(n_seg, np.inf)
    traversable = np.zeros(n_seg, bool)
    paths: list[np.ndarray] = []
    costs = np.where(blocked, np.inf, 1.0)
    for k in range(n_seg):
        if not (ok_cell[k] and ok_cell[k + 1]):
            continue
        a, b = wp_cells[k], wp_cells[k + 1]
        budget = max_detour * driven[k] / res + 2.0  # cells
        straight = float(np.hypot(*(b - a)))
        if straight > budget:
            continue
        margin = int(math.ceil((budget - straight) / 2)) + 1
        x0, y0 = max(0, min(a[0], b[0]) - margin), max(0, min(a[1], b[1]) - margin)
        x1 = min(geometry.width, max(a[0], b[0]) + margin + 1)
        y1 = min(geometry.height, max(a[1], b[1]) + margin + 1)
        mcp = MCP_Geometric(costs[y0:y1, x0:x1], fully_connected=True)
        start, end = (a[1] - y0, a[0] - x0), (b[1] - y0, b[0] - x0)
        cumulative, _ = mcp.find_costs([start], [end])
        length = float(cumulative[end])
        if not math.isfinite(length):
            continue
        planned[k] = length * res
        if length <= budget:
            traversable[k] = True
            path = np.asarray(mcp.traceback(end), np.int64)
            paths.append(np.stack([path[:, 1] + x0, path[:, 0] + y0], axis=1))
    total = float(driven.sum())
    fraction = float(driven[traversable].sum() / total) if total > 0 else 0.0
    report = {"traversable_fraction": round(fraction, 4), "trajectory_length": round(total, 3),
              "traversable_length": round(float(driven[traversable].sum()), 3), "waypoints": int(len(idx)),
              "segments": int(n_seg), "blocked_segments": int(n_seg - traversable.sum()),
              "blocked_waypoints": int((~ok_cell).sum())}
    return Navigability(fraction, wp, traversable, driven, planned, paths, blocked, report)


PATH_BGR = (60, 170, 30)
BLOCKED_BGR = (40, 40, 220)
INFLATED_BGR = (190, 190, 235)


def navigability_image(ternary: TernaryGrid, result: Navigability, *, upscale: int = 1) -> np.ndarray:
    """The map (row 0 = top) with the inflated obstacles in pink, planned paths in green and the
    blocked segments of the trajectory as red lines."""
    from .export import preview_image

    img = preview_image(ternary, draw_trajectory=False)
    inflated = result.blocked[::-1] & (ternary.cells[::-1] != OCCUPIED) & (ternary.cells[::-1] != UNKNOWN)
    img[inflated] = INFLATED_BGR
    if upscale > 1:
        img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    g = ternary.geometry

    def pixels(xy_cells: np.ndarray) -> np.ndarray:  # cell centres → sub-pixel image points (shift 4)
        px = (xy_cells[:, 0] + 0.5) * upscale
        py = (g.height - (xy_cells[:, 1] + 0.5)) * upscale
        return np.rint(np.stack([px, py], axis=1) * 16).astype(np.int32).reshape(-1, 1, 2)

    thickness = max(1, upscale // 2)
    for path in result.paths:
        cv2.polylines(img, [pixels(path)], False, PATH_BGR, thickness, cv2.LINE_AA, shift=4)
    wp = (result.waypoints - [g.origin_x, g.origin_y]) / g.resolution - 0.5
    for k in np.flatnonzero(~result.traversable):
        cv2.polylines(img, [pixels(wp[k:k + 2])], False, BLOCKED_BGR, thickness + 1, cv2.LINE_AA, shift=4)
    return img


# --------------------------------------------------------------------------------------------------
# stages


def _map_image_sha256(yaml_path: str) -> str:
    """Content hash of the image a map YAML names (so the cache follows the image, not only the YAML)."""
    try:
        image = read_map_yaml(yaml_path)["image"]
        digest = hashlib.sha256()
        with open(image, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
        return digest.hexdigest()
    except (OSError, InputFileError):
        return ""  # the stage itself then reports what is wrong


class LoadMapParams(StageParams):
    path: InputPath = param(description="map_server YAML (its image is read as Nav2 reads it)")
    trajectory: InputPath | None = param(None, description="NPZ with the map's trajectory 'frame_xy' "
                                                           "(export.npz writes one); default: <stem>.npz if present")

    @computed_field
    @property
    def image_sha256(self) -> str:
        return _map_image_sha256(self.path)


def _load_map(params: LoadMapParams) -> tuple[TernaryGrid, dict]:
    xy = read_map_trajectory(params.trajectory or params.path)
    grid = read_map_server(params.path, frame_xy=xy)
    known = grid.cells != UNKNOWN
    if not known.any():
        raise InputFileError(params.path, "the map has no known cells (every cell is unknown)")
    g = grid.geometry
    return grid, {"grid": f"{g.width}x{g.height}", "resolution": g.resolution, "known_cells": int(known.sum()),
                  "occupied_cells": int((grid.cells == OCCUPIED).sum()), "frames": int(len(grid.frame_xy))}


@stage("load.map", version=1, params=LoadMapParams, outputs=("ternary",),
       description="Read a map_server YAML + image (Nav2's map_io rules) as the pipeline's ternary map")
def run_load_map(inputs: dict, params: LoadMapParams) -> dict:
    grid, report = _load_map(params)
    return {"ternary": grid, "report": report}


@stage("load.reference_map", version=1, params=LoadMapParams, outputs=("reference",),
       description="Read a map_server YAML + image (Nav2's map_io rules) as the reference eval.compare scores against")
def run_load_reference_map(inputs: dict, params: LoadMapParams) -> dict:
    grid, report = _load_map(params)
    return {"reference": grid, "report": report}


class CompareParams(StageParams):
    align: Literal["none", "similarity", "image"] = param(
        "none", description="none: shared frame; similarity: Umeyama on the two trajectories (frame by frame); "
                            "image: OpenCV ECC on the occupied cells")
    resolution: float | None = param(None, unit="units", gt=0,
                                     description="common cell size (default: the coarser of the two maps')")
    image_motion: Literal["euclidean", "affine"] = param("euclidean", description="ECC motion model (image)")
    estimate_scale: bool = param(True, description="similarity: estimate the scale (monocular maps)")
    metrics: OutputPath = param("compare.json", description="metrics JSON to write, relative to output_dir")
    overlay: OutputPath = param("compare.png", description="overlay PNG (agree / missed / extra / unknown)")


@stage("eval.compare", version=1, params=CompareParams, inputs=("ternary", "reference"), outputs=("files",),
       sink=True, description="Score a map against a reference (completeness, accuracy, ratio correct, "
                              "occupied P/R/F1/IoU, ADNN) after aligning them; JSON + overlay PNG")
def run_compare(inputs: dict, params: CompareParams) -> dict:
    try:
        comparison = compare_maps(inputs["ternary"], inputs["reference"], align=params.align,
                                  resolution=params.resolution, image_motion=params.image_motion,
                                  estimate_scale=params.estimate_scale)
    except ValueError as exc:
        empty = "no known cells" in str(exc)
        raise StageError("eval.compare", str(exc) if empty else f"param 'align' ({params.align}): {exc}") from None
    metrics_path, overlay_path = write_comparison(comparison, params.metrics, params.overlay)
    return {"files": FileSet({"metrics": str(metrics_path), "overlay": str(overlay_path)}),
            "report": metrics_report(comparison)}


class NavigabilityParams(StageParams):
    robot_radius: float = param(0.3, unit="units", ge=0, description="radius of the round robot (obstacles are "
                                                                      "inflated by it)")
    spacing: float = param(5.0, unit="units", gt=0, description="distance between waypoints along the trajectory")
    unknown_is_obstacle: bool = param(True, description="inflate unknown cells too (false: plan through them)")
    max_detour: float = param(1.5, ge=1, description="a path longer than this × the driven stretch is blocked")
    image: OutputPath = param("navigability.png", description="PNG of the planned paths, relative to output_dir")
    metrics: OutputPath = param("navigability.json", description="JSON of the result, relative to output_dir")


@stage("eval.navigability", version=1, params=NavigabilityParams, inputs=("ternary",), outputs=("files",),
       sink=True, description="Plan paths (skimage MCP) between trajectory waypoints around obstacles inflated "
                              "by the robot radius; the traversable fraction of the trajectory + PNG")
def run_navigability(inputs: dict, params: NavigabilityParams) -> dict:
    ternary: TernaryGrid = inputs["ternary"]
    try:
        result = navigability(ternary.cells, ternary.geometry, ternary.frame_xy, robot_radius=params.robot_radius,
                              spacing=params.spacing, unknown_is_obstacle=params.unknown_is_obstacle,
                              max_detour=params.max_detour)
    except ValueError as exc:
        raise StageError("eval.navigability", str(exc)) from None
    upscale = _auto_upscale(ternary.geometry)
    ok, png = cv2.imencode(".png", navigability_image(ternary, result, upscale=upscale))
    if not ok:
        raise RuntimeError("OpenCV could not encode the navigability PNG")
    record = _json_value({**result.report, "robot_radius": params.robot_radius, "spacing": params.spacing,
                          "unknown_is_obstacle": params.unknown_is_obstacle, "max_detour": params.max_detour,
                          "segments_traversable": result.traversable.tolist(),
                          "segment_driven_length": result.driven_length.round(4).tolist(),
                          "segment_planned_length": [round(v, 4) if math.isfinite(v) else None
                                                     for v in result.planned_length.tolist()]})
    image_path, metrics_path = Path(params.image), Path(params.metrics)
    with atomic_path(image_path) as tmp_png, atomic_path(metrics_path) as tmp_json:
        tmp_png.write_bytes(png.tobytes())
        tmp_json.write_text(json.dumps(record, indent=1) + "\n")
    return {"files": FileSet({"image": str(image_path), "metrics": str(metrics_path)}), "report": result.report}


def compare_map_files(map_yaml: str | Path, ref_yaml: str | Path, *, output_dir: str | Path = ".",
                      align: Literal["none", "similarity", "image"] = "none", resolution: float | None = None,
                      image_motion: Literal["euclidean", "affine"] = "euclidean",
                      estimate_scale: bool = True) -> tuple[Comparison, Path, Path]:
    """``cloudgrid compare``: read two map_server maps, compare them, write ``<map>_vs_<ref>.{json,png}``.

    With ``align="similarity"`` each map's trajectory is read from the NPZ beside its YAML
    (:func:`read_map_trajectory`). Errors name the file they are about.
    """
    grids = []
    for path in (map_yaml, ref_yaml):
        xy = read_map_trajectory(path) if align == "similarity" else None
        grid = read_map_server(path, frame_xy=xy)
        if not (grid.cells != UNKNOWN).any():
            raise InputFileError(path, "the map has no known cells (every cell is unknown): nothing to compare")
        if align == "similarity" and xy is None:
            raise InputFileError(path, f"--align similarity needs the map's trajectory: no "
                                       f"{Path(path).with_suffix('.npz').name} with 'frame_xy' beside it "
                                       "(export.npz writes one)")
        grids.append(grid)
    try:
        comparison = compare_maps(grids[0], grids[1], align=align, resolution=resolution,
                                  image_motion=image_motion, estimate_scale=estimate_scale)
    except ValueError as exc:
        raise InputFileError(f"{map_yaml} vs {ref_yaml}", f"--align {align}: {exc}") from None
    stem = f"{Path(map_yaml).stem}_vs_{Path(ref_yaml).stem}"
    out = Path(output_dir)
    metrics_path, overlay_path = write_comparison(comparison, out / f"{stem}.json", out / f"{stem}.png",
                                                  map=str(map_yaml), reference=str(ref_yaml))
    return comparison, metrics_path, overlay_path

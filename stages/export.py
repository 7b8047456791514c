"""``export.*`` stages: map_server / Nav2 PGM+YAML, a PNG preview, an NPZ of counters and probabilities.

Plain functions: :func:`map_server_image`, :func:`map_server_yaml`, :func:`write_map_server`,
:func:`preview_image`, :func:`write_pgm`.

map_server semantics (Nav2 ``nav2_map_server/src/map_io.cpp``): a pixel's occupancy is
``occ = (255 - pixel) / 255`` (``negate: 0``) or ``pixel / 255`` (``negate: 1``); in ``trinary`` mode
``occ > occupied_thresh`` is occupied, ``occ < free_thresh`` free, anything else unknown; image row 0 is
the **top** of the map and ``origin`` is the pose of the lower-left pixel. We write map_saver's greys
(free 254, unknown 205, occupied 0) and thresholds that read each of them back as what it was: unknown
205 is ``occ = 0.196``, so ``free_thresh`` must not exceed 0.196 (Nav2's default 0.25 would read unknown
space as free).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import model_validator

from pipeline.fsutil import atomic_path, atomic_write_bytes
from pipeline.registry import OutputPath, StageParams, param, stage

from .types import FREE, OCCUPIED, UNKNOWN, CounterGrid, FileSet, GridGeometry, TernaryGrid

FREE_GREY, UNKNOWN_GREY, OCCUPIED_GREY = 254, 205, 0  # map_saver's trinary values (negate 0)


def _occ_of_grey(grey: int, negate: bool) -> float:
    return grey / 255.0 if negate else (255 - grey) / 255.0


def check_trinary_thresholds(free_thresh: float, occupied_thresh: float) -> None:
    """Raise ValueError unless map_server reads our free/unknown/occupied greys back unchanged."""
    occ_free, occ_unknown, occ_occ = (_occ_of_grey(g, False) for g in (FREE_GREY, UNKNOWN_GREY, OCCUPIED_GREY))
    if not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise ValueError(f"need 0 <= free_thresh < occupied_thresh <= 1 on occupancy "
                         f"(got free_thresh={free_thresh}, occupied_thresh={occupied_thresh})")
    if not occ_free < free_thresh <= occ_unknown:
        raise ValueError(f"'free_thresh' {free_thresh} must be in ({occ_free:.4f}, {occ_unknown:.4f}]: "
                         f"the unknown grey {UNKNOWN_GREY} reads as occ={occ_unknown:.4f} and would load as free")
    if not occ_unknown <= occupied_thresh < occ_occ:
        raise ValueError(f"'occupied_thresh' {occupied_thresh} must be in [{occ_unknown:.4f}, 1): "
                         "otherwise unknown or occupied cells do not load back as themselves")


def map_server_image(ternary: TernaryGrid, *, mode: str = "trinary", negate: bool = False) -> np.ndarray:
    """The map_server image of a ternary map, **row 0 = top** (rows flipped).

    ``trinary``: (H, W) uint8 greys 254 / 205 / 0. ``scale``: (H, W, 4) uint8 BGRA where the grey is
    ``round(255 * p_free)`` and unknown cells are transparent (alpha 0), which map_server reads as -1.
    With ``negate`` the greys are inverted so that the map still loads as the same occupancy.
    """
    if mode == "trinary":
        grey = np.full(ternary.cells.shape, UNKNOWN_GREY, np.uint8)
        grey[ternary.cells == FREE] = FREE_GREY
        grey[ternary.cells == OCCUPIED] = OCCUPIED_GREY
        if negate:
            grey = 255 - grey
        return np.ascontiguousarray(grey[::-1])
    if mode == "scale":
        p = ternary.p_free
        known = np.isfinite(p)
        grey = np.zeros(p.shape, np.uint8)
        grey[known] = np.rint(np.clip(p[known], 0, 1) * 255).astype(np.uint8)
        if negate:
            grey = 255 - grey
        alpha = np.where(known, 255, 0).astype(np.uint8)
        return np.ascontiguousarray(np.dstack([grey, grey, grey, alpha])[::-1])
    raise ValueError(f"unknown map_server mode {mode!r} (expected 'trinary' or 'scale')")


def pgm_bytes(image: np.ndarray, comment: str = "") -> bytes:
    """A binary PGM (P5, maxval 255) of a (H, W) uint8 image whose row 0 is the top."""
    if image.dtype != np.uint8 or image.ndim != 2:
        raise ValueError("PGM needs a 2-D uint8 image")
    header = "P5\n" + (f"# {comment}\n" if comment else "") + f"{image.shape[1]} {image.shape[0]}\n255\n"
    return header.encode("ascii") + image.tobytes()


def write_pgm(path: str | Path, image: np.ndarray, comment: str = "") -> Path:
    """Write ``image`` (row 0 = top) as a P5 PGM, atomically."""
    return atomic_write_bytes(path, pgm_bytes(image, comment))


def _num(x: float) -> str:
    return repr(float(x)) if x != 0 else "0.0"


def map_server_yaml(image_name: str, geometry: GridGeometry, *, mode: str = "trinary", negate: bool = False,
                    occupied_thresh: float = 0.65, free_thresh: float = 0.196, yaw: float = 0.0,
                    comment: str = "") -> str:
    """The text of a map_server YAML for an image beside it (``image`` is relative to the YAML)."""
    lines = [f"# {c}" for c in comment.splitlines()] + [
        f"image: {image_name}",
        f"mode: {mode}",
        f"resolution: {_num(geometry.resolution)}",
        f"origin: [{_num(geometry.origin_x)}, {_num(geometry.origin_y)}, {_num(yaw)}]",
        f"negate: {int(negate)}",
        f"occupied_thresh: {_num(occupied_thresh)}",
        f"free_thresh: {_num(free_thresh)}",
    ]
    return "\n".join(lines) + "\n"


def write_map_server(ternary: TernaryGrid, yaml_path: str | Path, *, mode: str = "trinary",
                     negate: bool = False, occupied_thresh: float = 0.65, free_thresh: float = 0.196,
                     comment: str = "") -> tuple[Path, Path]:
    """Write ``<name>.pgm`` (trinary) or ``<name>.png`` (scale) and ``<name>.yaml``, both atomically.

    Returns ``(yaml_path, image_path)``. Nothing is left behind if either write fails.
    """
    if mode == "trinary":
        check_trinary_thresholds(free_thresh, occupied_thresh)
    elif not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise ValueError(f"need 0 <= free_thresh < occupied_thresh <= 1 (got {free_thresh}, {occupied_thresh})")
    yaml_path = Path(yaml_path)
    if yaml_path.suffix not in (".yaml", ".yml"):
        yaml_path = yaml_path.with_name(yaml_path.name + ".yaml")
    image_path = yaml_path.with_suffix(".pgm" if mode == "trinary" else ".png")
    image = map_server_image(ternary, mode=mode, negate=negate)
    if mode == "trinary":
        data = pgm_bytes(image, "cloudgrid map_server export")
    else:
        ok, buf = cv2.imencode(".png", image)
        if not ok:
            raise RuntimeError("OpenCV could not encode the PNG")
        data = buf.tobytes()
    text = map_server_yaml(image_path.name, ternary.geometry, mode=mode, negate=negate,
                           occupied_thresh=occupied_thresh, free_thresh=free_thresh, comment=comment)
    with atomic_path(image_path) as tmp_image, atomic_path(yaml_path) as tmp_yaml:
        tmp_image.write_bytes(data)
        tmp_yaml.write_text(text)
    return yaml_path, image_path


TRAJECTORY_BGR = (40, 40, 220)
START_BGR = (40, 180, 40)


def preview_image(ternary: TernaryGrid, *, upscale: int = 1, draw_trajectory: bool = True,
                  colours: dict | None = None) -> np.ndarray:
    """A BGR picture of the map (row 0 = top, north up) with the sensor trajectory drawn on it."""
    colours = colours or {FREE: (255, 255, 255), UNKNOWN: (205, 205, 205), OCCUPIED: (0, 0, 0)}
    cells = ternary.cells[::-1]
    img = np.zeros((*cells.shape, 3), np.uint8)
    for value, bgr in colours.items():
        img[cells == value] = bgr
    if upscale > 1:
        img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    xy = ternary.frame_xy
    if draw_trajectory and len(xy):
        g = ternary.geometry
        px = (xy[:, 0] - g.origin_x) / g.resolution * upscale
        py = (g.height - (xy[:, 1] - g.origin_y) / g.resolution) * upscale
        pts = np.stack([px, py], axis=1)
        pts = np.rint(pts * 16).astype(np.int32)  # 4 fractional bits: sub-pixel lines
        thickness = max(1, upscale // 2)
        cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, TRAJECTORY_BGR, thickness, cv2.LINE_AA, shift=4)
        cv2.circle(img, tuple(int(v) for v in pts[0]), max(2, upscale) * 16, START_BGR, -1, cv2.LINE_AA, shift=4)
    return img


def write_png(path: str | Path, image: np.ndarray) -> Path:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("OpenCV could not encode the PNG")
    return atomic_write_bytes(path, buf.tobytes())


class MapServerParams(StageParams):
    path: OutputPath = param("map.yaml", description="YAML to write; the image goes beside it (.pgm, or .png "
                                                     "in scale mode). Relative to output_dir")
    mode: Literal["trinary", "scale"] = param("trinary", description="map_server mode")
    negate: bool = param(False, description="write inverted greys (map_server negate: 1)")
    occupied_thresh: float = param(0.65, ge=0, le=1, description="occupancy above which map_server marks occupied")
    free_thresh: float = param(0.196, ge=0, le=1, description="occupancy below which map_server marks free "
                                                              "(<= 0.196 keeps unknown 205 unknown)")

    @model_validator(mode="after")
    def _thresholds(self) -> MapServerParams:
        if self.mode == "trinary":
            check_trinary_thresholds(self.free_thresh, self.occupied_thresh)
        elif self.free_thresh >= self.occupied_thresh:
            raise ValueError(f"'free_thresh' ({self.free_thresh}) must be < 'occupied_thresh' "
                             f"({self.occupied_thresh})")
        return self


@stage("export.map_server", version=1, params=MapServerParams, inputs=("ternary",), outputs=("files",),
       sink=True, description="ROS map_server / Nav2 PGM + YAML (origin = lower-left pixel, rows flipped)")
def run_map_server(inputs: dict, params: MapServerParams) -> dict:
    ternary: TernaryGrid = inputs["ternary"]
    yaml_path, image_path = write_map_server(ternary, params.path, mode=params.mode, negate=params.negate,
                                             occupied_thresh=params.occupied_thresh,
                                             free_thresh=params.free_thresh,
                                             comment="written by cloudgrid; origin is the lower-left pixel")
    return {"files": FileSet({"yaml": str(yaml_path), "image": str(image_path)})}


class PngParams(StageParams):
    path: OutputPath = param("map.png", description="PNG to write, relative to output_dir")
    upscale: int = param(0, ge=0, le=64, description="pixels per cell (0 = enough for a ~1000 px image)")
    trajectory: bool = param(True, description="draw the sensor trajectory (red) and its start (green)")


@stage("export.png", version=1, params=PngParams, inputs=("ternary",), outputs=("files",), sink=True,
       description="PNG preview of the ternary map with the trajectory drawn on it")
def run_png(inputs: dict, params: PngParams) -> dict:
    ternary: TernaryGrid = inputs["ternary"]
    upscale = params.upscale or max(1, min(16, 1000 // max(ternary.geometry.width, ternary.geometry.height)))
    path = write_png(params.path, preview_image(ternary, upscale=upscale, draw_trajectory=params.trajectory))
    return {"files": FileSet({"png": str(path)})}


class NpzParams(StageParams):
    path: OutputPath = param("map.npz", description="NPZ to write, relative to output_dir")


@stage("export.npz", version=1, params=NpzParams, inputs=("ternary",), optional_inputs=("counters",),
       outputs=("files",), sink=True,
       description="NPZ with visit/occupied counters, p_free, the ternary cells and the grid geometry")
def run_npz(inputs: dict, params: NpzParams) -> dict:
    ternary: TernaryGrid = inputs["ternary"]
    counters: CounterGrid | None = inputs.get("counters")
    g = ternary.geometry
    arrays = {"p_free": ternary.p_free, "ternary": ternary.cells, "frame_xy": ternary.frame_xy,
              "origin": np.array([g.origin_x, g.origin_y]), "resolution": np.array(g.resolution)}
    if counters is not None:
        arrays.update(visit=counters.visit, occupied=counters.occupied)
    path = Path(params.path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return {"files": FileSet({"npz": os.fspath(path)})}

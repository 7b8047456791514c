"""Regenerate the README's depth-camera and laser pictures: ``python docs/figures_depth.py``.

Needs ../shared/data (7-Scenes redkitchen and the CARMEN logs). Writes

- ``docs/7scenes_redkitchen.png``: dense depth → 3D points → height band (left) beside depth → laser
  scan (right), both log-odds maps on the same extent;
- ``docs/carmen_intel.png``: our Intel Research Lab map beside the published ``intel-corrected.png``;
- ``docs/carmen_all.png``: every shared CARMEN log, mapped with ``configs/carmen_intel.yaml``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))

from bench.carmen_all import DATA, map_all  # noqa: E402
from pipeline.runner import run  # noqa: E402
from stages.io.png import preview_image  # noqa: E402
from stages.model import FREE, OCCUPIED, UNKNOWN, TernaryGrid  # noqa: E402

COLOURS = {FREE: (255, 255, 255), UNKNOWN: (205, 205, 205), OCCUPIED: (0, 0, 0)}
INK = (40, 40, 40)


def write(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise RuntimeError(f"could not write {path}")


def titled(image: np.ndarray, title: str, width: int | None = None) -> np.ndarray:
    """``image`` with a white band and ``title`` above it (and padded to ``width``)."""
    width = width or image.shape[1]
    band = np.full((34, width, 3), 255, np.uint8)
    cv2.putText(band, title, (6, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, INK, 1, cv2.LINE_AA)
    body = np.full((image.shape[0], width, 3), 255, np.uint8)
    body[:, :image.shape[1]] = image
    return np.vstack([band, body])


def side_by_side(images: list[np.ndarray], gap: int = 12) -> np.ndarray:
    height = max(i.shape[0] for i in images)
    padded = []
    for k, image in enumerate(images):
        canvas = np.full((height, image.shape[1] + (gap if k < len(images) - 1 else 0), 3), 255, np.uint8)
        canvas[:image.shape[0], :image.shape[1]] = image
        padded.append(canvas)
    return np.hstack(padded)


def known_crop(cells: np.ndarray, margin: int = 4) -> np.ndarray:
    """The rows/columns of ``cells`` (row 0 = top) that hold known cells, plus a margin."""
    rows = np.flatnonzero((cells != UNKNOWN).any(axis=1))
    cols = np.flatnonzero((cells != UNKNOWN).any(axis=0))
    r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, cells.shape[0])
    c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, cells.shape[1])
    return cells[r0:r1, c0:c1]


def shrink(cells: np.ndarray, factor: int) -> np.ndarray:
    """Down-sample a ternary map by an integer ``factor``: a block is occupied if any cell is (walls
    stay visible), else free if half its cells are free, else unknown."""
    if factor <= 1:
        return cells
    h = -(-cells.shape[0] // factor) * factor
    w = -(-cells.shape[1] // factor) * factor
    padded = np.full((h, w), UNKNOWN, cells.dtype)
    padded[:cells.shape[0], :cells.shape[1]] = cells
    blocks = padded.reshape(h // factor, factor, w // factor, factor)
    occupied = (blocks == OCCUPIED).any(axis=(1, 3))
    free = (blocks == FREE).mean(axis=(1, 3)) >= 0.5
    out = np.full(occupied.shape, UNKNOWN, cells.dtype)
    out[free] = FREE
    out[occupied] = OCCUPIED
    return out


def paint(cells: np.ndarray) -> np.ndarray:
    image = np.zeros((*cells.shape, 3), np.uint8)
    for value, bgr in COLOURS.items():
        image[cells == value] = bgr
    return image


def fit(cells: np.ndarray, size: int) -> np.ndarray:
    """A picture of ``cells`` (row 0 = top) no larger than ``size`` × ``size``."""
    factor = max(1, -(-max(cells.shape) // size))
    image = paint(shrink(cells, factor))
    scale = size / max(image.shape[:2])
    if scale > 1:
        image = cv2.resize(image, None, fx=int(scale), fy=int(scale), interpolation=cv2.INTER_NEAREST)
    return image


def seven_scenes(out: Path) -> None:
    panels = []
    for name, title in (("7scenes_redkitchen", "depth -> 3D points -> height band -> log-odds"),
                        ("7scenes_scan", "depth -> laser scan (10 rows) -> log-odds")):
        result = run(ROOT / "configs" / f"{name}.yaml", output_dir=out / name, echo=print)
        ternary: TernaryGrid = result.last("ternary")
        panels.append(titled(preview_image(ternary, upscale=4), title))
    write(DOCS / "7scenes_redkitchen.png", side_by_side(panels))


def carmen(out: Path) -> None:
    results = map_all(DATA, out / "carmen")
    intel = known_crop(results["intel"].last("ternary").cells[::-1])
    ours = paint(intel)
    reference = cv2.imread(str(DATA / "intel-corrected.png"))
    reference = cv2.resize(reference, (round(reference.shape[1] * ours.shape[0] / reference.shape[0]), ours.shape[0]),
                           interpolation=cv2.INTER_NEAREST)
    write(DOCS / "carmen_intel.png",
                side_by_side([titled(ours, "cloudgrid: load.carmen -> grid.logodds, 5 cm cells"),
                              titled(reference, "intel-corrected.png (published map)")]))
    tiles = []
    for name, result in results.items():
        cells = known_crop(result.last("ternary").cells[::-1])
        tile = fit(cells, 300)
        res = result.last("ternary").geometry.resolution
        tiles.append(titled(tile, f"{name} ({cells.shape[1] * res:.0f} x {cells.shape[0] * res:.0f} m)", 300))
    rows = [side_by_side(tiles[i:i + 5]) for i in range(0, len(tiles), 5)]
    width = max(r.shape[1] for r in rows)
    rows = [np.hstack([r, np.full((r.shape[0], width - r.shape[1], 3), 255, np.uint8)]) for r in rows]
    write(DOCS / "carmen_all.png", np.vstack(rows))


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        seven_scenes(Path(tmp))
        carmen(Path(tmp))
    for name in ("7scenes_redkitchen.png", "carmen_intel.png", "carmen_all.png"):
        print(f"docs/{name}: {(DOCS / name).stat().st_size / 1024:.0f} KB")


if __name__ == "__main__":
    main()

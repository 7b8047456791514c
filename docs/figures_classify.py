"""The classification / clean-up options on KITTI 00, one picture each (the source report's Figs. 6–11).

``python docs/figures_classify.py`` runs ``configs/kitti00.yaml`` with one option switched on at a time
(height, slope, Gaussian, Canny), all of them, and none; it writes ``docs/kitti00_options.png`` and
``docs/boundary_compare.png`` and prints, for each, the occupied cells on the driven path. Needs
``../shared/data``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from pipeline.runner import run
from stages.eval.navigability import path_occupancy
from stages.io.png import preview_image
from stages.model import OCCUPIED, TernaryGrid

DOCS = Path(__file__).resolve().parent
CONFIG = DOCS.parent / "configs" / "kitti00.yaml"
OPTIONS = ("classify.height", "classify.slope", "post.smooth", "post.boundary")
VARIANTS = {
    "none": (),
    "height": ("classify.height",),
    "slope": ("classify.slope",),
    "gaussian": ("post.smooth",),
    "canny": ("post.boundary",),
    "height + slope": ("classify.height", "classify.slope"),
    "all": OPTIONS,
}


def run_variant(enabled: tuple[str, ...], *, extra: tuple[str, ...] = (), output_dir: str | Path | None = None):
    """Run kitti00.yaml with exactly the ``enabled`` options on (others off); returns the RunResult."""
    overrides = [f"{stage}.enabled={'true' if stage in enabled else 'false'}" for stage in OPTIONS]
    return run(CONFIG, overrides=[*overrides, *extra], output_dir=output_dir)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = img.copy()
    cv2.rectangle(img, (0, 0), (img.shape[1], 34), (255, 255, 255), -1)
    cv2.putText(img, text, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 2, cv2.LINE_AA)
    return img


def _sheet(tiles: list[np.ndarray], columns: int) -> np.ndarray:
    h, w = tiles[0].shape[:2]
    blank = np.full_like(tiles[0], 255)
    rows = [np.hstack(tiles[i:i + columns] + [blank] * (columns - len(tiles[i:i + columns])))
            for i in range(0, len(tiles), columns)]
    return np.vstack(rows)


def _crop(img: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    x0, y0, x1, y1 = box
    return img[y0:y1, x0:x1]


def main(output_dir: str = "/tmp/cloudgrid-figures") -> None:
    tiles, lines = [], []
    for name, enabled in VARIANTS.items():
        result = run_variant(enabled, output_dir=Path(output_dir) / name.replace(" + ", "_"))
        ternary: TernaryGrid = result.last("ternary")
        stats = path_occupancy(ternary.cells, ternary.geometry, ternary.frame_xy)
        occupied = int((ternary.cells == OCCUPIED).sum())
        lines.append(f"{name:<15} occupied on the driven path: {stats['path_occupied']:4d} of "
                     f"{stats['path_cells']} path cells   occupied cells in the map: {occupied}")
        img = preview_image(ternary, upscale=1, draw_trajectory=False)
        tiles.append(_label(_crop(img, (60, 110, 480, 560)), f"{name}: {stats['path_occupied']} on path"))
    cv2.imwrite(str(DOCS / "kitti00_options.png"), _sheet(tiles, 4))

    pair = []
    for method in ("canny", "evidence"):
        result = run_variant(OPTIONS, extra=(f"post.boundary.method={method}",),
                             output_dir=Path(output_dir) / f"boundary_{method}")
        ternary = result.last("ternary")
        img = preview_image(ternary, upscale=2, draw_trajectory=False)
        added = next(r.report for r in result.records if r.stage == "post.boundary")["newly_occupied"]
        on_path = path_occupancy(ternary.cells, ternary.geometry, ternary.frame_xy)["path_occupied"]
        lines.append(f"boundary {method:<9} newly occupied: {added}   occupied on the driven path: {on_path}")
        pair.append(_label(_crop(img, (420, 500, 960, 1000)), f"{method}: +{added} occupied, {on_path} on path"))
    cv2.imwrite(str(DOCS / "boundary_compare.png"), np.hstack(pair))
    print("\n".join(lines))


if __name__ == "__main__":
    main(*sys.argv[1:])

"""The sparse maps' free space before and after (docs/free-space.md): ``python docs/figures_free_space_sparse.py``.

Writes ``docs/free_space_sparse.png``: for 7-Scenes redkitchen (``configs/compare_7scenes.yaml``, sparse vs the
dense map; needs ../shared/data, else that row is skipped) and the demo's synthetic building (sparse vs the exact
solid truth), the sparse map before (footprint free space, thresholds 0.55 / 0.50: the configs before issue 10's
free margin) and after (the configs: band free space, ``ground_end: ray``, ``free_margin: 0.20``, thresholds
1.0 / 0.99), scored by ``eval.compare`` (``stages.eval.compare_maps``). The colours are the overlay's
(``stages.eval.files.overlay_image``) with its red split in two: **red**, an obstacle of the reference the map
calls free (``false_free``: a robot would drive into it); **pink**, one the map leaves unknown (missed, but safe).
OpenCV only (no matplotlib).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np

from pipeline.cli import demo_config
from pipeline.runner import run
from stages.eval.files import overlay_image
from stages.eval.metrics import compare_maps
from stages.model import FREE, OCCUPIED, UNKNOWN

DOCS = Path(__file__).resolve().parent
CONFIGS = DOCS.parent / "configs"
BEFORE = ["sparse.counters.free_space=footprint", "sparse.counters.ground_end=visit",
          "sparse.counters.free_margin=0", "sparse.map.free_thresh=0.55", "sparse.map.occupied_thresh=0.50"]
FALSE_FREE = (30, 30, 230)     # BGR red
UNKNOWN_OBSTACLE = (190, 170, 250)  # BGR pink


def panel(result, reference: str, title: str, upscale: int) -> np.ndarray:
    """The overlay of ``result``'s ``sparse.map`` against ``reference``, false free red, unknown obstacles pink."""
    ref = result[reference]["reference" if reference == "scene" else "ternary"]
    comparison = compare_maps(result["sparse.map"]["ternary"], ref)
    img = overlay_image(comparison)
    m, r = comparison.map_cells[::-1], comparison.ref_cells[::-1]
    img[(r == OCCUPIED) & (m == FREE)] = FALSE_FREE
    img[(r == OCCUPIED) & (m == UNKNOWN)] = UNKNOWN_OBSTACLE
    ys, xs = np.nonzero(r != UNKNOWN)  # crop to what the reference knows (the lattices' extents differ)
    img = img[max(ys.min() - 4, 0):ys.max() + 5, max(xs.min() - 4, 0):xs.max() + 5]
    img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    s = comparison.metrics
    lines = [title, f"false_free {s['false_free']:.3f}, accuracy {s['accuracy']:.3f}",
             f"completeness {s['completeness']:.3f}"]
    band = np.full((80, img.shape[1], 3), 255, np.uint8)
    for i, text in enumerate(lines):
        cv2.putText(band, text, (8, 22 + 25 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([band, img])


def row(panels: list[np.ndarray], gap: int = 12) -> np.ndarray:
    height = max(p.shape[0] for p in panels)
    padded = [np.vstack([p, np.full((height - p.shape[0], p.shape[1], 3), 255, np.uint8)]) for p in panels]
    spacer = np.full((height, gap, 3), 255, np.uint8)
    return np.hstack([padded[0], spacer, padded[1]])


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = []
        if (DOCS.parent.parent / "shared" / "data" / "7scenes_redkitchen").is_dir():
            cases.append((CONFIGS / "compare_7scenes.yaml", "dense.map", "7-Scenes, sparse vs dense", 3))
        else:
            print("skipping 7-Scenes: ../shared/data/7scenes_redkitchen is absent")
        cases.append((demo_config(), "scene", "demo, sparse vs solid truth", 2))
        for config, reference, name, upscale in cases:
            before = run(config, output_dir=Path(tmp) / "before", overrides=BEFORE)
            after = run(config, output_dir=Path(tmp) / "after")
            rows.append(row([panel(before, reference, f"{name}: before", upscale),
                             panel(after, reference, f"{name}: after", upscale)]))
    width = max(r.shape[1] for r in rows)
    out = [np.hstack([r, np.full((r.shape[0], width - r.shape[1], 3), 255, np.uint8)]) for r in rows]
    legend = np.full((92, width, 3), 255, np.uint8)
    entries = (((255, 255, 255), "both free"), ((0, 0, 0), "both occupied"), (FALSE_FREE, "obstacle called free"),
               (UNKNOWN_OBSTACLE, "obstacle left unknown"), ((220, 120, 20), "extra obstacle"),
               ((80, 190, 240), "free left unknown"), ((205, 205, 205), "reference unknown"))
    for i, (colour, text) in enumerate(entries):
        x, y = 8 + 250 * (i % 3), 9 + 28 * (i // 3)
        cv2.rectangle(legend, (x, y), (x + 16, y + 16), colour, -1)
        cv2.rectangle(legend, (x, y), (x + 16, y + 16), (90, 90, 90), 1)
        cv2.putText(legend, text, (x + 22, y + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(DOCS / "free_space_sparse.png"), np.vstack([*out, legend]))


if __name__ == "__main__":
    main()

"""Regenerate the README's pictures: ``python docs/figures.py`` (the real-data ones need ../shared/data).

- ``demo.png``: the embedded default — truth, sparse map, depth map, depth map vs truth;
- ``kitti00.png``, ``tum_fr3.png``, ``csc_cam.png``: the ORB-SLAM seed dumps;
- ``kitti00_eval.png``: KITTI 00 in metres with the planned paths of ``eval.navigability``;
- ``compare_7scenes.png``: 7-Scenes, the sparse keypoint map, the dense depth map and their overlay.

The classification and depth/laser figures have their own scripts (``figures_classify.py``,
``figures_depth.py``).
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from pipeline.cli import demo_config
from pipeline.runner import run

DOCS = Path(__file__).resolve().parent
CONFIGS = DOCS.parent / "configs"


def labelled(path: Path, text: str, height: int) -> np.ndarray:
    """The PNG at ``path`` scaled to ``height`` pixels, with ``text`` in a white band on top."""
    img = cv2.imread(str(path))
    img = cv2.resize(img, (round(img.shape[1] * height / img.shape[0]), height), interpolation=cv2.INTER_AREA)
    band = np.full((34, img.shape[1], 3), 255, np.uint8)
    cv2.putText(band, text, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.65, (0, 0, 0), 2, cv2.LINE_AA)
    return np.vstack([band, img])


def side_by_side(panels: list[np.ndarray], gap: int = 10) -> np.ndarray:
    spacer = np.full((panels[0].shape[0], gap, 3), 255, np.uint8)
    out = [panels[0]]
    for panel in panels[1:]:
        out += [spacer, panel]
    return np.hstack(out)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        run(demo_config(), output_dir=out / "demo", echo=print)
        d = out / "demo"
        cv2.imwrite(str(DOCS / "demo.png"), side_by_side([
            labelled(d / "truth.png", "exact ground truth (observed area)", 420),
            labelled(d / "sparse_map.png", "sparse feature map", 420),
            labelled(d / "depth_map.png", "Kinect-depth map", 420),
            labelled(d / "depth_vs_truth.png", "depth map vs truth", 420)]))
        for name in ("kitti00", "tum_fr3", "csc_cam"):
            try:
                run(CONFIGS / f"{name}.yaml", output_dir=out / name, echo=print)
            except Exception as exc:  # real data absent
                print(f"skipping {name}: {exc}")
                continue
            shutil.copy(out / name / f"{name}.png", DOCS / f"{name}.png")
        try:
            run(CONFIGS / "kitti00_eval.yaml", output_dir=out / "kitti00_eval", echo=print)
            img = cv2.imread(str(out / "kitti00_eval" / "kitti00_eval_navigability.png"))
            scale = 800 / img.shape[1]
            cv2.imwrite(str(DOCS / "kitti00_eval.png"),
                        cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
        except Exception as exc:
            print(f"skipping kitti00_eval: {exc}")
        try:
            run(CONFIGS / "compare_7scenes.yaml", output_dir=out / "compare_7scenes", echo=print)
            c = out / "compare_7scenes"
            cv2.imwrite(str(DOCS / "compare_7scenes.png"), side_by_side([
                labelled(c / "sparse_map.png", "sparse ORB keypoints", 360),
                labelled(c / "dense_map.png", "dense Kinect depth", 360),
                labelled(c / "sparse_vs_dense.png", "sparse vs dense", 360)]))
        except Exception as exc:
            print(f"skipping compare_7scenes: {exc}")


if __name__ == "__main__":
    main()

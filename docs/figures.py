"""Regenerate the README's pictures: ``python docs/figures.py`` (needs ../shared/data for the real ones)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from pipeline.cli import demo_config
from pipeline.runner import run

DOCS = Path(__file__).resolve().parent
CONFIGS = DOCS.parent / "configs"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        run(demo_config(), output_dir=out / "demo", echo=print)
        shutil.copy(out / "demo" / "map.png", DOCS / "demo.png")
        for name in ("kitti00", "tum_fr3", "csc_cam"):
            config = CONFIGS / f"{name}.yaml"
            try:
                run(config, output_dir=out / name, echo=print)
            except Exception as exc:  # real data absent
                print(f"skipping {name}: {exc}")
                continue
            shutil.copy(out / name / f"{name}.png", DOCS / f"{name}.png")


if __name__ == "__main__":
    main()

"""Score the map of every CARMEN log against its published map picture (``*-corrected.png``), scale unknown.

    python bench/carmen_published.py [--data DIR] [--out DIR] [--markdown]

Each log is mapped as ``cloudgrid run configs/carmen_intel.yaml --set load.carmen.path=LOG`` maps it (through
the stage cache), its ``*-corrected.png`` is read as a ternary picture (:func:`stages.io.map_image.read_map_image`,
default grey-level classes) and the two are compared with ``align image`` and ``image_scale search``: the
scale is found, not given. The table gives the accuracy, the other headline metrics and the scale found
(metres per picture pixel), plus the seconds the comparison took.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pipeline.runner import run
from stages.eval.metrics import compare_maps
from stages.io.map_image import read_map_image

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "carmen_intel.yaml"
DATA = ROOT.parent / "shared" / "data" / "carmen"
COLUMNS = ("completeness", "accuracy", "ratio_correct", "f1", "f1_within", "false_free")


def log_name(path: Path) -> str:
    return path.name.removesuffix(".gz").removesuffix(".log").removesuffix("-corrected")


def score_log(log: Path, out: Path) -> dict:
    """Map ``log``, compare it with the picture beside it; the row of the table."""
    name = log_name(log)
    result = run(CONFIG, overrides=[f"load.carmen.path={log}"], output_dir=out / name)
    ternary = result["post.threshold"]["ternary"]
    picture = log.parent / f"{name}-corrected.png"
    reference = read_map_image(picture)
    start = time.perf_counter()
    try:
        comparison = compare_maps(ternary, reference, align="image", image_scale="search")
    except ValueError as exc:
        return {"log": name, "failed": str(exc), "seconds": time.perf_counter() - start}
    seconds = time.perf_counter() - start
    m, a = comparison.metrics, comparison.alignment
    return {"log": name, **{k: float(m[k]) for k in COLUMNS}, "ref_pixel_size": a["ref_pixel_size"],
            "rotation_deg": a["rotation_deg"], "score": a["score"], "picture": f"{reference.geometry.width}x"
            f"{reference.geometry.height}", "seconds": seconds}


def markdown(rows: list[dict]) -> str:
    head = ("| log | picture (px) | scale found (m/px) | rotation (°) | ECC score | "
            + " | ".join(COLUMNS) + " | compare s |")
    lines = [head, "|---" * (len(COLUMNS) + 6) + "|"]
    for r in rows:
        if "failed" in r:
            lines.append(f"| {r['log']} | failed: {r['failed']} |" + " |" * (len(COLUMNS) + 4))
            continue
        cells = [r["log"], r["picture"], f"{r['ref_pixel_size']:.4f}", f"{r['rotation_deg']:.1f}",
                 f"{r['score']:.3f}", *(f"{r[k]:.3f}" for k in COLUMNS), f"{r['seconds']:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "carmen_published")
    parser.add_argument("--only", action="append", default=[], help="only these logs (repeatable)")
    args = parser.parse_args()
    logs = sorted(p for p in args.data.glob("*-corrected.log.gz") if not args.only or log_name(p) in args.only)
    if not logs:
        raise SystemExit(f"no CARMEN logs in {args.data}")
    rows = []
    for log in logs:
        rows.append(score_log(log, args.out))
        r = rows[-1]
        if "failed" in r:
            print(f"{r['log']:<20} failed: {r['failed']}", flush=True)
            continue
        print(f"{r['log']:<20} accuracy {r['accuracy']:.3f}  scale {r['ref_pixel_size']:.4f} m/px  "
              f"rotation {r['rotation_deg']:.1f}°  ECC {r['score']:.3f}  ({r['seconds']:.1f} s)", flush=True)
    print()
    print(markdown(rows), end="")


if __name__ == "__main__":
    main()

"""The sparse maps' free-space rules on 7-Scenes and the demo's building, scored by eval.compare, in one process.

    python bench/free_space_sparse.py [--seeds 1 2 3] [--json FILE]

Each sparse cloud is loaded once by its config's own loader and cached: 7-Scenes redkitchen
(``configs/compare_7scenes.yaml``: ``sparse.keypoints`` and the dense reference ``dense.map``; skipped
without ../shared/data) and the demo (``pipeline/demo.yaml``: ``sparse.band`` and the exact truth of
``load.synthetic`` seed 0). Then ``grid.counters`` runs with each rule of ``RULES`` on top of the config's
grid params, ``post.probability`` (``visit_thresh: 0``) and ``post.threshold`` make the ternary map, and
``eval.compare`` (``stages.eval.compare_maps``) scores it against the reference (for the demo also against
the observable truth, ``reference_obstacles: surfaces``). The band is the configs': 0.10 … 1.20 m on
7-Scenes, 0.10 … 0.60 m on the demo. ``--seeds`` adds other ``load.synthetic`` seeds of the demo's building
(about a minute each to render). The stage cache of ``pipeline.run`` is the default one
(``$CLOUDGRID_CACHE_DIR``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from synthetic_depth import run_stage

ROOT = Path(__file__).resolve().parents[1]
ANY_HIT = {"free_thresh": 1.0, "occupied_thresh": 0.99}  # occupied once hit, free only if never hit
VOTES = {"free_thresh": 0.55, "occupied_thresh": 0.50}  # the configs' cut before
BAND_RAY = {"free_space": "band", "ground_end": "ray"}
#: name → (grid.counters params on top of the config's grid and band, post.threshold cut)
RULES = {
    "footprint (before)": ({"free_space": "footprint"}, VOTES),
    "footprint, occupied once hit": ({"free_space": "footprint"}, ANY_HIT),
    "footprint, occupied once hit, free_margin 0.20": ({"free_space": "footprint", "free_margin": 0.2}, ANY_HIT),
    "band, ground_end ray": (BAND_RAY, VOTES),
    "band, ground_end ray, occupied once hit": (BAND_RAY, ANY_HIT),
    "band, ground_end ray, free_margin 0.20": ({**BAND_RAY, "free_margin": 0.2}, VOTES),
    **{f"band, ground_end ray, occupied once hit, free_margin {m:.2f}": ({**BAND_RAY, "free_margin": m}, ANY_HIT)
       for m in (0.05, 0.10, 0.15, 0.16, 0.20, 0.25)},
    "column 10, column_free bottom": ({"free_space": "column", "column_free": "bottom"}, VOTES),
    "column 10, column_free bottom, occupied once hit": ({"free_space": "column", "column_free": "bottom"}, ANY_HIT),
    "column 10, ground_end ray, occupied once hit, free_margin 0.20": (
        {"free_space": "column", "ground_end": "ray", "free_margin": 0.2}, ANY_HIT),
}
KEYS = ("completeness", "accuracy", "false_free", "false_free_cells", "f1_within")
GRID_7SCENES = {"resolution": 0.05, "extent": "fixed", "x_min": -4.0, "x_max": 5.0, "y_min": -1.0, "y_max": 5.0,
                "local_counters": True, "min_obstacle_height": 0.10, "max_obstacle_height": 1.20}
GRID_DEMO = {"resolution": 0.05, "extent": "auto", "padding": 0.5, "local_counters": True,
             "min_obstacle_height": 0.10, "max_obstacle_height": 0.60}


def cases(seeds: list[int]) -> list[tuple[str, object, object, dict, tuple[str, ...]]]:
    """``(name, sparse cloud, reference, grid params, reference_obstacles)`` of every data set."""
    from pipeline.cli import demo_config
    from pipeline.runner import run

    out = []
    if (ROOT.parent / "shared" / "data" / "7scenes_redkitchen").is_dir():
        r = run(ROOT / "configs" / "compare_7scenes.yaml", output_dir="/tmp/cloudgrid_bench_fs_sparse/7scenes")
        out.append(("7-Scenes redkitchen vs dense", r["sparse.keypoints"]["cloud"], r["dense.map"]["ternary"],
                    GRID_7SCENES, ("solid",)))
    r = run(demo_config(), output_dir="/tmp/cloudgrid_bench_fs_sparse/demo")
    out.append(("demo seed 0 vs truth", r["sparse.band"]["cloud"], r["scene"]["reference"], GRID_DEMO,
                ("solid", "surfaces")))
    for seed in seeds:
        scene = run_stage("load.synthetic", {}, seed=seed, rooms_x=2, rooms_y=2, frames=90, keyframes=45,
                          min_obstacle_height=0.10, max_obstacle_height=0.60, reference_area="observed")
        cloud = run_stage("classify.height", {"cloud": scene["cloud"]}, height_reference="floor",
                          min_obstacle_height=0.10, max_obstacle_height=0.60)["cloud"]
        out.append((f"demo seed {seed} vs truth", cloud, scene["reference"], GRID_DEMO, ("solid", "surfaces")))
    return out


def main() -> None:
    from stages.eval.metrics import compare_maps

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="*", default=[])
    parser.add_argument("--json", help="write the results here too")
    args = parser.parse_args()
    results: dict = {}
    for name, cloud, reference, grid, obstacles in cases(args.seeds):
        for rule, (params, cut) in RULES.items():
            counters = run_stage("grid.counters", {"cloud": cloud}, **grid, **params)
            probability = run_stage("post.probability", counters, visit_thresh=0)
            ternary = run_stage("post.threshold", probability, **cut)["ternary"]
            for kind in obstacles:
                m = compare_maps(ternary, reference, reference_obstacles=kind).metrics
                row = {k: round(float(m[k]), 4) for k in KEYS}
                results.setdefault(f"{name} ({kind})", {})[rule] = row
                print(f"| {name} ({kind}) | {rule} | " + " | ".join(f"{row[k]:g}" for k in KEYS) + " |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

"""Issue 13 item 3: start-up imports only what a command needs.

Each command runs in a fresh interpreter through a small runner that calls ``pipeline.cli.main`` and then
writes ``sorted(sys.modules)`` to a file. ``cloudgrid --help``, ``stages``, ``validate`` and a fully cached
run must not have imported Open3D, OpenCV, scikit-image, numba, SciPy or rich: those load inside the stage
(or library function) that uses them. ``--help``, ``stages`` and ``validate`` import no NumPy either
(declarations import it inside their run wrappers; params validators do without it), and ``--help`` and
``stages`` no pydantic. No timing here; ``bench/speed.py`` times the commands.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline import run
from pipeline.open3d_plotly import MODULE as STAND_IN
from pipeline.stage_catalogue import load_catalogue

ROOT = Path(__file__).resolve().parents[1]

#: the libraries that only a stage's work may load (a module counts with its submodules)
HEAVY = ("open3d", "cv2", "skimage", "numba", "scipy", "rich")

RUNNER = """
import json, sys
out, preload, argv = sys.argv[1], sys.argv[2], sys.argv[3:]
for name in filter(None, preload.split(",")):
    __import__(name)
from pipeline.cli import main
try:
    code = main(argv)
except SystemExit as exc:
    code = exc.code
with open(out, "w") as f:
    json.dump({"code": code, "modules": sorted(sys.modules)}, f)
"""

# a small pipeline with the kernels' stages (numba), the smoothing (OpenCV) and the normals (Open3D): its
# second run takes every stage from the cache and only the sinks write (map_server and NPZ: NumPy only)
SMALL = {
    "description": "start-up test: a tiny ORB-SLAM dump, counters and log-odds",
    "output_dir": "out",
    "stages": [
        {"stage": "load.orbslam", "params": {"trajectory": "trajectory.txt", "map_points": "points.txt", "up": "-y"}},
        {"stage": "transform.ground_frame", "params": {"up": "auto", "scale": 1.0}},
        {"stage": "classify.height",
         "params": {"height_reference": "sensor", "min_obstacle_height": -0.5, "max_obstacle_height": 0.5}},
        {"stage": "classify.slope", "params": {"normal_thresh_deg": 75.0, "search": "knn", "max_nn": 8}},
        {"stage": "grid.counters", "params": {"resolution": 0.1, "extent": "auto", "padding": 0.5}},
        {"stage": "post.smooth", "params": {"kernel_size": 3, "sigma": 0.0}},
        {"stage": "post.probability", "params": {"visit_thresh": 0}},
        {"stage": "post.threshold", "name": "sparse.map"},
        {"stage": "export.map_server", "params": {"path": "sparse.yaml"}},
        {"stage": "grid.logodds", "inputs": {"cloud": "classify.slope"}, "params": {"resolution": 0.1}},
        {"stage": "post.threshold", "name": "logodds.map", "inputs": {"probability": "grid.logodds"}},
        {"stage": "export.npz", "params": {"path": "logodds.npz"}},
    ],
}


def write_small_dump(folder: Path) -> Path:
    """A tiny ORB-SLAM dump (10 keyframes driving along +z, 300 points, 3 observations each) and its config."""
    rng = np.random.default_rng(0)
    times = np.arange(10) * 0.1
    rows = [f"{t:.6f} 0 0 {t * 5:.6f} 0 0 0 1" for t in times]
    (folder / "trajectory.txt").write_text("\n".join(rows) + "\n")
    points = rng.uniform([-3.0, -1.0, 1.0], [3.0, 0.2, 8.0], size=(300, 3))
    lines = []
    for p in points:
        seen = np.sort(rng.choice(times, size=3, replace=False))
        lines.append(" ".join(f"{v:.6f}" for v in (*p, *seen)))
    (folder / "points.txt").write_text("\n".join(lines) + "\n")
    config = folder / "small.yaml"
    config.write_text(yaml.safe_dump(SMALL, sort_keys=False))
    return config


def run_fresh(tmp_path: Path, *argv: str, preload: str = "") -> tuple[int, list[str], str]:
    """``cloudgrid ARGV`` in a fresh interpreter: (exit code, the modules it imported, its stdout)."""
    out = tmp_path / "modules.json"
    env = {**os.environ, "CLOUDGRID_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-c", RUNNER, str(out), preload, *argv], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert out.is_file(), f"the runner did not finish: {proc.stderr[-2000:]}"
    record = json.loads(out.read_text())
    return record["code"], record["modules"], proc.stdout


def heavy_in(modules: list[str]) -> list[str]:
    # (the stand-in for open3d.visualization.draw_plotly that ``import pipeline`` installs is no import of Open3D)
    return sorted({m.split(".")[0] for m in modules if m.split(".")[0] in HEAVY and m != STAND_IN})


@pytest.mark.parametrize("argv", [("--help",), ("stages",),
                                  ("validate", "configs/kitti00.yaml")], ids=" ".join)
def test_listing_and_validating_import_no_heavy_library(tmp_path, request, argv):
    if argv[0] == "validate":
        request.getfixturevalue("shared_data")  # configs/kitti00.yaml reads ../shared/data: skipped without it
    code, modules, _ = run_fresh(tmp_path, *argv)
    assert code == 0
    assert heavy_in(modules) == []
    assert "numpy" not in modules
    if argv[0] == "validate":
        assert "pipeline.stages.grid" in modules  # the registry scan did run
    if argv == ("--help",) or argv == ("stages",) and load_catalogue() is not None:
        # stages prints the generated catalogue when it is current (else tests/test_startup_catalogue.py fails)
        assert "pydantic" not in modules and "yaml" not in modules and "pipeline.stages.grid" not in modules


def test_validating_imports_no_numpy(tmp_path):
    """Every built-in declaration is imported (the registry scan) and a pipeline of ORB loading, both
    classifiers, counters, smoothing, log-odds, thresholds and the map_server (its Nav2 threshold check:
    tests/test_startup_thresholds.py) and NPZ exporters validated, without NumPy (no shared data needed)."""
    code, modules, stdout = run_fresh(tmp_path, "validate", str(write_small_dump(tmp_path)))
    assert code == 0 and ": ok (12 stages" in stdout, stdout
    assert "pipeline.stages.grid" in modules and "stages.io.map_thresholds" in modules
    assert "numpy" not in modules and heavy_in(modules) == []


def test_every_declaration_imports_without_numpy():
    """The registry's full scan (what a config imports without a current catalogue, and ``stages`` with a
    plug-in) imports every declaration module, and still no NumPy."""
    code = ("import sys\nfrom pipeline.registry import registered_stages\nn = len(registered_stages())\n"
            "print(n, 'numpy' in sys.modules, 'pipeline.stages.load.rgbd' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    count, numpy_loaded, rgbd = out.stdout.split()
    assert int(count) > 25 and numpy_loaded == "False" and rgbd == "True"


def test_the_check_sees_an_eager_import(tmp_path):
    """The check is not vacuous: a library imported at start-up (here before main) is reported."""
    code, modules, _ = run_fresh(tmp_path, "stages", preload="stages.grid.counters,stages.eval.metrics")
    assert code == 0
    assert heavy_in(modules) == ["cv2", "numba", "scipy"]


def test_cached_run_imports_no_heavy_library(tmp_path):
    config = write_small_dump(tmp_path)
    first = run(config, cache_dir=tmp_path / "cache")  # in this process: its kernels are likely loaded already
    assert [r.status for r in first.records].count("computed") == len(SMALL["stages"]) - 2
    code, modules, stdout = run_fresh(tmp_path, "run", str(config))
    assert code == 0, stdout
    statuses = re.findall(r"^\s+\[[ \d]+/\d+\] \S+\s+(\w+)", stdout, flags=re.M)
    assert statuses.count("written") == 2 and statuses.count("cached") == len(SMALL["stages"]) - 2, stdout
    assert heavy_in(modules) == []
    assert (tmp_path / "out" / "sparse.pgm").is_file() and (tmp_path / "out" / "logodds.npz").is_file()


OPEN3D_CHECK = """
import json, sys
import pipeline
import numpy as np
import open3d as o3d
cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.random.default_rng(0).random((50, 3))))
cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(8))
before = sorted({m.split(".")[0] for m in sys.modules} & {"dash", "plotly"})
from pipeline.open3d_plotly import MODULE, _real
_real()  # what the first call of o3d.visualization.draw_plotly does
print(json.dumps({"normals": len(cloud.normals), "before": before, "after": "dash" in sys.modules,
                  "draw_plotly": [o3d.visualization.draw_plotly.__module__, callable(o3d.visualization.draw_plotly)]}))
"""


def test_open3d_imports_without_its_plotly_viewer():
    """``import pipeline`` defers open3d.visualization.draw_plotly (Dash, Plotly): Open3D works without it,
    and the real module takes its place when one of its functions is first called."""
    proc = subprocess.run([sys.executable, "-c", OPEN3D_CHECK], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    record = json.loads(proc.stdout.splitlines()[-1])
    assert record == {"normals": 50, "before": [], "after": True,
                      "draw_plotly": ["open3d.visualization.draw_plotly", True]}


def test_batch_help_line_matches_its_parser():
    """``cloudgrid --help`` lists ``batch`` without building its parser: the line is the real one."""
    import argparse

    from pipeline.cli import build_parser

    def batch_help(argv: list[str]) -> str:
        sub = next(a for a in build_parser(argv)._actions if isinstance(a, argparse._SubParsersAction))
        return next(c.help for c in sub._choices_actions if c.dest == "batch")

    assert batch_help(["--help"]) == batch_help(["batch", "runs.yaml"])

"""Params of the filter / transform.align_floor / classify / post.smooth / post.boundary stages: every bad
value is reported by ``load_config`` at the offending ``config.yaml:<line>`` naming the stage and param;
good values validate; each stage runs on the synthetic room and reports what it should.

As in ``test_config.py``, the offending line of each bad config is marked with ``# <-`` (the key's line
for a problem with one param, the ``params:`` line for a problem between params).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pipeline
from pipeline.config import load_config, yaml_load
from pipeline.errors import ConfigError, StageError
from stages.model import GROUND, IGNORED, OBSTACLE, OCCUPIED

MARK = "# <-"

HEAD = """\
output_dir: out
stages:
  - stage: load.synthetic_room
    params: {keyframes: 8, points: 400}
  - stage: transform.ground_frame
"""
GRID = """\
  - stage: grid.counters
    params: {resolution: 0.1}
"""
PROB = """\
  - stage: post.probability
"""
THRESH = """\
  - stage: post.threshold
"""

#: where a stage under test goes: (text before it, text after it, its 1-based position)
PLACES = {
    "cloud": (HEAD, GRID + PROB + THRESH, 3),  # filter.*, transform.*, classify.*: on the z-up cloud
    "counters": (HEAD + GRID, PROB + THRESH, 4),  # post.smooth: on the counters
    "ternary": (HEAD + GRID + PROB + THRESH, "", 6),  # post.boundary: on the ternary map
}
PLACE_OF = {"filter.voxel": "cloud", "filter.crop": "cloud", "filter.outliers": "cloud",
            "transform.align_floor": "cloud", "classify.height": "cloud", "classify.slope": "cloud",
            "post.smooth": "counters", "post.boundary": "ternary"}
STAGES = tuple(PLACE_OF)


def lines(*items: str) -> str:
    """Block-style params, one item per line (mark the offending one with MARK)."""
    return "\n" + "".join(f"      {item}\n" for item in items)


def flow(mapping: str, mark: bool = True) -> str:
    """Flow-style params on the ``params:`` line itself, where problems between params are reported."""
    return f" {mapping}" + (f"  {MARK}\n" if mark else "\n")


def pipeline_text(stage: str, params: str | None) -> str:
    before, after, _ = PLACES[PLACE_OF[stage]]
    block = f"  - stage: {stage}\n" + (f"    params:{params}" if params is not None else "")
    return before + block + after


def position(stage: str) -> int:
    return PLACES[PLACE_OF[stage]][2]


def marked_line(text: str) -> int:
    hits = [n for n, line in enumerate(text.splitlines(), 1) if MARK in line]
    assert len(hits) == 1, "one marked line per case"
    return hits[0]


def write_config(folder: Path, text: str, name: str = "config.yaml") -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def config_problems(path: Path, **kwargs) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(path, **kwargs)
    return str(info.value).splitlines()


@pytest.fixture
def data_folder(tmp_path: Path) -> Path:
    """A folder with a config's companion files: a valid gravity file (z-up frame, pointing down)."""
    (tmp_path / "gravity.txt").write_text("0.0 0.0 -9.81\n")
    return tmp_path


# -- bad values ---------------------------------------------------------------------------------------
# (id, stage, params text, the param the problem is about (None: between params / unknown key), fragments)

M = MARK
CROP_BOUNDS = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")

BAD_PARAMS = [
    # filter.voxel
    ("voxel-size-str", "filter.voxel", lines(f"voxel_size: fine  {M}"), "voxel_size", ["'fine'", "expected float"]),
    ("voxel-size-list", "filter.voxel", lines(f"voxel_size: [0.1]  {M}"), "voxel_size",
     ["[0.1]", "expected float"]),
    ("voxel-size-bool", "filter.voxel", lines(f"voxel_size: true  {M}"), "voxel_size", ["True", "expected float"]),
    ("voxel-size-zero", "filter.voxel", lines(f"voxel_size: 0  {M}"), "voxel_size", ["greater than 0", "(got 0)"]),
    ("voxel-size-negative", "filter.voxel", lines(f"voxel_size: -0.05  {M}"), "voxel_size",
     ["greater than 0", "-0.05"]),
    ("voxel-size-nan", "filter.voxel", lines(f"voxel_size: .nan  {M}"), "voxel_size", ["greater than 0", "nan"]),
    ("voxel-unknown-key", "filter.voxel", lines(f"voxelsize: 0.1  {M}"), None,
     ["unknown param 'voxelsize'", "(did you mean 'voxel_size'?)"]),
    # filter.crop: every bound's type, then the combinations
    *[(f"crop-{b}-str", "filter.crop", lines(f"{b}: far  {M}"), b, ["'far'", "expected float"]) for b in CROP_BOUNDS],
    ("crop-x-min-list", "filter.crop", lines(f"x_min: [0, 1]  {M}"), "x_min", ["[0, 1]", "expected float"]),
    ("crop-z-max-bool", "filter.crop", lines(f"z_max: false  {M}"), "z_max", ["False", "expected float"]),
    ("crop-x-min-equals-x-max", "filter.crop", flow("{x_min: 1.0, x_max: 1.0}"), None,
     ["'x_min' (1.0) must be < 'x_max' (1.0)"]),
    ("crop-x-min-above-x-max", "filter.crop", flow("{x_min: 2, x_max: -2}"), None,
     ["'x_min' (2.0) must be < 'x_max' (-2.0)"]),
    ("crop-y-min-above-y-max", "filter.crop", flow("{y_min: 5.0, y_max: 4.0}"), None,
     ["'y_min' (5.0) must be < 'y_max' (4.0)"]),
    ("crop-z-min-above-z-max", "filter.crop", flow("{x_min: 0.0, z_min: 2.0, z_max: 0.5}"), None,
     ["'z_min' (2.0) must be < 'z_max' (0.5)"]),
    ("crop-no-bound-empty-params", "filter.crop", flow("{}"), None, ["give at least one bound"]),
    ("crop-no-bound-all-null", "filter.crop", flow("{x_min: null, z_max: null}"), None,
     ["give at least one bound (x_min ... z_max)"]),
    # BUG: a NaN bound validates, then the run fails with "no point lies inside the crop box"
    ("crop-nan-bound", "filter.crop", lines(f"x_min: .nan  {M}", "x_max: 5.0"), "x_min", ["finite number"]),
    ("crop-unknown-key", "filter.crop", lines(f"xmin: 0.0  {M}"), None,
     ["unknown param 'xmin'", "(did you mean 'x_min'?)"]),
    # filter.outliers
    ("outliers-method-invalid", "filter.outliers", lines(f"method: statistic  {M}"), "method",
     ["'statistic'", "'statistical', 'radius' or 'both'"]),
    ("outliers-method-list", "filter.outliers", lines(f"method: [radius]  {M}"), "method",
     ["['radius']", "'statistical', 'radius' or 'both'"]),
    ("outliers-nb-neighbors-float", "filter.outliers", lines(f"nb_neighbors: 2.5  {M}"), "nb_neighbors",
     ["2.5", "expected int"]),
    ("outliers-nb-neighbors-str", "filter.outliers", lines(f"nb_neighbors: '20'  {M}"), "nb_neighbors",
     ["'20'", "expected int"]),
    ("outliers-nb-neighbors-zero", "filter.outliers", lines(f"nb_neighbors: 0  {M}"), "nb_neighbors",
     ["greater than or equal to 1"]),
    ("outliers-nb-neighbors-above-max", "filter.outliers", lines(f"nb_neighbors: 1001  {M}"), "nb_neighbors",
     ["less than or equal to 1000", "1001"]),
    ("outliers-std-ratio-str", "filter.outliers", lines(f"std_ratio: two  {M}"), "std_ratio",
     ["'two'", "expected float"]),
    ("outliers-std-ratio-zero", "filter.outliers", lines(f"std_ratio: 0.0  {M}"), "std_ratio", ["greater than 0"]),
    ("outliers-std-ratio-negative", "filter.outliers", lines(f"std_ratio: -1  {M}"), "std_ratio",
     ["greater than 0", "-1"]),
    ("outliers-nb-points-float", "filter.outliers", lines(f"nb_points: 1.5  {M}"), "nb_points",
     ["1.5", "expected int"]),
    ("outliers-nb-points-zero", "filter.outliers", lines(f"nb_points: 0  {M}"), "nb_points",
     ["greater than or equal to 1"]),
    ("outliers-nb-points-above-max", "filter.outliers", lines(f"nb_points: 10001  {M}"), "nb_points",
     ["less than or equal to 10000"]),
    ("outliers-radius-list", "filter.outliers", lines(f"radius: [0.5]  {M}"), "radius", ["[0.5]", "expected float"]),
    ("outliers-radius-zero", "filter.outliers", lines(f"radius: 0  {M}"), "radius", ["greater than 0"]),
    ("outliers-radius-negative", "filter.outliers", lines("method: radius", f"radius: -0.5  {M}"), "radius",
     ["greater than 0", "-0.5"]),
    ("outliers-unknown-key", "filter.outliers", lines(f"nb_neighbours: 20  {M}"), None,
     ["unknown param 'nb_neighbours'", "(did you mean 'nb_neighbors'?)"]),
    # transform.align_floor
    ("align-method-invalid", "transform.align_floor", lines(f"method: ransack  {M}"), "method",
     ["'ransack'", "'ransac', 'gravity' or 'axis'"]),
    ("align-method-int", "transform.align_floor", lines(f"method: 1  {M}"), "method",
     ["(got 1)", "'ransac', 'gravity' or 'axis'"]),
    ("align-up-invalid", "transform.align_floor", lines(f"up: y  {M}"), "up",
     ["'y'", "'auto', '+x', '-x', '+y', '-y', '+z' or '-z'"]),
    ("align-gravity-str", "transform.align_floor", lines("method: gravity", f"gravity: down  {M}"), "gravity",
     ["'down'"]),
    ("align-gravity-scalar", "transform.align_floor", lines("method: gravity", f"gravity: 9.81  {M}"), "gravity",
     ["9.81"]),
    ("align-gravity-item-str", "transform.align_floor", lines("method: gravity", f"gravity: [0, down, 0]  {M}"),
     "gravity", ["'down'"]),
    # the wrong number of components must be reported as such, not as "required param is missing"
    ("align-gravity-two-numbers", "transform.align_floor", lines("method: gravity", f"gravity: [0, 9.81]  {M}"),
     "gravity", ["[0, 9.81]"]),
    # BUG (the next three): a YAML list never validates as the strict tuple 'gravity', so the
    # cross-field checks behind it are unreachable from a config file
    ("align-gravity-zero-vector", "transform.align_floor", flow("{method: gravity, gravity: [0, 0, 0]}"), None,
     ["'gravity' must be a non-zero vector"]),
    ("align-gravity-with-ransac", "transform.align_floor", flow("{method: ransac, gravity: [0, 0, -9.81]}"), None,
     ["'gravity'/'gravity_file' given but method is 'ransac'", "method: gravity"]),
    ("align-gravity-and-gravity-file", "transform.align_floor",
     flow("{method: gravity, gravity: [0, 0, -9.81], gravity_file: gravity.txt}"), None,
     ["method 'gravity' needs exactly one of 'gravity' or 'gravity_file'"]),
    ("align-gravity-file-with-ransac", "transform.align_floor", flow("{gravity_file: gravity.txt}"), None,
     ["'gravity'/'gravity_file' given but method is 'ransac'"]),
    ("align-gravity-file-with-axis", "transform.align_floor", flow("{method: axis, gravity_file: gravity.txt}"), None,
     ["'gravity'/'gravity_file' given but method is 'axis'"]),
    ("align-gravity-method-without-vector", "transform.align_floor", flow("{method: gravity}"), None,
     ["method 'gravity' needs exactly one of 'gravity' or 'gravity_file'"]),
    ("align-gravity-file-missing", "transform.align_floor",
     lines("method: gravity", f"gravity_file: no_such_gravity.txt  {M}"), "gravity_file",
     ["input file not found", "no_such_gravity.txt"]),
    ("align-gravity-file-int", "transform.align_floor", lines("method: gravity", f"gravity_file: 3  {M}"),
     "gravity_file", ["(got 3;"]),
    ("align-find-height-str", "transform.align_floor", lines(f"find_height: 'yes'  {M}"), "find_height",
     ["'yes'", "expected bool"]),
    ("align-find-height-int", "transform.align_floor", lines(f"find_height: 1  {M}"), "find_height",
     ["(got 1;", "expected bool"]),
    ("align-distance-threshold-str", "transform.align_floor", lines(f"distance_threshold: 2cm  {M}"),
     "distance_threshold", ["'2cm'", "expected float"]),
    ("align-distance-threshold-zero", "transform.align_floor", lines(f"distance_threshold: 0  {M}"),
     "distance_threshold", ["greater than 0"]),
    ("align-max-tilt-zero", "transform.align_floor", lines(f"max_tilt_deg: 0  {M}"), "max_tilt_deg",
     ["greater than 0"]),
    ("align-max-tilt-above-max", "transform.align_floor", lines(f"max_tilt_deg: 91  {M}"), "max_tilt_deg",
     ["less than or equal to 90", "91"]),
    ("align-min-inlier-ratio-zero", "transform.align_floor", lines(f"min_inlier_ratio: 0  {M}"),
     "min_inlier_ratio", ["greater than 0"]),
    ("align-min-inlier-ratio-above-one", "transform.align_floor", lines(f"min_inlier_ratio: 1.5  {M}"),
     "min_inlier_ratio", ["less than or equal to 1", "1.5"]),
    ("align-num-iterations-float", "transform.align_floor", lines(f"num_iterations: 100.5  {M}"), "num_iterations",
     ["100.5", "expected int"]),
    ("align-num-iterations-below-min", "transform.align_floor", lines(f"num_iterations: 9  {M}"), "num_iterations",
     ["greater than or equal to 10"]),
    ("align-num-iterations-above-max", "transform.align_floor", lines(f"num_iterations: 2000000  {M}"),
     "num_iterations", ["less than or equal to 1000000"]),
    ("align-seed-negative", "transform.align_floor", lines(f"seed: -1  {M}"), "seed", ["greater than or equal to 0"]),
    ("align-seed-float", "transform.align_floor", lines(f"seed: 1.0  {M}"), "seed", ["1.0", "expected int"]),
    ("align-seed-bool", "transform.align_floor", lines(f"seed: true  {M}"), "seed", ["True", "expected int"]),
    ("align-on-failure-invalid", "transform.align_floor", lines(f"on_failure: warn  {M}"), "on_failure",
     ["'warn'", "'error' or 'axis'"]),
    ("align-unknown-key", "transform.align_floor", lines(f"on_fail: axis  {M}"), None,
     ["unknown param 'on_fail'", "(did you mean 'on_failure'?)"]),
    # classify.height
    ("height-reference-invalid", "classify.height", lines(f"height_reference: ground  {M}"), "height_reference",
     ["'ground'", "'floor' or 'sensor'"]),
    ("height-floor-nan", "classify.height", lines(f"floor_height: .nan  {M}"), "floor_height",
     ["finite number"]),
    ("height-old-name", "classify.height", lines(f"reference: floor  {M}"), None,
     ["unknown param 'reference': it was renamed to 'height_reference'"]),
    ("height-min-str", "classify.height", lines(f"min_obstacle_height: low  {M}"), "min_obstacle_height",
     ["'low'", "expected float"]),
    ("height-min-list", "classify.height", lines(f"min_obstacle_height: [0.05]  {M}"), "min_obstacle_height",
     ["[0.05]", "expected float"]),
    ("height-max-str", "classify.height", lines(f"max_obstacle_height: 2m  {M}"), "max_obstacle_height",
     ["'2m'", "expected float"]),
    ("height-min-equals-max", "classify.height", flow("{min_obstacle_height: 1.0, max_obstacle_height: 1.0}"), None,
     ["'min_obstacle_height' (1.0) must be < 'max_obstacle_height' (1.0)"]),
    ("height-min-above-max", "classify.height", flow("{min_obstacle_height: 2, max_obstacle_height: 0.5}"), None,
     ["'min_obstacle_height' (2.0) must be < 'max_obstacle_height' (0.5)"]),
    ("height-min-above-default-max", "classify.height", flow("{min_obstacle_height: 3.0}"), None,
     ["'min_obstacle_height' (3.0) must be < 'max_obstacle_height' (2.0)"]),
    ("height-length-units-invalid", "classify.height", lines(f"length_units: feet  {M}"), "length_units",
     ["'feet'", "'map' or 'm'"]),
    ("height-unknown-key", "classify.height", lines(f"max_obstacle_hight: 2.0  {M}"), None,
     ["unknown param 'max_obstacle_hight'", "(did you mean 'max_obstacle_height'?)"]),
    # classify.slope
    ("slope-thresh-str", "classify.slope", lines(f"normal_thresh_deg: steep  {M}"), "normal_thresh_deg",
     ["'steep'", "expected float"]),
    ("slope-thresh-zero", "classify.slope", lines(f"normal_thresh_deg: 0  {M}"), "normal_thresh_deg",
     ["greater than 0"]),
    ("slope-thresh-negative", "classify.slope", lines(f"normal_thresh_deg: -5  {M}"), "normal_thresh_deg",
     ["greater than 0", "-5"]),
    ("slope-thresh-ninety", "classify.slope", lines(f"normal_thresh_deg: 90  {M}"), "normal_thresh_deg",
     ["less than 90"]),
    ("slope-search-invalid", "classify.slope", lines(f"search: knnn  {M}"), "search", ["'knnn'", "'hybrid' or 'knn'"]),
    ("slope-radius-str", "classify.slope", lines(f"radius: wide  {M}"), "radius", ["'wide'", "expected float"]),
    ("slope-radius-zero", "classify.slope", lines(f"radius: 0  {M}"), "radius", ["greater than 0"]),
    ("slope-radius-negative", "classify.slope", lines(f"radius: -0.25  {M}"), "radius", ["greater than 0"]),
    ("slope-max-nn-float", "classify.slope", lines(f"max_nn: 20.5  {M}"), "max_nn", ["20.5", "expected int"]),
    ("slope-max-nn-below-min", "classify.slope", lines(f"max_nn: 2  {M}"), "max_nn", ["greater than or equal to 3"]),
    ("slope-max-nn-above-max", "classify.slope", lines(f"max_nn: 1001  {M}"), "max_nn",
     ["less than or equal to 1000"]),
    ("slope-scope-invalid", "classify.slope", lines(f"scope: global  {M}"), "scope",
     ["'global'", "'map' or 'keyframe'"]),
    ("slope-tolerance-negative", "classify.slope", lines(f"ground_tolerance: -0.1  {M}"), "ground_tolerance",
     ["greater than or equal to 0"]),
    ("slope-floor-nan", "classify.slope", lines(f"floor_height: .nan  {M}"), "floor_height", ["finite number"]),
    ("slope-length-units-invalid", "classify.slope", lines(f"length_units: feet  {M}"), "length_units",
     ["'feet'", "'map' or 'm'"]),
    ("slope-unknown-key", "classify.slope", lines(f"normal_tresh_deg: 75.0  {M}"), None,
     ["unknown param 'normal_tresh_deg'", "(did you mean 'normal_thresh_deg'?)"]),
    # post.smooth
    ("smooth-kernel-even", "post.smooth", flow("{kernel_size: 4}"), None, ["'kernel_size' must be odd (got 4)"]),
    ("smooth-kernel-float", "post.smooth", lines(f"kernel_size: 3.0  {M}"), "kernel_size", ["3.0", "expected int"]),
    ("smooth-kernel-str", "post.smooth", lines(f"kernel_size: '3'  {M}"), "kernel_size", ["'3'", "expected int"]),
    ("smooth-kernel-zero", "post.smooth", lines(f"kernel_size: 0  {M}"), "kernel_size",
     ["greater than or equal to 1"]),
    ("smooth-kernel-above-max", "post.smooth", lines(f"kernel_size: 103  {M}"), "kernel_size",
     ["less than or equal to 101"]),
    ("smooth-sigma-negative", "post.smooth", lines(f"sigma: -1.0  {M}"), "sigma", ["greater than or equal to 0"]),
    ("smooth-sigma-str", "post.smooth", lines(f"sigma: auto  {M}"), "sigma", ["'auto'", "expected float"]),
    ("smooth-unknown-key", "post.smooth", lines(f"kernelsize: 3  {M}"), None,
     ["unknown param 'kernelsize'", "(did you mean 'kernel_size'?)"]),
    # post.boundary
    ("boundary-method-invalid", "post.boundary", lines(f"method: sobel  {M}"), "method",
     ["'sobel'", "'canny' or 'evidence'"]),
    ("boundary-low-str", "post.boundary", lines(f"low: weak  {M}"), "low", ["'weak'", "expected float"]),
    ("boundary-low-zero", "post.boundary", lines(f"low: 0  {M}"), "low", ["greater than 0"]),
    ("boundary-low-above-max", "post.boundary", lines(f"low: 2001  {M}"), "low", ["less than or equal to 2000"]),
    ("boundary-radius-float", "post.boundary", lines(f"radius: 1.5  {M}"), "radius", ["1.5", "expected int"]),
    ("boundary-radius-negative", "post.boundary", lines(f"radius: -1  {M}"), "radius", ["greater than or equal to 0"]),
    ("boundary-radius-above-max", "post.boundary", lines(f"radius: 51  {M}"), "radius", ["less than or equal to 50"]),
    ("boundary-min-hits-zero", "post.boundary", lines(f"min_hits: 0  {M}"), "min_hits", ["greater than or equal to 1"]),
    ("boundary-min-hits-float", "post.boundary", lines(f"min_hits: 2.0  {M}"), "min_hits", ["2.0", "expected int"]),
    ("boundary-unknown-key", "post.boundary", lines(f"min_hit: 2  {M}"), None,
     ["unknown param 'min_hit'", "(did you mean 'min_hits'?)"]),
]


@pytest.mark.parametrize(("stage", "params", "param_name", "fragments"), [c[1:] for c in BAD_PARAMS],
                         ids=[c[0] for c in BAD_PARAMS])
def test_bad_param_is_reported(data_folder: Path, stage: str, params: str, param_name: str | None,
                               fragments: list[str]) -> None:
    text = pipeline_text(stage, params)
    path = write_config(data_folder, text)
    problems = config_problems(path)
    assert len(problems) == 1, "\n".join(problems)  # the cases have exactly one thing wrong
    problem = problems[0]
    line = marked_line(text)
    assert problem.startswith(f"{path}:{line}: "), f"expected config.yaml:{line}: {problem}"
    assert f"config.yaml:{line}: " in problem
    assert f"stage {position(stage)} '{stage}'" in problem, problem
    marked = text.splitlines()[line - 1].strip()
    if param_name is not None:
        assert f"param '{param_name}'" in problem, problem
        assert marked.startswith(f"{param_name}:"), "the mark is on the param's key"
    else:
        unknown = [f.split("'")[1] for f in fragments if f.startswith("unknown param '")]
        assert marked.startswith(f"{unknown[0]}:" if unknown else "params:"), marked
    missing = [f for f in fragments if f not in problem]
    assert not missing, f"{missing} not in: {problem}"


def test_every_stage_and_param_has_a_bad_case() -> None:
    from pipeline.registry import all_stages

    ids = [c[0] for c in BAD_PARAMS]
    assert len(set(ids)) == len(ids), "duplicate case ids"
    registry = all_stages()
    for stage in STAGES:
        cases = [c for c in BAD_PARAMS if c[1] == stage]
        covered = {c[3] for c in cases} | {f for c in cases for f in registry[stage].params.model_fields
                                            if f"'{f}'" in " ".join(c[4])}
        assert covered >= set(registry[stage].params.model_fields), (stage, covered)
        assert any("did you mean" in " ".join(c[4]) for c in cases), f"{stage}: no misspelt-key case"


def test_every_problem_of_one_stage_is_reported_on_its_own_line(data_folder: Path) -> None:
    text = pipeline_text("filter.outliers", lines("method: ransack", "nb_neighbors: 2.5", "std_ratio: 0",
                                                  "radius: fine", "nb_neighbours: 20"))
    path = write_config(data_folder, text)
    problems = config_problems(path)
    expected = [(8, "param 'method'"), (9, "param 'nb_neighbors'"), (10, "param 'std_ratio'"),
                (11, "param 'radius'"), (12, "unknown param 'nb_neighbours' (did you mean 'nb_neighbors'?)")]
    for line, fragment in expected:
        hits = [p for p in problems if p.startswith(f"{path}:{line}: stage 3 'filter.outliers'") and fragment in p]
        assert len(hits) == 1, f"line {line} {fragment!r}:\n" + "\n".join(problems)
    assert len(problems) == len(expected), "\n".join(problems)


def test_a_bad_param_set_with_set_is_reported(data_folder: Path) -> None:
    path = write_config(data_folder, pipeline_text("classify.slope", None))
    problems = config_problems(path, overrides=["classify.slope.normal_thresh_deg=95"])
    assert len(problems) == 1 and "stage 3 'classify.slope': param 'normal_thresh_deg'" in problems[0], problems
    assert "less than 90" in problems[0]


# -- good values --------------------------------------------------------------------------------------
# (id, stage, flow-style params): each validates, and the stage's params hold exactly these values

GOOD_PARAMS = [
    ("voxel-int-size", "filter.voxel", "{voxel_size: 1}"),
    ("voxel-small", "filter.voxel", "{voxel_size: 1.0e-3}"),
    ("crop-all-bounds", "filter.crop", "{x_min: -1, x_max: 11, y_min: -1.0, y_max: 7.0, z_min: 0.0, z_max: 2.0}"),
    ("crop-one-bound", "filter.crop", "{z_max: 1.5}"),
    ("crop-negative-range", "filter.crop", "{y_min: -3.5, y_max: -0.5}"),
    ("outliers-statistical", "filter.outliers", "{method: statistical, nb_neighbors: 1000, std_ratio: 0.5}"),
    ("outliers-radius", "filter.outliers", "{method: radius, nb_points: 10000, radius: 2}"),
    ("outliers-both", "filter.outliers",
     "{method: both, nb_neighbors: 1, std_ratio: 3, nb_points: 1, radius: 0.1}"),
    ("align-ransac", "transform.align_floor",
     "{method: ransac, up: '+z', distance_threshold: 0.05, max_tilt_deg: 90, min_inlier_ratio: 1, "
     "num_iterations: 10, seed: 7, on_failure: axis}"),
    ("align-axis", "transform.align_floor", "{method: axis, up: '-y', find_height: false}"),
    ("align-gravity-file", "transform.align_floor", "{method: gravity, gravity_file: gravity.txt}"),
    # BUG: the inline gravity vector is a YAML list, which the strict tuple field rejects
    ("align-gravity-vector", "transform.align_floor", "{method: gravity, gravity: [0.0, 0.0, -9.81]}"),
    ("align-gravity-int-vector", "transform.align_floor", "{method: gravity, gravity: [0, 0, -1], find_height: false}"),
    ("height-floor", "classify.height", "{height_reference: floor, min_obstacle_height: 0, max_obstacle_height: 1.8}"),
    ("height-sensor", "classify.height",
     "{height_reference: sensor, min_obstacle_height: -1.5, max_obstacle_height: 0.5}"),
    ("slope-hybrid", "classify.slope", "{normal_thresh_deg: 89.9, search: hybrid, radius: 0.1, max_nn: 3}"),
    ("slope-knn-keyframe", "classify.slope", "{normal_thresh_deg: 1, search: knn, max_nn: 1000, scope: keyframe}"),
    ("smooth-min", "post.smooth", "{kernel_size: 1, sigma: 0}"),
    ("smooth-max", "post.smooth", "{kernel_size: 101, sigma: 2.5}"),
    ("boundary-canny", "post.boundary", "{method: canny, low: 2000}"),
    ("boundary-evidence", "post.boundary", "{method: evidence, radius: 0, min_hits: 1}"),
    ("boundary-evidence-far", "post.boundary", "{method: evidence, radius: 50, min_hits: 100}"),
]


@pytest.mark.parametrize("stage", [s for s in STAGES if s != "filter.crop"])  # a crop needs a bound
def test_defaults_validate(data_folder: Path, stage: str) -> None:
    cfg = load_config(write_config(data_folder, pipeline_text(stage, None)))
    assert [s.name for s in cfg.stages][position(stage) - 1] == stage


@pytest.mark.parametrize(("stage", "params"), [c[1:] for c in GOOD_PARAMS], ids=[c[0] for c in GOOD_PARAMS])
def test_good_params_validate(data_folder: Path, stage: str, params: str) -> None:
    cfg = load_config(write_config(data_folder, pipeline_text(stage, flow(params, mark=False))))
    sc = cfg.stages[position(stage) - 1]
    assert sc.name == stage
    for key, value in yaml_load(params).items():
        got = getattr(sc.params, key)
        if key == "gravity_file":
            assert got == str(data_folder / value)  # relative to the config's folder
        elif isinstance(value, list):
            assert tuple(got) == tuple(float(v) for v in value)
        else:
            assert got == value
            if isinstance(value, int) and not isinstance(value, bool) and isinstance(got, float):
                continue  # an int given for a float param is read as a float
            assert type(got) is type(value), (key, got, value)


def test_every_stage_has_good_values() -> None:
    assert {c[1] for c in GOOD_PARAMS} == set(STAGES)


# -- runs ---------------------------------------------------------------------------------------------


def run_stage(folder: Path, stage: str, params: str | None, name: str = "config.yaml") -> pipeline.RunResult:
    path = write_config(folder, pipeline_text(stage, flow(params, mark=False) if params else None), name)
    return pipeline.run(path, cache_dir=folder / "cache")


def report_of(result: pipeline.RunResult, stage: str) -> dict:
    return next(r.report for r in result.records if r.name == stage)


def points_in(result: pipeline.RunResult) -> int:
    return result["transform.ground_frame"]["cloud"].n_points


def test_run_filter_voxel(tmp_path: Path) -> None:
    result = run_stage(tmp_path, "filter.voxel", "{voxel_size: 0.3}")
    report = report_of(result, "filter.voxel")
    assert set(report) == {"points_before", "points_after"}
    assert report["points_before"] == points_in(result)
    assert 0 < report["points_after"] < report["points_before"]  # 0.3 m voxels merge wall points
    assert result["filter.voxel"]["cloud"].n_points == report["points_after"]
    assert result.last("ternary").cells.size > 0


def test_run_filter_crop(tmp_path: Path) -> None:
    result = run_stage(tmp_path, "filter.crop", "{x_min: 1.0, z_max: 2.0}")
    report = report_of(result, "filter.crop")
    assert set(report) == {"points_before", "points_after"}
    assert report["points_before"] == points_in(result)
    assert 0 < report["points_after"] < report["points_before"]
    cloud = result["filter.crop"]["cloud"]
    assert cloud.n_points == report["points_after"]
    assert (cloud.points[:, 0] >= 1.0).all() and (cloud.points[:, 2] <= 2.0).all()


def test_run_filter_crop_with_nothing_inside_is_a_stage_error(tmp_path: Path) -> None:
    with pytest.raises(StageError, match="no point lies inside the crop box") as info:
        run_stage(tmp_path, "filter.crop", "{x_min: 100.0}")
    assert info.value.stage == "filter.crop"


@pytest.mark.parametrize("method", ["statistical", "radius", "both"])
def test_run_filter_outliers(tmp_path: Path, method: str) -> None:
    result = run_stage(tmp_path, "filter.outliers", f"{{method: {method}, nb_points: 2, radius: 0.5}}")
    report = report_of(result, "filter.outliers")
    assert set(report) == {"points_before", "points_after"}
    assert report["points_before"] == points_in(result)
    assert 0 < report["points_after"] <= report["points_before"]
    assert result["filter.outliers"]["cloud"].n_points == report["points_after"]


def test_run_transform_align_floor_gravity_file(data_folder: Path) -> None:
    result = run_stage(data_folder, "transform.align_floor",
                       "{method: gravity, gravity_file: gravity.txt, find_height: false}")
    report = report_of(result, "transform.align_floor")
    assert report["method"] == "gravity"
    cloud, before = result["transform.align_floor"]["cloud"], result["transform.ground_frame"]["cloud"]
    assert cloud.up == "+z"
    # gravity (0, 0, -g) in a z-up frame: up stays +z, x stays x, nothing moves
    np.testing.assert_allclose(cloud.points, before.points, atol=1e-9)


def test_run_transform_align_floor_axis(tmp_path: Path) -> None:
    result = run_stage(tmp_path, "transform.align_floor", "{method: axis, find_height: false}")
    assert report_of(result, "transform.align_floor") == {"method": "axis"}
    assert result["transform.align_floor"]["cloud"].up == "+z"


# The synthetic room has points on its walls and boxes only: no floor, no box tops. RANSAC finds only
# vertical planes, so there is no plausible floor.

def test_align_floor_without_a_floor_fails_with_a_clear_stage_error(tmp_path: Path) -> None:
    with pytest.raises(StageError, match="no plausible floor") as info:
        run_stage(tmp_path, "transform.align_floor", "{method: ransac, on_failure: error}")
    assert info.value.stage == "transform.align_floor"
    assert str(info.value).startswith("stage 'transform.align_floor': ")
    assert "on_failure: axis" in str(info.value)  # says how to get past it
    # the default is on_failure: error
    with pytest.raises(StageError, match="no plausible floor"):
        run_stage(tmp_path, "transform.align_floor", None, name="default.yaml")


def test_align_floor_without_a_floor_falls_back_to_the_axis(tmp_path: Path) -> None:
    result = run_stage(tmp_path, "transform.align_floor", "{method: ransac, on_failure: axis}")
    report = report_of(result, "transform.align_floor")
    assert report["fallback"] == "axis"
    assert report["method"] == "ransac"
    assert report["floor_height"] == 0.0
    cloud, before = result["transform.align_floor"]["cloud"], result["transform.ground_frame"]["cloud"]
    assert cloud.up == "+z"
    np.testing.assert_allclose(cloud.points, before.points, atol=1e-9)  # the up axis alone: no change
    assert result.last("ternary").cells.size > 0  # and the rest of the pipeline runs on


def test_align_floor_on_the_raw_cloud_without_a_floor(tmp_path: Path) -> None:
    """Directly on the loader's y-down cloud (no ground_frame): the fallback is ground_frame's rotation."""
    text = (HEAD.replace("  - stage: transform.ground_frame\n", "")
            + "  - stage: transform.align_floor\n    params: {on_failure: axis}\n" + GRID + PROB + THRESH)
    result = pipeline.run(write_config(tmp_path, text), cache_dir=tmp_path / "cache")
    assert report_of(result, "transform.align_floor")["fallback"] == "axis"
    reference = pipeline.run(write_config(tmp_path, HEAD, "ref.yaml"), cache_dir=tmp_path / "cache")
    np.testing.assert_allclose(result["transform.align_floor"]["cloud"].points,
                               reference["transform.ground_frame"]["cloud"].points, atol=1e-9)
    with pytest.raises(StageError, match="no plausible floor"):
        pipeline.run(write_config(tmp_path, text.replace("{on_failure: axis}", "{on_failure: error}"), "err.yaml"),
                     cache_dir=tmp_path / "cache")


def test_align_floor_height_search_error_names_the_tolerance_it_used(tmp_path: Path) -> None:
    """method axis/gravity with find_height searches planes within 5° of up, not within max_tilt_deg."""
    with pytest.raises(StageError, match="no plausible floor") as info:
        run_stage(tmp_path, "transform.align_floor", "{method: axis, find_height: true, max_tilt_deg: 20}")
    # BUG: the message says "none within 20.0° of up" although the search used 5°
    assert "within 5.0° of up" in str(info.value), str(info.value)


def test_align_floor_on_a_nearly_empty_cloud_is_a_stage_error(tmp_path: Path) -> None:
    text = (HEAD + "  - stage: filter.voxel\n    params: {voxel_size: 1000.0}\n"  # one voxel: one point
            + "  - stage: transform.align_floor\n    params: {on_failure: axis}\n" + GRID + PROB + THRESH)
    with pytest.raises(StageError, match="fewer than 3 points") as info:
        pipeline.run(write_config(tmp_path, text), cache_dir=tmp_path / "cache")
    assert info.value.stage == "transform.align_floor"


def test_outliers_removing_every_point_is_reported_by_filter_outliers(tmp_path: Path) -> None:
    """Like filter.crop, an outlier filter that leaves no point must say so itself (not grid.counters)."""
    text = (HEAD + "  - stage: filter.voxel\n    params: {voxel_size: 1000.0}\n"  # one point left
            + "  - stage: filter.outliers\n" + GRID + PROB + THRESH)
    with pytest.raises(StageError) as info:
        pipeline.run(write_config(tmp_path, text), cache_dir=tmp_path / "cache")
    # BUG: the empty cloud passes silently and grid.counters fails with "cloud has no observations"
    assert info.value.stage == "filter.outliers", str(info.value)


@pytest.mark.parametrize("reference", ["floor", "sensor"])
def test_run_classify_height(tmp_path: Path, reference: str) -> None:
    lo, hi = (0.3, 2.0) if reference == "floor" else (-0.9, 0.8)  # the sensors are 1.2 m up
    result = run_stage(tmp_path, "classify.height",
                       f"{{height_reference: {reference}, min_obstacle_height: {lo}, max_obstacle_height: {hi}}}")
    report = report_of(result, "classify.height")
    assert set(report) == {"obstacle", "ground", "ignored"}
    assert report["obstacle"] + report["ground"] + report["ignored"] == points_in(result)
    assert min(report.values()) > 0  # walls span 0.05-2.45 m: every band holds points
    cloud = result["classify.height"]["cloud"]
    assert [int((cloud.point_class == c).sum()) for c in (OBSTACLE, GROUND, IGNORED)] == \
        [report["obstacle"], report["ground"], report["ignored"]]
    if reference == "floor":
        z = cloud.points[:, 2]
        assert (z[cloud.point_class == GROUND] < lo).all() and (z[cloud.point_class == IGNORED] > hi).all()


@pytest.mark.parametrize("scope", ["map", "keyframe"])
def test_run_classify_slope(tmp_path: Path, scope: str) -> None:
    result = run_stage(tmp_path, "classify.slope", f"{{scope: {scope}, search: hybrid}}")
    report = report_of(result, "classify.slope")
    assert set(report) == {"obstacle", "ground", "ignored", "to_ground"}
    assert report["obstacle"] + report["ground"] + report["ignored"] == points_in(result)
    assert report["ignored"] == 0 and report["to_ground"] == report["ground"]  # all points were obstacles
    if scope == "map":  # every point lies on a vertical face: (almost) none is horizontal
        assert report["to_ground"] <= 0.02 * points_in(result)


def test_run_post_smooth(tmp_path: Path) -> None:
    result = run_stage(tmp_path, "post.smooth", "{kernel_size: 5, sigma: 1.0}")
    raw, smooth = result["grid.counters"]["counters"], result["post.smooth"]["counters"]
    assert smooth.visit.shape == raw.visit.shape and smooth.visit.dtype == np.float32
    # a Gaussian spreads the counts (more cells touched) but keeps their sum away from the border
    assert np.isclose(smooth.visit.sum(), raw.visit.sum(), rtol=1e-3)
    assert np.isclose(smooth.occupied.sum(), raw.occupied.sum(), rtol=1e-3)
    assert (smooth.visit > 0).sum() > (raw.visit > 0).sum()
    # post.probability reads the smoothed counters
    assert report_of(result, "post.probability")["known_cells"] == int((smooth.visit > 0).sum())
    assert report_of(result, "post.smooth") == {}  # post.smooth reports nothing


@pytest.mark.parametrize("params", ["{method: canny, low: 350}", "{method: evidence, radius: 2, min_hits: 1}"])
def test_run_post_boundary(tmp_path: Path, params: str) -> None:
    result = run_stage(tmp_path, "post.boundary", params)
    report = report_of(result, "post.boundary")
    assert set(report) == {"boundary_cells", "newly_occupied"}
    assert 0 < report["newly_occupied"] <= report["boundary_cells"]
    before = report_of(result, "post.threshold")["occupied"]
    assert int((result["post.boundary"]["ternary"].cells == OCCUPIED).sum()) == before + report["newly_occupied"]

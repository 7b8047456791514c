"""Config validation, pinned by exact messages (issue 16, mutation testing of ``pipeline/config*.py``).

The contract of a bad config (docs/configs.md, ``pipeline/config.py``): every problem is one line
``<file>:<line>: <message>`` where the line is the offending key's, the message names the stage (by
position and name, ``stage 2 'g' (transform.ground_frame)``) and the param, and a misspelt name gets a
did-you-mean. ``--set`` items are blamed as ``--set <item>``. These tests compare whole lines, so a
changed word, a wrong line or a lost stage name fails them; ``tests/test_config.py`` checks fragments of
the same rules on more cases.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import pipeline.config as config_module
from pipeline.config import apply_overrides, load_config, validate_config
from pipeline.config_checks import parse_memory_size
from pipeline.errors import ConfigError
from pipeline.registry import all_stages

MARK = "# <-"
ROOM = "output_dir: out\nstages:\n  - stage: load.synthetic_room\n"
TO_TERNARY = ROOM + "  - stage: grid.counters\n  - stage: post.probability\n  - stage: post.threshold\n"
ALL_CLOUD_MAKERS = ("classify.floor_band, classify.height, classify.slope, filter.crop, filter.outliers, filter.voxel, "
                    "load.orbslam, load.rgbd, load.rgbd_keypoints, load.rosbag, load.scans, load.synthetic, "
                    "load.synthetic_room, transform.align_floor, transform.align_trajectory, transform.depth_to_cloud, "
                    "transform.ground_frame")

# (id, config text, the expected problems: (line, message) in order; a line marked "# <-" is the first's)
# {dir} is the config's folder.
EXACT = [
    # a stage's 'name' must be a non-empty string; the stage keeps its type as its name, so the next
    # problem of the same stage still names it
    ("name-not-a-string", ROOM + "  - stage: transform.ground_frame\n    name: 5\n    params: {scale: fine}\n",
     [(5, "stage 2 'transform.ground_frame': 'name' must be a string"),
      (6, "stage 2 'transform.ground_frame': param 'scale': input should be a valid number "
          "(got 'fine'; expected float)")]),
    ("name-empty", ROOM + "  - stage: transform.ground_frame\n    name: ''\n",
     [(5, "stage 2 'transform.ground_frame': 'name' must be a string")]),
    ("name-not-identifiers", ROOM + "  - stage: transform.ground_frame\n    name: a/b\n    params: {scale: 0}\n",
     [(5, "stage 2 'transform.ground_frame': 'name' must be identifiers joined by dots (letters, digits, '_', "
          "'-'; no '/' or '..'), got 'a/b'"),
      (6, "stage 2 'transform.ground_frame': param 'scale': input should be greater than 0 (got 0)")]),
    # 'enabled' must be a bool; a bad one counts as true, so the stage's wiring is still checked
    ("enabled-not-a-bool", ROOM + "  - stage: grid.counters\n    enabled: 'no'\n    inputs: {cloud: nowhere}\n",
     [(5, "stage 2 'grid.counters': 'enabled' must be true or false (got 'no')"),
      (6, "stage 2 'grid.counters': input 'cloud' names 'nowhere', which is not an earlier stage "
          "(expected one of: load.synthetic_room)")]),
    # a stage named otherwise than its type is named "'name' (type)"
    ("prefix-with-name", ROOM + "  - stage: transform.ground_frame\n    name: g\n    params:\n      scale: 0\n",
     [(7, "stage 2 'g' (transform.ground_frame): param 'scale': input should be greater than 0 (got 0)")]),
    ("unknown-stage-at-its-key", ROOM + "  - name: g\n    stage: grid.countrs\n",
     [(5, "stage 2: unknown stage 'grid.countrs' (did you mean 'grid.counters'?)")]),
    ("duplicate-name", ROOM + "  - stage: load.synthetic_room\n",
     [(4, "stage 2 'load.synthetic_room': duplicate stage name 'load.synthetic_room'; give each one a "
          "distinct 'name'")]),
    # params: non-string keys, NaN / infinity, Optional types, literals, renamed params, missing params
    ("params-non-string-key", ROOM.replace("room\n", "room\n    params:\n      1: 2\n"),
     [(4, "stage 1 'load.synthetic_room': keywords must be strings")]),
    ("params-not-finite", ROOM + "  - stage: classify.height\n    params:\n      min_obstacle_height: .nan\n"
                                 "      max_obstacle_height: 1.0\n  - stage: grid.counters\n    params:\n"
                                 "      padding: .inf\n",
     [(6, "stage 2 'classify.height': param 'min_obstacle_height': must be a finite number (got nan)"),
      (10, "stage 3 'grid.counters': param 'padding': must be a finite number (got inf)")]),
    ("optional-float-type", "stages:\n  - stage: load.orbslam\n    params:\n      trajectory: t.txt\n"
                            "      cloud: t.txt\n      max_range: far\n",
     [(6, "stage 1 'load.orbslam': param 'max_range': input should be a valid number (got 'far'; "
          "expected float | None)")]),
    ("literal", ROOM + "  - stage: classify.height\n    params:\n      height_reference: ceiling\n",
     [(6, "stage 2 'classify.height': param 'height_reference': input should be 'floor' or 'sensor' "
          "(got 'ceiling')")]),
    ("renamed-param", ROOM + "  - stage: classify.height\n    params:\n      min_height: 0.1\n",
     [(6, "stage 2 'classify.height': unknown param 'min_height': it was renamed to 'min_obstacle_height'")]),
    ("field-value-error", ROOM + "  - stage: transform.align_floor\n    params:\n      gravity: [0, 1]\n",
     [(6, "stage 2 'transform.align_floor': param 'gravity': must be 3 numbers x, y, z (got 2) (got [0, 1])")]),
    # a model-level error names no param and drops pydantic's "Value error, "
    ("model-value-error", TO_TERNARY.replace("  - stage: post.threshold\n", "  - stage: post.threshold\n"
                                            "    params: {free_thresh: 0.4, occupied_thresh: 0.5}\n"),
     [(7, "stage 4 'post.threshold': 'occupied_thresh' (0.5) must be < 'free_thresh' (0.4): both are on p_free, "
          "occupied is the low end")]),
    ("missing-param", "stages:\n  - stage: load.orbslam\n    params:\n      cloud: t.txt\n",
     [(3, "stage 1 'load.orbslam': param 'trajectory': required param is missing")]),
    ("input-folder-missing", "stages:\n  - stage: load.scans\n    params:\n      path: nofolder\n"
                             "      poses: t.txt\n",
     [(4, "stage 1 'load.scans': param 'path': input file or folder not found: {dir}/nofolder")]),
    # wiring
    ("inputs-not-a-mapping", ROOM + "  - stage: grid.counters\n    inputs: [a]\n",
     [(5, "stage 2 'grid.counters': 'inputs' must map kind → stage name")]),
    ("inputs-did-you-mean", ROOM.replace("room\n", "room\n    name: slam\n")
     + "  - stage: grid.counters\n    inputs: {cloud: slm}\n",
     [(6, "stage 2 'grid.counters': input 'cloud' names 'slm', which is not an earlier stage "
          "(did you mean 'slam'?)")]),
    ("inputs-wrong-kind-lists-the-kinds", "stages:\n  - stage: load.synthetic\n  - stage: post.probability\n"
                                          "    inputs: {counters: load.synthetic}\n",
     [(4, "stage 2 'post.probability': stage 'load.synthetic' produces cloud, depth, scans, reference, "
          "not 'counters'"),
      (3, "stage 2 'post.probability': needs a 'counters' input but no earlier stage produces one "
          "(add one of: grid.counters, post.smooth)")]),
    ("needs-an-input-at-the-stage-key", "stages:\n  - name: g\n    stage: grid.counters\n",
     [(3, f"stage 1 'g' (grid.counters): needs a 'cloud' input but no earlier stage produces one "
          f"(add one of: {ALL_CLOUD_MAKERS})")]),
    ("needs-one-of-at-the-stage-key", "stages:\n  - name: g\n    stage: grid.logodds\n",
     [(3, "stage 1 'g' (grid.logodds): needs one of the inputs 'scans', 'cloud' but no earlier stage "
          "produces one")]),
    # top level: each setting checked, each problem at its key
    ("top-level-types", "stages:\n  - stage: load.synthetic_room\noutput_dir: 5\ncache_dir: [1]\nmax_memory: lots\n"
                        "allow_outside_output: 'yes'\ndescription: [x]\n",
     [(3, "'output_dir' must be a path (got 5)"), (4, "'cache_dir' must be a path (got [1])"),
      (5, "'max_memory': expected a size such as 4GB or a number of bytes (got 'lots')"),
      (6, "'allow_outside_output' must be true or false (got 'yes')"),
      (7, "'description' must be a string (got list)")]),
    ("stages-missing-is-line-1", "description: no stages\n",
     [(1, "'stages' must be a non-empty list of {stage: ..., params: ...}")]),
    ("stages-missing-and-an-unknown-key", "description: no stages\nstage: []\n",
     [(2, "unknown top-level key 'stage' (did you mean 'stages'?)"),
      (1, "'stages' must be a non-empty list of {stage: ..., params: ...}")]),
    # every output param is checked, not only a stage's first
    ("an-output-after-other-params", TO_TERNARY + "  - stage: eval.navigability\n    params:\n      robot_radius: 0.2\n"
                                     "      image: ../nav.png\n",
     [(10, "stage 'eval.navigability': param 'image': output {dir}/nav.png is outside output_dir {dir}/out "
           "(set 'allow_outside_output: true' to allow it)")]),
    # a bad output_dir falls back to 'out'; a bad allow_outside_output to false
    ("bad-output-dir-falls-back-to-out", "output_dir: 5\nallow_outside_output: 1\n" + TO_TERNARY.split("\n", 1)[1]
     + "  - stage: export.png\n    params:\n      path: ../x.png\n",
     [(1, "'output_dir' must be a path (got 5)"), (2, "'allow_outside_output' must be true or false (got 1)"),
      (10, "stage 'export.png': param 'path': output {dir}/x.png is outside output_dir {dir}/out "
           "(set 'allow_outside_output: true' to allow it)")]),
    ("output-overwrites-an-input-folder", "output_dir: .\nstages:\n  - stage: load.scans\n"
                                          "    params: {path: scans, poses: t.txt}\n  - stage: grid.counters\n"
                                          "  - stage: post.probability\n  - stage: post.threshold\n"
                                          "  - stage: export.npz\n    params:\n      path: scans\n",
     [(10, "stage 'export.npz': param 'path': output {dir}/scans would overwrite a file the run reads "
           "(stage 'load.scans' param 'path')")]),
    ("output-overwrites-an-input-file", "output_dir: .\nstages:\n  - stage: load.scans\n"
                                        "    params: {path: scans, poses: t.txt}\n  - stage: grid.counters\n"
                                        "  - stage: post.probability\n  - stage: post.threshold\n"
                                        "  - stage: export.npz\n    params:\n      path: t.txt\n",
     [(10, "stage 'export.npz': param 'path': output {dir}/t.txt would overwrite a file the run reads "
           "(stage 'load.scans' param 'poses')")]),
]


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    (tmp_path / "t.txt").write_text("x\n")
    (tmp_path / "scans").mkdir()
    return tmp_path


def problems_of(path: Path, **kwargs) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(path, **kwargs)
    return str(info.value).splitlines()


@pytest.mark.parametrize(("text", "expected"), [c[1:] for c in EXACT], ids=[c[0] for c in EXACT])
def test_each_problem_is_exactly_one_line_at_its_key(folder: Path, text: str, expected: list) -> None:
    path = folder / "config.yaml"
    path.write_text(text)
    want = [f"{path}:{line}: {message.replace('{dir}', str(folder))}" for line, message in expected]
    assert problems_of(path) == want


def test_the_type_of_an_optional_annotated_param_is_named_without_typing(folder: Path) -> None:
    path = folder / "config.yaml"
    path.write_text(ROOM + "  - stage: transform.align_floor\n    params:\n      method: gravity\n"
                    "      gravity: down\n")
    assert problems_of(path) == [f"{path}:7: stage 2 'transform.align_floor': param 'gravity': input should be a "
                                 "valid tuple (got 'down'; expected Optional)"]


def test_a_stage_producing_nothing_says_so(folder: Path, monkeypatch) -> None:
    # no built-in stage has no outputs; a plug-in may (outputs=())
    real = all_stages()
    sink = dataclasses.replace(real["export.png"], name="test.sink", outputs=())
    monkeypatch.setattr(config_module, "all_stages", lambda: {**real, "test.sink": sink})
    path = folder / "config.yaml"
    path.write_text(TO_TERNARY + "  - stage: test.sink\n  - stage: export.png\n    inputs: {ternary: test.sink}\n")
    assert problems_of(path) == [f"{path}:9: stage 6 'export.png': stage 'test.sink' produces nothing, "
                                 "not 'ternary'"]


def test_output_dir_that_is_a_file_or_inside_one(folder: Path) -> None:
    (folder / "f").write_text("x")
    for out, what in (("f", "is"), ("f/sub", f"is inside {folder / 'f'}, which is")):
        path = folder / "config.yaml"
        path.write_text(f"stages:\n  - stage: load.synthetic_room\noutput_dir: {out}\n")
        assert problems_of(path) == [f"{path}:3: 'output_dir' {folder / out} {what} a file, not a folder"]


# -- the validated config ------------------------------------------------------------------------------


def test_the_validated_config_carries_every_setting(folder: Path, monkeypatch) -> None:
    text = ("description: two grids\nmax_memory: 1.5 GB\nallow_outside_output: true\ncache_dir: c\n"
            "stages:\n  - stage: load.synthetic_room\n  - stage: grid.counters\n    enabled: false\n"
            "  - stage: grid.counters\n    name: g2\n  - stage: post.probability\n  - stage: post.threshold\n"
            "  - stage: export.png\n    params: {path: ../outside.png}\n")
    path = folder / "config.yaml"
    path.write_text(text)
    cfg = load_config(path)
    assert cfg.source == str(path)
    assert cfg.description == "two grids"
    assert cfg.max_memory == 1610612736
    assert cfg.allow_outside_output is True
    assert cfg.raw["description"] == "two grids"
    assert cfg.output_dir == folder / "out"  # the default, relative to the config
    assert cfg.cache_dir == folder / "c"
    # the disabled stage is left out, and the stages after it are all there with their list index
    assert [(s.index, s.name) for s in cfg.stages] == [(0, "load.synthetic_room"), (2, "g2"),
                                                        (3, "post.probability"), (4, "post.threshold"),
                                                        (5, "export.png")]
    assert cfg.stages[1].inputs == {"cloud": "load.synthetic_room"}
    assert cfg.stages[1].input_kinds == {}
    assert load_config(path, cache_dir="here").cache_dir == Path.cwd() / "here"
    defaults = folder / "d.yaml"
    defaults.write_text(ROOM)
    cfg = load_config(defaults)
    assert (cfg.cache_dir, cfg.max_memory, cfg.allow_outside_output, cfg.description) == (None, None, False, "")


def test_a_ternary_stands_in_for_a_reference(folder: Path) -> None:
    # eval.compare takes a ternary and a reference: wired by name, a ternary map may serve as the reference
    text = (TO_TERNARY + "  - stage: post.threshold\n    name: other\n"
            "  - stage: eval.compare\n    inputs: {ternary: post.threshold, reference: other}\n")
    path = folder / "config.yaml"
    path.write_text(text)
    compare = load_config(path).stages[-1]
    assert compare.inputs == {"ternary": "post.threshold", "reference": "other"}
    assert compare.input_kinds == {"reference": "ternary"}
    # wiring the first input by name still wires the second by default (the latest producer)
    path.write_text(text.replace(", reference: other", "").replace("room\n", "room\n  - stage: load.synthetic\n", 1))
    compare = load_config(path).stages[-1]
    assert compare.inputs == {"ternary": "post.threshold", "reference": "load.synthetic"}
    assert compare.input_kinds == {}


def test_validate_config_checks_files_by_default(folder: Path) -> None:
    data = {"stages": [{"stage": "load.orbslam", "params": {"trajectory": "missing.txt", "cloud": "t.txt"}}]}
    with pytest.raises(ConfigError) as info:
        validate_config(data, base_dir=folder)
    assert str(info.value) == f"<dict>: stage 1 'load.orbslam': param 'trajectory': input file not found: " \
                              f"{folder / 'missing.txt'}"
    assert validate_config(data, base_dir=folder, check_files=False).stages[0].params.cloud == str(folder / "t.txt")


def test_load_config_can_skip_the_file_checks(folder: Path) -> None:
    path = folder / "config.yaml"
    path.write_text("stages:\n  - stage: load.orbslam\n    params: {trajectory: missing.txt, cloud: t.txt}\n")
    assert load_config(path, check_files=False).stages[0].params.trajectory == str(folder / "missing.txt")
    assert problems_of(path) == [f"{path}:3: stage 1 'load.orbslam': param 'trajectory': input file not found: "
                                 f"{folder / 'missing.txt'}"]


def test_where_a_problem_is_without_a_line(folder: Path) -> None:
    data = {"stages": [{"stage": "grid.countrs"}]}
    # a named source without its text: no line number
    with pytest.raises(ConfigError, match=r"^given\.yaml: stage 1: unknown stage"):
        validate_config(data, source="given.yaml")
    # a dict config never has one, even given the text
    with pytest.raises(ConfigError, match=r"^<dict>: stage 1: unknown stage"):
        validate_config(data, text="stages:\n  - stage: grid.countrs\n")


def test_input_locations_are_resolved_against_the_config(folder: Path) -> None:
    path = folder / "cfg" / "config.yaml"
    path.parent.mkdir()
    path.write_text("stages:\n  - stage: load.scans\n    params: {path: ../scans, poses: ../t.txt}\n")
    assert load_config(path).stages[0].params.path == str(folder / "scans")


# -- --set -----------------------------------------------------------------------------------------------


def test_set_items_are_blamed_for_their_problems(folder: Path) -> None:
    path = folder / "config.yaml"
    path.write_text(TO_TERNARY + "  - stage: export.png\n    params:\n      path: map.png\n")
    problems = problems_of(path, overrides=["max_memory=lots", "grid.counters.enabled=maybe",
                                            "grid.counters.resolution=fine", "export.png.path=../x.png"])
    assert problems == [
        "--set max_memory=lots: 'max_memory': expected a size such as 4GB or a number of bytes (got 'lots')",
        "--set grid.counters.enabled=maybe: stage 2 'grid.counters': 'enabled' must be true or false (got 'maybe')",
        "--set grid.counters.resolution=fine: stage 2 'grid.counters': param 'resolution': input should be a "
        "valid number (got 'fine'; expected float)",
        f"--set export.png.path=../x.png: stage 'export.png': param 'path': output {folder}/x.png is outside "
        f"output_dir {folder}/out (set 'allow_outside_output: true' to allow it)"]
    # the problems the file itself has keep their file:line beside a --set item
    path.write_text(TO_TERNARY.replace("counters\n", "counters\n    params: {resolution: 0}\n", 1))
    assert problems_of(path, overrides=["post.threshold.free_thresh=2"]) == [
        f"{path}:5: stage 2 'grid.counters': param 'resolution': input should be greater than 0 (got 0)",
        "--set post.threshold.free_thresh=2: stage 4 'post.threshold': param 'free_thresh': input should be less "
        "than or equal to 1 (got 2)"]


# (id, --set items, the raw config they give from ROOM + grid.counters)
OVERRIDES = [
    ("value-with-equals-signs", ["description=a=b"], {"description": "a=b"}),
    ("empty-value-is-empty-string", ["description="], {"description": ""}),
    ("value-that-is-not-yaml-stays-text", ["description=[oops"], {"description": "[oops"}),
    ("yaml-value", ["max_memory=1024"], {"max_memory": 1024}),
    ("only-path-keys-are-made-absolute", ["description=~/x"], {"description": "~/x"}),
    ("a-non-string-path-is-left-for-validation", ["output_dir=5"], {"output_dir": 5}),
    ("enabled-then-a-param", ["grid.counters.enabled=false", "grid.counters.resolution=0.5"],
     {"stages": [{"stage": "load.synthetic_room"},
                 {"stage": "grid.counters", "enabled": False, "params": {"resolution": 0.5}}]}),
]


@pytest.mark.parametrize(("items", "expected"), [c[1:] for c in OVERRIDES], ids=[c[0] for c in OVERRIDES])
def test_apply_overrides(items: list[str], expected: dict) -> None:
    data = {"output_dir": "out", "stages": [{"stage": "load.synthetic_room"}, {"stage": "grid.counters"}]}
    got = apply_overrides(data, items)
    assert got == {**data, **expected}
    assert data == {"output_dir": "out", "stages": [{"stage": "load.synthetic_room"}, {"stage": "grid.counters"}]}


def test_set_takes_the_longest_stage_name(folder: Path) -> None:
    # a stage named 'grid' and a stage of type 'grid.counters': grid.counters.resolution is the latter's
    data = {"stages": [{"stage": "load.synthetic_room", "name": "grid"}, {"stage": "grid.counters"}]}
    got = apply_overrides(data, ["grid.counters.resolution=0.5", "grid.keyframes=3"])
    assert got["stages"] == [{"stage": "load.synthetic_room", "name": "grid", "params": {"keyframes": 3}},
                             {"stage": "grid.counters", "params": {"resolution": 0.5}}]


@pytest.mark.parametrize(("data", "item", "message"), [
    ({"stages": None}, "grid.resolution=1", "--set 'grid.resolution=1': no stage named 'grid' in the config"),
    ({"stages": [{"stage": "grid.counters"}]}, "stages=[]",
     "--set 'stages=[]': no stage named 'stages' in the config (expected one of: grid.counters)"),
    ({"stages": [{"stage": "grid.counters"}, {"stage": "grid.counters"}]}, "grid.counters.resolution=1",
     "--set 'grid.counters.resolution=1': 2 stages match 'grid.counters'; give them distinct 'name's and use "
     "the name"),
], ids=["stages-not-a-list", "stages-is-not-settable", "ambiguous"])
def test_bad_set_items(data: dict, item: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        apply_overrides(data, [item])
    assert str(info.value) == message


def test_set_disables_a_stage_and_paths_are_relative_to_the_cwd(folder: Path, monkeypatch) -> None:
    path = folder / "cfg" / "config.yaml"
    path.parent.mkdir()
    path.write_text(ROOM + "  - stage: grid.counters\n")
    cfg = load_config(path, overrides=["grid.counters.enabled=false"])
    assert [s.name for s in cfg.stages] == ["load.synthetic_room"]
    path.write_text("stages:\n  - stage: load.scans\n    params: {path: ../scans, poses: ../t.txt}\n")
    (folder / "elsewhere" / "scans2").mkdir(parents=True)
    monkeypatch.chdir(folder / "elsewhere")
    cfg = load_config(path, overrides=["load.scans.path=scans2"])
    assert cfg.stages[0].params.path == str(folder / "elsewhere" / "scans2")


# -- max_memory ----------------------------------------------------------------------------------------

# the documented sizes: bytes, or a number with k/m/g/t (powers of 1024), an optional "i" and "B"
SIZES = [(1, 1), (1.9, 1), (1024, 1024), ("1", 1), ("10", 10), ("3b", 3), ("2k", 2048), ("100kB", 102400),
         ("512 MiB", 512 << 20), ("2g", 2 << 30), ("2G", 2 << 30), ("4GB", 4 << 30), ("1.5 GB", 1610612736),
         ("1 TB", 1 << 40)]
BAD_SIZES = [(0, "must be > 0 bytes (got 0)"), (-1, "must be > 0 bytes (got -1)"),
             (0.5, "must be > 0 bytes (got 0.5)"), (float("nan"), "must be > 0 bytes (got nan)"),
             (float("inf"), "must be > 0 bytes (got inf)"), ("0", "must be > 0 bytes (got '0')"),
             ("0.1", "must be > 0 bytes (got '0.1')"),
             (True, "expected a size such as 4GB or a number of bytes (got True)"),
             ("lots", "expected a size such as 4GB or a number of bytes (got 'lots')"),
             ("4 PB", "expected a size such as 4GB or a number of bytes (got '4 PB')"),
             (["1"], "expected a size such as 4GB or a number of bytes (got ['1'])")]


@pytest.mark.parametrize(("value", "size"), SIZES, ids=[repr(v) for v, _ in SIZES])
def test_parse_memory_size(value, size: int) -> None:
    assert parse_memory_size(value) == size


@pytest.mark.parametrize(("value", "message"), BAD_SIZES, ids=[repr(v) for v, _ in BAD_SIZES])
def test_parse_memory_size_refuses(value, message: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_memory_size(value)
    assert str(info.value) == message

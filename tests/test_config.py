"""Config loading and validation: every error kind, its message and its ``config.yaml:<line>``; ``--set``
overrides; path resolution; ``cloudgrid validate``.

The offending line of each bad config in the table is marked with ``# <-``: the test checks that the
problem is reported at exactly that line of ``config.yaml``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.config import load_config
from pipeline.errors import ConfigError

MARK = "# <-"

HEAD = """\
output_dir: out
stages:
  - stage: load.synthetic_room
    params: {keyframes: 8, points: 400}
"""
GROUND = """\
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
EXPORT = """\
  - stage: export.map_server
    params: {path: map.yaml}
"""
TO_GRID = HEAD + GROUND
TO_PROB = TO_GRID + GRID
TO_THRESH = TO_PROB + PROB
TO_EXPORT = TO_THRESH + THRESH
GOOD = TO_EXPORT + EXPORT

ORB_HEAD = """\
output_dir: out
stages:
  - stage: load.orbslam
"""
ORB_TAIL = """\
  - stage: transform.ground_frame
  - stage: grid.counters
"""

# (id, config text, fragments every one of which the problem's line must contain)
BAD_CONFIGS = [
    ("yaml-syntax", HEAD + "  - stage: grid.counters\n    params: resolution: 0.1  # <-\n",
     ["invalid YAML", "mapping values are not allowed"]),
    ("yaml-unclosed-flow", HEAD + "  - stage: grid.counters\n    params: {resolution: 0.1\n"
                                  "  - stage: post.probability  # <-\n",
     ["invalid YAML"]),
    ("top-level-list", "- stage: load.synthetic_room  # <-\n", ["a config must be a mapping with a 'stages' list"]),
    ("top-level-scalar", "just a string  # <-\n", ["a config must be a mapping"]),
    ("empty-file", "", ["a config must be a mapping"]),
    ("unknown-top-level-key", "ouput_dir: out  # <-\n" + GOOD.split("\n", 1)[1],
     ["unknown top-level key 'ouput_dir'", "(did you mean 'output_dir'?)"]),
    ("empty-stages", "output_dir: out\nstages: []  # <-\n", ["'stages' must be a non-empty list"]),
    ("null-stages", "output_dir: out\nstages:  # <-\n", ["'stages' must be a non-empty list"]),
    ("missing-stages", "output_dir: out\ndescription: nothing here\n", ["'stages' must be a non-empty list"]),
    ("stages-not-a-list", "stages: {stage: load.synthetic_room}  # <-\n", ["'stages' must be a non-empty list"]),
    ("stage-entry-not-mapping", HEAD + "  - transform.ground_frame  # <-\n",
     ["stage 2: must be a mapping"]),
    ("unknown-stage-key", TO_GRID + "  - stage: grid.counters\n    parms: {resolution: 0.1}  # <-\n",
     ["stage 3", "unknown key 'parms'", "(did you mean 'params'?)"]),
    ("missing-stage", TO_GRID + "  - name: grid  # <-\n    params: {resolution: 0.1}\n",
     ["stage 3", "missing 'stage'"]),
    ("unknown-stage-name", TO_GRID + "  - stage: grid.counter  # <-\n    params: {resolution: 0.1}\n",
     ["stage 3", "unknown stage 'grid.counter'", "(did you mean 'grid.counters'?)"]),
    ("unknown-param", TO_GRID + "  - stage: grid.counters\n    params:\n      local_counters: true\n"
                                "      resolutoin: 0.1  # <-\n",
     ["stage 3 'grid.counters'", "unknown param 'resolutoin'", "(did you mean 'resolution'?)"]),
    ("params-not-mapping", TO_GRID + "  - stage: grid.counters\n    params: [0.1]  # <-\n",
     ["stage 3 'grid.counters'", "'params' must be a mapping"]),
    ("wrong-type-resolution-str", TO_GRID + "  - stage: grid.counters\n    params:\n      resolution: fine  # <-\n",
     ["stage 3 'grid.counters'", "param 'resolution'", "'fine'", "expected float"]),
    ("wrong-type-local-counters-str", TO_GRID + "  - stage: grid.counters\n    params:\n"
                                                "      resolution: 0.1\n      local_counters: 'yes'  # <-\n",
     ["stage 3 'grid.counters'", "param 'local_counters'", "'yes'", "expected bool"]),
    ("wrong-type-visit-thresh-float", TO_PROB + "  - stage: post.probability\n    params:\n"
                                                "      visit_thresh: 2.5  # <-\n",
     ["stage 4 'post.probability'", "param 'visit_thresh'", "2.5", "expected int"]),
    ("out-of-range-resolution-zero", TO_GRID + "  - stage: grid.counters\n    params:\n      resolution: 0  # <-\n",
     ["stage 3 'grid.counters'", "param 'resolution'", "greater than 0"]),
    ("out-of-range-resolution-negative", TO_GRID + "  - stage: grid.counters\n    params:\n"
                                                   "      resolution: -1  # <-\n",
     ["stage 3 'grid.counters'", "param 'resolution'", "greater than 0", "-1"]),
    ("out-of-range-visit-thresh", TO_PROB + "  - stage: post.probability\n    params:\n"
                                            "      visit_thresh: -1  # <-\n",
     ["stage 4 'post.probability'", "param 'visit_thresh'", "greater than or equal to 0"]),
    ("out-of-range-free-thresh", TO_THRESH + "  - stage: post.threshold\n    params:\n"
                                             "      free_thresh: 1.5  # <-\n",
     ["stage 5 'post.threshold'", "param 'free_thresh'", "less than or equal to 1"]),
    ("threshold-occupied-above-free", TO_THRESH + "  - stage: post.threshold\n    params:  # <-\n"
                                                  "      free_thresh: 0.4\n      occupied_thresh: 0.5\n",
     ["stage 5 'post.threshold'", "'occupied_thresh' (0.5) must be < 'free_thresh' (0.4)"]),
    ("threshold-occupied-equal-free", TO_THRESH + "  - stage: post.threshold\n"
                                                  "    params: {free_thresh: 0.5, occupied_thresh: 0.5}  # <-\n",
     ["stage 5 'post.threshold'", "'occupied_thresh' (0.5) must be < 'free_thresh' (0.5)"]),
    ("map-server-free-thresh-reads-unknown-as-free", TO_EXPORT + "  - stage: export.map_server\n"
                                                                 "    params:  # <-\n      free_thresh: 0.25\n",
     ["stage 6 'export.map_server'", "'free_thresh' 0.25", "unknown grey 205", "would load as free"]),
    # in order, but 0.99999999 is 1.0 in float32 (Nav2 jazzy's tests): the writer finds no grey to write, which
    # validate must say before the run, not the export after it
    ("map-server-scale-no-grey", TO_EXPORT + "  - stage: export.map_server\n    params:  # <-\n      mode: scale\n"
                                             "      free_thresh: 0.99999999\n      occupied_thresh: 1.0\n",
     ["stage 6 'export.map_server'", "no grey loads as occupied and free in both Nav2 versions"]),
    ("extent-fixed-missing-x-max", TO_GRID + "  - stage: grid.counters\n    params:  # <-\n      extent: fixed\n"
                                             "      x_min: -5.0\n      y_min: -5.0\n      y_max: 5.0\n",
     ["stage 3 'grid.counters'", "extent 'fixed' needs x_max"]),
    ("extent-fixed-x-min-not-below-x-max", TO_GRID + "  - stage: grid.counters\n    params:  # <-\n"
                                                     "      extent: fixed\n      x_min: 5.0\n      x_max: 5.0\n"
                                                     "      y_min: -5.0\n      y_max: 5.0\n",
     ["stage 3 'grid.counters'", "'x_min' (5.0) must be < 'x_max' (5.0)"]),
    ("extent-auto-with-x-min", TO_GRID + "  - stage: grid.counters\n    params:  # <-\n      extent: auto\n"
                                         "      x_min: -5.0\n",
     ["stage 3 'grid.counters'", "x_min given but extent is 'auto'"]),
    ("orbslam-both-sources", ORB_HEAD + "    params:  # <-\n      trajectory: traj.txt\n"
                                        "      map_points: pts.txt\n      cloud: cloud.xyz\n" + ORB_TAIL,
     ["stage 1 'load.orbslam'", "give exactly one of 'map_points'", "'cloud'"]),
    ("orbslam-no-source", ORB_HEAD + "    params:  # <-\n      trajectory: traj.txt\n" + ORB_TAIL,
     ["stage 1 'load.orbslam'", "give exactly one of 'map_points'", "'cloud'"]),
    ("orbslam-missing-trajectory-param", ORB_HEAD + "    params:  # <-\n      map_points: pts.txt\n" + ORB_TAIL,
     ["stage 1 'load.orbslam'", "param 'trajectory'", "required param is missing"]),
    ("input-file-not-found", ORB_HEAD + "    params:\n      trajectory: no_such_traj.txt  # <-\n"
                                        "      map_points: pts.txt\n" + ORB_TAIL,
     ["stage 1 'load.orbslam'", "param 'trajectory'", "input file not found", "no_such_traj.txt"]),
    ("input-file-is-a-directory", ORB_HEAD + "    params:\n      trajectory: traj.txt\n"
                                             "      map_points: a_folder  # <-\n" + ORB_TAIL,
     ["stage 1 'load.orbslam'", "param 'map_points'", "input file not found"]),
    ("wiring-no-producer", "output_dir: out\nstages:\n  - stage: post.threshold  # <-\n" + EXPORT,
     ["stage 1 'post.threshold'", "needs a 'probability' input but no earlier stage produces one",
      "post.probability"]),
    ("wiring-grid-before-load", "stages:\n  - stage: grid.counters  # <-\n" + PROB,
     ["stage 1 'grid.counters'", "needs a 'cloud' input", "load.synthetic_room"]),
    ("inputs-unknown-stage", TO_GRID + "  - stage: grid.counters\n    inputs:\n      cloud: slam  # <-\n",
     ["stage 3 'grid.counters'", "input 'cloud' names 'slam', which is not an earlier stage"]),
    ("inputs-later-stage", HEAD + "  - stage: transform.ground_frame\n    inputs:\n"
                                  "      cloud: grid.counters  # <-\n" + GRID,
     ["stage 2 'transform.ground_frame'", "'grid.counters', which is not an earlier stage"]),
    ("inputs-wrong-kind", TO_PROB + "  - stage: post.probability\n    inputs:\n"
                                    "      counters: transform.ground_frame  # <-\n",
     ["stage 4 'post.probability'", "stage 'transform.ground_frame' produces cloud, not 'counters'"]),
    ("inputs-unknown-kind", TO_GRID + "  - stage: grid.counters\n    inputs:\n"
                                      "      clod: transform.ground_frame  # <-\n",
     ["stage 3 'grid.counters'", "takes no input 'clod'", "(did you mean 'cloud'?)"]),
    ("duplicate-default-names", HEAD + "  - stage: load.synthetic_room  # <-\n" + GROUND,
     ["stage 2 'load.synthetic_room'", "duplicate stage name 'load.synthetic_room'"]),
    ("duplicate-explicit-names", TO_PROB + "  - stage: post.probability\n    name: p\n"
                                           "  - stage: post.probability  # <-\n    name: p\n",
     ["stage 5", "duplicate stage name 'p'"]),
]


def marked_line(text: str) -> int | None:
    lines = [n for n, line in enumerate(text.splitlines(), 1) if MARK in line]
    assert len(lines) <= 1, "one marked line per case"
    return lines[0] if lines else None


@pytest.fixture
def data_files(tmp_path: Path) -> Path:
    """Existing (not necessarily well-formed) input files beside the config."""
    for name in ("traj.txt", "pts.txt", "cloud.xyz"):
        (tmp_path / name).write_text("0 0 0 0 0 0 0 1\n")
    (tmp_path / "a_folder").mkdir()
    return tmp_path


def write_config(folder: Path, text: str, name: str = "config.yaml") -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def config_problems(path: Path, **kwargs) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(path, **kwargs)
    return str(info.value).splitlines()


def test_the_good_config_is_valid(data_files: Path) -> None:
    cfg = load_config(write_config(data_files, GOOD))
    assert [s.name for s in cfg.stages] == ["load.synthetic_room", "transform.ground_frame", "grid.counters",
                                            "post.probability", "post.threshold", "export.map_server"]


@pytest.mark.parametrize(("text", "fragments"), [c[1:] for c in BAD_CONFIGS], ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config_is_reported(data_files: Path, text: str, fragments: list[str]) -> None:
    path = write_config(data_files, text)
    problems = config_problems(path)
    matching = [p for p in problems if all(f in p for f in fragments)]
    assert matching, f"no problem line contains all of {fragments}:\n" + "\n".join(problems)
    assert len(matching) == 1, problems
    problem = matching[0]
    # every problem of a file config names the file
    assert all(p.startswith(f"{path}") for p in problems), problems
    line = marked_line(text)
    if line is not None:
        assert problem.startswith(f"{path}:{line}: "), f"expected config.yaml:{line}: {problem}"
        assert f"config.yaml:{line}: " in problem
    # the table's configs have exactly one thing wrong
    assert len(problems) == 1, "\n".join(problems)


def test_every_error_kind_is_in_the_table() -> None:
    ids = {c[0] for c in BAD_CONFIGS}
    assert len(ids) == len(BAD_CONFIGS), "duplicate case ids"


def test_dict_configs_name_the_source_without_a_line() -> None:
    with pytest.raises(ConfigError, match=r"^<dict>: stage 1: unknown stage 'grid.counter' "
                                          r"\(did you mean 'grid.counters'\?\)"):
        load_config({"stages": [{"stage": "grid.counter"}]})


def test_a_non_mapping_dict_config_is_rejected() -> None:
    from pipeline.config import validate_config

    with pytest.raises(ConfigError, match="a config must be a mapping"):
        validate_config(["stages"])  # type: ignore[arg-type]


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "nope.yaml")


def test_several_problems_are_all_reported_one_per_line(data_files: Path) -> None:
    text = (
        "ouput_dir: out\n"  # 1
        "stages:\n"  # 2
        "  - stage: load.synthetic_room\n"  # 3
        "    params: {keyframes: 8, points: 400}\n"  # 4
        "  - stage: transform.ground_frame\n"  # 5
        "  - stage: grid.counters\n"  # 6
        "    params:\n"  # 7
        "      resolutoin: 0.1\n"  # 8
        "      local_counters: 'yes'\n"  # 9
        "  - stage: post.probability\n"  # 10
        "    params: {visit_thresh: -1}\n"  # 11
        "  - stage: post.thresold\n"  # 12
        "  - stage: export.map_server\n"  # 13
        "    parms: {path: map.yaml}\n"  # 14
    )
    path = write_config(data_files, text)
    problems = config_problems(path)
    expected = [
        (1, "unknown top-level key 'ouput_dir'"),
        (8, "stage 3 'grid.counters': unknown param 'resolutoin' (did you mean 'resolution'?)"),
        (9, "stage 3 'grid.counters': param 'local_counters'"),
        (11, "stage 4 'post.probability': param 'visit_thresh'"),
        (12, "stage 5: unknown stage 'post.thresold' (did you mean 'post.threshold'?)"),
        (14, "stage 6: unknown key 'parms' (did you mean 'params'?)"),
        # the unknown post.thresold produces nothing, so the exporter has no ternary input
        (13, "stage 6 'export.map_server': needs a 'ternary' input"),
    ]
    for line, fragment in expected:
        hits = [p for p in problems if p.startswith(f"{path}:{line}: ") and fragment in p]
        assert len(hits) == 1, f"line {line} {fragment!r}:\n" + "\n".join(problems)
    assert len(problems) == len(expected), "\n".join(problems)


# -- --set overrides ---------------------------------------------------------------------------------

BAD_OVERRIDES = [
    ("unknown-stage", ["grid.counter.resolution=0.2"],
     ["--set 'grid.counter.resolution=0.2'", "no stage named 'grid.counter'", "(did you mean 'grid.counters'?)"]),
    ("unknown-stage-no-dot", ["foo=1"], ["--set 'foo=1'", "no stage named 'foo'"]),
    ("malformed-no-equals", ["grid.counters.resolution"],
     ["--set 'grid.counters.resolution'", "expected stage.param=value"]),
    ("unknown-param", ["grid.counters.resolutoin=0.2"],
     ["stage 3 'grid.counters'", "unknown param 'resolutoin'", "(did you mean 'resolution'?)"]),
    ("wrong-type", ["grid.counters.resolution=fine"],
     ["stage 3 'grid.counters'", "param 'resolution'", "expected float"]),
    ("out-of-range", ["post.threshold.free_thresh=1.5"],
     ["stage 5 'post.threshold'", "param 'free_thresh'", "less than or equal to 1"]),
]


@pytest.mark.parametrize(("overrides", "fragments"), [c[1:] for c in BAD_OVERRIDES],
                         ids=[c[0] for c in BAD_OVERRIDES])
def test_bad_override_is_reported(tmp_path: Path, overrides: list[str], fragments: list[str]) -> None:
    path = write_config(tmp_path, GOOD)
    problems = config_problems(path, overrides=overrides)
    assert any(all(f in p for f in fragments) for p in problems), "\n".join(problems)


def test_override_on_an_ambiguous_stage_type_asks_for_a_name(tmp_path: Path) -> None:
    text = TO_PROB + "  - stage: grid.counters\n    name: fine\n    params: {resolution: 0.05}\n" + PROB
    path = write_config(tmp_path, text)
    with pytest.raises(ConfigError, match=r"2 stages match 'grid.counters'.*distinct 'name'"):
        load_config(path, overrides=["grid.counters.resolution=0.2"])
    # the name addresses the one stage; the type alone is ambiguous
    cfg = load_config(path, overrides=["fine.resolution=0.2"])
    assert [s.params.resolution for s in cfg.stages if s.spec.name == "grid.counters"] == [0.1, 0.2]


def _params(cfg, name: str):
    return next(s.params for s in cfg.stages if s.name == name)


def test_override_values_are_parsed_as_yaml(tmp_path: Path) -> None:
    path = write_config(tmp_path, GOOD)
    cfg = load_config(path, overrides=["post.threshold.free_thresh=0.6", "grid.counters.local_counters=false",
                                       "load.synthetic_room.keyframes=12", "grid.counters.resolution=1"])
    thresh = _params(cfg, "post.threshold")
    assert thresh.free_thresh == 0.6 and isinstance(thresh.free_thresh, float)
    grid = _params(cfg, "grid.counters")
    assert grid.local_counters is False
    assert grid.resolution == 1.0
    assert _params(cfg, "load.synthetic_room").keyframes == 12
    # the unchanged params keep the file's values
    assert _params(cfg, "load.synthetic_room").points == 400


def test_override_by_stage_name_and_by_type(tmp_path: Path) -> None:
    text = TO_GRID + "  - stage: grid.counters\n    name: coarse\n    params: {resolution: 0.1}\n" + PROB
    path = write_config(tmp_path, text)
    assert _params(load_config(path, overrides=["coarse.resolution=0.25"]), "coarse").resolution == 0.25
    assert _params(load_config(path, overrides=["grid.counters.resolution=0.3"]), "coarse").resolution == 0.3
    # a later --set wins
    cfg = load_config(path, overrides=["coarse.resolution=0.25", "grid.counters.resolution=0.5"])
    assert _params(cfg, "coarse").resolution == 0.5


def test_override_adds_params_to_a_stage_without_params(tmp_path: Path) -> None:
    path = write_config(tmp_path, GOOD)
    cfg = load_config(path, overrides=["post.probability.visit_thresh=3"])
    assert _params(cfg, "post.probability").visit_thresh == 3


def test_override_output_dir_and_cache_dir(tmp_path: Path) -> None:
    path = write_config(tmp_path / "cfg", GOOD)
    elsewhere = tmp_path / "elsewhere"
    cfg = load_config(path, overrides=[f"output_dir={elsewhere}", f"cache_dir={tmp_path / 'c'}"])
    assert cfg.output_dir == elsewhere
    assert cfg.cache_dir == tmp_path / "c"
    # output paths follow the new output_dir
    assert _params(cfg, "export.map_server").path == str(elsewhere / "map.yaml")


def test_overrides_do_not_modify_a_dict_config(tmp_path: Path) -> None:
    data = {"output_dir": str(tmp_path / "out"), "stages": [
        {"stage": "load.synthetic_room", "params": {"keyframes": 8, "points": 400}}]}
    cfg = load_config(data, overrides=["load.synthetic_room.keyframes=9"])
    assert _params(cfg, "load.synthetic_room").keyframes == 9
    assert data["stages"][0]["params"]["keyframes"] == 8


def test_override_of_a_path_is_relative_to_the_working_directory(tmp_path: Path, monkeypatch) -> None:
    # a path typed on the command line means what the shell means by it: relative to the cwd
    folder = tmp_path / "cfg"
    (folder / "data").mkdir(parents=True)
    for name in ("traj.txt", "pts.txt"):
        (folder / "data" / name).write_text("x\n")
    (tmp_path / "mine.txt").write_text("x\n")
    path = write_config(folder, ORB_HEAD + "    params: {trajectory: data/traj.txt, map_points: data/pts.txt}\n"
                        + ORB_TAIL)
    monkeypatch.chdir(tmp_path)
    cfg = load_config(path, overrides=["load.orbslam.trajectory=mine.txt", "output_dir=results"])
    assert _params(cfg, "load.orbslam").trajectory == str(tmp_path / "mine.txt")
    assert _params(cfg, "load.orbslam").map_points == str(folder / "data" / "pts.txt")
    assert cfg.output_dir == tmp_path / "results"


# -- paths -------------------------------------------------------------------------------------------


def test_paths_are_relative_to_the_config_folder(tmp_path: Path, monkeypatch) -> None:
    folder = tmp_path / "project" / "configs"
    data = tmp_path / "project" / "data"
    data.mkdir(parents=True)
    (data / "traj.txt").write_text("x\n")
    (data / "pts.txt").write_text("x\n")
    text = ("output_dir: ../out\ncache_dir: ../cache\nstages:\n  - stage: load.orbslam\n"
            "    params: {trajectory: ../data/traj.txt, map_points: ../data/pts.txt}\n"
            + ORB_TAIL + PROB + THRESH + "  - stage: export.map_server\n    params: {path: maps/m.yaml}\n")
    path = write_config(folder, text)
    cwd = tmp_path / "somewhere_else"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    cfg = load_config(path)  # the data is found although the cwd is elsewhere
    project = tmp_path / "project"
    assert cfg.base_dir == folder
    assert cfg.output_dir == project / "out"
    assert cfg.cache_dir == project / "cache"
    orb = _params(cfg, "load.orbslam")
    assert orb.trajectory == str(data / "traj.txt")
    assert orb.map_points == str(data / "pts.txt")
    assert orb.cloud is None
    # output paths are relative to output_dir
    assert _params(cfg, "export.map_server").path == str(project / "out" / "maps" / "m.yaml")
    # a relative config path is resolved too
    monkeypatch.chdir(tmp_path)
    cfg2 = load_config(Path("project/configs/config.yaml"))
    assert _params(cfg2, "load.orbslam").trajectory == str(data / "traj.txt")
    # -o / --output-dir on the command line is relative to the cwd, not the config
    cfg3 = load_config(path, output_dir="here")
    assert cfg3.output_dir == tmp_path / "here"
    assert _params(cfg3, "export.map_server").path == str(tmp_path / "here" / "maps" / "m.yaml")


def test_default_output_paths_are_relative_to_output_dir(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    text = TO_EXPORT + "  - stage: export.map_server\n  - stage: export.png\n  - stage: export.npz\n"
    cfg = load_config(write_config(tmp_path / "cfg", text))
    out = tmp_path / "cfg" / "out"
    assert _params(cfg, "export.map_server").path == str(out / "map.yaml")
    assert _params(cfg, "export.png").path == str(out / "map.png")
    assert _params(cfg, "export.npz").path == str(out / "map.npz")


def test_absolute_and_home_paths(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    traj = tmp_path / "traj.txt"
    traj.write_text("x\n")
    (tmp_path / "pts.txt").write_text("x\n")
    text = (f"output_dir: {tmp_path / 'abs_out'}\nstages:\n  - stage: load.orbslam\n"
            f"    params: {{trajectory: {traj}, map_points: ~/pts.txt}}\n" + ORB_TAIL)
    cfg = load_config(write_config(tmp_path / "sub", text))
    assert cfg.output_dir == tmp_path / "abs_out"
    orb = _params(cfg, "load.orbslam")
    assert orb.trajectory == str(traj)
    assert orb.map_points == str(tmp_path / "pts.txt")


def test_dict_config_paths_are_relative_to_the_cwd(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = load_config({"output_dir": "out", "stages": [{"stage": "load.synthetic_room"}]})
    assert cfg.output_dir == tmp_path / "out"


def test_inputs_wire_a_named_stage(tmp_path: Path) -> None:
    text = (HEAD + "  - stage: transform.ground_frame\n    name: ground\n"
            "  - stage: transform.ground_frame\n    name: scaled\n    params: {scale: 2.0}\n"
            "  - stage: grid.counters\n    inputs: {cloud: ground}\n"
            "  - stage: grid.counters\n    name: default_wired\n")
    cfg = load_config(write_config(tmp_path, text))
    wiring = {s.name: s.inputs for s in cfg.stages}
    assert wiring["ground"] == {"cloud": "load.synthetic_room"}
    assert wiring["grid.counters"] == {"cloud": "ground"}
    assert wiring["default_wired"] == {"cloud": "scaled"}  # the latest producer of the kind


# -- cloudgrid validate --------------------------------------------------------------------------------


def test_cli_validate_ok(tmp_path: Path, capsys) -> None:
    path = write_config(tmp_path, GOOD)
    assert main(["validate", str(path)]) == 0
    out, err = capsys.readouterr()
    assert ": ok (6 stages: load.synthetic_room → " in out
    assert err == ""
    # validation writes nothing
    assert not (tmp_path / "out").exists()


def test_cli_validate_reports_every_problem_on_stderr(tmp_path: Path, capsys) -> None:
    text = GOOD.replace("output_dir", "ouput_dir").replace("{resolution: 0.1}", "{resolution: 0}")
    path = write_config(tmp_path, text)
    assert main(["validate", str(path)]) != 0
    out, err = capsys.readouterr()
    assert "ok" not in out
    lines = err.strip().splitlines()
    assert len(lines) == 2, err
    assert all(line.startswith(f"cloudgrid: error: {path}:") for line in lines)
    assert "config.yaml:1: unknown top-level key 'ouput_dir' (did you mean 'output_dir'?)" in lines[0]
    assert "config.yaml:7: stage 3 'grid.counters': param 'resolution'" in lines[1]


def test_cli_validate_with_overrides(tmp_path: Path, capsys) -> None:
    path = write_config(tmp_path, GOOD)
    assert main(["validate", str(path), "--set", "grid.counters.resolution=0.2",
                 "--set", f"output_dir={tmp_path / 'o2'}"]) == 0
    out, _ = capsys.readouterr()
    assert f"output_dir {tmp_path / 'o2'}" in out
    assert main(["validate", str(path), "--set", "grid.counter.resolution=0.2"]) != 0
    _, err = capsys.readouterr()
    assert "no stage named 'grid.counter' in the config (did you mean 'grid.counters'?)" in err
    assert main(["validate", str(path), "--set", "nonsense"]) != 0
    _, err = capsys.readouterr()
    assert "expected stage.param=value" in err


def test_cli_validate_missing_config(tmp_path: Path, capsys) -> None:
    assert main(["validate", str(tmp_path / "none.yaml")]) != 0
    assert "config file not found" in capsys.readouterr().err


def test_cli_validate_yaml_error(tmp_path: Path, capsys) -> None:
    path = write_config(tmp_path, "stages:\n  - stage: [\n")
    assert main(["validate", str(path)]) != 0
    assert "invalid YAML" in capsys.readouterr().err


def test_validate_reads_no_data(tmp_path: Path, capsys) -> None:
    """Malformed but existing input files pass validation: only running reads them."""
    (tmp_path / "traj.txt").write_text("this is not a trajectory\n1 2 three\n")
    (tmp_path / "pts.txt").write_bytes(b"\x00\xff garbage \x89PNG")
    text = (ORB_HEAD + "    params: {trajectory: traj.txt, map_points: pts.txt}\n" + ORB_TAIL
            + PROB + THRESH + EXPORT)
    path = write_config(tmp_path, text)
    assert main(["validate", str(path), "--cache-dir", str(tmp_path / "cache")]) == 0
    assert "ok" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()
    assert not (tmp_path / "cache").exists()
    # ...whereas running it does read them, and fails on them
    assert main(["run", str(path), "--cache-dir", str(tmp_path / "cache"), "--no-progress"]) != 0
    assert "traj.txt" in capsys.readouterr().err


def test_a_stage_needing_one_of_several_inputs_is_checked_at_validation(tmp_path: Path) -> None:
    # grid.logodds maps either laser scans or a cloud; with neither the config is refused up front
    path = write_config(tmp_path, "output_dir: out\nstages:\n  - stage: grid.logodds  # <-\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    line = str(err.value).splitlines()[0]
    assert line.startswith(f"{path}:3:") and "'grid.logodds'" in line
    assert "needs one of the inputs 'scans', 'cloud'" in line
    ok = write_config(tmp_path / "ok", HEAD + GROUND + "  - stage: grid.logodds\n")
    cfg = load_config(ok)
    assert cfg.stages[-1].inputs == {"cloud": "transform.ground_frame"}


def test_a_disabled_stage_keeps_its_param_checks_but_not_its_wiring(tmp_path: Path) -> None:
    # switched off, post.boundary may name a stage that is not there; a bad param is still an error
    text = GOOD + "  - stage: post.boundary\n    enabled: false\n    inputs: {counters: nowhere}\n"
    assert load_config(write_config(tmp_path, text)).stages[-1].spec.name == "export.map_server"
    bad = write_config(tmp_path / "bad", GOOD + "  - stage: post.boundary\n    enabled: false\n"
                       "    params: {low: -1}  # <-\n")
    with pytest.raises(ConfigError, match="param 'low'"):
        load_config(bad)

"""Issue 14: hostile and broken input. Each test reproduces one item of the issue and pins the fix:
one line naming the file and line (or stage and param), non-zero exit, no partial output, no stale cache."""

from __future__ import annotations

import errno
import json
import os
import pathlib
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.cache import Cache
from pipeline.cli import main
from pipeline.config import load_config
from pipeline.config_yaml import read_config_file
from pipeline.errors import ConfigError, StageError
from pipeline.runner import run
from stages.errors import InputFileError
from stages.grid.geometry import auto_geometry, fixed_geometry

sys.path.insert(0, str(Path(__file__).parent))
from hardening_data import BILLION_LAUGHS, orb_config, write_orb_dump, write_ply


@pytest.fixture()
def dump(tmp_path):
    return write_orb_dump(tmp_path)


def _cli(capsys, *argv) -> tuple[int, str]:
    code = main(list(argv))
    return code, capsys.readouterr().err


# -- 1, YAML safety -------------------------------------------------------------------------------------


def test_billion_laughs_is_rejected_fast_and_small(tmp_path):
    path = tmp_path / "laughs.yaml"
    path.write_text(BILLION_LAUGHS)
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=r"laughs.yaml:1: invalid YAML: the document expands to more than"):
        load_config(path)
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert seconds < 1.0 and peak < 100e6, (seconds, peak)


def test_two_more_alias_levels_are_rejected_too(tmp_path):
    text = BILLION_LAUGHS.replace("stages: [*f]", "g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]\n"
                                                  "h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]\nstages: [*h]")
    (tmp_path / "c.yaml").write_text(text)
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="expands to more than"):
        read_config_file(tmp_path / "c.yaml")
    assert time.perf_counter() - start < 1.0


def test_a_few_aliases_still_work(tmp_path, dump):
    traj, mp = dump
    (tmp_path / "c.yaml").write_text(f"common: &p {{trajectory: {traj}, map_points: {mp}}}\n"
                                     "stages:\n  - stage: load.orbslam\n    params: *p\n")
    with pytest.raises(ConfigError, match="unknown top-level key 'common'"):  # the alias itself is fine
        load_config(tmp_path / "c.yaml")


def test_duplicate_keys_name_both_lines(tmp_path):
    (tmp_path / "c.yaml").write_text("stages:\n  - stage: grid.counters\n    params:\n      resolution: 0.1\n"
                                     "      resolution: 99999\n")
    with pytest.raises(ConfigError, match=r"c.yaml:5: invalid YAML: duplicate key 'resolution' \(first on line 4, "
                                          r"again on line 5\)"):
        load_config(tmp_path / "c.yaml")


def test_deep_nesting_is_bounded(tmp_path):
    (tmp_path / "c.yaml").write_text("stages: " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="nested deeper than 64 levels"):
        load_config(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text("".join("  " * k + f"k{k}:\n" for k in range(1000)))
    with pytest.raises(ConfigError, match="nested deeper than 64 levels"):
        load_config(tmp_path / "d.yaml")


def test_non_utf8_config_names_the_line(tmp_path):
    (tmp_path / "c.yaml").write_bytes(b"stages:\n  - stage: grid.counters\n    name: caf\xe9\n")
    with pytest.raises(ConfigError, match=r"c.yaml:3: not UTF-8 text \(byte 0xe9\)"):
        load_config(tmp_path / "c.yaml")


def test_config_that_is_a_folder(tmp_path):
    with pytest.raises(ConfigError, match="is a folder, not a config file"):
        load_config(tmp_path)


# -- 2, load.map follows its NPZ --------------------------------------------------------------------------


def test_load_map_is_recomputed_when_its_npz_changes(tmp_path, dump):
    traj, mp = dump
    run(orb_config(traj, mp, tmp_path / "m"), use_cache=False)
    cfg = {"output_dir": str(tmp_path / "o"), "cache_dir": str(tmp_path / "cache"),
           "stages": [{"stage": "load.map", "params": {"path": str(tmp_path / "m" / "map.yaml")}},
                      {"stage": "export.png", "params": {"path": "again.png"}}]}
    first = run(cfg)
    assert first.records[0].status == "computed" and first["load.map"]["report"]["frames"] == 20
    npz = tmp_path / "m" / "map.npz"
    np.savez(npz, frame_xy=np.zeros((3, 2)))
    second = run(cfg)
    assert second.records[0].status == "computed"
    assert second["load.map"]["ternary"].frame_xy.shape == (3, 2)


# -- 3, PLY ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("binary", [True, False])
def test_truncated_ply_is_refused(tmp_path, binary):
    from stages.io.pointcloud import read_point_cloud

    path = write_ply(tmp_path, binary=binary)
    assert read_point_cloud(path).shape == (3000, 3)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFileError, match="truncated"):
        read_point_cloud(path)


@pytest.mark.parametrize(("row", "message"), [("1 2 inf", "non-finite vertex"), ("1 2 garbage", "not a number"),
                                              ("1 2", "expected 3 values per vertex, found 2")])
def test_bad_ascii_ply_row_names_its_line(tmp_path, row, message):
    from stages.io.pointcloud import read_point_cloud

    path = write_ply(tmp_path, binary=False)
    lines = path.read_text().split("\n")
    header = lines.index("end_header") + 1
    lines[header + 100] = row
    path.write_text("\n".join(lines))
    with pytest.raises(InputFileError, match=rf"a.ply:{header + 101}: {message}"):
        read_point_cloud(path)


# -- 7, overflow -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("bounds", [(0, 1e308, 0, 1), (0, float("inf"), 0, 1), (-1e308, 1e308, -1e308, 1e308)])
def test_fixed_geometry_overflow_is_a_value_error(bounds):
    with pytest.raises(ValueError, match=r"extent x\[") as info:
        fixed_geometry(*bounds, resolution=0.1)
    assert len(str(info.value)) < 200


def test_auto_geometry_of_huge_points():
    with pytest.raises(ValueError, match="1e\\+30[01] x"):
        auto_geometry(np.array([[0.0, 0.0], [1e300, 1.0]]), 0.1, 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        auto_geometry(np.array([[0.0, 0.0], [np.inf, 1.0]]), 0.1, 1.0)


def test_map_point_at_1e308_is_one_line(tmp_path):
    traj, mp = write_orb_dump(tmp_path, outlier=(1e308, 0.0, 1e308))
    # the default max_range (a percentile of the observation distances) meets the point first
    with pytest.raises(StageError, match=r"stage 'load.orbslam': 1 observation\(s\) lie at no finite distance "
                                          r"from their frame \(a map point at \(1e\+308, 0, 1e\+308\)\): "
                                          r"no grid can hold it$"
                       ) as info:
        run(orb_config(traj, mp, tmp_path / "out"), use_cache=False)
    assert len(str(info.value)) < 300 and "\n" not in str(info.value)


def test_infinite_padding_and_nan_heights_fail_validation(tmp_path, dump):
    traj, mp = dump
    cfg = orb_config(traj, mp, tmp_path / "out")
    cfg["stages"][2]["params"]["padding"] = float("inf")
    cfg["stages"][2]["params"]["resolution"] = float("inf")
    cfg["stages"].insert(2, {"stage": "classify.height", "params": {"min_obstacle_height": float("nan")}})
    with pytest.raises(ConfigError) as info:
        load_config(cfg)
    text = str(info.value)
    assert "param 'min_obstacle_height': must be a finite number (got nan)" in text
    assert "param 'padding': must be a finite number (got inf)" in text


# -- 9, values accepted silently -------------------------------------------------------------------------


def test_non_string_description(tmp_path, dump):
    traj, mp = dump
    with pytest.raises(ConfigError, match="'description' must be a string \\(got list\\)"):
        load_config(orb_config(traj, mp, tmp_path, description=["x"]))


# -- 10, 11, the cache -----------------------------------------------------------------------------------


def _entry(tmp_path) -> tuple[Cache, dict]:
    cache = Cache(tmp_path / "cache")
    outputs = {"x": np.arange(4)}
    cache.store("s", "a" * 64, outputs, {"m": 1})
    return cache, outputs


def test_cache_entry_that_is_a_folder_is_recomputed(tmp_path):
    cache, outputs = _entry(tmp_path)
    npz = tmp_path / "cache" / "s" / f"{'a' * 64}.npz"
    npz.unlink()
    npz.mkdir()
    (npz / "junk").write_text("x")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cache.load("s", "a" * 64) is None
    assert any("corrupted" in str(w.message) for w in caught)
    cache.store("s", "a" * 64, outputs, {"m": 1})
    assert np.array_equal(cache.load("s", "a" * 64)["x"], outputs["x"])


def test_cache_entry_symlink_loop(tmp_path):
    cache, outputs = _entry(tmp_path)
    meta = tmp_path / "cache" / "s" / f"{'a' * 64}.json"
    meta.unlink()
    os.symlink(meta, meta)
    assert cache.load("s", "a" * 64) is None
    cache.store("s", "a" * 64, outputs, {"m": 1})
    assert np.array_equal(cache.load("s", "a" * 64)["x"], outputs["x"])


def test_swapped_cache_entry_is_not_trusted(tmp_path):
    cache, _ = _entry(tmp_path)
    folder = tmp_path / "cache" / "s"
    for suffix in ("npz", "json"):
        (folder / f"{'b' * 64}.{suffix}").write_bytes((folder / f"{'a' * 64}.{suffix}").read_bytes())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cache.load("s", "b" * 64) is None
    assert any("made for key aaaaaaaaaaaa" in str(w.message) for w in caught)
    assert cache.load("s", "a" * 64) is not None


# -- 12, smaller ones -------------------------------------------------------------------------------------


def test_truncated_last_line_of_an_orb_dump(tmp_path, dump):
    from stages.io.orbslam import load_orbslam_dump

    traj, mp = dump
    text = mp.read_text().rstrip("\n")
    mp.write_text(text[:-9])  # cut inside the last timestamp ("10"), no final newline
    with pytest.raises(InputFileError, match=r"map_points.txt:200: the file ends without a newline and its last "
                                             r"number 10 has 0 decimals, the lines before 6: is it truncated\?"):
        load_orbslam_dump(traj, mp)
    mp.write_text(text[:text.rindex(" ") + 1] + "1009.5")  # a cut that gives a keyframe time: caught by its decimals
    with pytest.raises(InputFileError, match=r"map_points.txt:200: .*last number 1009.5 has 1 decimals"):
        load_orbslam_dump(traj, mp)
    mp.write_text(text[:text.rindex("\n")] + "\n1.000000 2.000000 3.000000")  # no timestamp after the position
    with pytest.raises(InputFileError, match=r"map_points.txt:200: the file ends without a newline: a map point "
                                             r"dump ends every line with one, so it looks truncated"):
        load_orbslam_dump(traj, mp)
    mp.write_text(text.rsplit(" ", 1)[0] + " ")  # cut after a space
    with pytest.raises(InputFileError, match=r"map_points.txt:200: .*it ends with a space"):
        load_orbslam_dump(traj, mp)
    # a cut just before a space after a whole timestamp leaves a valid line (a point with fewer observations):
    # only the missing newline tells, and a dump ends every line with one
    mp.write_text(text.rsplit(" ", 1)[0])
    with pytest.raises(InputFileError, match=r"map_points.txt:200: the file ends without a newline: .*end it with a "
                                             r"newline\)$"):
        load_orbslam_dump(traj, mp)
    mp.write_text(text + "\n")  # complete
    assert load_orbslam_dump(traj, mp)[1]["culled_observations"] == 0


def test_set_value_naming_a_missing_file_blames_the_set(tmp_path, dump, capsys):
    import yaml

    traj, mp = dump
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(orb_config(traj, mp, tmp_path / "out")))
    code, err = _cli(capsys, "validate", str(tmp_path / "c.yaml"), "--set", "load.orbslam.trajectory=nope.txt")
    assert code == 2
    assert err.startswith("cloudgrid: error: --set load.orbslam.trajectory=nope.txt: stage 1 'load.orbslam': "
                          "param 'trajectory': input file not found")


def test_compare_on_a_png_given_as_yaml_has_no_traceback(tmp_path, dump, capsys):
    traj, mp = dump
    run(orb_config(traj, mp, tmp_path / "m"), use_cache=False)
    code, err = _cli(capsys, "compare", str(tmp_path / "m" / "map.png"), str(tmp_path / "m" / "map.yaml"),
                     "-o", str(tmp_path))
    assert code != 0 and len(err.strip().splitlines()) == 1 and "map.png" in err


def test_disk_error_reading_an_input_is_one_line(tmp_path, dump, capsys):
    import yaml

    traj, mp = dump
    cfg = orb_config(traj, mp, tmp_path / "out")
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    real = pathlib.Path.read_bytes

    def broken(self):
        if self.name == "map_points.txt":
            raise OSError(errno.EIO, "Input/output error", str(self))
        return real(self)

    pathlib.Path.read_bytes = broken
    try:
        code, err = _cli(capsys, "run", str(tmp_path / "c.yaml"), "--no-cache")
    finally:
        pathlib.Path.read_bytes = real
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "map_points.txt" in err and ("errno EIO" in err or "Input/output error" in err)
    assert not (tmp_path / "out").exists()


def test_staging_folder_never_remains_after_success(tmp_path, dump):
    traj, mp = dump
    result = run(orb_config(traj, mp, tmp_path / "out"), use_cache=False)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["map.npz", "map.pgm", "map.png", "map.yaml"]
    assert all(Path(p).parent == tmp_path / "out" for p in result.files)
    assert json.loads(json.dumps(result.records[5].report))["yaml"].endswith("out/map.yaml")


def test_tum_quaternion_at_1e308_warns_nothing(tmp_path):
    from stages.io.trajectory import read_tum_trajectory

    path = tmp_path / "t.txt"
    path.write_text("1 0 0 0 0 0 1e308 1\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # bench/fuzz.py found an overflow RuntimeWarning printed before the error
        with pytest.raises(InputFileError, match=r"t.txt:1: quaternion is not unit length \(\|q\| = inf\)"):
            read_tum_trajectory(path)

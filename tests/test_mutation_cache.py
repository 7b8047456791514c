"""What a cache key is made of, pinned byte for byte by the rule of ``pipeline/cache.py`` (issue 16).

The module's rule: key = SHA-256 of the sorted JSON of the stage name, its version, its own params (input
files by the SHA-256 of their content, not their path; output paths left out) and the keys of its inputs;
a folder contributes its listing (names and sizes); a stage's extra ``reads`` are keyed by base name and
content, in the order it reads them. These tests compute each expected digest from literal bytes, without
calling the module, so that a change of format, order or encoding moves them. Fast, for the mutation run.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import pipeline.cache
from pipeline.cache import (
    FORMAT,
    Cache,
    default_cache_dir,
    file_sha256,
    fingerprint,
    folder_listing,
    key_material,
    stage_key,
)
from pipeline.registry import all_stages
from stages.model import GridGeometry, ProbabilityGrid, TernaryGrid


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_stage_key_is_the_sha256_of_sorted_json() -> None:
    assert stage_key({"b": 1, "a": [1, "x"], "c": {"z": None, "y": 0.5}}) == \
        _sha(b'{"a": [1, "x"], "b": 1, "c": {"y": 0.5, "z": null}}')
    assert stage_key({"é": "ü"}) == _sha(b'{"\\u00e9": "\\u00fc"}')


def test_file_sha256_reads_every_block(tmp_path: Path) -> None:
    data = bytes(range(256)) * 8193  # just over 2 MiB: three 1 MiB blocks
    path = tmp_path / "big.bin"
    path.write_bytes(data)
    assert file_sha256(path) == _sha(data)
    (tmp_path / "empty").write_bytes(b"")
    assert file_sha256(tmp_path / "empty") == _sha(b"")


def test_fingerprint_of_a_file_and_of_a_folder(tmp_path: Path) -> None:
    (tmp_path / "d" / "sub").mkdir(parents=True)
    (tmp_path / "d" / "b.txt").write_bytes(b"abc")
    (tmp_path / "d" / "sub" / "a.txt").write_bytes(b"x")
    (tmp_path / "d" / "empty").mkdir()  # folders themselves are not listed
    listing = _sha(b"b.txt\x003\nsub/a.txt\x001\n")
    assert folder_listing(tmp_path / "d") == listing
    assert fingerprint(tmp_path / "d") == {"listing": listing}
    assert fingerprint(tmp_path / "d" / "b.txt") == {"sha256": _sha(b"abc")}


def test_key_material_of_a_stage_without_paths() -> None:
    spec = all_stages()["post.threshold"]
    params = spec.params(free_thresh=0.75, occupied_thresh=0.25)
    material = key_material(spec, params, {"z": "k2", "probability": "k1"})
    assert material == {"format": FORMAT, "stage": "post.threshold", "version": spec.version,
                        "params": params.model_dump(mode="json"), "inputs": {"probability": "k1", "z": "k2"}}
    assert list(material["inputs"]) == ["probability", "z"] and FORMAT == 2
    assert material["params"]["free_thresh"] == 0.75 and material["params"]["occupied_thresh"] == 0.25


def _map_files(folder: Path) -> Path:
    folder.mkdir()
    (folder / "m.pgm").write_bytes(b"P5\n1 1\n255\n\xfe")
    yaml_path = folder / "m.yaml"
    yaml_path.write_text("image: m.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\n"
                         "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return yaml_path


def test_key_material_keys_input_files_by_content_and_reads_by_name(tmp_path: Path) -> None:
    spec = all_stages()["load.map"]
    yaml_path = _map_files(tmp_path / "a")
    params = spec.params(path=str(yaml_path))
    material = key_material(spec, params, {})
    # the input path by its content, the optional input left as it is (None); the YAML's image in "reads"
    assert material["params"] == {"path": {"sha256": _sha(yaml_path.read_bytes())}, "trajectory": None,
                                  "nav2": "jazzy"}
    assert material["reads"] == [["m.pgm", {"sha256": _sha(b"P5\n1 1\n255\n\xfe")}]]
    assert material["inputs"] == {} and material["stage"] == "load.map"
    # the same files in another folder: the same key
    other = _map_files(tmp_path / "b")
    assert stage_key(key_material(spec, spec.params(path=str(other)), {})) == stage_key(material)
    # a trajectory file is keyed too
    (tmp_path / "a" / "t.npz").write_bytes(b"npz")
    with_traj = key_material(spec, spec.params(path=str(yaml_path), trajectory=str(tmp_path / "a" / "t.npz")), {})
    assert with_traj["params"]["trajectory"] == {"sha256": _sha(b"npz")}
    assert with_traj["reads"][0] == ["t.npz", {"sha256": _sha(b"npz")}]


def test_output_paths_are_not_part_of_the_key(tmp_path: Path) -> None:
    spec = all_stages()["export.npz"]
    material = key_material(spec, spec.params(path=str(tmp_path / "x.npz")), {"ternary": "k"})
    assert material["params"] == {} and "reads" not in material


def test_default_cache_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # $CLOUDGRID_CACHE_DIR, else $XDG_CACHE_HOME/cloudgrid, else ~/.cache/cloudgrid
    monkeypatch.setenv("CLOUDGRID_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    monkeypatch.setenv("HOME", str(tmp_path / "h"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.setenv("CLOUDGRID_CACHE_DIR", "")  # empty counts as unset
    assert default_cache_dir() == tmp_path / "x" / "cloudgrid"
    monkeypatch.delenv("CLOUDGRID_CACHE_DIR")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir() == tmp_path / "h" / ".cache" / "cloudgrid"


def test_a_folder_param_is_keyed_by_its_listing(tmp_path: Path) -> None:
    # an input_location param (load.scans' folder of scans) contributes the folder's listing, not its path
    spec = all_stages()["load.scans"]
    (tmp_path / "scans").mkdir()
    (tmp_path / "scans" / "0.xyz").write_bytes(b"1 2 3\n")
    (tmp_path / "poses.txt").write_bytes(b"0 0 0 0 0 0 0 1\n")
    params = spec.params(path=str(tmp_path / "scans"), poses=str(tmp_path / "poses.txt"))
    material = key_material(spec, params, {})
    assert material["params"]["path"] == {"listing": _sha(b"0.xyz\x006\n")}
    assert material["params"]["poses"] == {"sha256": _sha(b"0 0 0 0 0 0 0 1\n")}


# -- the Cache class: entries, misses, corruption ------------------------------------------------------
# Rule (pipeline/cache.py): an entry is root/<stage>/<key>.npz (the arrays, no pickle) + <key>.json (key,
# what it is made of, the sorted output names, the non-array values and classes, the .npz's SHA-256); a
# missing half is a plain miss; an entry that does not match its key or hash, or cannot be read, is
# reported (a warning), removed and treated as a miss.

KEY, OTHER = "a" * 64, "b" * 64


def _grid() -> TernaryGrid:
    g = GridGeometry(-1.5, 2.5, 0.25, 2, 1, yaw=0.5, metres_per_unit=2.0)
    return TernaryGrid(g, np.array([[0, 100]], np.int8), np.array([[1.0, np.nan]], np.float32),
                       np.array([[0.5, 0.75]]))


def test_an_entry_is_stored_and_loaded_back(tmp_path: Path) -> None:
    cache = Cache(tmp_path / "c")
    material = {"z": 1, "a": [2]}
    cache.store("post.threshold", KEY, {"ternary": _grid(), "stats": {"n": 3, "names": ["x"]}}, material)
    npz, js = tmp_path / "c" / "post.threshold" / f"{KEY}.npz", tmp_path / "c" / "post.threshold" / f"{KEY}.json"
    assert sorted(p.name for p in (tmp_path / "c" / "post.threshold").iterdir()) == sorted([npz.name, js.name])
    sidecar = json.loads(js.read_text())
    assert sidecar["key"] == KEY and sidecar["made_of"] == material and list(sidecar["made_of"]) == ["z", "a"]
    assert sidecar["outputs"] == ["stats", "ternary"] and sidecar["npz_sha256"] == _sha(npz.read_bytes())
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d", sidecar["created"])
    assert sidecar["meta"]["stats"] == {"__value__": {"n": 3, "names": ["x"]}}
    assert sidecar["meta"]["ternary"] == {"__class__": "stages.model.TernaryGrid"}
    assert sidecar["meta"]["ternary.geometry.yaw"] == {"__value__": 0.5}
    with np.load(npz, allow_pickle=False) as arrays:
        assert sorted(arrays.files) == ["ternary.cells", "ternary.frame_xy", "ternary.p_free"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = Cache(tmp_path / "c").load("post.threshold", KEY)
    assert sorted(got) == ["stats", "ternary"] and got["stats"] == {"n": 3, "names": ["x"]}
    t = got["ternary"]
    assert isinstance(t, TernaryGrid) and t.geometry == _grid().geometry and t.geometry.metres_per_unit == 2.0
    assert t.cells.dtype == np.int8 and t.cells.tolist() == [[0, 100]]
    assert t.p_free.dtype == np.float32 and np.array_equal(t.p_free, [[1.0, np.nan]], equal_nan=True)
    assert t.frame_xy.tolist() == [[0.5, 0.75]]


@pytest.mark.parametrize("name", ["", "a/b", "a\\b", ".hidden", "a..b", "..", "/abs"])
def test_a_stage_name_must_name_one_folder(tmp_path: Path, name: str) -> None:
    for call in (lambda: Cache(tmp_path).load(name, KEY), lambda: Cache(tmp_path).store(name, KEY, {}, {})):
        with pytest.raises(ValueError, match=r"^stage name .* cannot name a cache folder \(no '/', no '\.\.'\)$"):
            call()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("keep", ["", "npz", "json"])
def test_a_missing_entry_or_half_of_one_is_a_plain_miss(tmp_path: Path, keep: str) -> None:
    cache = Cache(tmp_path)
    cache.store("s", KEY, {"v": np.arange(3)}, {})
    for suffix in ("npz", "json"):
        if suffix != keep:
            (tmp_path / "s" / f"{KEY}.{suffix}").unlink()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache.load("s", KEY) is None
        assert cache.load("s", OTHER) is None
    assert [p.suffix for p in (tmp_path / "s").iterdir()] == ([f".{keep}"] if keep else [])


def _copied(npz: Path, js: Path) -> str:  # the entry of KEY copied under OTHER
    shutil.copy(npz, npz.with_name(f"{OTHER}.npz"))
    shutil.copy(js, js.with_name(f"{OTHER}.json"))
    return OTHER


def _rehashed(npz: Path, js: Path) -> str:  # another valid npz, sidecar unchanged
    np.savez(npz, v=np.arange(4))
    return KEY


def _unreadable(npz: Path, js: Path) -> str:  # the right hash, but not an npz
    npz.write_bytes(b"not a zip")
    sidecar = json.loads(js.read_text())
    sidecar["npz_sha256"] = _sha(b"not a zip")
    js.write_text(json.dumps(sidecar))
    return KEY


@pytest.mark.parametrize(("corrupt", "why"), [
    (_copied, f"it was made for key {KEY[:12]}…, not {OTHER[:12]}…"),
    (_rehashed, "content hash mismatch"),
    (_unreadable, "This file contains pickled (object) data.")])
def test_a_bad_entry_is_reported_removed_and_missed(tmp_path: Path, corrupt, why: str) -> None:
    cache = Cache(tmp_path)
    cache.store("s", KEY, {"v": np.arange(3)}, {})
    key = corrupt(tmp_path / "s" / f"{KEY}.npz", tmp_path / "s" / f"{KEY}.json")
    bad = tmp_path / "s" / f"{key}.npz"
    with pytest.warns(UserWarning, match=f"^cache entry {re.escape(str(bad))} is corrupted "
                                         f"\\({re.escape(why)}.*\\); recomputing$") as record:
        assert cache.load("s", key) is None
    # stacklevel 2: the warning names the caller's line, not the cache's (mutmut's trampoline may be the caller)
    assert len(record) == 1 and Path(record[0].filename) != Path(pipeline.cache.__file__)
    # the bad entry goes, whole; a good one beside it stays
    left = sorted(p.name for p in (tmp_path / "s").iterdir())
    assert left == ([f"{KEY}.json", f"{KEY}.npz"] if key == OTHER else [])


def test_a_folder_in_an_entrys_place(tmp_path: Path) -> None:
    # a folder where an entry's file should be: load removes it as a corrupted entry, store replaces it
    cache = Cache(tmp_path)
    for suffix in ("npz", "json"):
        (tmp_path / "s" / f"{KEY}.{suffix}" / "sub").mkdir(parents=True)
    with pytest.warns(UserWarning, match="is corrupted"):
        assert cache.load("s", KEY) is None
    assert list((tmp_path / "s").iterdir()) == []
    (tmp_path / "s" / f"{KEY}.npz" / "sub").mkdir(parents=True)
    (tmp_path / "s" / f"{KEY}.json").mkdir()
    cache.store("s", KEY, {"v": np.arange(3)}, {})
    assert cache.load("s", KEY)["v"].tolist() == [0, 1, 2]


def test_remove_takes_a_link_not_its_target(tmp_path: Path) -> None:
    (tmp_path / "target").mkdir()
    (tmp_path / "target" / "f").write_text("x")
    (tmp_path / "link").symlink_to(tmp_path / "target")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "dir" / "sub").mkdir(parents=True)
    for name in ("link", "dangling", "dir", "absent"):
        Cache._remove(tmp_path / name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["target"] and (tmp_path / "target" / "f").exists()


def test_what_cannot_be_cached(tmp_path: Path) -> None:
    cache = Cache(tmp_path)
    with pytest.raises(TypeError, match=r"^cannot cache object array v\.p_free$"):
        cache.store("s", KEY, {"v": ProbabilityGrid(_grid().geometry, np.array([None]))}, {})
    with pytest.raises(TypeError, match="not JSON serializable"):
        cache.store("s", KEY, {"v": {1, 2}}, {})
    assert not (tmp_path / "s").exists()  # refused before anything is written, not half an entry


def test_a_failed_store_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def failing_savez(fh, **arrays):
        fh.write(b"PK\x03\x04 half")
        raise OSError("disk full")

    monkeypatch.setattr(pipeline.cache.np, "savez", failing_savez)
    with pytest.raises(OSError, match="disk full"):
        Cache(tmp_path).store("s", KEY, {"v": np.arange(3)}, {})
    assert list((tmp_path / "s").iterdir()) == []


def test_a_failed_store_keeps_the_entry_it_would_replace(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the root may be a str; an entry rewritten under the same key is replaced only once the new one is written
    cache = Cache(str(tmp_path))
    cache.store("s", KEY, {"v": np.arange(3)}, {})
    monkeypatch.setattr(pipeline.cache.np, "savez", lambda fh, **arrays: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError, match="disk full"):
        cache.store("s", KEY, {"v": np.arange(5)}, {})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache.load("s", KEY)["v"].tolist() == [0, 1, 2]


def test_only_classes_of_stages_model_are_rebuilt(tmp_path: Path) -> None:
    cache = Cache(tmp_path)
    cache.store("s", KEY, {"g": _grid().geometry}, {})
    js = tmp_path / "s" / f"{KEY}.json"
    sidecar = json.loads(js.read_text())
    assert sidecar["meta"]["g"] == {"__class__": "stages.model.GridGeometry"}
    sidecar["meta"]["g"] = {"__class__": "stages.model_x.GridGeometry"}
    js.write_text(json.dumps(sidecar))
    with pytest.warns(UserWarning, match=r"\(refusing to rebuild class stages\.model_x\.GridGeometry\); recomputing$"):
        assert cache.load("s", KEY) is None

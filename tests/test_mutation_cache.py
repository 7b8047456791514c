"""What a cache key is made of, pinned byte for byte by the rule of ``pipeline/cache.py`` (issue 16).

The module's rule: key = SHA-256 of the sorted JSON of the stage name, its version, its own params (input
files by the SHA-256 of their content, not their path; output paths left out) and the keys of its inputs;
a folder contributes its listing (names and sizes); a stage's extra ``reads`` are keyed by base name and
content, in the order it reads them. These tests compute each expected digest from literal bytes, without
calling the module, so that a change of format, order or encoding moves them. Fast, for the mutation run.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from pipeline.cache import FORMAT, default_cache_dir, file_sha256, fingerprint, folder_listing, key_material, stage_key
from pipeline.registry import all_stages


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

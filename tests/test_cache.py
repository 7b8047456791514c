"""The stage cache: what is recomputed after a change, content-addressed input files, corrupted entries,
atomic writes, and what a key is made of."""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline import registry
from pipeline.cache import Cache, file_sha256, key_material, stage_key
from pipeline.config import load_config
from pipeline.runner import run
from stages import synthetic

SOURCE_STAGES = ["load.synthetic_room", "transform.ground_frame", "grid.counters", "post.probability",
                 "post.threshold"]
EXPORTS = ["export.map_server", "export.npz"]
ALL = SOURCE_STAGES + EXPORTS


def pipeline_config(tmp_path: Path) -> dict:
    return {
        "output_dir": str(tmp_path / "out"),
        "cache_dir": str(tmp_path / "cache"),
        "stages": [
            {"stage": "load.synthetic_room", "params": {"seed": 0, "keyframes": 8, "points": 400}},
            {"stage": "transform.ground_frame", "params": {"up": "-y"}},
            {"stage": "grid.counters", "params": {"resolution": 0.1, "padding": 0.5}},
            {"stage": "post.probability", "params": {"visit_thresh": 0}},
            {"stage": "post.threshold", "params": {"free_thresh": 0.55, "occupied_thresh": 0.5}},
            {"stage": "export.map_server", "params": {"path": "map.yaml"}},
            {"stage": "export.npz", "params": {"path": "map.npz"}},
        ],
    }


@pytest.fixture
def calls(monkeypatch) -> collections.Counter:
    """Counts how often each registered stage's run function is executed."""
    registry.load_builtin_stages()
    counter: collections.Counter = collections.Counter()
    for name, spec in list(registry._REGISTRY.items()):
        def counting(inputs, params, _run=spec.run, _name=name):
            counter[_name] += 1
            return _run(inputs, params)

        monkeypatch.setitem(registry._REGISTRY, name, dataclasses.replace(spec, run=counting))
    return counter


def statuses(result) -> dict[str, str]:
    return {r.name: r.status for r in result.records}


def executed(counter: collections.Counter) -> set[str]:
    names = {name for name, n in counter.items() if n}
    counter.clear()
    return names


def assert_same_results(a, b) -> None:
    ca, cb = a["grid.counters"]["counters"], b["grid.counters"]["counters"]
    assert ca.geometry == cb.geometry
    assert np.array_equal(ca.visit, cb.visit) and ca.visit.dtype == cb.visit.dtype
    assert np.array_equal(ca.occupied, cb.occupied) and ca.occupied.dtype == cb.occupied.dtype
    assert np.array_equal(ca.frame_xy, cb.frame_xy)
    pa, pb = a["post.probability"]["probability"], b["post.probability"]["probability"]
    assert np.array_equal(pa.p_free, pb.p_free, equal_nan=True) and pa.p_free.dtype == pb.p_free.dtype
    ta, tb = a["post.threshold"]["ternary"], b["post.threshold"]["ternary"]
    assert ta.geometry == tb.geometry
    assert np.array_equal(ta.cells, tb.cells) and ta.cells.dtype == tb.cells.dtype
    assert np.array_equal(ta.p_free, tb.p_free, equal_nan=True)
    la, lb = a["load.synthetic_room"]["cloud"], b["load.synthetic_room"]["cloud"]
    for f in dataclasses.fields(la):
        va, vb = getattr(la, f.name), getattr(lb, f.name)
        assert np.array_equal(va, vb) if isinstance(va, np.ndarray) else va == vb, f.name


# -- (a) what runs after a change ----------------------------------------------------------------------


def test_only_what_changed_is_recomputed(tmp_path: Path, calls: collections.Counter) -> None:
    cfg = pipeline_config(tmp_path)

    first = run(cfg)
    assert executed(calls) == set(ALL)
    assert statuses(first) == {**dict.fromkeys(SOURCE_STAGES, "computed"), **dict.fromkeys(EXPORTS, "written")}
    assert all(r.key and len(r.key) == 64 for r in first.records)

    # nothing changed: every cacheable stage is a hit; exporters always write
    again = run(cfg)
    assert executed(calls) == set(EXPORTS)
    assert statuses(again) == {**dict.fromkeys(SOURCE_STAGES, "cached"), **dict.fromkeys(EXPORTS, "written")}
    assert [r.key for r in again.records] == [r.key for r in first.records]
    assert_same_results(first, again)  # cached outputs equal computed ones

    # an exporter's threshold only re-runs the exporters
    exp = run(cfg, overrides=["export.map_server.free_thresh=0.15"])
    assert executed(calls) == set(EXPORTS)
    assert statuses(exp) == statuses(again)
    assert "free_thresh: 0.15" in (tmp_path / "out" / "map.yaml").read_text()

    # a post.threshold param: post.threshold and the exporters, not the grid or what comes before it
    thr = run(cfg, overrides=["post.threshold.free_thresh=0.7"])
    assert executed(calls) == {"post.threshold", *EXPORTS}
    assert statuses(thr) == {**dict.fromkeys(SOURCE_STAGES[:4], "cached"), "post.threshold": "computed",
                             **dict.fromkeys(EXPORTS, "written")}
    assert not np.array_equal(thr["post.threshold"]["ternary"].cells, first["post.threshold"]["ternary"].cells)
    assert np.array_equal(thr["grid.counters"]["counters"].visit, first["grid.counters"]["counters"].visit)
    # ...and going back to the first value is a hit again
    run(cfg)
    assert executed(calls) == set(EXPORTS)

    # the grid's resolution: the grid and everything after it, not load/transform
    res = run(cfg, overrides=["grid.counters.resolution=0.2"])
    assert executed(calls) == {"grid.counters", "post.probability", "post.threshold", *EXPORTS}
    assert statuses(res) == {"load.synthetic_room": "cached", "transform.ground_frame": "cached",
                             **dict.fromkeys(SOURCE_STAGES[2:], "computed"), **dict.fromkeys(EXPORTS, "written")}
    assert res["grid.counters"]["counters"].geometry.resolution == 0.2
    assert res.records[0].key == first.records[0].key
    assert res.records[2].key != first.records[2].key
    assert res.records[3].key != first.records[3].key  # a new input key changes the downstream keys

    # force recomputes everything, and gives the same results
    forced = run(cfg, force=True)
    assert executed(calls) == set(ALL)
    assert statuses(forced) == statuses(first)
    assert [r.key for r in forced.records] == [r.key for r in first.records]
    assert_same_results(first, forced)

    # and a cache-less run computes everything without touching the cache
    before = sorted(p.name for p in (tmp_path / "cache").rglob("*"))
    run(cfg, overrides=["grid.counters.resolution=0.3"], use_cache=False)
    assert executed(calls) == set(ALL)
    assert sorted(p.name for p in (tmp_path / "cache").rglob("*")) == before


def test_cached_outputs_equal_a_fresh_computation(tmp_path: Path) -> None:
    cfg = pipeline_config(tmp_path)
    computed = run(cfg)
    cached = run(cfg)
    assert set(statuses(cached).values()) == {"cached", "written"}
    uncached = run(cfg, use_cache=False)
    assert_same_results(computed, cached)
    assert_same_results(uncached, cached)
    # the reports survive the cache too
    assert cached.records[2].report == computed.records[2].report
    # and the exported files are byte-identical
    a = np.load(tmp_path / "out" / "map.npz")
    assert np.array_equal(a["visit"], computed["grid.counters"]["counters"].visit)


def test_cache_dir_from_the_environment(tmp_path: Path, monkeypatch, calls) -> None:
    cfg = pipeline_config(tmp_path)
    del cfg["cache_dir"]
    monkeypatch.setenv("CLOUDGRID_CACHE_DIR", str(tmp_path / "envcache"))
    run(cfg)
    assert (tmp_path / "envcache" / "grid.counters").is_dir()
    calls.clear()
    assert set(statuses(run(cfg)).values()) == {"cached", "written"}
    assert executed(calls) == set(EXPORTS)


def test_sidecar_says_what_the_key_is_made_of(tmp_path: Path) -> None:
    result = run(pipeline_config(tmp_path))
    rec = result.records[2]
    sidecar = json.loads((tmp_path / "cache" / "grid.counters" / f"{rec.key}.json").read_text())
    assert sidecar["key"] == rec.key
    assert stage_key(sidecar["made_of"]) == rec.key
    assert sidecar["made_of"]["stage"] == "grid.counters"
    assert sidecar["made_of"]["params"]["resolution"] == 0.1
    assert sidecar["made_of"]["inputs"] == {"cloud": result.records[1].key}
    assert sidecar["npz_sha256"] == file_sha256(tmp_path / "cache" / "grid.counters" / f"{rec.key}.npz")
    # exporters (sinks) are never cached
    assert not (tmp_path / "cache" / "export.map_server").exists()


# -- (b) input files are keyed by content ---------------------------------------------------------------


@pytest.fixture(scope="module")
def orb_dump(tmp_path_factory) -> tuple[Path, Path]:
    dump = synthetic.make_room_dump(seed=1, n_keyframes=8, n_points=300)
    return synthetic.write_orbslam_dump(dump, tmp_path_factory.mktemp("dump"), name="room")


def orb_config(tmp_path: Path, traj: Path, pts: Path) -> dict:
    return {
        "output_dir": str(tmp_path / "out"),
        "cache_dir": str(tmp_path / "cache"),
        "stages": [
            {"stage": "load.orbslam", "params": {"trajectory": str(traj), "map_points": str(pts), "units": "m"}},
            {"stage": "transform.ground_frame"},
            {"stage": "grid.counters", "params": {"resolution": 0.1}},
            {"stage": "post.probability"},
            {"stage": "post.threshold"},
        ],
    }


def load_key(cfg: dict) -> str:
    sc = load_config(cfg).stages[0]
    return stage_key(key_material(sc.spec, sc.params, {}))


def test_input_files_are_keyed_by_content_not_name(tmp_path: Path, orb_dump, calls) -> None:
    data = tmp_path / "data"
    data.mkdir()
    traj, pts = (Path(shutil.copy(p, data)) for p in orb_dump)
    cfg = orb_config(tmp_path, traj, pts)
    key = load_key(cfg)
    material = key_material(load_config(cfg).stages[0].spec, load_config(cfg).stages[0].params, {})
    assert material["params"]["trajectory"] == {"sha256": file_sha256(traj)}
    assert str(traj) not in json.dumps(material)  # the path is not part of the key
    first = run(cfg)
    assert statuses(first)["load.orbslam"] == "computed"
    calls.clear()

    # moved and renamed, same content: same key, a cache hit
    moved = tmp_path / "elsewhere" / "deeper"
    moved.mkdir(parents=True)
    traj2, pts2 = moved / "t.txt", moved / "p.txt"
    os.replace(traj, traj2)
    os.replace(pts, pts2)
    cfg2 = orb_config(tmp_path, traj2, pts2)
    assert load_key(cfg2) == key
    second = run(cfg2)
    assert set(statuses(second).values()) == {"cached"}
    assert executed(calls) == set()
    assert_same_grids(first, second)

    # same name, changed content: a new key, recomputed
    lines = pts2.read_text().splitlines()
    pts2.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    assert load_key(cfg2) != key
    third = run(cfg2)
    assert executed(calls) == {"load.orbslam", "transform.ground_frame", "grid.counters", "post.probability",
                               "post.threshold"}
    assert third["load.orbslam"]["cloud"].n_points < first["load.orbslam"]["cloud"].n_points

    # a copy of the original content under yet another name is a hit on the first entry again
    shutil.copy(orb_dump[1], pts2)
    assert load_key(cfg2) == key
    assert statuses(run(cfg2))["load.orbslam"] == "cached"


def assert_same_grids(a, b) -> None:
    assert np.array_equal(a["grid.counters"]["counters"].visit, b["grid.counters"]["counters"].visit)
    assert np.array_equal(a["post.threshold"]["ternary"].cells, b["post.threshold"]["ternary"].cells)


def test_a_same_size_edit_with_an_unchanged_mtime_changes_the_key(tmp_path: Path, orb_dump, calls) -> None:
    """The key is the file's content: an edit that keeps the size and the modification time (a coarse
    file-system clock, ``cp -p``, ``rsync -t``, ``shutil.copy2``, an archive extracted over it) must not
    reuse the hash of the old content, or a later run silently serves the old data's results."""
    traj, pts = (Path(shutil.copy(p, tmp_path)) for p in orb_dump)
    cfg = orb_config(tmp_path, traj, pts)
    key = load_key(cfg)
    first = run(cfg)
    calls.clear()
    st = pts.stat()
    text = pts.read_text()
    dot = text.index(".")  # a digit of the first point's x: same size, one point moved
    digit = text[dot + 1]
    edited = text[: dot + 1] + str((int(digit) + 5) % 10) + text[dot + 2:]
    assert edited != text and len(edited) == len(text)
    pts.write_text(edited)
    os.utime(pts, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (pts.stat().st_size, pts.stat().st_mtime_ns) == (st.st_size, st.st_mtime_ns)

    assert file_sha256(pts) == hashlib.sha256(pts.read_bytes()).hexdigest()
    assert load_key(cfg) != key
    second = run(cfg)
    assert statuses(second)["load.orbslam"] == "computed"
    assert "load.orbslam" in executed(calls)
    assert not np.array_equal(second["load.orbslam"]["cloud"].points, first["load.orbslam"]["cloud"].points)


# -- (c) corrupted entries -----------------------------------------------------------------------------


def _entry(tmp_path: Path, stage: str, key: str) -> tuple[Path, Path]:
    folder = tmp_path / "cache" / stage
    return folder / f"{key}.npz", folder / f"{key}.json"


def _truncate(npz: Path, js: Path) -> None:
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])


def _flip_bytes(npz: Path, js: Path) -> None:
    data = bytearray(npz.read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 16):
        data[i] ^= 0xFF
    npz.write_bytes(bytes(data))


def _garbage_json(npz: Path, js: Path) -> None:
    js.write_text("{ this is not json")


def _json_without_fields(npz: Path, js: Path) -> None:
    sidecar = json.loads(js.read_text())
    del sidecar["meta"]
    js.write_text(json.dumps(sidecar))


def _empty_npz(npz: Path, js: Path) -> None:
    npz.write_bytes(b"")


def _sidecar_wrong_hash(npz: Path, js: Path) -> None:
    sidecar = json.loads(js.read_text())
    sidecar["npz_sha256"] = "0" * 64
    js.write_text(json.dumps(sidecar))


@pytest.mark.parametrize("corrupt", [_truncate, _flip_bytes, _garbage_json, _json_without_fields, _empty_npz,
                                     _sidecar_wrong_hash])
def test_a_corrupted_entry_is_detected_and_recomputed(tmp_path: Path, calls, corrupt) -> None:
    cfg = pipeline_config(tmp_path)
    first = run(cfg)
    key = first.records[2].key
    npz, js = _entry(tmp_path, "grid.counters", key)
    assert npz.is_file() and js.is_file()
    corrupt(npz, js)
    calls.clear()
    with pytest.warns(UserWarning, match=r"cache entry .*grid\.counters.* is corrupted.*recomputing"):
        second = run(cfg)
    assert statuses(second)["grid.counters"] == "computed"
    assert statuses(second)["load.synthetic_room"] == "cached"
    assert statuses(second)["post.probability"] == "cached"  # its key did not change
    assert executed(calls) == {"grid.counters", *EXPORTS}
    assert second.records[2].key == key
    assert_same_results(first, second)
    # the entry was rewritten, whole: the next run is a clean hit
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        third = run(cfg)
    assert statuses(third)["grid.counters"] == "cached"
    assert_same_results(first, third)


def test_an_entry_missing_half_is_a_plain_miss(tmp_path: Path, calls) -> None:
    cfg = pipeline_config(tmp_path)
    first = run(cfg)
    npz, js = _entry(tmp_path, "grid.counters", first.records[2].key)
    js.unlink()
    calls.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        second = run(cfg)
    assert statuses(second)["grid.counters"] == "computed"
    assert_same_results(first, second)
    assert js.is_file()


def test_cache_refuses_to_rebuild_foreign_classes(tmp_path: Path) -> None:
    cache = Cache(tmp_path / "cache")
    cache.store("x.y", "k" * 64, {"value": {"a": 1}}, {})
    _, js = cache._paths("x.y", "k" * 64)
    sidecar = json.loads(js.read_text())
    sidecar["meta"]["value"] = {"__class__": "os.system"}
    js.write_text(json.dumps(sidecar))
    with pytest.warns(UserWarning, match="refusing to rebuild class os.system"):
        assert cache.load("x.y", "k" * 64) is None
    assert not js.exists()


# -- (d) atomic writes ---------------------------------------------------------------------------------


def _stray(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".")]


def test_entries_are_written_atomically(tmp_path: Path) -> None:
    cfg = pipeline_config(tmp_path)
    run(cfg)
    run(cfg, overrides=["grid.counters.resolution=0.2"])
    run(cfg, force=True)
    cache_dir = tmp_path / "cache"
    assert _stray(cache_dir) == []
    assert _stray(tmp_path / "out") == []
    for folder in cache_dir.iterdir():
        stems = collections.Counter(p.stem for p in folder.iterdir())
        assert stems and set(stems.values()) == {2}, folder  # every entry is a .npz + .json pair


def test_a_failed_write_leaves_no_partial_entry(tmp_path: Path, monkeypatch) -> None:
    cfg = pipeline_config(tmp_path)
    real_savez = np.savez

    def failing_savez(fh, **arrays):
        fh.write(b"PK\x03\x04 half an archive")
        raise OSError("disk full")

    import pipeline.cache

    monkeypatch.setattr(pipeline.cache.np, "savez", failing_savez)
    # a cache that cannot be written costs the cache, not the run
    with pytest.warns(UserWarning, match="could not write the cache entry.*disk full"):
        failed = run(cfg)
    assert all(r.status in ("computed", "written") for r in failed.records)
    assert _stray(tmp_path / "cache") == []
    assert list((tmp_path / "cache").rglob("*.npz")) == []
    assert list((tmp_path / "cache").rglob("*.json")) == []
    monkeypatch.setattr(pipeline.cache.np, "savez", real_savez)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing corrupted was left to be found
        result = run(cfg)
    assert statuses(result)["load.synthetic_room"] == "computed"


# -- (e) what a key is made of ---------------------------------------------------------------------------


def test_key_material_and_stage_key(tmp_path: Path, orb_dump) -> None:
    cfg = load_config(pipeline_config(tmp_path))
    grid = next(s for s in cfg.stages if s.name == "grid.counters")
    base = key_material(grid.spec, grid.params, {"cloud": "a" * 64})
    key = stage_key(base)
    assert len(key) == 64 and key == stage_key(key_material(grid.spec, grid.params, {"cloud": "a" * 64}))

    # a version bump changes the key
    bumped = dataclasses.replace(grid.spec, version=grid.spec.version + 1)
    assert key_material(bumped, grid.params, {"cloud": "a" * 64})["version"] == grid.spec.version + 1
    assert stage_key(key_material(bumped, grid.params, {"cloud": "a" * 64})) != key
    # so do a param, an input's key and the stage's name
    changed = grid.params.model_copy(update={"resolution": 0.2})
    assert stage_key(key_material(grid.spec, changed, {"cloud": "a" * 64})) != key
    assert stage_key(key_material(grid.spec, grid.params, {"cloud": "b" * 64})) != key
    renamed = dataclasses.replace(grid.spec, name="grid.other")
    assert stage_key(key_material(renamed, grid.params, {"cloud": "a" * 64})) != key
    # the order in which inputs are given does not matter
    assert stage_key({"b": 1, "a": 2}) == stage_key({"a": 2, "b": 1})

    # where an output is written is not part of the key
    export = next(s for s in cfg.stages if s.name == "export.map_server")
    elsewhere = export.params.model_copy(update={"path": str(tmp_path / "other.yaml")})
    assert "path" not in key_material(export.spec, export.params, {})["params"]
    assert (stage_key(key_material(export.spec, export.params, {}))
            == stage_key(key_material(export.spec, elsewhere, {})))


def test_version_bump_misses_the_cache(tmp_path: Path, monkeypatch, calls) -> None:
    cfg = pipeline_config(tmp_path)
    run(cfg)
    calls.clear()
    spec = registry._REGISTRY["post.probability"]
    monkeypatch.setitem(registry._REGISTRY, "post.probability", dataclasses.replace(spec, version=spec.version + 1))
    result = run(cfg)
    assert executed(calls) == {"post.probability", "post.threshold", *EXPORTS}
    assert statuses(result)["grid.counters"] == "cached"
    assert statuses(result)["post.probability"] == "computed"


def test_a_folder_input_is_keyed_by_its_listing(tmp_path: Path) -> None:
    from pipeline.cache import folder_listing

    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "frame-000000.depth.png").write_bytes(b"12345")
    first = folder_listing(folder)
    assert folder_listing(folder) == first
    (folder / "frame-000001.depth.png").write_bytes(b"1")
    second = folder_listing(folder)
    assert second != first
    (folder / "frame-000001.depth.png").write_bytes(b"12")  # same names, another size
    assert folder_listing(folder) != second

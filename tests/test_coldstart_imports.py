"""Issue 13, the cold run's start-up: what a counters run loads, the background cache sidecars, the collector.

No timing here (``bench/end_to_end.py`` times the cold KITTI 00 run): these tests check the mechanisms.

- A (local) counters run loads numba's typing registries (``numba.np.arraymath``) but neither
  ``scipy.linalg`` (:mod:`stages.grid._numba_blas` loads SciPy's BLAS table on its own) nor the log-odds,
  column or global counters' band kernels.
- The runner's cache writes each ``.npz`` at once and its SHA-256 sidecar on a worker thread: the entries
  equal the synchronous ones, and a sidecar that cannot be written costs the entry, not the run.
- During a run the first collector threshold is raised, and restored afterwards; at exit the heap is frozen.
"""

from __future__ import annotations

import gc
import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import yaml

import pipeline.cache
import pipeline.runner
from pipeline.cache import Cache, file_sha256
from pipeline.gc_policy import RUN_GC_THRESHOLD, fewer_collections
from pipeline.runner import run
from tests.test_cache import pipeline_config

ROOT = Path(__file__).resolve().parents[1]

FRESH_RUN = """
import atexit, gc, json, sys
out, config = sys.argv[1], sys.argv[2]
record = {}
atexit.register(lambda: json.dump({**record, "frozen": gc.get_freeze_count()}, open(out, "w")))  # runs last
from pipeline.cli import main
record["code"] = main(["run", config])
record["modules"] = sorted(sys.modules)
record["threshold"] = gc.get_threshold()[0]
"""


def test_a_counters_run_loads_neither_scipy_linalg_nor_other_kernels(tmp_path: Path) -> None:
    """A fresh ``cloudgrid run`` of a counters pipeline (synthetic room, no Open3D). Over 2 s: one fresh
    interpreter importing numba and loading the counter kernel is the point of the test."""
    cfg = pipeline_config(tmp_path)
    cfg["stages"][2]["params"]["local_counters"] = True  # as KITTI 00's: no global counters' band kernels
    config = tmp_path / "counters.yaml"
    config.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "record.json"
    proc = subprocess.run([sys.executable, "-c", FRESH_RUN, str(out), str(config)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    record = json.loads(out.read_text())
    modules = set(record["modules"])
    assert record["code"] == 0 and (tmp_path / "out" / "map.pgm").is_file()
    assert "numba.np.arraymath" in modules  # the kernel was loaded: numba's BLAS check did run
    assert "scipy.linalg.cython_blas" in modules and "scipy.linalg" not in modules
    assert "stages.grid._counter_kernels" in modules
    assert not modules & {"stages.grid._logodds_kernels", "stages.grid.logodds", "stages.grid.slabs",
                          "stages.grid.partition", "stages.grid._counter_bands"}
    assert record["threshold"] == gc.get_threshold()[0] != RUN_GC_THRESHOLD  # restored after the run
    assert record["frozen"] > 10_000  # the atexit hook froze the heap before the final collection


PRELOAD = """
import json, sys
from stages.grid._numba_blas import NAME, preload_blas_table
first, second = preload_blas_table(), preload_blas_table()
table = sys.modules[NAME].__pyx_capi__
alone = "scipy.linalg" not in sys.modules
import scipy.linalg
import scipy.linalg.cython_blas as blas
print(json.dumps([first, second, alone, sorted(table) == sorted(blas.__pyx_capi__), "dgemm" in table,
                  float(scipy.linalg.norm([3.0, 4.0]))]))
"""


def test_the_blas_table_loads_alone_once_and_scipy_linalg_still_imports() -> None:
    proc = subprocess.run([sys.executable, "-c", PRELOAD], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout) == [True, False, True, True, True, 5.0]


def _entries(root: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in root.rglob("*.json")}


def test_background_sidecars_equal_the_synchronous_ones(tmp_path: Path, monkeypatch) -> None:
    """(About 2.5 s when it is the first test of its process to load the counter kernel; 0.3 s after.)"""
    cfg = pipeline_config(tmp_path)
    result = run(cfg)  # the runner's cache: background sidecars
    background = _entries(tmp_path / "cache")
    assert len(background) == len(result.records) - 2  # every stage but the two sinks
    for stage, sidecar in background.items():
        npz = tmp_path / "cache" / stage / f"{sidecar['key']}.npz"
        assert sidecar["npz_sha256"] == file_sha256(npz)
        assert list(sidecar) == ["key", "made_of", "outputs", "meta", "npz_sha256", "created"]
    sync = tmp_path / "sync"
    monkeypatch.setattr(pipeline.runner, "Cache", lambda root, background=False: Cache(root))  # synchronous
    run({**cfg, "cache_dir": str(sync)})
    synchronous = _entries(sync)
    drop = lambda d: {k: v for k, v in d.items() if k != "created"}  # noqa: E731
    assert {k: drop(v) for k, v in synchronous.items()} == {k: drop(v) for k, v in background.items()}


def test_a_sidecar_that_cannot_be_written_costs_the_entry_not_the_run(tmp_path: Path, monkeypatch) -> None:
    cfg = pipeline_config(tmp_path)
    real = pipeline.cache.atomic_write_text

    def failing(path, text):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pipeline.cache, "atomic_write_text", failing)
    with pytest.warns(UserWarning, match="could not write the cache entry of .*No space left") as caught:
        first = run(cfg)
    assert {str(w.message).split()[7] for w in caught} == {r.name for r in first.records[:-2]}  # one per entry
    assert all(r.status in ("computed", "written") for r in first.records)
    assert list((tmp_path / "cache").rglob("*.json")) == []  # no entry is complete
    monkeypatch.setattr(pipeline.cache, "atomic_write_text", real)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an .npz without its sidecar is a plain miss, not a corrupted entry
        again = run(cfg)
    assert all(r.status in ("computed", "written") for r in again.records)
    assert [r.status for r in run(cfg).records].count("cached") == len(first.records) - 2


def test_fewer_collections_raises_and_restores_the_threshold() -> None:
    before = gc.get_threshold()
    with pytest.raises(RuntimeError), fewer_collections():
        assert gc.get_threshold() == (max(before[0], RUN_GC_THRESHOLD), *before[1:])
        raise RuntimeError("a failing stage")
    assert gc.get_threshold() == before


def test_overlapping_runs_restore_the_threshold_when_the_last_one_ends() -> None:
    """Runs in threads (a Dask worker) may end in any order: the thresholds before the first come back
    only when the last one ends."""
    before = gc.get_threshold()
    first, second = fewer_collections(), fewer_collections()
    first.__enter__()
    second.__enter__()
    first.__exit__(None, None, None)  # the first to start ends first
    assert gc.get_threshold()[0] == max(before[0], RUN_GC_THRESHOLD)
    second.__exit__(None, None, None)
    assert gc.get_threshold() == before

"""cloudgrid batch: the batch file (strict keys, sequences, matrix, validation of every run), the executors
(local processes, a Dask LocalCluster), failure isolation, reruns through the cache, tuning."""

from __future__ import annotations

import hashlib
import html
import json
import textwrap
from pathlib import Path

import pytest

from pipeline.batch import RunSpec, load_batch, substitute
from pipeline.batch_cli import main as batch_main
from pipeline.batch_tune import Objective, rank
from pipeline.config import load_config
from pipeline.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]

# the embedded demo, small: a few frames of small depth images (a run takes a second or two)
SMALL = """\
      scene.frames: 8
      scene.keyframes: 8
      scene.width: 160
      scene.height: 120
      scene.fx: 131.25
      scene.fy: 131.25
      scene.cx: 79.5
      scene.cy: 59.5"""

# six runs: five resolutions of the sparse map, and one that fails while it runs (a visit threshold no cell
# reaches leaves the map all unknown, which eval.compare refuses)
SIX_RUNS = f"""\
description: six small demo runs, one failing
runs:
  - id: broken
    config: demo
    set:
{SMALL}
      sparse.probability.visit_thresh: 100000
  - id: demo
    config: demo
    thumbnail: sparse.png
    set:
{SMALL}
    matrix:
      sparse.counters.resolution: [0.05, 0.08, 0.1, 0.15, 0.2]
objective:
  - {{metric: score.sparse_vs_truth.f1, maximize: true}}
  - {{metric: score.sparse_vs_truth.adnn, minimize: true}}
"""


def write(folder: Path, text: str, name: str = "batch.yaml") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def problems(path: Path, **kwargs) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_batch(path, **kwargs)
    return str(info.value).splitlines()


def run_files(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# -- the batch file ---------------------------------------------------------------------------------------


def test_substitute():
    assert substitute({"a": ["${x}-${y}", 3], "b": "$${x}"}, {"x": "p", "y": 2}) == {"a": ["p-2", 3], "b": "${x}"}
    with pytest.raises(ConfigError, match=r"unknown variable \$\{lg\} \(did you mean 'log'\?\)"):
        substitute("${lg}", {"log": "a"})


def test_unknown_keys_are_errors_with_did_you_mean(tmp_path):
    path = write(tmp_path, """\
        descripton: x
        runs:
          - config: demo
            sequnces: {a: [1]}
        objective: {metric: f1, maximise: true}
        """)
    lines = problems(path)
    assert any(f"{path}:1: unknown top-level key 'descripton' (did you mean 'description'?)" in x for x in lines)
    assert any(f"{path}:4: run 1: unknown key 'sequnces' (did you mean 'sequences'?)" in x for x in lines)
    assert any("objective 1: unknown key 'maximise' (did you mean 'maximize'?)" in x for x in lines)
    assert all("\n" not in x for x in lines)


def test_every_expanded_run_is_validated_before_anything_runs(tmp_path):
    path = write(tmp_path, """\
        runs:
          - config: demo
            matrix:
              sparse.counters.resolution: [0.05, -1]
              sparse.probability.visit_thresh: [0, 2]
          - id: log-${log}
            config: %s
            sequences: {log: [missing]}
            set: {load.carmen.path: "logs/${log}.log"}
          - config: demo
            set: {sparse.countres.resolution: 0.1}
        """ % (ROOT / "configs" / "carmen_intel.yaml"))
    lines = problems(path, output_dir=tmp_path / "out")
    bad = [x for x in lines if "resolution=-1" in x]
    assert len(bad) == 2 and all("run 'demo-resolution=-1-visit_thresh=" in x and "'resolution'" in x for x in bad)
    assert any("run 'log-missing'" in x and "input file not found" in x and str(tmp_path / "logs") in x
               for x in lines)
    assert any("sparse.countres" in x and "did you mean 'sparse.counters'" in x for x in lines)
    assert not (tmp_path / "out").exists()


def test_sequences_and_matrix_expand_into_named_runs(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("a", "b"):
        (logs / f"{name}.log").write_text("")  # validation checks that input files exist, it does not read them
    path = write(tmp_path, """\
        output_dir: results
        runs:
          - config: %s
            sequences: {log: [a, b]}
            set: {load.carmen.path: "logs/${log}.log"}
            matrix:
              grid.logodds.resolution: [0.05, 0.1]
              post.threshold.free_thresh: [0.7, 0.8, 0.9]
          - id: pair-${name}
            config: demo
            sequences: [{name: one, frames: 8}, {name: two, frames: 9}]
            set: ["scene.frames=${frames}", "scene.keyframes=4"]
        """ % (ROOT / "configs" / "carmen_intel.yaml"))
    batch = load_batch(path)
    ids = [r.id for r in batch.runs]
    assert len(ids) == 2 * 2 * 3 + 2 and len(set(ids)) == len(ids)
    assert ids[0] == "carmen_intel-a-resolution=0.05-free_thresh=0.7" and ids[-1] == "pair-two"
    first = batch.runs[0]
    assert first.group == "carmen_intel-a"
    assert first.params == {"log": "a", "grid.logodds.resolution": 0.05, "post.threshold.free_thresh": 0.7}
    assert Path(first.output_dir) == tmp_path / "results" / first.id
    carmen = next(e for e in first.data["stages"] if e["stage"] == "load.carmen")
    assert carmen["params"]["path"] == str(logs / "a.log")  # relative to the batch file, not the cwd
    assert next(e for e in batch.runs[-1].data["stages"] if e.get("name") == "scene")["params"]["frames"] == 9
    assert [r.id for r in load_batch(path, only=("pair-*",)).runs] == ["pair-one", "pair-two"]
    # --set on the command line applies to every run
    assert all(e["params"]["seed"] == 3 for r in load_batch(path, overrides=["scene.seed=3"], only=("pair-*",)).runs
               for e in r.data["stages"] if e.get("name") == "scene")


def test_batch_file_mistakes_are_one_line_each(tmp_path):
    path = write(tmp_path, """\
        runs:
          - id: x
            config: demo
            sequences: {a: [1, 2], b: [1]}
          - id: y
            config: demo
            matrix: {sparse.counters.resolution: 0.1}
          - id: z
            config: demo
          - id: z
            config: demo
            thumbnail: sparse.map
        objective:
          - {metric: nope.f1, minimize: true, maximize: false}
          - {metric: nope.f1, minimize: true}
        """)
    lines = problems(path)
    assert any("run 1: the 'sequences' lists have different lengths (a: 2, b: 1)" in x for x in lines)
    assert any(":7: run 2: matrix 'sparse.counters.resolution' must be a non-empty list" in x for x in lines)
    assert any("run 'z': duplicate run id" in x for x in lines)
    assert any("thumbnail 'sparse.map' is not an export.png stage (did you mean 'sparse.png'?)" in x for x in lines)
    assert any("objective 1: give exactly one of 'minimize: true' or 'maximize: true'" in x for x in lines)
    assert any("objective 'nope.f1': no eval stage 'nope' in the run" in x for x in lines)


def test_rank_tie_breaks_in_objective_order():
    rows = [{"id": i, "group": "g", "status": s, "metrics": m} for i, s, m in [
        ("a", "ok", {"e.f1": 0.5, "e.adnn": 0.3}),
        ("b", "ok", {"e.f1": 0.7, "e.adnn": 0.4}),
        ("c", "ok", {"e.f1": 0.7, "e.adnn": 0.2}),
        ("d", "failed", {}),
        ("e", "ok", {"e.f1": float("nan"), "e.adnn": 0.1}),
        ("alone", "ok", {"e.f1": 0.9, "e.adnn": 0.1})]]
    rows[-1]["group"] = "h"
    tuning = rank(rows, (Objective("f1", minimize=False), Objective("e.adnn", minimize=True)))
    (group,) = tuning.groups
    assert [i for i, _ in group.ranked] == ["c", "b", "a"] and group.best == "c"
    assert dict(group.unranked) == {"d": "failed", "e": "no value for f1"}
    assert rank(rows, (Objective("f11", minimize=True),)).problems == [
        "objective 'f11': no run reports this metric (did you mean 'f1'?)"]


# -- running ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def local_batch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("batch")
    path = write(folder, SIX_RUNS)
    cache = folder / "cache"
    out = folder / "local"
    code = batch_main(["batch", str(path), "--workers", "2", "--cache-dir", str(cache), "-o", str(out),
                       "--no-progress"])
    return {"path": path, "cache": cache, "out": out, "code": code,
            "record": json.loads((out / "batch.json").read_text())}


def test_local_batch_isolates_the_failing_run(local_batch, capsys):
    record, out = local_batch["record"], local_batch["out"]
    assert local_batch["code"] == 1  # one run failed
    assert record["counts"] == {"ok": 5, "failed": 1, "cancelled": 0}
    runs = {r["id"]: r for r in record["runs"]}
    assert "no known cells" in runs["broken"]["error"] and runs["broken"]["error"].startswith("stage ")
    ok = [r for r in record["runs"] if r["status"] == "ok"]
    assert all(r["metrics"]["score.sparse_vs_truth.f1"] >= 0 and r["outputs"] for r in ok)
    assert (out / "demo-resolution=0.1" / "sparse_map.pgm").is_file()
    lines = (out / "batch.csv").read_text().splitlines()
    assert len(lines) == 7 and "param:sparse.counters.resolution" in lines[0]
    assert "metric:score.sparse_vs_truth.f1" in lines[0]
    page = (out / "report.html").read_text()
    assert all(f'data-run="{r}"' in page for r in runs) and "no known cells" in page
    # tuning: the best of the five, as a config that validates on its own
    (best,) = record["tuning"]["groups"]  # the one-run group 'broken' has nothing to tune
    assert best["group"] == "demo" and len(best["ranked"]) == 5
    cfg = load_config(best["config"])
    counters = next(s for s in cfg.stages if s.name == "sparse.counters")
    assert counters.params.resolution == runs[best["best"]]["params"]["sparse.counters.resolution"]


def test_rerun_recomputes_only_what_changed(local_batch, tmp_path, capsys):
    out = tmp_path / "again"
    args = ["batch", str(local_batch["path"]), "--workers", "2", "--cache-dir", str(local_batch["cache"]), "-o",
            str(out), "--no-progress", "--only", "demo-resolution=0.1", "--only", "broken"]
    assert batch_main(args) == 1
    runs = {r["id"]: r for r in json.loads((out / "batch.json").read_text())["runs"]}
    assert runs["demo-resolution=0.1"]["computed"] == 0 and runs["broken"]["status"] == "failed"
    assert run_files(out / "demo-resolution=0.1") == run_files(local_batch["out"] / "demo-resolution=0.1")
    assert batch_main([*args[:-4], "--only", "demo-resolution=0.1", "--set", "sparse.map.occupied_thresh=0.98"]) == 0
    (run,) = json.loads((out / "batch.json").read_text())["runs"]
    assert [s["name"] for s in run["stages"] if s["status"] == "computed"] == ["sparse.map"]
    assert "(1 computed, 7 cached)" in capsys.readouterr().out


def test_fail_fast_stops_at_the_first_failure(local_batch, tmp_path):
    out = tmp_path / "ff"
    code = batch_main(["batch", str(local_batch["path"]), "--workers", "1", "--fail-fast", "--cache-dir",
                       str(local_batch["cache"]), "-o", str(out), "--no-progress"])
    record = json.loads((out / "batch.json").read_text())
    assert code == 1 and record["counts"] == {"ok": 0, "failed": 1, "cancelled": 5}


def test_dask_local_cluster_gives_the_same_files(local_batch, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "dask"
    code = batch_main(["batch", str(local_batch["path"]), "--executor", "dask", "--workers", "2", "--cache-dir",
                       str(tmp_path / "cache"), "-o", str(out), "--no-progress"])
    record = json.loads((out / "batch.json").read_text())
    assert code == 1 and record["counts"] == {"ok": 5, "failed": 1, "cancelled": 0}
    assert record["executor"] == "dask"
    ok = [r["id"] for r in record["runs"] if r["status"] == "ok"]
    assert len(ok) == 5
    for run_id in ok:
        files = run_files(out / run_id)
        assert files and files == run_files(local_batch["out"] / run_id), run_id
    runs = {r["id"]: r for r in record["runs"]}
    assert runs["broken"]["error"] == {r["id"]: r for r in local_batch["record"]["runs"]}["broken"]["error"]
    assert html.escape(runs["broken"]["error"]) in (out / "report.html").read_text()


def test_dry_run_and_invalid_batch_exit_codes(tmp_path, capsys):
    path = write(tmp_path, SIX_RUNS)
    assert batch_main(["batch", str(path), "--dry-run", "-o", str(tmp_path / "out")]) == 0
    assert "6 runs" in capsys.readouterr().out and not (tmp_path / "out").exists()
    bad = write(tmp_path, "runs: [{config: demo, set: {sparse.counters.resolutoin: 1}}]\n", "bad.yaml")
    assert batch_main(["batch", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "cloudgrid: error:" in err and "run 'demo'" in err and "did you mean 'resolution'" in err
    assert batch_main(["batch", str(path), "--scheduler", "tcp://127.0.0.1:1", "--executor", "local"]) == 2


def test_run_spec_is_plain_data():
    spec = RunSpec("a", "g", "demo", {"stages": []}, "/tmp", "/tmp/a", "/tmp/c", {"x": 1})
    assert json.loads(json.dumps(spec.__dict__))["id"] == "a"


# -- the shared data --------------------------------------------------------------------------------------


@pytest.mark.realdata
def test_shared_batch_files_validate(shared_data):
    shared = load_batch(ROOT / "configs" / "batch_shared.yaml")
    ids = [r.id for r in shared.runs]
    assert len(ids) == 14 and sum(i.startswith("carmen-") for i in ids) == 10 and "demo" in ids
    assert {"orbslam-kitti00", "orbslam-tum_fr3", "orbslam-csc_cam"} <= set(ids)
    tune = load_batch(ROOT / "configs" / "tune_kitti00.yaml")
    assert len(tune.runs) >= 6 and tune.objectives

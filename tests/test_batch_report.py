"""The batch results: batch.csv, batch.json and the self-contained report.html (opened in headless Chromium)."""

from __future__ import annotations

import base64
import csv
import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.batch import Batch, RunSpec
from pipeline.batch_exec import thumbnail_png
from pipeline.batch_report import best_runs, collect_rows, metrics_of, write_reports
from pipeline.batch_tune import Objective, rank, write_best_configs

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _map_png(path: Path, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    cells = rng.choice(np.array([0, 205, 254], np.uint8), size=(300, 400), p=[0.1, 0.4, 0.5])
    cv2.imwrite(str(path), cells)
    return path


def _eval(name: str, **metrics) -> dict:
    return {"name": name, "stage": "eval.compare", "status": "written", "seconds": 0.1,
            "report": {**metrics, "metrics": f"{name}.json"}}


@pytest.fixture()
def fake_batch(tmp_path):
    """A batch of four runs without running anything: three ok (with maps), one failed."""
    out = tmp_path / "out"
    runs, outcomes = [], []
    for i, (f1, adnn) in enumerate([(0.5, 0.2), (0.7, 0.3), (0.7, 0.1), (None, None)]):
        run_id = f"demo-resolution={0.05 * (i + 1):.2f}"
        folder = out / run_id
        folder.mkdir(parents=True)
        spec = RunSpec(run_id, "demo", "demo", {"stages": []}, str(tmp_path), str(folder), str(tmp_path / "c"),
                       {"scene.frames": 8, "sparse.counters.resolution": 0.05 * (i + 1)})
        runs.append(spec)
        if f1 is None:
            outcomes.append({"id": run_id, "group": "demo", "status": "failed", "seconds": 0.4,
                             "error": "stage 'score': the map has no known cells <&>", "stages": [], "files": []})
            continue
        png = _map_png(folder / "map.png", i)
        stages = [{"name": "grid", "stage": "grid.counters", "status": "computed", "seconds": 1.0,
                   "report": {"rays": 10}},
                  _eval("score", f1=f1, adnn=adnn, iou=float("nan")),
                  {"name": "png", "stage": "export.png", "status": "written", "seconds": 0.1,
                   "report": {"png": str(png)}}]
        outcomes.append({"id": run_id, "group": "demo", "status": "ok", "seconds": 1.5 + i, "error": None,
                         "stages": stages, "files": [str(png)], "thumbnail": thumbnail_png(str(png)),
                         "host": "here", "warnings": []})
    batch = Batch(str(tmp_path / "batch.yaml"), tmp_path, out, tmp_path / "c", tuple(runs),
                  (Objective("f1", minimize=False), Objective("adnn", minimize=True)), "four fake runs")
    summary = {"executor": "local", "scheduler": None, "workers": 2, "wall_seconds": 3.2,
               "counts": {"ok": 3, "failed": 1, "cancelled": 0}, "created": "2024-01-01 00:00:00"}
    return batch, outcomes, summary


def test_metrics_are_the_eval_stages_numbers():
    outcome = {"stages": [_eval("a", f1=0.5, n=3, flag=True), {"name": "g", "stage": "grid.counters",
                                                               "report": {"rays": 4}}]}
    assert metrics_of(outcome) == {"a.f1": 0.5, "a.n": 3}


def test_thumbnail_is_a_small_png(tmp_path):
    data = base64.b64decode(thumbnail_png(str(_map_png(tmp_path / "m.png", 0))))
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and max(image.shape) == 240
    assert thumbnail_png(str(tmp_path / "none.png")) is None


def test_csv_json_and_best_marks(fake_batch):
    batch, outcomes, summary = fake_batch
    tuning = rank(collect_rows(batch, outcomes), batch.objectives)
    write_best_configs(batch, tuning)
    paths = write_reports(batch, outcomes, summary, tuning)
    rows = list(csv.DictReader(paths["csv"].open()))
    assert [r["id"] for r in rows] == [o["id"] for o in outcomes]
    assert rows[0]["metric:score.f1"] == "0.5" and rows[0]["param:sparse.counters.resolution"] == "0.05"
    assert rows[0]["metric:score.iou"] == "nan"
    assert rows[3]["status"] == "failed" and "no known cells" in rows[3]["error"]
    record = json.loads(paths["json"].read_text())  # strict JSON: NaN is null
    assert record["runs"][0]["metrics"]["score.iou"] is None and record["counts"]["failed"] == 1
    assert record["runs"][0]["outputs"] == ["demo-resolution=0.05/map.png"]
    assert record["tuning"]["groups"][0]["best"] == "demo-resolution=0.15"  # f1 tie → the lower adnn
    best = best_runs(collect_rows(batch, outcomes), batch.objectives)
    assert best["score.f1"] == {"demo-resolution=0.10", "demo-resolution=0.15"}
    assert best["score.adnn"] == {"demo-resolution=0.15"} and "score.iou" not in best


def test_report_page_is_self_contained(fake_batch):
    batch, outcomes, summary = fake_batch
    page = write_reports(batch, outcomes, summary)["html"].read_text()
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page) and "<link" not in page
    assert "<script src" not in page and "@import" not in page
    assert page.count('src="data:image/png;base64,') == 3 and page.count("<tr class=") == 4
    assert "no known cells &lt;&amp;&gt;" in page  # escaped
    assert "same in every run: scene.frames=8" in page


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium; scripts/system-deps.sh)")


def test_report_page_in_headless_chromium(fake_batch, tmp_path):
    chromium = _chromium()
    batch, outcomes, summary = fake_batch
    tuning = rank(collect_rows(batch, outcomes), batch.objectives)
    page = write_reports(batch, outcomes, summary, tuning)["html"]
    flags = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    try:
        dom = subprocess.run([*flags, "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=90,
                             check=True).stdout
        shot = tmp_path / "report.png"
        subprocess.run([*flags, f"--screenshot={shot}", "--window-size=1280,900", page.as_uri()],
                       capture_output=True, timeout=90, check=True)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        pytest.skip(f"headless Chromium could not run here: {exc}")
    assert 'data-ready="1"' in dom  # the page's script ran
    for outcome in outcomes:
        row = re.search(rf'<tr class="[\w ]+" data-run="{re.escape(outcome["id"])}">(.*?)</tr>', dom, re.S)
        assert row, outcome["id"]
        assert ('src="data:image/png;base64,' in row.group(1)) == (outcome["status"] == "ok")
    assert dom.count("★") >= 3 and dom.count("tuned best") == 1
    image = cv2.imread(str(shot))
    assert image is not None and image.shape[1] == 1280 and image.std() > 10

"""Issue 13 item 3: ``cloudgrid stages`` prints the generated catalogue (pipeline/stage_catalogue.json).

The catalogue must be what the live registry gives (this file fails when it is stale: make it again with
``python -m pipeline.stage_catalogue``); it is used only when its fingerprint matches the declaration
sources and no plug-in may add stages, and then ``stages`` imports neither pydantic nor the declarations.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import stage_catalogue
from pipeline.stage_docs import markdown_reference, text_reference

ROOT = Path(__file__).resolve().parents[1]
REMAKE = "pipeline/stage_catalogue.json is stale: run `python -m pipeline.stage_catalogue`"

PLUGIN = '''
from pipeline.params import StageParams, param
from pipeline.registry import stage


class LabelParams(StageParams):
    label: str = param("x", description="a label")


@stage("post.label_demo", version=1, params=LabelParams, inputs=("ternary",), outputs=("ternary",),
       description="A plug-in example stage")
def run_label(inputs, params):
    return {"ternary": inputs["ternary"]}
'''


def _cli(*argv: str, site: Path | None = None) -> tuple[subprocess.CompletedProcess, list[str]]:
    """``cloudgrid ARGV`` in a fresh interpreter (``site`` first on sys.path): the process and its modules."""
    code = ("import sys, json\n" + (f"sys.path.insert(0, {str(site)!r})\n" if site else "") +
            "from pipeline.cli import main\ncode = main(sys.argv[1:])\n"
            "print('\\x00' + json.dumps(sorted(sys.modules)), file=sys.stderr)\nsys.exit(code)\n")
    proc = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, capture_output=True, text=True, timeout=300)
    err, _, modules = proc.stderr.rpartition("\x00")
    return subprocess.CompletedProcess(proc.args, proc.returncode, proc.stdout, err), json.loads(modules)


def test_the_catalogue_is_current():
    shipped = json.loads(stage_catalogue.CATALOGUE.read_text(encoding="utf-8"))
    live = stage_catalogue.build_catalogue()
    assert shipped["fingerprint"] == live["fingerprint"], REMAKE
    assert shipped == live, REMAKE


def test_stages_prints_the_catalogue_without_pydantic():
    """The three forms of the command print what the live reference is, importing no pydantic."""
    if stage_catalogue.load_catalogue() is None:
        pytest.skip(REMAKE if not stage_catalogue.plugins_may_be_installed() else "a plug-in is installed")
    cases = [(("stages",), text_reference()), (("stages", "grid.counters"), text_reference("grid.counters")),
             (("stages", "--markdown"), markdown_reference())]
    for argv, expected in cases:
        proc, modules = _cli(*argv)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout == expected
        assert "pydantic" not in modules and "numpy" not in modules and "pipeline.stages.grid" not in modules
    proc, _ = _cli("stages", "grid.count")
    assert proc.returncode == 2
    assert proc.stderr.strip() == "cloudgrid: error: unknown stage 'grid.count' (did you mean 'grid.counters'?)"


def test_validating_imports_only_the_declarations_it_uses(tmp_path):
    """With a current catalogue the registry imports a stage's declaration module when the stage is looked
    up: a config of counters and thresholds imports grid and post, not the RGB-D or bag loaders; what it
    reports is what the full registry reports (a misspelt stage gets the same did-you-mean)."""
    if stage_catalogue.load_catalogue() is None:
        pytest.skip(REMAKE if not stage_catalogue.plugins_may_be_installed() else "a plug-in is installed")
    good = tmp_path / "good.yaml"
    good.write_text("output_dir: out\nstages:\n  - stage: load.synthetic_room\n  - stage: transform.ground_frame\n"
                    "    params: {up: '-y'}\n  - stage: grid.counters\n  - stage: post.probability\n"
                    "  - stage: post.threshold\n")
    proc, modules = _cli("validate", str(good))
    assert proc.returncode == 0 and ": ok (5 stages" in proc.stdout, proc.stderr
    declared = sorted(m for m in modules if m.startswith("pipeline.stages.") and m != "pipeline.stages.load")
    assert declared == ["pipeline.stages.grid", "pipeline.stages.load.synthetic", "pipeline.stages.post",
                        "pipeline.stages.transform"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("output_dir: out\nstages:\n  - stage: grid.counter\n")
    proc, _ = _cli("validate", str(bad))
    assert proc.returncode == 2
    assert "unknown stage 'grid.counter' (did you mean 'grid.counters'?)" in proc.stderr


def test_the_lazy_table_is_the_registry():
    """Names, order and specs of all_stages()'s table are the full scan's."""
    from pipeline import registry

    catalogue = stage_catalogue.load_catalogue()
    if catalogue is None:
        pytest.skip(REMAKE if not stage_catalogue.plugins_may_be_installed() else "a plug-in is installed")
    table = registry._StageTable(catalogue["names"], catalogue["modules"])
    full = registry.registered_stages()
    assert list(table) == list(full) and len(table) == len(full)
    assert all(table[name] is full[name] for name in full) and "grid.nope" not in table
    assert table.get("grid.nope") is None


def test_a_stale_catalogue_is_not_used(tmp_path, monkeypatch):
    """A catalogue made from other sources is ignored (the reference is built live); a current one is
    read as it is (here one whose text was replaced, to see that it is the one printed)."""
    catalogue = json.loads(stage_catalogue.CATALOGUE.read_text(encoding="utf-8"))
    catalogue["fingerprint"] = stage_catalogue.sources_fingerprint()
    catalogue["text"] = "from the catalogue\n"
    path = tmp_path / "stage_catalogue.json"
    path.write_text(json.dumps(catalogue))
    monkeypatch.setattr(stage_catalogue, "CATALOGUE", path)
    monkeypatch.setattr(stage_catalogue, "plugins_may_be_installed", lambda: False)
    assert stage_catalogue.reference() == ("from the catalogue\n", "")
    catalogue["fingerprint"] = "0badf00d"
    path.write_text(json.dumps(catalogue))
    assert stage_catalogue.reference() == (text_reference(), "")
    path.write_text("{not json")
    assert stage_catalogue.reference(markdown=True) == (markdown_reference(), "")


def test_the_fingerprint_follows_the_declarations(tmp_path, monkeypatch):
    """Editing a declaration (or adding one) changes the fingerprint."""
    copy = tmp_path / "pipeline"
    for name in stage_catalogue.SOURCES:
        src = stage_catalogue.ROOT / name
        files = [src] if src.is_file() else sorted(src.rglob("*.py"))
        for f in files:
            dest = copy / f.relative_to(stage_catalogue.ROOT)
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(f.read_bytes())
    monkeypatch.setattr(stage_catalogue, "ROOT", copy)
    before = stage_catalogue.sources_fingerprint()
    post = copy / "stages" / "post.py"
    post.write_text(post.read_text().replace("odd Gaussian kernel width", "odd Gaussian kernel size"))
    edited = stage_catalogue.sources_fingerprint()
    (copy / "stages" / "extra.py").write_text("")
    assert len({before, edited, stage_catalogue.sources_fingerprint()}) == 3


def _site_with(tmp_path: Path, group: str) -> Path:
    site = tmp_path / "site"
    (site / "cg_label_demo").mkdir(parents=True)
    (site / "cg_label_demo" / "__init__.py").write_text("")
    (site / "cg_label_demo" / "stages.py").write_text(PLUGIN)
    info = site / "cg_label_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: cg-label-demo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{group}]\nlabel_demo = cg_label_demo.stages\n")
    return site


@pytest.mark.parametrize("group, seen", [("cloudgrid.stages", True), ("console_scripts", False)])
def test_plugins_are_detected(tmp_path, monkeypatch, group, seen):
    monkeypatch.syspath_prepend(str(_site_with(tmp_path, group)))
    assert stage_catalogue.plugins_may_be_installed() is seen


def test_stages_lists_a_plugin(tmp_path):
    """With a plug-in installed the reference is built live: the plug-in's stage is listed, in the text and
    in the Markdown (its family marked as a plug-in's)."""
    site = _site_with(tmp_path, "cloudgrid.stages")
    proc, modules = _cli("stages", site=site)
    assert proc.returncode == 0, proc.stderr
    assert "post.label_demo  (v1)  A plug-in example stage" in proc.stdout and "cg_label_demo.stages" in modules
    assert proc.stdout.startswith(text_reference().split("\n", 1)[0])
    proc, _ = _cli("stages", "post.label_demo", site=site)
    assert proc.stdout.startswith("post.label_demo  (v1)") and "    label " in proc.stdout
    proc, _ = _cli("stages", "--markdown", site=site)
    assert "### post.label_demo" in proc.stdout and "Declared in `cg_label_demo.stages`" in proc.stdout


def test_the_catalogue_is_shipped():
    """pyproject's package data takes the JSON along (a wheel without it would list the stages live)."""
    import tomllib

    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "*.json" in package_data["pipeline"]
    assert os.path.getsize(stage_catalogue.CATALOGUE) > 10_000


@pytest.mark.parametrize("module, seen", [("importlib_metadata", False), ("some_zip_distributions", True)])
def test_a_distribution_finder_counts_unless_it_reads_the_path(monkeypatch, module, seen):
    """The importlib_metadata backport (dask imports it) reads the same dist-info folders as the standard
    finder, so it hides no plug-in; a finder of anything else might, and sends ``stages`` to the live build."""
    finder = type("Finder", (), {"__module__": module, "find_distributions": staticmethod(lambda *a, **k: iter(()))})
    monkeypatch.setattr(sys, "meta_path", [f for f in sys.meta_path if not hasattr(f, "find_distributions")
                                           or f.__module__.startswith("_frozen")] + [finder()])
    assert stage_catalogue.plugins_may_be_installed() is seen

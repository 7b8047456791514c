"""Third-party stages register through the ``cloudgrid.stages`` entry-point group (docs/plugins.md)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PLUGIN = '''
import dataclasses

from pipeline.params import StageParams
from pipeline.registry import stage


class InvertParams(StageParams):
    """No params: the stage only swaps two classes."""


@stage("post.invert_demo", version=1, params=InvertParams, inputs=("ternary",), outputs=("ternary",),
       description="Swap free and occupied (a plug-in example)")
def run_invert(inputs, params):
    grid = inputs["ternary"]
    cells = grid.cells.copy()
    cells[grid.cells == 0] = 100
    cells[grid.cells == 100] = 0
    return {"ternary": dataclasses.replace(grid, cells=cells)}
'''


def _install_plugin(site: Path) -> None:
    """A package and its ``.dist-info`` (what pip would leave), on a folder put on sys.path."""
    (site / "cg_plugin_demo").mkdir(parents=True)
    (site / "cg_plugin_demo" / "__init__.py").write_text("")
    (site / "cg_plugin_demo" / "stages.py").write_text(PLUGIN)
    info = site / "cg_plugin_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: cg-plugin-demo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[cloudgrid.stages]\ninvert_demo = cg_plugin_demo.stages\n")


def test_entry_point_stage_is_registered_and_runs(tmp_path):
    site = tmp_path / "site"
    _install_plugin(site)
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(site)!r})
        from pipeline.registry import all_stages
        from pipeline.runner import run
        assert "post.invert_demo" in all_stages(), sorted(all_stages())
        cfg = {{"output_dir": {str(tmp_path / 'out')!r}, "stages": [
            {{"stage": "load.synthetic_room", "params": {{"keyframes": 12, "points": 800}}}},
            {{"stage": "transform.ground_frame", "params": {{"up": "-y"}}}},
            {{"stage": "grid.counters"}}, {{"stage": "post.probability"}}, {{"stage": "post.threshold"}},
            {{"stage": "post.invert_demo"}}]}}
        result = run(cfg, use_cache=False)
        before = result["post.threshold"]["ternary"].cells
        after = result["post.invert_demo"]["ternary"].cells
        assert ((before == 0) == (after == 100)).all() and ((before == 100) == (after == 0)).all()
        print("ok", int((after == 100).sum()))
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok ")
    assert int(out.stdout.split()[1]) > 0


def test_without_the_plugin_the_stage_is_unknown(tmp_path):
    code = "from pipeline.registry import all_stages; print('post.invert_demo' in all_stages())"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_broken_plugin_names_itself(tmp_path):
    site = tmp_path / "site"
    _install_plugin(site)
    (site / "cg_plugin_demo" / "stages.py").write_text("raise ImportError('no numpy here')\n")
    code = (f"import sys; sys.path.insert(0, {str(site)!r})\n"
            "from pipeline.cli import main\nsys.exit(main(['stages']))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode != 0
    assert "invert_demo" in out.stderr and "no numpy here" in out.stderr

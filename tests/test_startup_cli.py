"""Issue 13 (start-up): what ``cloudgrid`` skips at start-up, and that skipping it changes nothing.

- the parser builds only the named command's arguments: ``--help`` and every command's ``--help`` are
  the text of the parser with every command built;
- pydantic's plug-in search (``importlib.metadata`` over every installed distribution) is switched off
  for a command, with pydantic's documented ``PYDANTIC_DISABLE_PLUGINS``, only when no distribution on
  ``sys.path`` may declare a ``pydantic`` entry point: an installed plug-in is still found and used;
- ``did_you_mean``'s ``difflib`` is imported only for a misspelt name.

No timing here (``bench/end_to_end.py`` times the commands).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import entry_point_scan
from pipeline.cli import COMMAND_HELP, build_parser

ROOT = Path(__file__).resolve().parents[1]
DEMO = str(ROOT / "pipeline" / "demo.yaml")  # validates without shared data


def _help(parser, command: str | None = None) -> str:
    if command is None:
        return parser.format_help()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[command].format_help()


@pytest.mark.parametrize("command", [None, *COMMAND_HELP], ids=lambda c: c or "cloudgrid")
def test_help_is_the_same_as_with_every_command_built(command, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    full = build_parser([], every_command=True)
    lazy = build_parser([] if command is None else [command, "x"])
    assert _help(lazy, command) == _help(full, command)
    assert "usage: cloudgrid" in _help(lazy, command)


def test_only_the_named_command_gets_its_arguments():
    parser = build_parser(["validate", "c.yaml"])
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert [a.dest for a in sub.choices["validate"]._actions][1:] == ["config", "overrides", "output_dir",
                                                                     "cache_dir", "max_memory"]
    assert sub.choices["run"]._actions == []  # listed (its help line), not built
    args = parser.parse_args(["validate", "c.yaml", "--set", "a.b=1", "-o", "out"])
    assert (args.command, args.config, args.overrides, args.output_dir) == ("validate", "c.yaml", ["a.b=1"], "out")


def _dist(site: Path, name: str, entry_points: str | None) -> None:
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    if entry_points is not None:
        (info / "entry_points.txt").write_text(entry_points)


def test_may_declare_reads_the_entry_points_files(tmp_path, monkeypatch):
    site = tmp_path / "site"
    _dist(site, "plain", None)
    _dist(site, "tool", "[console_scripts]\ntool = tool:main\n")
    monkeypatch.setattr(sys, "path", [str(site), str(tmp_path / "missing")])
    monkeypatch.setattr(sys, "meta_path", [f for f in sys.meta_path if not hasattr(f, "find_distributions")
                                           or f.__module__ in entry_point_scan.PATH_DISTRIBUTION_FINDERS])
    assert entry_point_scan.may_declare("pydantic") is False
    _dist(site, "probe", "[pydantic]\nprobe = probe:plugin\n")
    assert entry_point_scan.may_declare("pydantic") is True
    assert entry_point_scan.may_declare("cloudgrid.stages") is False
    # what it cannot look into counts as a possible plug-in
    monkeypatch.setattr(sys, "path", [str(site / "probe-0.1.dist-info" / "METADATA")])  # a file (a zip?)
    assert entry_point_scan.may_declare("x") is True
    monkeypatch.setattr(sys, "path", [str(tmp_path / "old.egg")])
    assert entry_point_scan.may_declare("x") is True


def test_the_switch_is_set_inside_only_and_a_users_setting_wins(monkeypatch):
    var = entry_point_scan.PYDANTIC_DISABLE_PLUGINS
    monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(entry_point_scan, "may_declare", lambda group: False)
    with entry_point_scan.pydantic_plugin_search_skipped_when_none() as skipped:
        assert skipped and os.environ[var] == "__all__"
    assert var not in os.environ
    monkeypatch.setattr(entry_point_scan, "may_declare", lambda group: group == "pydantic")
    with entry_point_scan.pydantic_plugin_search_skipped_when_none() as skipped:
        assert not skipped and var not in os.environ
    monkeypatch.setattr(entry_point_scan, "may_declare", lambda group: False)
    monkeypatch.setenv(var, "")  # the user's own setting (here: search every plug-in)
    with entry_point_scan.pydantic_plugin_search_skipped_when_none() as skipped:
        assert not skipped and os.environ[var] == ""


PROBE = """
from pathlib import Path
OUT = Path(__file__).with_name("seen.txt")


class Plugin:
    def new_schema_validator(self, schema, schema_type, schema_type_path, schema_kind, config, plugin_settings):
        with OUT.open("a") as f:
            f.write(schema_type_path.name + "\\n")
        return None, None, None


plugin = Plugin()
"""

RUNNER = """
import json, sys
from pipeline.cli import main
code = main(sys.argv[2:])
import pydantic.plugin._loader as loader
with open(sys.argv[1], "w") as f:
    json.dump({"code": code, "searched": loader._plugins is not None}, f)
"""


def _validate_fresh(tmp_path: Path, pythonpath: str | None = None) -> dict:
    out = tmp_path / "record.json"
    env = {k: v for k, v in os.environ.items() if k != entry_point_scan.PYDANTIC_DISABLE_PLUGINS}
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    proc = subprocess.run([sys.executable, "-c", RUNNER, str(out), "validate", DEMO], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert out.is_file(), proc.stderr[-2000:]
    return json.loads(out.read_text())


def test_validate_skips_the_search_when_no_plugin_is_installed(tmp_path):
    if entry_point_scan.may_declare("pydantic"):
        pytest.skip("a distribution here may declare a pydantic plug-in")
    assert _validate_fresh(tmp_path) == {"code": 0, "searched": False}


def test_an_installed_pydantic_plugin_is_still_used(tmp_path):
    """A pydantic plug-in on the path (a module and its dist-info, as pip leaves them) sees the params
    models that ``validate`` builds."""
    site = tmp_path / "site"
    _dist(site, "cg_probe", "[pydantic]\nprobe = cg_probe_plugin:plugin\n")
    (site / "cg_probe_plugin.py").write_text(PROBE)
    assert _validate_fresh(tmp_path, pythonpath=str(site)) == {"code": 0, "searched": True}
    seen = (site / "seen.txt").read_text().split()
    assert {"SyntheticParams", "CountersParams", "LogOddsParams", "MapServerParams"} <= set(seen), seen


def test_difflib_is_imported_only_for_a_misspelt_name():
    code = ("import sys\nfrom pipeline.config import load_config\nload_config(sys.argv[1])\n"
            "before = 'difflib' in sys.modules\nfrom pipeline.suggest import did_you_mean\n"
            "hint = did_you_mean('valdiate', ['validate', 'run'])\nprint(before, 'difflib' in sys.modules, hint)\n")
    out = subprocess.run([sys.executable, "-c", code, DEMO], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[0] == "False True  (did you mean 'validate'?)"


def test_a_command_collects_cycles_less_often_and_restores_the_thresholds(monkeypatch):
    import gc

    from pipeline import cli, gc_policy

    seen = []
    monkeypatch.setitem(cli.COMMANDS, "stages", lambda args: seen.append(gc.get_threshold()[0]) or 0)
    before = gc.get_threshold()
    assert cli.main(["stages"]) == 0
    assert seen == [max(before[0], gc_policy.RUN_GC_THRESHOLD)] and gc.get_threshold() == before
    assert gc_policy._freeze_registered  # the exit's collection is skipped (atexit gc.freeze)

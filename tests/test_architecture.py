"""The house rules, checked: the library never imports the framework, modules and functions stay small,
the generated stage reference is in sync, and the docs link only inside the repository."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80
FORBIDDEN_IN_LIBRARY = ("pipeline", "pydantic", "rich")


def library_modules() -> list[str]:
    names = []
    for path in sorted((ROOT / "stages").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def test_library_imports_no_framework():
    """Every ``stages`` module imports in a fresh interpreter without pipeline, pydantic or rich."""
    code = ("import importlib, json, sys\n"
            f"for name in {library_modules()!r}:\n"
            "    importlib.import_module(name)\n"
            f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN_IN_LIBRARY!r})))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    leaked = json.loads(out.stdout.strip().splitlines()[-1])
    assert leaked == [], f"stages pulls in {leaked}"


def test_isolation_check_catches_a_leak(tmp_path):
    """The check above would see a framework import (it is not vacuous)."""
    code = "import stages.model, pipeline.params, sys; print('pydantic' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_framework_is_not_imported_by_library_source():
    """No ``import pipeline`` anywhere in ``stages/``, not even inside a function."""
    offenders = []
    for path in (ROOT / "stages").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{path.relative_to(ROOT)}:{node.lineno}" for n in names
                          if n.split(".")[0] in FORBIDDEN_IN_LIBRARY]
    assert offenders == []


def _sizes() -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    modules, functions = [], []
    for folder in ("stages", "pipeline"):
        for path in (ROOT / folder).rglob("*.py"):
            text = path.read_text()
            rel = str(path.relative_to(ROOT))
            modules.append((len(text.splitlines()), rel))
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    functions.append((node.end_lineno - node.lineno + 1, f"{rel}:{node.lineno} {node.name}"))
    return sorted(modules, reverse=True), sorted(functions, reverse=True)


def test_modules_and_functions_stay_small(capsys):
    """No module over ~400 lines, no function over ~80 (numba kernels included: split or justify)."""
    modules, functions = _sizes()
    with capsys.disabled():
        print(f"\n  largest module: {modules[0][1]} ({modules[0][0]} lines); "
              f"largest function: {functions[0][1]} ({functions[0][0]} lines)")
    assert [m for m in modules if m[0] > MAX_MODULE_LINES] == []
    assert [f for f in functions if f[0] > MAX_FUNCTION_LINES] == []


def test_stage_reference_is_in_sync():
    """``docs/stages.md`` is exactly what ``cloudgrid stages --markdown`` prints."""
    from pipeline.stage_docs import markdown_reference

    committed = (ROOT / "docs" / "stages.md").read_text()
    assert committed == markdown_reference(), \
        "docs/stages.md is stale: run `cloudgrid stages --markdown > docs/stages.md`"


def test_every_stage_is_in_the_reference_and_the_readme():
    from pipeline.registry import all_stages

    reference = (ROOT / "docs" / "stages.md").read_text()
    readme = (ROOT / "README.md").read_text()
    for name in all_stages():
        assert f"### {name}" in reference
        assert f"`{name}`" in readme, f"README's stage list lacks {name}"


_LINK = re.compile(r"\]\(([^)\s]+)\)|src=\"([^\"]+)\"")


def _doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


@pytest.mark.parametrize("doc", _doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_link_only_inside_the_repository(doc):
    """Every relative link resolves to a file of the repository (none points outside it)."""
    bad = []
    for match in _LINK.finditer(doc.read_text()):
        target = (match.group(1) or match.group(2)).split("#")[0]
        if not target or re.match(r"^[a-z]+:", target):
            continue
        resolved = (doc.parent / target).resolve()
        if not resolved.is_relative_to(ROOT) or not resolved.exists():
            bad.append(target)
    assert bad == []


def test_readme_is_a_guide_not_a_manual():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250
    assert (ROOT / "docs" / "architecture.md").is_file()

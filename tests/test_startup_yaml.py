"""Issue 13 (start-up): the config reader composes a config once, from libyaml's events, and reads exactly
what PyYAML's pure-Python reader reads.

``pipeline/config_yaml.py`` composes with the config rules (depth, expanded size, duplicate keys) in Python
over libyaml's parser, and falls back to the pure-Python reader (``ConfigLoader``) when libyaml refuses a
text or the text holds a character where the two readers differ (``PURE_PYTHON_ONLY``). These tests hold
the pure-Python reader as the reference: the same data, the same key lines and the same error messages, on
the shipped configs and on mutated copies of them; and ``load_config`` composes a file once (it composed
it twice: once for the data, once for the key lines).
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
import yaml

import pipeline.config_yaml as cy
from pipeline.config import load_config

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.yaml")) + [ROOT / "pipeline" / "demo.yaml"]

pytestmark = pytest.mark.skipif(len(cy._LOADERS) < 2, reason="PyYAML without libyaml: one reader only")


def reference(text: str) -> tuple:
    """What the pure-Python reader makes of ``text``: ``("ok", data, lines)`` or ``("error", message)``."""
    try:
        loader, node = cy._compose(cy.ConfigLoader, text)
    except yaml.YAMLError as exc:
        return ("error", f"{type(exc).__name__}: {exc}")
    try:
        lines = cy._Lines.of_node(node).lines if node is not None else {}
    except TypeError:  # a list or mapping as a key (the constructor refuses it)
        lines = None
    try:
        data = loader.construct_document(node) if node is not None else None
    except Exception as exc:  # (PyYAML's constructors raise several kinds on bad tagged values)
        return ("error", f"{type(exc).__name__}: {exc}")
    return ("ok", repr(data), lines)


def ours(text: str) -> tuple:
    """The same, through ``yaml_load`` and ``lines_of`` (libyaml's events where they apply)."""
    cy._recent_lines.clear()
    try:
        data = cy.yaml_load(text)
    except Exception as exc:  # (as reference)
        return ("error", f"{type(exc).__name__}: {exc}")
    if data is None:
        return ("ok", repr(data), {})
    lines = cy._recent_lines.get(text)
    return ("ok", repr(data), lines.lines if lines is not None else None)


def uses_libyaml(text: str) -> bool:
    """Whether ``compose`` takes libyaml's events for ``text`` (it does not fall back)."""
    try:
        loader, _ = cy.compose(text)
    except yaml.YAMLError:
        return False
    return type(loader) is cy._LOADERS[0]


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_read_the_same_through_libyaml(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert uses_libyaml(text)
    assert ours(text) == reference(text)


#: what the mutations insert: YAML's indicators, the white space and line breaks the two readers could
#: count differently, tags, anchors, directives, and the characters of ``PURE_PYTHON_ONLY``
INSERTS = [*":-[]{}&*!|>'\"#%@`,?\t\r\n ", "\x85", "\u2028", "\u2029", "\ufeff", "é", "\x00", "\x07", "\x0b", "\x0c",
           "\u00a0", "\u3000", "\U0001f600", "1e3", "<<", "~", "\\", "\n  ", "\n- ", "- ", "---\n", "...\n",
           "%YAML 1.1\n", "%TAG ! tag:x:\n", "!!str ", "!!float ", "!!int ", "!!binary ", "!!set ", "!!omap ",
           "!local ", "&a ", "*a", "? ", "\t\n", "\r\n", "|-\n", ">+\n", "'''", '"\\x41"', '"\\N"', "0o17", "1:20",
           ".inf", "=", "{", ": ", "- [", "]\n"]


def mutated(rng: random.Random, text: str) -> str:
    for _ in range(rng.randint(1, 4)):
        i = rng.randrange(len(text) + 1)
        op = rng.random()
        if op < 0.45:
            text = text[:i] + rng.choice(INSERTS) + text[i:]
        elif op < 0.7:
            text = text[:i] + text[i + rng.randint(1, 5):]
        else:  # a piece of the text elsewhere
            j = rng.randrange(len(text) + 1)
            text = text[:i] + text[j:j + rng.randint(1, 30)] + text[i:]
    return text


def test_mutated_configs_read_the_same_as_the_pure_python_reader() -> None:
    """100 mutated configs (seeded): the same data and key lines, or the same error, as the pure-Python
    reader. About 1 s: the pure-Python reader is the slow part (the reason for the libyaml path)."""
    rng = random.Random(13)
    seeds = [p.read_text(encoding="utf-8") for p in CONFIGS]
    through_libyaml = accepted = 0
    for _ in range(100):
        text = mutated(rng, rng.choice(seeds))
        expected = reference(text)
        assert ours(text) == expected, repr(text)
        through_libyaml += uses_libyaml(text)
        accepted += expected[0] == "ok"
    assert through_libyaml >= 25 and accepted >= 25  # both paths, and both outcomes, were exercised


@pytest.mark.parametrize("text", [
    "a: {b?c: 1}\n",  # libyaml reads 'b?c' as a key; PyYAML refuses the '?'
    "a: x\ty\n",  # a tab inside a plain scalar
    "a: [1,\t2]\n",
    "a: 1\nb: \ufeff2\n",  # a BOM past the start: libyaml's columns differ
    "a: {b: 1\n",  # libyaml refuses, in its own words: PyYAML's error is reported
    "a: 1\na: 2\n",  # a duplicate key: the config rules' error, with PyYAML's marks
    "\udcff: 1\n",  # a lone surrogate (a --set value from undecodable argv bytes): libyaml cannot take it
])
def test_where_the_readers_differ_the_pure_python_reader_decides(text: str) -> None:
    assert ours(text) == reference(text)


def test_load_config_composes_the_file_once(monkeypatch, shared_data) -> None:
    calls = []
    real = cy._compose

    def counting(loader_class, text):
        calls.append(loader_class)
        return real(loader_class, text)

    monkeypatch.setattr(cy, "_compose", counting)
    cfg = load_config(ROOT / "configs" / "kitti00.yaml")
    assert len(cfg.stages) == 11
    assert calls == [cy._LOADERS[0]]  # once, through libyaml (it was twice, in pure Python)
    # with --set values (each read as YAML too) the file is still composed once
    calls.clear()
    cfg = load_config(ROOT / "configs" / "kitti00.yaml",
                      overrides=["grid.counters.resolution=0.2", "post.boundary.enabled=true"])
    assert cfg.stages[4].params.resolution == 0.2 and len(cfg.stages) == 12
    assert calls == [cy._LOADERS[0]] * 3


def test_an_error_names_the_line_the_pure_python_reader_names(tmp_path: Path) -> None:
    from pipeline.errors import ConfigError

    path = tmp_path / "c.yaml"
    path.write_text("stages:\n  - stage: x\n    params: {a: 1, b?: 2}\n")
    with pytest.raises(ConfigError) as info:
        cy.read_config_file(path)
    assert str(info.value) == f"{path}:3: invalid YAML: expected ',' or '}}', but got '?'"


@pytest.mark.parametrize(("value", "problem"), [
    ("!!int abc", "cannot read 'abc' as int"), ("!!float 1,5", "cannot read '1,5' as float"),
    ("!!bool maybe", "cannot read 'maybe' as bool"), ("!!timestamp soon", "cannot read 'soon' as timestamp"),
    ("[1, !!int x]", "cannot read 'x' as int"),
])
def test_a_tagged_value_pyyaml_cannot_read_is_an_error_at_its_line(tmp_path: Path, value: str, problem: str) -> None:
    """(It was a ValueError, KeyError or AttributeError from PyYAML's constructors: a traceback.)"""
    from pipeline.errors import ConfigError

    path = tmp_path / "c.yaml"
    path.write_text(f"stages: []\nmax_memory: {value}\n")
    with pytest.raises(ConfigError) as info:
        cy.read_config_file(path)
    assert str(info.value) == f"{path}:2: invalid YAML: {problem}"

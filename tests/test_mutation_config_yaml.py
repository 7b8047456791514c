"""The config YAML reader, pinned at its bounds (issue 16, mutation testing of ``pipeline/config_yaml.py``).

Documented rules (``pipeline/config_yaml.py``): YAML 1.2 floats (``1e-3`` is a float); nesting deeper than
``MAX_DEPTH`` levels, more than ``MAX_EXPANDED_NODES`` values once aliases are expanded, duplicate keys
(naming both lines), files over ``MAX_CONFIG_BYTES`` and text that is not UTF-8 are refused with one line
naming the file and line; every key's line is known for the error messages.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

import pipeline.config_yaml as cy
from pipeline.config_yaml import ConfigYAMLError, _Lines, read_config_file, yaml_load
from pipeline.errors import ConfigError

# YAML 1.2 floats (PyYAML's 1.1 resolver reads 1e-3 as a string); what is not a float stays what it was
FLOATS = [("1e-3", 0.001), ("1E3", 1000.0), ("-2.5e+2", -250.0), ("1_000.5", 1000.5), (".5", 0.5),
          ("1.", 1.0), ("+.inf", float("inf")), ("-.Inf", float("-inf")), ("1", 1), ("0x10", 16),
          ("1e", "1e"), ("e3", "e3")]


@pytest.mark.parametrize(("text", "value"), FLOATS, ids=[t for t, _ in FLOATS])
def test_yaml_1_2_floats(text: str, value) -> None:
    got = yaml_load(text)
    assert got == value and type(got) is type(value)


def test_nan_is_a_float() -> None:
    got = yaml_load(".nan")
    assert isinstance(got, float) and got != got


def _nested(k: int) -> str:
    return "[" * k + "]" * k


def test_depth_bound_is_max_depth_levels() -> None:
    assert cy.MAX_DEPTH == 64
    assert yaml_load(_nested(64)) is not None  # 64 nested lists: the deepest accepted
    with pytest.raises(ConfigYAMLError) as info:
        yaml_load("a: 1\nb: " + _nested(65))
    assert info.value.problem == "nested deeper than 64 levels"
    assert info.value.problem_mark.line == 1  # the line of the too-deep node (0-based)
    # the depth counter goes back down by one level per node: many shallow siblings are fine, and a node
    # after a sibling's subtree is as deep as its parent says
    assert len(yaml_load("[" + ", ".join([_nested(60)] * 5) + "]")) == 5
    assert yaml_load("[[x, " + _nested(62) + "]]") is not None
    with pytest.raises(ConfigYAMLError, match="nested deeper than 64 levels"):
        yaml_load("[[x, " + _nested(63) + "]]")


def test_duplicate_keys_name_both_lines() -> None:
    with pytest.raises(ConfigYAMLError) as info:
        yaml_load("a: 1\nb: 2\na: 3\n")
    assert info.value.problem == "duplicate key 'a' (first on line 1, again on line 3)"
    assert info.value.problem_mark.line == 2
    # the same text under different tags, and merge keys, are not duplicates
    assert yaml_load("1: x\n'1': y\n") == {1: "x", "1": "y"}
    assert yaml_load("base: &b {x: 1}\nc:\n  <<: *b\n  y: 2\n") == {"base": {"x": 1}, "c": {"x": 1, "y": 2}}
    # merge keys are not compared, wherever they are in the mapping
    assert yaml_load("a: &a {x: 1}\nb: &b {y: 2}\nc:\n  <<: *a\n  <<: *b\n")["c"] == {"y": 2}
    with pytest.raises(ConfigYAMLError, match=r"duplicate key 'z' \(first on line 4, again on line 5\)"):
        yaml_load("a: &a {x: 1}\nc:\n  <<: *a\n  z: 1\n  z: 2\n")
    # only keys of one mapping are compared
    assert yaml_load("a: {k: 1}\nb: {k: 2}\n") == {"a": {"k": 1}, "b": {"k": 2}}


@pytest.mark.parametrize(("text", "nodes"), [
    ("[1, 2, 3]", 4),  # the list and its three items
    ("- &a [1, 2]\n- *a\n- *a\n", 10),  # an aliased node counts once per use: 1 + 3 × 3
    ("{k: v}", 3),  # a mapping counts its keys and values
])
def test_expanded_size_counts_every_use(monkeypatch, text: str, nodes: int) -> None:
    monkeypatch.setattr(cy, "MAX_EXPANDED_NODES", nodes)
    assert yaml_load(text) is not None
    monkeypatch.setattr(cy, "MAX_EXPANDED_NODES", nodes - 1)
    with pytest.raises(ConfigYAMLError) as info:
        yaml_load(text)
    assert info.value.problem == (f"the document expands to more than {nodes - 1} values (aliases nested too deep: "
                                  "a 'billion laughs' document?)")
    assert info.value.problem_mark.line == 0


def test_billion_laughs_is_refused_quickly() -> None:
    # 10 levels of 10 aliases: 10**10 values if expanded; the count never expands them
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 10)]
    with pytest.raises(ConfigYAMLError, match="expands to more than 100000 values"):
        yaml_load("\n".join(lines) + "\n")


def test_lines_of_keys_items_and_aliases() -> None:
    text = "a: 1\nb:\n  - x: 1\n    y: &n\n      k: 2\n  - *n\nc: 3\n"
    lines = _Lines(text)
    assert lines.lines == {(): 1, ("a",): 1, ("b",): 2, ("b", 0): 3, ("b", 0, "x"): 3, ("b", 0, "y"): 4,
                           ("b", 0, "y", "k"): 5, ("b", 1): 4, ("c",): 7}
    assert lines.get("b", 1, "k") == 4  # not walked into the alias: its node's line
    assert lines.get("b", 0, "x", "deeper") == 3  # the nearest known parent
    assert lines.get("zzz") == 1  # nothing known: the document's first line
    assert _Lines(None).get("a") is None
    assert _Lines("a: [").get("a") is None  # not YAML: no lines
    assert _Lines("").get("a") is None  # an empty document
    assert _Lines("a: 1\na: 2\n").lines == {}  # the config loader's refusals: no index either


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_read_config_file_errors_name_the_file_and_line(tmp_path: Path) -> None:
    cases = [
        (_write(tmp_path / "bad.yaml", b"stages:\n  - stage: x\n    params: a: 1\n"),
         "{p}:3: invalid YAML: mapping values are not allowed here"),
        (_write(tmp_path / "dup.yaml", b"stages: []\nstages: []\n"),
         "{p}:2: invalid YAML: duplicate key 'stages' (first on line 1, again on line 2)"),
        # the problem, not the context PyYAML puts first ("while parsing a flow mapping")
        (_write(tmp_path / "flow.yaml", b"stages: []\na: {b: 1\n"),
         "{p}:3: invalid YAML: expected ',' or '}}', but got '<stream end>'"),
        (_write(tmp_path / "list.yaml", b"- a\n"), "{p}:1: a config must be a mapping with a 'stages' list"),
        (_write(tmp_path / "latin1.yaml", b"a: 1\nb: 2\nc: caf\xe9\n"),
         "{p}:3: not UTF-8 text (byte 0xe9); save the config as UTF-8"),
        (_write(tmp_path / "latin1b.yaml", b"\nc: caf\xe9\n"),
         "{p}:2: not UTF-8 text (byte 0xe9); save the config as UTF-8"),
        (tmp_path, "{p}: is a folder, not a config file"),
        (tmp_path / "none.yaml", "{p}: config file not found"),
        (tmp_path / "list.yaml" / "x.yaml", "{p}: cannot read config: Not a directory"),
    ]
    for path, message in cases:
        with pytest.raises(ConfigError) as info:
            read_config_file(path)
        assert str(info.value) == message.format(p=path)


def test_a_utf8_bom_is_allowed(tmp_path: Path) -> None:
    data, text = read_config_file(_write(tmp_path / "c.yaml", "\ufeffstages: [é]\n".encode()))
    assert data == {"stages": ["é"]} and text == "stages: [é]\n"


def test_size_bound(tmp_path: Path, monkeypatch) -> None:
    big = _write(tmp_path / "big.yaml", b"#" * ((8 << 20) + 1))
    with pytest.raises(ConfigError) as info:
        read_config_file(big)
    assert str(info.value) == f"{big}: config file is over 8 MB; a config is a small YAML file"
    monkeypatch.setattr(cy, "MAX_CONFIG_BYTES", 64)
    exact = _write(tmp_path / "exact.yaml", b"stages: []\n" + b"#" * 52 + b"\n")
    assert len(exact.read_bytes()) == 64
    assert read_config_file(exact)[0] == {"stages": []}
    exact.write_bytes(exact.read_bytes() + b"\n")
    with pytest.raises(ConfigError, match="config file is over"):
        read_config_file(exact)


def test_yaml_errors_without_a_mark_name_the_file(tmp_path: Path, monkeypatch) -> None:
    def fail(text):
        raise yaml.YAMLError("something went wrong\nsecond line")

    monkeypatch.setattr(cy, "yaml_load", fail)
    path = _write(tmp_path / "c.yaml", b"stages: []\n")
    with pytest.raises(ConfigError) as info:
        read_config_file(path)
    assert str(info.value) == f"{path}: invalid YAML: something went wrong"


def test_recursion_error_is_one_line(tmp_path: Path, monkeypatch) -> None:
    # a safety net behind the depth bound
    def fail(text):
        raise RecursionError

    monkeypatch.setattr(cy, "yaml_load", fail)
    path = _write(tmp_path / "c.yaml", b"stages: []\n")
    with pytest.raises(ConfigError) as info:
        read_config_file(path)
    assert str(info.value) == f"{path}: invalid YAML: nested too deep"

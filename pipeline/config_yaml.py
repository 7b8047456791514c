"""Reading config YAML: the safe loader (YAML 1.2 floats) with budgets against hostile documents, the
key → line index, and file reading whose errors name the file and line.

A config is small. The loader refuses, with one line naming the file and line, what no config needs and a
hostile one uses: alias expansion beyond :data:`MAX_EXPANDED_NODES` nodes (billion laughs), nesting deeper
than :data:`MAX_DEPTH`, duplicate keys (naming both lines), files over :data:`MAX_CONFIG_BYTES` and text
that is not UTF-8.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

#: the most nodes a config may hold once its aliases are expanded
MAX_EXPANDED_NODES = 100_000
#: the deepest nesting of mappings and lists
MAX_DEPTH = 64
#: the largest config file read
MAX_CONFIG_BYTES = 8 << 20


class ConfigYAMLError(yaml.MarkedYAMLError):
    """A YAML document the config loader refuses (too many aliases, too deep, a duplicate key)."""


class ConfigLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading floats as YAML 1.2 does: ``1e-3`` is a float, not a string.

    It bounds the nesting depth and the expanded size of the document, and rejects duplicate keys.
    """

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise ConfigYAMLError(problem=f"nested deeper than {MAX_DEPTH} levels",
                                      problem_mark=self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_mapping_node(self, anchor: Any) -> Any:
        node = super().compose_mapping_node(anchor)
        seen: dict[tuple, int] = {}
        for key, _ in node.value:
            if not isinstance(key, yaml.ScalarNode) or key.tag == "tag:yaml.org,2002:merge":
                continue
            ident = (key.tag, key.value)
            line = key.start_mark.line + 1
            if ident in seen:
                raise ConfigYAMLError(problem=f"duplicate key {key.value!r} (first on line {seen[ident]}, "
                                              f"again on line {line})", problem_mark=key.start_mark)
            seen[ident] = line
        return node

    def compose_document(self) -> Any:
        node = super().compose_document()
        _check_expanded_size(node)
        return node


def _check_expanded_size(root: Any) -> None:
    """Raise when ``root`` would hold more than :data:`MAX_EXPANDED_NODES` nodes with its aliases expanded
    (each shared node counted once per use, computed without expanding)."""
    sizes: dict[int, int] = {}
    order: list[Any] = []
    stack = [root]
    while stack:  # post-order without recursion: children before parents
        node = stack.pop()
        if id(node) in sizes:
            continue
        sizes[id(node)] = -1
        order.append(node)
        stack.extend(_children(node))
    for node in reversed(order):
        sizes[id(node)] = min(1 + sum(sizes[id(c)] for c in _children(node)), MAX_EXPANDED_NODES + 1)
    if sizes[id(root)] > MAX_EXPANDED_NODES:
        raise ConfigYAMLError(problem=f"the document expands to more than {MAX_EXPANDED_NODES} values "
                                      "(aliases nested too deep: a 'billion laughs' document?)",
                              problem_mark=root.start_mark)


def _children(node: Any) -> list:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+][0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def yaml_load(text: str):
    """Parse YAML with :class:`ConfigLoader` (safe: plain data only, no Python objects; bounded)."""
    return yaml.load(text, Loader=ConfigLoader)


class _Lines:
    """Line numbers of the keys of a YAML document, by path (("stages", 2, "params", "resolution")).

    An alias is not walked into: the keys under it take the alias's line.
    """

    def __init__(self, text: str | None) -> None:
        self.lines: dict[tuple, int] = {}
        if text is None:
            return
        try:
            node = yaml.compose(text, Loader=ConfigLoader)
        except yaml.YAMLError:
            return
        self._seen: set[int] = set()
        self._walk(node, ())

    def _walk(self, node: Any, path: tuple) -> None:
        if node is None:
            return
        self.lines.setdefault(path, node.start_mark.line + 1)
        if id(node) in self._seen:  # an alias of a node already walked
            return
        self._seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                self.lines[(*path, key.value)] = key.start_mark.line + 1
                self._walk(value, (*path, key.value))
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                self._walk(item, (*path, i))

    def get(self, *path: Any) -> int | None:
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return self.lines.get(())


def _read_text(path: Path) -> str:
    """The config's text: at most :data:`MAX_CONFIG_BYTES`, UTF-8 (a BOM is allowed)."""
    try:
        if path.is_dir():
            raise ConfigError(f"{path}: is a folder, not a config file")
        with open(path, "rb") as fh:
            data = fh.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: config file is over {MAX_CONFIG_BYTES >> 20} MB; a config is a small YAML file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"{path}:{line}: not UTF-8 text (byte 0x{data[exc.start]:02x}); "
                          "save the config as UTF-8") from None


def read_config_file(path: str | Path) -> tuple[dict, str]:
    """Parse a config file with the safe loader; YAML errors name the file and line."""
    path = Path(path)
    text = _read_text(path)
    try:
        data = yaml_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else f"{path}"
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: invalid YAML: {problem}") from None
    except RecursionError:  # a safety net: the depth bound should make this unreachable
        raise ConfigError(f"{path}: invalid YAML: nested too deep") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}:1: a config must be a mapping with a 'stages' list")
    return data, text

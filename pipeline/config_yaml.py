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
from yaml.composer import Composer

from .errors import ConfigError

#: the most nodes a config may hold once its aliases are expanded
MAX_EXPANDED_NODES = 100_000
#: the deepest nesting of mappings and lists
MAX_DEPTH = 64
#: the largest config file read
MAX_CONFIG_BYTES = 8 << 20


class ConfigYAMLError(yaml.MarkedYAMLError):
    """A YAML document the config loader refuses (too many aliases, too deep, a duplicate key)."""


class _BoundedComposer(Composer):
    """The config rules at composition: the nesting depth, the expanded size, no duplicate keys. Shared by
    :class:`ConfigLoader` (PyYAML's pure-Python reader) and :class:`_FastConfigLoader` (libyaml's events)."""

    _depth = 0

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


class ConfigLoader(_BoundedComposer, yaml.SafeLoader):
    """PyYAML's safe loader, reading floats as YAML 1.2 does: ``1e-3`` is a float, not a string.

    It bounds the nesting depth and the expanded size of the document, and rejects duplicate keys. A tagged
    value PyYAML's constructors cannot read (``!!int abc``, ``!!bool maybe``, ``!!timestamp x``) is a
    YAML error at its line, not a crash.
    """

    def construct_object(self, node: Any, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep=deep)
        except (ValueError, KeyError, AttributeError, TypeError):
            raise yaml.constructor.ConstructorError(
                problem=f"cannot read {node.value!r} as {node.tag.removeprefix('tag:yaml.org,2002:')}",
                problem_mark=node.start_mark) from None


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


try:  # libyaml's parser, when PyYAML was built with it
    from yaml.cyaml import CParser
except ImportError:  # pragma: no cover (every PyYAML wheel of the supported platforms has it)
    CParser = None

if CParser is not None:
    class _FastConfigLoader(_BoundedComposer, CParser, yaml.constructor.SafeConstructor, yaml.resolver.Resolver):
        """:class:`ConfigLoader`'s rules over libyaml's events: the same composer (depth, duplicate keys,
        expanded size), constructor and resolver, in Python; only the scanner and parser are C (about ten
        times faster on a config). Whatever it refuses is read again by :class:`ConfigLoader`, whose error
        is the one reported (libyaml words its errors differently)."""

        yaml_implicit_resolvers = ConfigLoader.yaml_implicit_resolvers

        def __init__(self, stream: Any) -> None:
            CParser.__init__(self, stream)
            Composer.__init__(self)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)

    _LOADERS: tuple[type, ...] = (_FastConfigLoader, ConfigLoader)
else:  # pragma: no cover
    _LOADERS = (ConfigLoader,)


def _compose(loader_class: type, text: str) -> tuple[Any, Any]:
    """``(loader, root node)`` of ``text`` read by ``loader_class``."""
    loader = loader_class(text)
    try:
        return loader, loader.get_single_node()
    finally:
        loader.dispose()


#: where libyaml reads a document PyYAML's pure-Python reader refuses: a tab that PyYAML takes for no white
#: space, a ``?`` inside a plain scalar of a flow collection (``{a?b: 1}``); and a BOM past the start (the
#: same data, other columns). A text with any of them is read by the pure-Python reader only.
PURE_PYTHON_ONLY = ("\t", "?", "\ufeff")


def compose(text: str) -> tuple[Any, Any]:
    """``(loader, root node)``: composed from libyaml's events, or by the pure-Python reader when those fail
    (which then raises its own error, or reads what libyaml refused) or the text has a character of
    :data:`PURE_PYTHON_ONLY`. Either way the same nodes, tags, values and lines
    (``tests/test_startup_yaml.py`` compares the two readers on mutated configs)."""
    if len(_LOADERS) > 1 and not any(c in text for c in PURE_PYTHON_ONLY):
        try:
            return _compose(_LOADERS[0], text)
        except (yaml.YAMLError, ValueError):  # (ValueError: a str libyaml cannot take, e.g. a lone surrogate)
            pass
    return _compose(_LOADERS[-1], text)


class _Lines:
    """Line numbers of the keys of a YAML document, by path (("stages", 2, "params", "resolution")).

    An alias is not walked into: the keys under it take the alias's line.
    """

    def __init__(self, text: str | None) -> None:
        self.lines: dict[tuple, int] = {}
        if text is None:
            return
        try:
            _, node = compose(text)
        except yaml.YAMLError:
            return
        self._seen: set[int] = set()
        self._walk(node, ())

    @classmethod
    def of_node(cls, node: Any) -> _Lines:
        """The index of a composed document."""
        lines = cls(None)
        lines._seen = set()
        lines._walk(node, ())
        return lines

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


#: the key → line index of the texts ``yaml_load`` read last (text → lines; the newest few, a config's
#: text and its ``--set`` values), so that validating the config just read does not compose it again
_recent_lines: dict[str, _Lines] = {}
RECENT_LINES = 8


def yaml_load(text: str):
    """Parse YAML with :class:`ConfigLoader`'s rules (safe: plain data only, no Python objects; bounded)."""
    loader, node = compose(text)
    if node is None:
        return None
    try:  # before construction, which rewrites merge keys in place
        lines = _Lines.of_node(node)
    except TypeError:  # a key that is a list or mapping: refused by the constructor below
        pass
    else:
        _recent_lines.pop(text, None)
        _recent_lines[text] = lines
        while len(_recent_lines) > RECENT_LINES:
            del _recent_lines[next(iter(_recent_lines))]
    try:
        return loader.construct_document(node)
    except Exception:
        if type(loader) is ConfigLoader:
            raise
    # a value the constructor refuses (a bad tagged value): the pure-Python reader's error, whose marks
    # quote the line (libyaml's marks carry no text)
    loader, node = _compose(ConfigLoader, text)
    return loader.construct_document(node)


def lines_of(text: str | None) -> _Lines:
    """:class:`_Lines` of ``text``, from a recent ``yaml_load`` of this text."""
    lines = _recent_lines.get(text) if text is not None else None
    return lines if lines is not None else _Lines(text)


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

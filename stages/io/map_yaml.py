"""The YAML of a ROS map_server / Nav2 map, checked as Nav2's ``loadMapYaml`` checks it (yaml-cpp's
scalar rules: ``1e3`` is a double, ``0x10`` an int, ``yes`` a bool).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from ..errors import InputFileError

# --------------------------------------------------------------------------------------------------
# YAML scalars as yaml-cpp reads them

_DOUBLE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\s*\Z")
_INT = re.compile(r"(?P<sign>[+-]?)(?:0[xX](?P<hex>[0-9a-fA-F]+)|(?P<oct>0[0-7]*)|(?P<dec>[1-9][0-9]*))\s*\Z")
_SPECIAL_DOUBLES = {".inf": math.inf, ".Inf": math.inf, ".INF": math.inf, "+.inf": math.inf, "+.Inf": math.inf,
                    "+.INF": math.inf, "-.inf": -math.inf, "-.Inf": -math.inf, "-.INF": -math.inf,
                    ".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan}
_BOOLS = {"y": True, "n": False, "yes": True, "no": False, "true": True, "false": False, "on": True, "off": False}
#: the ``mode`` values a map_server YAML may give
MAP_MODES = ("trinary", "scale", "raw")


def _scalar_text(node: yaml.Node | None, key: str) -> str:
    """yaml-cpp's view of a scalar: its text, whatever its quoting or tag; nulls and collections fail."""
    if node is None:
        raise ValueError(f"missing key '{key}'")
    if not isinstance(node, yaml.ScalarNode) or (node.style is None and node.tag == "tag:yaml.org,2002:null"
                                                 and node.value in ("", "~", "null", "Null", "NULL")):
        raise ValueError(f"'{key}' must be a scalar")
    return node.value


def _double(node: yaml.Node | None, key: str) -> float:
    text = _scalar_text(node, key)
    if _DOUBLE.match(text):
        value = float(text)
        if math.isinf(value):
            raise ValueError(f"'{key}' is out of range ({text!r})")
        return value
    if text in _SPECIAL_DOUBLES:
        return _SPECIAL_DOUBLES[text]
    raise ValueError(f"'{key}' must be a number (got {text!r})")


def _negate(node: yaml.Node | None) -> bool:
    text = _scalar_text(node, "negate")
    m = _INT.match(text)
    if m:  # yaml-cpp reads it as an int first (decimal, 0x hex or leading-0 octal), then != 0
        digits = m["hex"] or m["oct"] or m["dec"]
        return int(digits, 16 if m["hex"] else 8 if m["oct"] else 10) != 0
    if text.lower() in _BOOLS and (text.islower() or text.isupper() or text[1:].islower()):
        return _BOOLS[text.lower()]
    raise ValueError(f"'negate' must be 0/1 or a bool (got {text!r})")


# --------------------------------------------------------------------------------------------------
# the YAML (loadMapYaml)


#: the first bytes of the binary files most often given where a map YAML is expected
_MAGIC = ((b"\x89PNG\r\n\x1a\n", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"), (b"GIF8", "a GIF image"),
          (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
          (b"PK\x03\x04", "a ZIP archive (an .npz?)"), (b"\x1f\x8b", "gzip data"), (b"\x93NUMPY", "a NumPy array"))
_PNM = re.compile(rb"P[1-6][ \t\r\n#]")


def binary_kind(data: bytes) -> str | None:
    r"""What a file that is not a YAML is, from its first bytes (None: it may be text).

    Parameters
    ----------
    data : bytes
        The file's first bytes (8 are enough).

    Returns
    -------
    str or None
        ``"a PNG image"``, ``"a PGM image"``, ... or None.

    Examples
    --------
    >>> binary_kind(b"\x89PNG\r\n\x1a\n...")
    'a PNG image'
    >>> binary_kind(b"P5\n20 10\n255\n"), binary_kind(b"image: map.pgm\n")
    ('a PGM image', None)
    """
    kind = next((what for magic, what in _MAGIC if data.startswith(magic)), None)
    if kind is None and _PNM.match(data):
        kind = {b"1": "a PBM", b"4": "a PBM", b"2": "a PGM", b"5": "a PGM"}.get(data[1:2], "a PPM") + " image"
    return kind


def _yaml_text(path: Path) -> str:
    """The text of a map YAML; a binary file (an image given for the YAML) or non-UTF-8 text is refused."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputFileError(path, "map YAML not found") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read the map YAML: {exc.strerror or exc}") from None
    kind = binary_kind(data[:16])
    if kind is not None:
        hint = " (for a map picture as the reference, use compare --ref-image)" if "image" in kind else ""
        raise InputFileError(path, f"is {kind}, not a map YAML{hint}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputFileError(path, f"not UTF-8 text (byte 0x{data[exc.start]:02x}): is it a map YAML?", line) from None


def _compose_mapping(path: Path) -> yaml.MappingNode:
    """Compose the first YAML document of ``path``; InputFileError unless it is a mapping."""
    text = _yaml_text(path)
    try:
        doc = next(iter(yaml.compose_all(text, Loader=yaml.SafeLoader)), None)
    except yaml.reader.ReaderError as exc:  # a control character: the message would hold a second line
        line = text.count("\n", 0, exc.position) + 1
        raise InputFileError(path, f"invalid YAML: control character #x{exc.character:04x} (a binary file?)",
                             line) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = str(getattr(exc, "problem", None) or exc).splitlines()[0]
        raise InputFileError(path, f"invalid YAML: {problem}", mark.line + 1 if mark is not None else None) from None
    if not isinstance(doc, yaml.MappingNode):
        raise InputFileError(path, "a map YAML must be a mapping (image, resolution, origin, ...)")
    return doc


class _Keys:
    """The value nodes of a YAML mapping by key, with the (1-based) line of each key."""

    def __init__(self, path: Path, doc: yaml.MappingNode) -> None:
        self.path = path
        self.nodes: dict[str, tuple[yaml.Node, int]] = {}
        for k, v in doc.value:  # the first matching key wins, as in yaml-cpp
            if isinstance(k, yaml.ScalarNode) and k.value not in self.nodes:
                self.nodes[k.value] = (v, k.start_mark.line + 1)

    def line(self, key: str) -> int | None:
        return self.nodes.get(key, (None, None))[1]

    def node(self, key: str) -> yaml.Node | None:
        return self.nodes.get(key, (None, None))[0]

    def get(self, key: str, convert: Callable[[yaml.Node | None, str], Any]) -> Any:
        """``convert(node, key)``; its ValueError becomes an InputFileError at the key's line."""
        try:
            return convert(self.node(key), key)
        except ValueError as exc:
            raise InputFileError(self.path, f"map_server key {exc}", self.line(key)) from None

    def error(self, key: str, message: str) -> InputFileError:
        return InputFileError(self.path, message, self.line(key))


def _origin(keys: _Keys) -> tuple[float, float, float]:
    """Read the ``origin: [x, y, yaw]`` of a map YAML: three finite numbers."""
    origin_node = keys.node("origin")
    if not isinstance(origin_node, yaml.SequenceNode) or len(origin_node.value) != 3:
        raise keys.error("origin", "'origin' must be exactly 3 numbers [x, y, yaw]")
    origin = [keys.get("origin", lambda _n, _k, item=item: _double(item, "origin")) for item in origin_node.value]
    if not all(math.isfinite(v) for v in origin):
        raise keys.error("origin", f"'origin' must be finite (got {origin})")
    return tuple(origin)


def _mode(keys: _Keys) -> str:
    """Read the map ``mode`` (lower-cased; ``trinary`` when absent)."""
    mode = "trinary"
    if keys.node("mode") is not None:
        mode = keys.get("mode", _scalar_text).lower()
        if mode not in MAP_MODES:
            raise keys.error("mode", f"'mode' must be trinary, scale or raw (got {mode!r})")
    return mode


def read_map_yaml(yaml_path: str | Path) -> dict:
    r"""Read the keys of a map_server YAML, checked as Nav2's ``loadMapYaml`` checks them.

    Unlike Nav2 (which checks nothing there), a resolution that is not a positive finite number is an
    error too: nothing can be measured on it.

    Parameters
    ----------
    yaml_path : str or Path
        The map YAML.

    Returns
    -------
    dict
        ``image`` (str: the image path, resolved against the YAML's folder as map_io does),
        ``resolution`` (float, map units per cell), ``origin`` (tuple ``(x, y, yaw)``: map units and
        radians), ``free_thresh`` and ``occupied_thresh`` (float occupancies), ``mode`` (one of
        :data:`MAP_MODES`) and ``negate`` (bool).

    Raises
    ------
    InputFileError
        Naming the YAML, and the line of the key at fault where there is one.

    Examples
    --------
    >>> import tempfile; path = Path(tempfile.mkdtemp()) / "m.yaml"
    >>> _ = path.write_text("image: m.pgm\nresolution: 0.05\norigin: [-1, 2.5, 0]\nnegate: 0\n"
    ...                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    >>> meta = read_map_yaml(path)
    >>> meta["image"] == str(path.parent / "m.pgm"), meta["resolution"], meta["origin"], meta["mode"], meta["negate"]
    (True, 0.05, (-1.0, 2.5, 0.0), 'trinary', False)
    """
    path = Path(yaml_path)
    keys = _Keys(path, _compose_mapping(path))
    image = keys.get("image", _scalar_text)
    if not image:
        raise keys.error("image", "'image' is empty")
    resolution = keys.get("resolution", _double)
    if not (math.isfinite(resolution) and resolution > 0):
        raise keys.error("resolution", f"'resolution' must be a positive number (got {resolution})")
    origin = _origin(keys)
    free_thresh = keys.get("free_thresh", _double)
    occupied_thresh = keys.get("occupied_thresh", _double)
    mode = _mode(keys)
    negate = keys.get("negate", lambda n, _k: _negate(n))
    # POSIX dirname of the YAML path, as map_io does (an absolute image path is taken as it is)
    image_path = image if image.startswith("/") else os.path.join(os.path.dirname(str(path)) or ".", image)
    return {"image": image_path, "resolution": resolution, "origin": origin, "free_thresh": free_thresh,
            "occupied_thresh": occupied_thresh, "mode": mode, "negate": negate}


# --------------------------------------------------------------------------------------------------
# the pixels (loadMapFromFile)



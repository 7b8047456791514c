"""Independent Python re-implementation of how Nav2's map_server loads a map (the test judge).

Two Nav2 versions: ``load_map(path, version="jazzy")`` (the default) follows the loader of jazzy,
kilted and rolling (Nav2 PR #5071, ``map_io.cpp`` at rolling commit ``a3a97043``: GraphicsMagick grey,
Eigen float32 masks), ``version="humble"`` the humble loader described below. The jazzy rules are in
:func:`_jazzy_cells`' docstring.

Our tests use this module to decide whether an exported PGM/PNG + YAML pair "loads in Nav2's
semantics". It is our own code, written from a reading of the upstream C++; nothing here is copied.

Source read
-----------
``ros-navigation/navigation2``, file ``nav2_map_server/src/map_io.cpp``, functions ``loadMapYaml``,
``loadMapFromFile`` and ``loadMapFromYaml`` at commit ``36e9a25b1c551725d6185aea55da7319e81879c7``
(the version with ``expand_user_home_dir_if_needed``). The pixel and YAML logic is the same at
commit ``000b462d2db64e200574f83a4c039386ab3af7b2`` and in the later copy
``nav2_map_server/src/map_2d/map_io_2d.cpp`` (commit ``03c54f524539534a61c185950217206c0ca66635``).
``map_mode_from_string`` comes from ``nav2_map_server/src/map_mode.cpp``.
Scalar conversions follow the yaml-cpp releases ROS ships
(0.6-0.8: ``YAML_DEFINE_CONVERT_STREAMABLE`` in ``include/yaml-cpp/node/convert.h``, ``convert<bool>`` in
``src/convert.cpp``). The pixel scale comes from GraphicsMagick Magick++ ``Color.h``
(``scaleQuantumToDouble(double q) == q / MaxRGB``), assuming the Q16 build Debian/Ubuntu ship.

loadMapYaml rules (``load_map_yaml``)
-------------------------------------
* The keys are read in this order, and the first failure is the error raised: ``image``
  (a string; ``""`` -> "The image tag was empty."), ``resolution`` (a double), ``origin`` (a sequence of
  doubles, and it must have exactly 3 elements), ``free_thresh``, ``occupied_thresh`` (doubles), then ``mode``
  (optional), then ``negate``.
* ``mode``: a missing key means ``trinary``. If the key is present, its value must be a string; it is
  lower-cased and must be ``trinary``, ``scale`` or ``raw`` (``map_mode_from_string``). Anything else,
  including ``mode:`` with no value, is rejected.
* ``negate``: first tried as an ``int`` (decimal, ``0x`` hex or leading-``0`` octal, optional sign, int32
  range), which becomes ``!= 0``. If that fails it is tried as a yaml-cpp bool (``y/n yes/no true/false
  on/off``, written all lower, all UPPER or Capitalised). So ``negate: 1.0`` is REJECTED.
* A double is a decimal literal ``[+-]?(d+[.d*]|.d+)([eE][+-]?d+)?``, or one of yaml-cpp's
  ``.inf``/``-.inf``/``.nan`` spellings. Overflow is rejected; yaml-cpp does not honour quoting or tags.
  A YAML null (plain ``~``, ``null``, ``Null``, ``NULL`` or empty) is not a scalar, so it is rejected
  everywhere.
* Key lookup takes the first matching key. The file is the first YAML document. A ``~/`` prefix on the
  YAML path is expanded with ``$HOME`` only to open the file.
* The image path: if ``image`` does not start with ``/``, it becomes POSIX ``dirname(yaml_path)`` + ``/`` +
  ``image``. The dirname is taken from the *unexpanded* YAML path, as upstream does. Its existence is NOT
  checked here; ``load_map`` fails later if the file cannot be read.
* There are NO range or ordering checks on ``free_thresh``/``occupied_thresh`` and none on
  ``resolution``. The checks "occupied <= 1", "free >= 0" and "free < occupied" live only in
  ``checkSaveParameters``, which is the *saver*. So thresholds like 0.9/0.1 load without complaint.

loadMapFromFile rules (``load_map``)
------------------------------------
* Quantum: GraphicsMagick Q16, so ``MaxRGB = 65535``. An 8-bit sample ``v`` becomes ``v * 257`` and a
  16-bit sample is used as it is. Grey images have R = G = B = grey.
* Channels: R, G, B. Only in trinary mode, and only if the image has an alpha channel (``img.matte()``),
  a 4th channel ``MaxRGB - opacity`` (that is, the ordinary alpha, 65535 = opaque) is appended.
* ``shade = (sum(channels) / n_channels) / 65535.0`` in float64, with no integer truncation
  (the ``double`` overload of ``scaleQuantumToDouble`` is used).
* ``occ = shade if negate else 1.0 - shade``.
* trinary: ``occupied_thresh < occ`` -> 100; else ``occ < free_thresh`` -> 0; else -1. Both
  comparisons are STRICT, and the occupied test comes first.
* scale: alpha is not averaged in. A pixel that is not fully opaque (opacity != 0, i.e. 8-bit
  alpha != 255) -> -1. Otherwise ``occupied_thresh < occ`` -> 100; ``occ < free_thresh`` -> 0; else
  ``rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)`` (``std::rint``: round half to
  even). If that expression is NaN (``free == occupied == occ``, or NaN thresholds), C++ has undefined
  behaviour; this judge raises ``ValueError``.
* raw: ``p = std::round(shade * 255)`` (round half AWAY from zero); 0 <= p <= 100 -> p, else -1. Alpha and
  ``negate`` are ignored.
* Storage: image row ``y`` (top row = 0) goes to ``data[w * (h - y - 1) + x]``, so the returned
  ``(h, w)`` array has row 0 = the BOTTOM image row.

Known pitfall (reproduced on purpose)
-------------------------------------
map_saver writes unknown cells as grey 205. On load that is ``shade = 205/255 = 0.80392``, so
``occ = 0.19608``. With the common ``free_thresh: 0.25``, ``0.19608 < 0.25`` holds, so **unknown loads
back as FREE**. Only ``free_thresh <= 0.196`` (map_saver's default YAML writes 0.196) keeps it unknown.

Limits of this judge (it fails closed): PNM files with a maxval other than 255/65535, PAM and
bitmap PBM files, non-integer images, and PNGs whose ``tRNS`` transparency OpenCV drops all raise
``ValueError`` instead of guessing what GraphicsMagick would do. YAML is parsed with PyYAML (YAML 1.1).
Exotic syntax that yaml-cpp parses differently is out of scope; node kinds and scalar text are what we
compare.
"""

from __future__ import annotations

import math
import os
import re
import struct
from dataclasses import dataclass

import cv2
import numpy as np
import yaml

__all__ = ["VERSIONS", "LoadedMap", "load_map", "load_map_yaml"]

VERSIONS = ("jazzy", "humble")

MAX_RGB = 65535  # GraphicsMagick Q16 MaxRGB; OpaqueOpacity == 0, TransparentOpacity == MaxRGB
OCC_GRID_FREE = 0
OCC_GRID_OCCUPIED = 100
OCC_GRID_UNKNOWN = -1
MAP_MODES = ("trinary", "scale", "raw")


@dataclass
class LoadedMap:
    data: np.ndarray  # (height, width) int8, ROS memory order: row 0 = bottom of the image
    resolution: float
    origin: tuple[float, float, float]
    width: int
    height: int
    mode: str  # 'trinary' | 'scale' | 'raw'
    negate: bool
    occupied_thresh: float
    free_thresh: float


# --------------------------------------------------------------------------------------------
# yaml-cpp-like node access on top of PyYAML's composed node graph (scalar text is what counts)
# --------------------------------------------------------------------------------------------

_NULL_TAG = "tag:yaml.org,2002:null"
_NULL_TEXTS = {"", "~", "null", "Null", "NULL"}
_FLOAT_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?[ \t\n\v\f\r]*\Z")
_POS_INF = {".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF"}
_NEG_INF = {"-.inf", "-.Inf", "-.INF"}
_NAN = {".nan", ".NaN", ".NAN"}
# istream >> int with the basefield cleared: 0x/0X -> hex, leading 0 -> octal, else decimal.
_INT_RE = re.compile(
    r"(?P<sign>[+-]?)(?:0[xX](?P<hex>[0-9a-fA-F]+)|(?P<oct>0[0-7]*)|(?P<dec>[1-9][0-9]*))[ \t\n\v\f\r]*\Z"
)
_BOOL_NAMES = (("y", "n"), ("yes", "no"), ("true", "false"), ("on", "off"))


class _Conversion(Exception):
    """A yaml-cpp conversion failure (TypedBadConversion / InvalidNode)."""


def _is_null(node) -> bool:
    return (
        isinstance(node, yaml.ScalarNode)
        and node.style is None
        and node.tag == _NULL_TAG
        and node.value in _NULL_TEXTS
    )


def _is_scalar(node) -> bool:
    return isinstance(node, yaml.ScalarNode) and not _is_null(node)


def _lookup(doc, key: str):
    """Const ``node[key]``: the first mapping pair whose key is the scalar ``key``, else None (zombie)."""
    if not isinstance(doc, yaml.MappingNode):
        return None
    for k, v in doc.value:
        if _is_scalar(k) and k.value == key:
            return v
    return None


def _as_string(node) -> str:
    if not _is_scalar(node):
        raise _Conversion("bad conversion (not a scalar)")
    return node.value


def _as_double(node) -> float:
    text = _as_string(node)
    if _FLOAT_RE.match(text):
        value = float(text)
        if math.isinf(value):  # strtod overflow -> istream failbit
            raise _Conversion("bad conversion (out of range)")
        return value
    if text in _POS_INF:
        return math.inf
    if text in _NEG_INF:
        return -math.inf
    if text in _NAN:
        return math.nan
    raise _Conversion(f"bad conversion ({text!r} is not a number)")


def _as_int(node) -> int:
    text = _as_string(node)
    m = _INT_RE.match(text)
    if not m:
        raise _Conversion(f"bad conversion ({text!r} is not an int)")
    if m["hex"] is not None:
        value = int(m["hex"], 16)
    elif m["oct"] is not None:
        value = int(m["oct"], 8)
    else:
        value = int(m["dec"], 10)
    if m["sign"] == "-":
        value = -value
    if not -(2**31) <= value <= 2**31 - 1:
        raise _Conversion("bad conversion (int out of range)")
    return value


def _flexible_case(s: str) -> bool:
    def lower(c: str) -> bool:
        return "a" <= c <= "z"

    def upper(c: str) -> bool:
        return "A" <= c <= "Z"

    if not s or all(lower(c) for c in s):
        return True
    rest = s[1:]
    return upper(s[0]) and (all(lower(c) for c in rest) or all(upper(c) for c in rest))


def _as_bool(node) -> bool:
    text = _as_string(node)
    if _flexible_case(text):
        low = "".join(chr(ord(c) + 32) if "A" <= c <= "Z" else c for c in text)
        for true_name, false_name in _BOOL_NAMES:
            if low == true_name:
                return True
            if low == false_name:
                return False
    raise _Conversion(f"bad conversion ({text!r} is not a bool)")


def _as_double_list(node) -> list[float]:
    if not isinstance(node, yaml.SequenceNode):
        raise _Conversion("bad conversion (not a sequence)")
    return [_as_double(item) for item in node.value]


def _get(doc, key: str, convert):
    """map_io's ``yaml_get_value<T>``: convert ``doc[key]``, wrapping failures with the key name."""
    node = _lookup(doc, key)
    try:
        if node is None:
            raise _Conversion("invalid node; the key does not exist in the map")
        return convert(node)
    except _Conversion as e:
        raise ValueError(f"Failed to parse YAML tag '{key}' for reason: {e}") from None


def _posix_dirname(path: str) -> str:
    """POSIX ``dirname(3)`` (not ``os.path.dirname``: ``dirname("map.yaml") == "."``)."""
    if not path:
        return "."
    p = path.rstrip("/")
    if not p:
        return "/"
    i = p.rfind("/")
    if i < 0:
        return "."
    head = p[:i].rstrip("/")
    return head if head else "/"


def _expand_home(path: str) -> str:
    if len(path) < 2 or not path.startswith("~/"):
        return path
    home = os.environ.get("HOME", "")
    return home + path[1:] if home else path


def _read_first_document(path: str):
    try:
        with open(_expand_home(path), encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"Failed processing YAML file {path}: {e}") from None
    try:
        return next(iter(yaml.compose_all(text, Loader=yaml.SafeLoader)), None)
    except yaml.YAMLError as e:
        raise ValueError(f"Failed processing YAML file {path}: {e}") from None


def load_map_yaml(yaml_path) -> dict:
    """Parse and validate a map YAML the way ``map_io.cpp::loadMapYaml`` does.

    Returns ``{'image', 'resolution', 'origin', 'free_thresh', 'occupied_thresh', 'mode', 'negate'}``,
    where ``image`` is the resolved path. Raises ``ValueError`` wherever map_io would return
    INVALID_MAP_METADATA.
    """
    yaml_filename = os.fspath(yaml_path)
    if not yaml_filename:
        raise ValueError("YAML file name is empty, can't load!")
    doc = _read_first_document(yaml_filename)

    image = _get(doc, "image", _as_string)
    if not image:
        raise ValueError("The image tag was empty.")
    if image[0] != "/":
        image = _posix_dirname(yaml_filename) + "/" + image

    resolution = _get(doc, "resolution", _as_double)
    origin = _get(doc, "origin", _as_double_list)
    if len(origin) != 3:
        raise ValueError(f"value of the 'origin' tag should have 3 elements, not {len(origin)}")
    free_thresh = _get(doc, "free_thresh", _as_double)
    occupied_thresh = _get(doc, "occupied_thresh", _as_double)

    mode_node = _lookup(doc, "mode")
    if mode_node is None:
        mode = "trinary"
    else:
        try:
            mode_name = _as_string(mode_node)
        except _Conversion as e:
            raise ValueError(f"Failed to parse YAML tag 'mode': {e}") from None
        mode = "".join(chr(ord(c) + 32) if "A" <= c <= "Z" else c for c in mode_name)
        if mode not in MAP_MODES:
            raise ValueError(f"invalid map mode {mode_name!r} (expected trinary, scale or raw)")

    try:
        negate = _get(doc, "negate", _as_int) != 0
    except ValueError:
        negate = _get(doc, "negate", _as_bool)

    return {
        "image": image,
        "resolution": resolution,
        "origin": origin,
        "free_thresh": free_thresh,
        "occupied_thresh": occupied_thresh,
        "mode": mode,
        "negate": bool(negate),
    }


# --------------------------------------------------------------------------------------------
# image -> quantums (what GraphicsMagick's pixelColor() would hand map_io)
# --------------------------------------------------------------------------------------------

_PNM_TOKEN = re.compile(rb"(?:\s|#[^\n\r]*[\n\r])*(\S+)")


def _check_format_supported(path: str, head: bytes) -> None:
    if head[:2] in (b"P2", b"P3", b"P5", b"P6"):
        pos, tokens = 2, []
        while len(tokens) < 3:
            m = _PNM_TOKEN.match(head, pos)
            if not m:
                raise ValueError(f"{path}: truncated PNM header")
            tokens.append(m.group(1))
            pos = m.end()
        try:
            maxval = int(tokens[2])
        except ValueError:
            raise ValueError(f"{path}: bad PNM maxval {tokens[2]!r}") from None
        if maxval not in (255, 65535):
            raise ValueError(f"{path}: PNM maxval {maxval} is not supported by this judge (255/65535 only)")
    elif head[:2] in (b"P1", b"P4", b"P7"):
        raise ValueError(f"{path}: PBM/PAM images are not supported by this judge")


def _png_has_trns(path: str) -> bool:
    with open(path, "rb") as f:
        if f.read(8) != b"\x89PNG\r\n\x1a\n":
            return False
        while True:
            hdr = f.read(8)
            if len(hdr) < 8:
                return False
            length, ctype = struct.unpack(">I4s", hdr)
            if ctype == b"tRNS":
                return True
            if ctype in (b"IDAT", b"IEND"):
                return False  # tRNS must precede IDAT
            f.seek(length + 4, os.SEEK_CUR)


def _read_quantums(path: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Return (rgb quantums (h, w, 3) float64, alpha quantums (h, w) float64 or None = no matte)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as e:
        raise ValueError(f"Failed to load image file {path}: {e}") from None
    _check_format_supported(path, head)
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"Failed to load image file {path}: OpenCV could not decode it")
    if img.dtype == np.uint8:
        q = img.astype(np.float64) * 257.0
    elif img.dtype == np.uint16:
        q = img.astype(np.float64)
    else:
        raise ValueError(f"{path}: sample type {img.dtype} is not supported by this judge")
    if q.ndim == 2:
        q = q[:, :, None]
    channels = q.shape[2]
    if channels == 1:
        rgb, alpha = np.repeat(q, 3, axis=2), None
    elif channels == 2:  # grey + alpha
        rgb, alpha = np.repeat(q[:, :, :1], 3, axis=2), q[:, :, 1]
    elif channels == 3:
        rgb, alpha = q[:, :, ::-1], None  # BGR -> RGB (order does not change the mean)
    elif channels == 4:
        rgb, alpha = q[:, :, 2::-1], q[:, :, 3]
    else:
        raise ValueError(f"{path}: {channels} channels are not supported")
    if alpha is None and head[:8] == b"\x89PNG\r\n\x1a\n" and _png_has_trns(path):
        raise ValueError(f"{path}: PNG tRNS transparency is dropped by OpenCV; not supported by this judge")
    return rgb, alpha


def _round_half_away(x: np.ndarray) -> np.ndarray:
    """``std::round``: halfway cases go away from zero (unlike ``np.rint``)."""
    t = np.trunc(x)
    return t + np.where(np.abs(x - t) >= 0.5, np.sign(x), 0.0)


# --------------------------------------------------------------------------------------------
# jazzy and later: GraphicsMagick grey (Rec. 601 luma tables), Eigen float32 masks
# --------------------------------------------------------------------------------------------

_LUMA_R = np.float32(0.299) * np.arange(MAX_RGB + 1, dtype=np.float32)  # xform.x[i].x of GM's RGBTransformImage
_LUMA_G = np.float32(0.587) * np.arange(MAX_RGB + 1, dtype=np.float32)
_LUMA_B = np.float32(0.114) * np.arange(MAX_RGB + 1, dtype=np.float32)


def _gm_gray_char(rgb: np.ndarray) -> np.ndarray:
    """``gray.type(GrayscaleType)`` then ``write(..., "I", CharPixel)``: 8-bit grey per pixel.

    GRAYColorspace in GraphicsMagick Q16: ``y = x[R] + y[G] + z[B]`` summed in float from float32 tables,
    then ``floor(y + 0.5)`` clamped to MaxMap; the intensity of a grey pixel is itself; CharPixel export is
    ``ScaleQuantumToChar(q) = q / 257`` (integer division).
    """
    idx = rgb.astype(np.int64)
    total = (_LUMA_R[idx[:, :, 0]] + _LUMA_G[idx[:, :, 1]]) + _LUMA_B[idx[:, :, 2]]  # float32 sums
    quantum = np.minimum(np.floor(total.astype(np.float64) + 0.5), MAX_RGB).astype(np.int64)
    return quantum // 257


def _jazzy_cells(rgb, alpha, mode, negate, free_t, occ_t) -> np.ndarray:
    """The jazzy ``loadMapFromFile``, top row first.

    * grey8 from :func:`_gm_gray_char`; raw mode: ``grey8`` cast to int8, kept where 0..100, else -1
      (alpha and negate ignored);
    * trinary / scale: ``normalized = float(grey8) / 255.0f`` (float32), ``1.0f - normalized`` unless
      negate; thresholds are converted to float (Eigen's scalar comparison); cells start unknown, then
      ``normalized >= occupied`` -> 100, then ``normalized <= free`` -> 0 (free applied last wins);
    * scale: where ``free < normalized < occupied``,
      ``round(((normalized - free) / float(occupied - free)) * 100.0f)`` (round half away from zero);
    * with a matte, every pixel whose 8-bit alpha ``(MaxRGB - opacity) / 257`` is < 255 becomes -1.
    """
    grey8 = _gm_gray_char(rgb)
    if mode == "raw":
        as_int8 = grey8.astype(np.uint8).astype(np.int8).astype(np.int64)  # uint8 -> int8 wraps
        return np.where((as_int8 >= 0) & (as_int8 <= 100), as_int8, -1)
    normalized = grey8.astype(np.float32) / np.float32(255.0)
    if not negate:
        normalized = np.float32(1.0) - normalized
    f_free, f_occ = np.float32(free_t), np.float32(occ_t)
    cells = np.full(grey8.shape, OCC_GRID_UNKNOWN, np.int64)
    cells = np.where(normalized >= f_occ, OCC_GRID_OCCUPIED, cells)
    cells = np.where(normalized <= f_free, OCC_GRID_FREE, cells)
    if mode == "scale":
        in_between = (normalized > f_free) & (normalized < f_occ)
        if in_between.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                scaled = ((normalized - f_free) / np.float32(occ_t - free_t)) * np.float32(100.0)
            rounded = np.where(scaled >= 0, np.floor(scaled.astype(np.float64) + 0.5),
                               np.ceil(scaled.astype(np.float64) - 0.5))
            cells = np.where(in_between, rounded, cells).astype(np.int64)
    if alpha is not None:
        alpha8 = (MAX_RGB - (MAX_RGB - alpha.astype(np.int64))) // 257
        cells = np.where(alpha8 < 255, OCC_GRID_UNKNOWN, cells)
    return cells


def load_map(yaml_path, version: str = "jazzy") -> LoadedMap:
    """Load a map the way ``map_io.cpp::loadMapFromYaml`` (loadMapYaml + loadMapFromFile) of ``version`` does."""
    if version not in VERSIONS:
        raise ValueError(f"unknown Nav2 version {version!r} (expected one of {VERSIONS})")
    p = load_map_yaml(yaml_path)
    mode, negate = p["mode"], p["negate"]
    free_t, occ_t = p["free_thresh"], p["occupied_thresh"]

    rgb, alpha = _read_quantums(p["image"])
    height, width = rgb.shape[:2]
    if version == "jazzy":
        cells = _jazzy_cells(rgb, alpha, mode, negate, free_t, occ_t)
        return _loaded(p, cells, width, height)

    total = rgb[:, :, 0] + rgb[:, :, 1] + rgb[:, :, 2]
    n_channels = 3.0
    if mode == "trinary" and alpha is not None:
        total = total + alpha  # MaxRGB - opacity == alpha
        n_channels = 4.0
    shade = (total / n_channels) / float(MAX_RGB)
    occ = shade if negate else 1.0 - shade

    if mode == "trinary":
        cells = np.where(
            occ_t < occ, OCC_GRID_OCCUPIED, np.where(occ < free_t, OCC_GRID_FREE, OCC_GRID_UNKNOWN)
        )
    elif mode == "scale":
        opaque = np.ones(occ.shape, bool) if alpha is None else (MAX_RGB - alpha) == 0
        occupied = opaque & (occ_t < occ)
        free = opaque & ~occupied & (occ < free_t)
        middle = opaque & ~occupied & ~free
        with np.errstate(divide="ignore", invalid="ignore"):
            scaled = np.rint((occ - free_t) / (occ_t - free_t) * 100.0)
        if np.any(middle & ~np.isfinite(scaled)):
            raise ValueError(
                "scale mode: (occ - free_thresh) / (occupied_thresh - free_thresh) is NaN for some pixel; "
                "map_io's conversion to int8 is undefined behaviour there"
            )
        cells = np.full(occ.shape, OCC_GRID_UNKNOWN, dtype=np.int64)
        cells[occupied] = OCC_GRID_OCCUPIED
        cells[free] = OCC_GRID_FREE
        cells[middle] = scaled[middle].astype(np.int64)
    else:  # raw
        pct = _round_half_away(shade * 255.0)
        in_range = (OCC_GRID_FREE <= pct) & (pct <= OCC_GRID_OCCUPIED)
        cells = np.where(in_range, pct, OCC_GRID_UNKNOWN).astype(np.int64)

    return _loaded(p, cells, width, height)


def _loaded(p: dict, cells: np.ndarray, width: int, height: int) -> LoadedMap:
    # data[w * (h - y - 1) + x] = cell(x, y): flip rows so that row 0 is the bottom image row.
    data = np.ascontiguousarray(cells[::-1].astype(np.int8))
    mode, negate = p["mode"], p["negate"]
    free_t, occ_t = p["free_thresh"], p["occupied_thresh"]
    ox, oy, oyaw = p["origin"]
    return LoadedMap(
        data=data,
        resolution=p["resolution"],
        origin=(ox, oy, oyaw),
        width=int(width),
        height=int(height),
        mode=mode,
        negate=negate,
        occupied_thresh=occ_t,
        free_thresh=free_t,
    )


# --------------------------------------------------------------------------------------------
# what Nav2's static costmap layer makes of a value (StaticLayer::interpretValue, trinary_costmap)
# --------------------------------------------------------------------------------------------

UNKNOWN, FREE, INSCRIBED, LETHAL = "unknown", "free", "inscribed", "lethal"


def static_layer_class(data: np.ndarray, version: str = "jazzy") -> np.ndarray:
    """Per value: ``unknown`` (-1, unknown_cost_value), ``lethal`` (>= lethal_cost_threshold 100),
    ``inscribed`` (== inscribed_obstacle_cost_value 99; rolling's static layer, tested before lethal;
    humble has no such value) or ``free`` (trinary_costmap: everything else)."""
    data = np.asarray(data).astype(np.int64)
    out = np.full(data.shape, FREE, dtype=object)
    out[data >= 100] = LETHAL
    if version == "jazzy":
        out[data == 99] = INSCRIBED
    out[data == -1] = UNKNOWN
    return out

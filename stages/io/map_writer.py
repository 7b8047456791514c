"""Write a ternary map as a ROS map_server / Nav2 map (PGM or PNG + YAML), and as an NPZ of its arrays.

map_server semantics (Nav2 ``nav2_map_server/src/map_io.cpp``): a pixel's occupancy is
``occ = (255 - pixel) / 255`` (``negate: 0``) or ``pixel / 255`` (``negate: 1``); image row 0 is the
**top** of the map and ``origin`` is the pose of the lower-left pixel. Trinary mode writes map_saver's
greys (free 254, unknown 205, occupied 0) with thresholds that read each of them back as what it was in
both Nav2 versions; scale mode writes the inverse of Nav2's scaling, so that every cell loads back with
its class and with Nav2's value ``100 * (1 - p_free)`` (:mod:`stages.io.map_thresholds`). A 0 threshold
means Nav2's saver default; ``image:`` is quoted when YAML needs it. See ``docs/nav2.md``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..model import FREE, OCCUPIED, CounterGrid, GridGeometry, TernaryGrid
from .files import atomic_path, atomic_write_bytes
from .map_thresholds import (
    FREE_GREY,
    MAX_FREE_VALUE,
    OCCUPIED_GREY,
    UNKNOWN_GREY,
    check_scale_thresholds,
    check_trinary_thresholds,
    saver_thresholds,
    scale_greys,
)
from .png import png_bytes

__all__ = ["FREE_GREY", "OCCUPIED_GREY", "UNKNOWN_GREY", "check_trinary_thresholds", "map_server_image",
           "map_server_yaml", "pgm_bytes", "write_map_npz", "write_map_server", "write_pgm", "yaml_string"]


def _free_values(p_free: np.ndarray) -> np.ndarray:
    """Nav2's value ``round(100 * (1 - p_free))`` of free cells, capped at 98 (NaN: 0)."""
    p = p_free.astype(np.float64)
    value = np.where(np.isfinite(p), np.trunc((1.0 - np.clip(p, 0.0, 1.0)) * 100.0 + 0.5), 0.0)
    return np.clip(value, 0, MAX_FREE_VALUE).astype(np.int64)


def _scale_image(ternary: TernaryGrid, negate: bool, free_thresh: float, occupied_thresh: float) -> np.ndarray:
    """BGRA greys of a scale-mode export (row 0 = bottom): the inverse of Nav2's scaling, unknown transparent."""
    occupied_grey, free_greys = scale_greys(free_thresh, occupied_thresh, negate)
    grey = free_greys[_free_values(ternary.p_free)]
    grey[ternary.cells == OCCUPIED] = occupied_grey
    unknown = (ternary.cells != FREE) & (ternary.cells != OCCUPIED)
    grey[unknown] = 255 - UNKNOWN_GREY if negate else UNKNOWN_GREY
    alpha = np.where(unknown, 0, 255).astype(np.uint8)
    return np.dstack([grey, grey, grey, alpha])


def map_server_image(ternary: TernaryGrid, *, mode: str = "trinary", negate: bool = False,
                     free_thresh: float = 0.25, occupied_thresh: float = 0.65) -> np.ndarray:
    """Draw the map_server image of a ternary map, **row 0 = top** (rows flipped).

    Parameters
    ----------
    ternary : TernaryGrid
        The map.
    mode : {"trinary", "scale", "raw"}
        ``trinary``: the three greys; ``scale``: the grey Nav2 scales back to the cell's value; ``raw``:
        the value itself (unknown 255), as Nav2's saver writes it.
    negate : bool
        Invert the greys, so that the map still loads as the same occupancy with ``negate: 1``.
    free_thresh, occupied_thresh : float
        The YAML's thresholds (scale mode: the greys depend on them).

    Returns
    -------
    numpy.ndarray
        ``trinary``: (H, W) uint8 greys 254 / 205 / 0. ``scale``: (H, W, 4) uint8 BGRA: occupied cells
        load as 100 (lethal), free cells as ``round(100 * (1 - p_free))`` capped at 98 (99 is Nav2's
        inscribed value) — the nearest value 8-bit greys can give —, unknown cells are transparent.
        ``raw``: (H, W) uint8 values 0..100, unknown 255.

    Examples
    --------
    >>> from stages.model import UNKNOWN
    >>> cells = np.array([[FREE, UNKNOWN], [OCCUPIED, FREE]], np.int8)
    >>> map_server_image(TernaryGrid(GridGeometry(0, 0, 1, 2, 2), cells, np.zeros((2, 2), np.float32)))
    array([[  0, 254],
           [254, 205]], dtype=uint8)
    """
    if mode == "trinary":
        grey = np.full(ternary.cells.shape, UNKNOWN_GREY, np.uint8)
        grey[ternary.cells == FREE] = FREE_GREY
        grey[ternary.cells == OCCUPIED] = OCCUPIED_GREY
        if negate:
            grey = 255 - grey
        return np.ascontiguousarray(grey[::-1])
    if mode == "scale":
        return np.ascontiguousarray(_scale_image(ternary, negate, free_thresh, occupied_thresh)[::-1])
    if mode == "raw":  # Nav2's saver: the value itself as the grey, unknown 255
        grey = np.full(ternary.cells.shape, 255, np.uint8)
        grey[ternary.cells == OCCUPIED] = 100
        free = ternary.cells == FREE
        grey[free] = _free_values(ternary.p_free[free])
        return np.ascontiguousarray(grey[::-1])
    raise ValueError(f"unknown map_server mode {mode!r} (expected 'trinary', 'scale' or 'raw')")


def pgm_bytes(image: np.ndarray, comment: str = "") -> bytes:
    r"""Encode a (H, W) uint8 image whose row 0 is the top as a binary PGM (P5, maxval 255).

    Parameters
    ----------
    image : (H, W) uint8
        The greys, row 0 = top.
    comment : str
        One line written as a ``#`` comment in the header (none when empty).

    Returns
    -------
    bytes
        The PGM file's content.

    Examples
    --------
    >>> pgm_bytes(np.array([[0, 254]], np.uint8), "hi")
    b'P5\n# hi\n2 1\n255\n\x00\xfe'
    """
    if image.dtype != np.uint8 or image.ndim != 2:
        raise ValueError("PGM needs a 2-D uint8 image")
    header = "P5\n" + (f"# {comment}\n" if comment else "") + f"{image.shape[1]} {image.shape[0]}\n255\n"
    return header.encode("ascii") + image.tobytes()


def write_pgm(path: str | Path, image: np.ndarray, comment: str = "") -> Path:
    """Write ``image`` (row 0 = top) as a P5 PGM, atomically.

    Parameters
    ----------
    path : str or Path
        The file to write.
    image : (H, W) uint8
        The greys, row 0 = top.
    comment : str
        A header comment line (none when empty).

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     data = write_pgm(Path(d) / "map.pgm", np.array([[0, 205, 254]], np.uint8)).read_bytes()
    >>> data[:11].split(), list(data[11:])
    ([b'P5', b'3', b'1', b'255'], [0, 205, 254])
    """
    return atomic_write_bytes(path, pgm_bytes(image, comment))


_PLAIN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*\Z")


def yaml_string(text: str) -> str:
    r"""Write ``text`` as a YAML scalar that yaml-cpp and PyYAML both read back as that string.

    Plain when it is safe (letters, digits, ``_ . + -``, and not a number, bool or null to YAML 1.1),
    double-quoted with escapes otherwise.

    Parameters
    ----------
    text : str
        E.g. an image name.

    Returns
    -------
    str
        The YAML scalar.

    Examples
    --------
    >>> yaml_string("map.pgm"), yaml_string("map #1.pgm"), yaml_string("yes")
    ('map.pgm', '"map #1.pgm"', '"yes"')
    """
    import yaml

    if _PLAIN.match(text) and yaml.safe_load(text) == text:
        return text
    out = []
    for ch in text:
        code = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 0x20 <= code < 0x7F:
            out.append(ch)
        else:
            out.append(f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    return '"' + "".join(out) + '"'


def _num(x: float) -> str:
    return repr(float(x)) if x != 0 else "0.0"


def map_server_yaml(image_name: str, geometry: GridGeometry, *, mode: str = "trinary", negate: bool = False,
                    occupied_thresh: float = 0.65, free_thresh: float = 0.196, yaw: float = 0.0,
                    comment: str = "") -> str:
    """Compose the text of a map_server YAML for an image beside it.

    Parameters
    ----------
    image_name : str
        The image, relative to the YAML; quoted when YAML needs it (:func:`yaml_string`).
    geometry : GridGeometry
        The map's lattice: ``resolution`` (map units per cell) and the lower-left corner as ``origin``.
    mode : {"trinary", "scale"}
        The map_server mode.
    negate : bool
        Whether the greys are inverted.
    occupied_thresh, free_thresh : float
        Occupancy thresholds (0..1).
    yaw : float
        The origin's yaw, radians.
    comment : str
        Lines written as ``#`` comments at the top (none when empty).

    Returns
    -------
    str
        The YAML text, one key a line.

    Examples
    --------
    >>> print(map_server_yaml("m.pgm", GridGeometry(-1.5, 0.0, 0.05, 10, 10)), end="")
    image: m.pgm
    mode: trinary
    resolution: 0.05
    origin: [-1.5, 0.0, 0.0]
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    """
    lines = [f"# {c}" for c in comment.splitlines()] + [
        f"image: {yaml_string(image_name)}",
        f"mode: {mode}",
        f"resolution: {_num(geometry.resolution)}",
        f"origin: [{_num(geometry.origin_x)}, {_num(geometry.origin_y)}, {_num(yaw)}]",
        f"negate: {int(negate)}",
        f"occupied_thresh: {_num(occupied_thresh)}",
        f"free_thresh: {_num(free_thresh)}",
    ]
    return "\n".join(lines) + "\n"


def write_map_server(ternary: TernaryGrid, yaml_path: str | Path, *, mode: str = "trinary",
                     negate: bool = False, occupied_thresh: float = 0.65, free_thresh: float = 0.196,
                     comment: str = "", pgm_comment: str = "cloudgrid map_server export") -> tuple[Path, Path]:
    """Write ``<name>.pgm`` (trinary, raw) or ``<name>.png`` (scale) and ``<name>.yaml``, both atomically.

    Nothing is left behind if either write fails; a missing folder is created (Nav2's saver refuses it).

    Parameters
    ----------
    ternary : TernaryGrid
        The map; an empty one (0 cells) is refused: Nav2 cannot load it.
    yaml_path : str or Path
        The YAML to write (``.yaml`` is appended unless it ends in ``.yaml`` / ``.yml``); the image goes
        beside it with the same stem.
    mode : {"trinary", "scale"}
        See :func:`map_server_image`.
    negate : bool
        Write inverted greys (``negate: 1``).
    occupied_thresh, free_thresh : float
        The YAML's thresholds (0..1; 0 means Nav2's saver default, :func:`saver_thresholds`). In trinary
        mode they must read the three greys back in both Nav2 versions (:func:`check_trinary_thresholds`).
    comment : str
        Comment lines at the top of the YAML.
    pgm_comment : str
        The PGM header's comment line (none when empty).

    Returns
    -------
    tuple of Path
        ``(yaml_path, image_path)``.

    Examples
    --------
    In ``raw`` mode a pixel is Nav2's value: occupied 100, a free cell of p_free 0.75 ``100·(1 − 0.75) = 25``,
    p_free 1 gives 0, unknown 255; the top image row is the map's last row:

    >>> import tempfile
    >>> from stages.model import UNKNOWN
    >>> cells = np.array([[FREE, UNKNOWN], [OCCUPIED, FREE]], np.int8)
    >>> grid = TernaryGrid(GridGeometry(0.5, -1.0, 0.05, 2, 2), cells, np.array([[1, np.nan], [0, 0.75]], np.float32))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     yaml_path, image_path = write_map_server(grid, Path(d) / "map", mode="raw")
    ...     text, pixels = yaml_path.read_text(), list(image_path.read_bytes()[-4:])
    >>> yaml_path.name, image_path.name, pixels
    ('map.yaml', 'map.pgm', [100, 25, 0, 255])
    >>> [line for line in text.splitlines() if line.startswith(("origin", "mode"))]
    ['mode: raw', 'origin: [0.5, -1.0, 0.0]']
    """
    free_thresh, occupied_thresh = saver_thresholds(mode, free_thresh, occupied_thresh)
    if mode == "trinary":
        check_trinary_thresholds(free_thresh, occupied_thresh)
    elif mode in ("scale", "raw"):
        check_scale_thresholds(free_thresh, occupied_thresh)
    else:
        raise ValueError(f"unknown map_server mode {mode!r} (expected 'trinary', 'scale' or 'raw')")
    if ternary.cells.size == 0:
        raise ValueError(f"cannot write an empty map ({ternary.geometry.width} x {ternary.geometry.height} cells): "
                         "Nav2 cannot load it")
    yaml_path = Path(yaml_path)
    if yaml_path.suffix not in (".yaml", ".yml"):
        yaml_path = yaml_path.with_name(yaml_path.name + ".yaml")
    image_path = yaml_path.with_suffix(".png" if mode == "scale" else ".pgm")
    image = map_server_image(ternary, mode=mode, negate=negate, free_thresh=free_thresh,
                             occupied_thresh=occupied_thresh)
    data = png_bytes(image) if mode == "scale" else pgm_bytes(image, pgm_comment)
    text = map_server_yaml(image_path.name, ternary.geometry, mode=mode, negate=negate,
                           occupied_thresh=occupied_thresh, free_thresh=free_thresh,
                           yaw=ternary.geometry.yaw, comment=comment)
    with atomic_path(image_path) as tmp_image, atomic_path(yaml_path) as tmp_yaml:
        tmp_image.write_bytes(data)
        tmp_yaml.write_text(text)
    return yaml_path, image_path


def write_map_npz(path: str | Path, ternary: TernaryGrid, counters: CounterGrid | None = None) -> Path:
    """Write a map's arrays to a compressed NPZ, atomically (what ``export.npz`` writes).

    Parameters
    ----------
    path : str or Path
        The NPZ to write.
    ternary : TernaryGrid
        Stored as ``p_free``, ``ternary`` (the cells), ``frame_xy``, ``origin`` (x, y, map units) and
        ``resolution`` (map units per cell).
    counters : CounterGrid, optional
        Adds its ``visit`` and ``occupied`` counters.

    Returns
    -------
    Path
        ``path``. :func:`stages.io.map_reader.read_map_trajectory` reads its ``frame_xy`` back.

    Examples
    --------
    >>> import tempfile
    >>> from stages.model import UNKNOWN
    >>> grid = TernaryGrid(GridGeometry(0.5, -1.0, 0.05, 2, 1), np.array([[FREE, UNKNOWN]], np.int8),
    ...                    np.array([[0.75, np.nan]], np.float32))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with np.load(write_map_npz(Path(d) / "map.npz", grid)) as z:
    ...         sorted(z.files), z["ternary"].tolist(), z["origin"].tolist(), float(z["resolution"])
    (['frame_xy', 'origin', 'p_free', 'resolution', 'ternary'], [[0, -1]], [0.5, -1.0], 0.05)
    """
    g = ternary.geometry
    arrays = {"p_free": ternary.p_free, "ternary": ternary.cells, "frame_xy": ternary.frame_xy,
              "origin": np.array([g.origin_x, g.origin_y]), "resolution": np.array(g.resolution)}
    if counters is not None:
        arrays.update(visit=counters.visit, occupied=counters.occupied)
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return path

"""Write a ternary map as a ROS map_server / Nav2 map (PGM or PNG + YAML), and as an NPZ of its arrays.

map_server semantics (Nav2 ``nav2_map_server/src/map_io.cpp``): a pixel's occupancy is
``occ = (255 - pixel) / 255`` (``negate: 0``) or ``pixel / 255`` (``negate: 1``); in ``trinary`` mode
``occ > occupied_thresh`` is occupied, ``occ < free_thresh`` free, anything else unknown; image row 0 is
the **top** of the map and ``origin`` is the pose of the lower-left pixel. We write map_saver's greys
(free 254, unknown 205, occupied 0) and thresholds that read each of them back as what it was: unknown
205 is ``occ = 0.196``, so ``free_thresh`` must not exceed 0.196 (Nav2's default 0.25 would read unknown
space as free).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model import FREE, OCCUPIED, CounterGrid, GridGeometry, TernaryGrid
from .files import atomic_path, atomic_write_bytes
from .png import png_bytes

FREE_GREY, UNKNOWN_GREY, OCCUPIED_GREY = 254, 205, 0  # map_saver's trinary values (negate 0)


def _occ_of_grey(grey: int, negate: bool) -> float:
    return grey / 255.0 if negate else (255 - grey) / 255.0


def check_trinary_thresholds(free_thresh: float, occupied_thresh: float) -> None:
    """Raise ValueError unless map_server reads our free/unknown/occupied greys back unchanged.

    Parameters
    ----------
    free_thresh, occupied_thresh : float
        The map YAML's thresholds, occupancies in [0, 1].

    Raises
    ------
    ValueError
        Naming the threshold at fault and the range it must lie in.

    Examples
    --------
    >>> check_trinary_thresholds(0.196, 0.65)
    >>> check_trinary_thresholds(0.25, 0.65)
    Traceback (most recent call last):
    ...
    ValueError: 'free_thresh' 0.25 must be in (0.0039, 0.1961]: the unknown grey 205 reads as occ=0.1961 and would load as free
    """  # noqa: E501
    occ_free, occ_unknown, occ_occ = (_occ_of_grey(g, False) for g in (FREE_GREY, UNKNOWN_GREY, OCCUPIED_GREY))
    if not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise ValueError(f"need 0 <= free_thresh < occupied_thresh <= 1 on occupancy "
                         f"(got free_thresh={free_thresh}, occupied_thresh={occupied_thresh})")
    if not occ_free < free_thresh <= occ_unknown:
        raise ValueError(f"'free_thresh' {free_thresh} must be in ({occ_free:.4f}, {occ_unknown:.4f}]: "
                         f"the unknown grey {UNKNOWN_GREY} reads as occ={occ_unknown:.4f} and would load as free")
    if not occ_unknown <= occupied_thresh < occ_occ:
        raise ValueError(f"'occupied_thresh' {occupied_thresh} must be in [{occ_unknown:.4f}, 1): "
                         "otherwise unknown or occupied cells do not load back as themselves")


def map_server_image(ternary: TernaryGrid, *, mode: str = "trinary", negate: bool = False) -> np.ndarray:
    """Draw the map_server image of a ternary map, **row 0 = top** (rows flipped).

    Parameters
    ----------
    ternary : TernaryGrid
        The map.
    mode : {"trinary", "scale"}
        ``trinary``: the three greys; ``scale``: the grey of ``p_free``.
    negate : bool
        Invert the greys, so that the map still loads as the same occupancy with ``negate: 1``.

    Returns
    -------
    numpy.ndarray
        ``trinary``: (H, W) uint8 greys 254 / 205 / 0. ``scale``: (H, W, 4) uint8 BGRA where the grey is
        ``round(255 * p_free)`` and unknown cells are transparent (alpha 0), which map_server reads as -1.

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
        p = ternary.p_free
        known = np.isfinite(p)
        grey = np.zeros(p.shape, np.uint8)
        grey[known] = np.rint(np.clip(p[known], 0, 1) * 255).astype(np.uint8)
        if negate:
            grey = 255 - grey
        alpha = np.where(known, 255, 0).astype(np.uint8)
        return np.ascontiguousarray(np.dstack([grey, grey, grey, alpha])[::-1])
    raise ValueError(f"unknown map_server mode {mode!r} (expected 'trinary' or 'scale')")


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
    """
    return atomic_write_bytes(path, pgm_bytes(image, comment))


def _num(x: float) -> str:
    return repr(float(x)) if x != 0 else "0.0"


def map_server_yaml(image_name: str, geometry: GridGeometry, *, mode: str = "trinary", negate: bool = False,
                    occupied_thresh: float = 0.65, free_thresh: float = 0.196, yaw: float = 0.0,
                    comment: str = "") -> str:
    """Compose the text of a map_server YAML for an image beside it.

    Parameters
    ----------
    image_name : str
        The image, relative to the YAML.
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
        f"image: {image_name}",
        f"mode: {mode}",
        f"resolution: {_num(geometry.resolution)}",
        f"origin: [{_num(geometry.origin_x)}, {_num(geometry.origin_y)}, {_num(yaw)}]",
        f"negate: {int(negate)}",
        f"occupied_thresh: {_num(occupied_thresh)}",
        f"free_thresh: {_num(free_thresh)}",
    ]
    return "\n".join(lines) + "\n"


def _check_thresholds(mode: str, free_thresh: float, occupied_thresh: float) -> None:
    if mode == "trinary":
        check_trinary_thresholds(free_thresh, occupied_thresh)
    elif not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise ValueError(f"need 0 <= free_thresh < occupied_thresh <= 1 (got {free_thresh}, {occupied_thresh})")


def write_map_server(ternary: TernaryGrid, yaml_path: str | Path, *, mode: str = "trinary",
                     negate: bool = False, occupied_thresh: float = 0.65, free_thresh: float = 0.196,
                     comment: str = "") -> tuple[Path, Path]:
    """Write ``<name>.pgm`` (trinary) or ``<name>.png`` (scale) and ``<name>.yaml``, both atomically.

    Nothing is left behind if either write fails.

    Parameters
    ----------
    ternary : TernaryGrid
        The map.
    yaml_path : str or Path
        The YAML to write (``.yaml`` is appended unless it ends in ``.yaml`` / ``.yml``); the image goes
        beside it with the same stem.
    mode : {"trinary", "scale"}
        See :func:`map_server_image`.
    negate : bool
        Write inverted greys (``negate: 1``).
    occupied_thresh, free_thresh : float
        The YAML's thresholds (0..1); in trinary mode they must read the three greys back
        (:func:`check_trinary_thresholds`).
    comment : str
        Comment lines at the top of the YAML.

    Returns
    -------
    tuple of Path
        ``(yaml_path, image_path)``.
    """
    _check_thresholds(mode, free_thresh, occupied_thresh)
    yaml_path = Path(yaml_path)
    if yaml_path.suffix not in (".yaml", ".yml"):
        yaml_path = yaml_path.with_name(yaml_path.name + ".yaml")
    image_path = yaml_path.with_suffix(".pgm" if mode == "trinary" else ".png")
    image = map_server_image(ternary, mode=mode, negate=negate)
    if mode == "trinary":
        data = pgm_bytes(image, "cloudgrid map_server export")
    else:
        data = png_bytes(image)
    text = map_server_yaml(image_path.name, ternary.geometry, mode=mode, negate=negate,
                           occupied_thresh=occupied_thresh, free_thresh=free_thresh, comment=comment)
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

"""A comparison's files: the metrics JSON and the overlay PNG, and ``cloudgrid compare`` on two map files.

The maps are read through :mod:`stages.io.map_reader` (as Nav2 reads them); files are written
atomically (:mod:`stages.io.files`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from ..errors import InputFileError
from ..io.files import atomic_path
from ..model import FREE, OCCUPIED, UNKNOWN, GridGeometry
from .metrics import Comparison, compare_maps

# BGR colours of the comparison overlay
OVERLAY_COLOURS = {
    "agree_free": (255, 255, 255),      # both free
    "agree_occupied": (0, 0, 0),        # both occupied
    "missed": (40, 40, 220),            # occupied in the reference, not in the map (red)
    "extra": (220, 120, 20),            # occupied in the map, free in the reference (blue)
    "unknown": (80, 190, 240),          # free in the reference, unknown in the map (amber)
    "outside": (205, 205, 205),         # the reference does not know the cell (grey)
    "outside_occupied": (235, 200, 170),  # occupied in the map where the reference knows nothing
}


def overlay_image(comparison: Comparison, *, upscale: int = 1) -> np.ndarray:
    """A BGR picture (row 0 = top) of where the map agrees with the reference, in four colours.

    **agree** (white where both are free, black where both are occupied), **missed** (red: an obstacle of
    the reference the map lacks), **extra** (blue: an obstacle of the map where the reference is free),
    **unknown** (amber: the reference knows the cell, the map does not). Cells the reference does not know
    are grey; an obstacle of the map there is a pale blue.

    Parameters
    ----------
    comparison : Comparison
    upscale : int
        Pixels per cell along each axis.

    Returns
    -------
    (H * upscale, W * upscale, 3) uint8
        BGR, :data:`OVERLAY_COLOURS`.

    Examples
    --------
    Reference free / occupied / occupied, map unknown / occupied / free: amber, black, red:

    >>> from .metrics import compare_maps
    >>> from ..model import TernaryGrid
    >>> g = GridGeometry(0.0, 0.0, 1.0, 3, 1)
    >>> ref = TernaryGrid(g, np.array([[0, 100, 100]], np.int8), np.zeros((1, 3), np.float32))
    >>> run = TernaryGrid(g, np.array([[-1, 100, 0]], np.int8), np.zeros((1, 3), np.float32))
    >>> overlay_image(compare_maps(run, ref)).tolist()
    [[[80, 190, 240], [0, 0, 0], [40, 40, 220]]]
    """
    m, r = comparison.map_cells, comparison.ref_cells
    img = np.empty((*m.shape, 3), np.uint8)
    img[:] = OVERLAY_COLOURS["outside"]
    ref_known = r != UNKNOWN
    img[(r == FREE) & (m == FREE)] = OVERLAY_COLOURS["agree_free"]
    img[(r == OCCUPIED) & (m == OCCUPIED)] = OVERLAY_COLOURS["agree_occupied"]
    img[(r == OCCUPIED) & (m != OCCUPIED)] = OVERLAY_COLOURS["missed"]
    img[(r == FREE) & (m == OCCUPIED)] = OVERLAY_COLOURS["extra"]
    img[ref_known & (m == UNKNOWN) & (r == FREE)] = OVERLAY_COLOURS["unknown"]
    img[~ref_known & (m == OCCUPIED)] = OVERLAY_COLOURS["outside_occupied"]
    img = np.ascontiguousarray(img[::-1])
    if upscale > 1:
        img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    return img


def _auto_upscale(geometry: GridGeometry) -> int:
    """Pixels per cell of a picture about 1000 pixels across (1 to 16)."""
    return max(1, min(16, 1000 // max(geometry.width, geometry.height)))


def _json_value(v):
    """``v`` with NumPy scalars made Python ones and non-finite floats None (JSON has no NaN)."""
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_value(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    return v


def comparison_record(comparison: Comparison, **about: object) -> dict:
    """What the metrics JSON holds: the metrics, the alignment, the lattice and anything in ``about``.

    Parameters
    ----------
    comparison : Comparison
    **about
        Entries written first (``map=``, ``reference=``: what was compared).

    Returns
    -------
    dict
        JSON-ready (NaN → None).

    Examples
    --------
    >>> from .metrics import compare_maps
    >>> from ..model import TernaryGrid
    >>> g = GridGeometry(0.0, 0.0, 1.0, 3, 1)
    >>> ref = TernaryGrid(g, np.array([[0, 100, 100]], np.int8), np.zeros((1, 3), np.float32))
    >>> record = comparison_record(compare_maps(TernaryGrid(g, np.array([[-1, 100, 0]], np.int8),
    ...                                                     np.zeros((1, 3), np.float32)), ref), map="run.yaml")
    >>> list(record)[:2], record["metrics"]["recall"], record["lattice"]["width"], record["alignment"]["method"]
    (['map', 'metrics'], 0.5, 3, 'none')
    """
    g = comparison.geometry
    return _json_value({
        **about,
        "metrics": comparison.metrics,
        "alignment": {**comparison.alignment, "matrix": comparison.transform.tolist()},
        "lattice": {"resolution": g.resolution, "origin": [g.origin_x, g.origin_y], "width": g.width,
                    "height": g.height},
        "overlay_colours_bgr": {k: list(v) for k, v in OVERLAY_COLOURS.items()},
    })


def write_comparison(comparison: Comparison, metrics_path: str | Path, overlay_path: str | Path,
                     **about: object) -> tuple[Path, Path]:
    """Write the metrics JSON and the overlay PNG, both atomically (both or neither).

    Parameters
    ----------
    comparison : Comparison
    metrics_path, overlay_path : path
        The JSON (:func:`comparison_record`) and the PNG (:func:`overlay_image`) to write.
    **about
        Passed to :func:`comparison_record`.

    Returns
    -------
    metrics_path, overlay_path : Path

    Examples
    --------
    >>> import tempfile
    >>> from .metrics import compare_maps
    >>> from ..model import TernaryGrid
    >>> g = GridGeometry(0.0, 0.0, 1.0, 3, 1)
    >>> ref = TernaryGrid(g, np.array([[0, 100, 100]], np.int8), np.zeros((1, 3), np.float32))
    >>> run = TernaryGrid(g, np.array([[-1, 100, 0]], np.int8), np.zeros((1, 3), np.float32))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     metrics_path, overlay_path = write_comparison(compare_maps(run, ref), Path(d) / "m.json", Path(d) / "o.png")
    ...     json.loads(metrics_path.read_text())["metrics"]["precision"], cv2.imread(str(overlay_path)).shape
    (1.0, (16, 48, 3))
    """
    record = comparison_record(comparison, **about)
    ok, png = cv2.imencode(".png", overlay_image(comparison, upscale=_auto_upscale(comparison.geometry)))
    if not ok:
        raise RuntimeError("OpenCV could not encode the overlay PNG")
    metrics_path, overlay_path = Path(metrics_path), Path(overlay_path)
    with atomic_path(metrics_path) as tmp_json, atomic_path(overlay_path) as tmp_png:
        tmp_json.write_text(json.dumps(record, indent=1) + "\n")
        tmp_png.write_bytes(png.tobytes())
    return metrics_path, overlay_path


def _read_reference(ref_yaml: str | Path, ref_picture: dict | None, align: str, nav2: str):
    """The reference of :func:`compare_map_files`: a map_server map, or a picture read by grey level."""
    from ..io.map_image import read_map_image
    from ..io.map_reader import read_map_server, read_map_trajectory

    if ref_picture is None:
        xy = read_map_trajectory(ref_yaml) if align == "similarity" else None
        return read_map_server(ref_yaml, frame_xy=xy, nav2=nav2), xy
    if align == "similarity":
        raise InputFileError(ref_yaml, "--align similarity needs the reference's trajectory, and a map picture "
                                       "carries none: use --align image")
    try:
        return read_map_image(ref_yaml, **ref_picture), None
    except InputFileError:
        raise
    except ValueError as exc:
        raise InputFileError(ref_yaml, str(exc)) from None


def compare_map_files(map_yaml: str | Path, ref_yaml: str | Path, *, ref_picture: dict | None = None,
                      output_dir: str | Path = ".", align: Literal["none", "similarity", "image"] = "none",
                      resolution: float | None = None, image_motion: Literal["euclidean", "affine"] = "euclidean",
                      estimate_scale: bool = True, nav2: str = "jazzy", tolerance: int = 1,
                      image_scale: Literal["fixed", "search"] = "fixed") -> tuple[Comparison, Path, Path]:
    """``cloudgrid compare``: read two map_server maps, compare them, write ``<map>_vs_<ref>.{json,png}``.

    With ``align="similarity"`` each map's trajectory is read from the NPZ beside its YAML
    (:func:`stages.io.map_reader.read_map_trajectory`). Errors name the file they are about.

    Parameters
    ----------
    map_yaml, ref_yaml : path
        map_server YAML files of the map and of the reference (or the reference's picture, with
        ``ref_picture``).
    ref_picture : dict, optional
        ``ref_yaml`` is a map picture without a YAML: keyword arguments of
        :func:`stages.io.map_image.read_map_image` (``resolution``, ``occupied_max``, ``free_min``).
    output_dir : path
        Where the JSON and the PNG are written.
    align, resolution, image_motion, estimate_scale, tolerance, image_scale
        As :func:`~stages.eval.metrics.compare_maps`.
    nav2 : {"jazzy", "humble"}
        The Nav2 loader the maps are read with (:func:`stages.io.map_reader.read_map_server`).

    Returns
    -------
    comparison : Comparison
    metrics_path, overlay_path : Path

    Raises
    ------
    InputFileError
        A map that cannot be read, has no known cell or (``similarity``) no trajectory, or a comparison
        that fails (naming both files).

    Examples
    --------
    >>> import tempfile
    >>> from ..io.map_writer import write_map_server
    >>> from ..model import TernaryGrid
    >>> g = GridGeometry(0.0, 0.0, 0.05, 3, 1)
    >>> ref_grid = TernaryGrid(g, np.array([[0, 100, 100]], np.int8), np.zeros((1, 3), np.float32))
    >>> run_grid = TernaryGrid(g, np.array([[-1, 100, 0]], np.int8), np.zeros((1, 3), np.float32))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     ref, _ = write_map_server(ref_grid, Path(d) / "ref")
    ...     run, _ = write_map_server(run_grid, Path(d) / "run")
    ...     comparison, metrics_path, overlay_path = compare_map_files(run, ref, output_dir=d)
    >>> metrics_path.name, round(comparison.metrics["completeness"], 4), comparison.metrics["recall"]
    ('run_vs_ref.json', 0.6667, 0.5)
    """
    # imported here: stages.io.map_reader resamples rotated maps with stages.eval.resample
    from ..io.map_reader import read_map_server, read_map_trajectory

    grids = []
    for i, path in enumerate((map_yaml, ref_yaml)):
        if i == 0:
            xy = read_map_trajectory(path) if align == "similarity" else None
            grid = read_map_server(path, frame_xy=xy, nav2=nav2)
        else:
            grid, xy = _read_reference(path, ref_picture, align, nav2)
        if not (grid.cells != UNKNOWN).any():
            raise InputFileError(path, "the map has no known cells (every cell is unknown): nothing to compare")
        if align == "similarity" and xy is None:
            raise InputFileError(path, f"--align similarity needs the map's trajectory: no "
                                       f"{Path(path).with_suffix('.npz').name} with 'frame_xy' beside it "
                                       "(export.npz writes one)")
        grids.append(grid)
    try:
        comparison = compare_maps(grids[0], grids[1], align=align, resolution=resolution,
                                  image_motion=image_motion, estimate_scale=estimate_scale, tolerance=tolerance,
                                  image_scale=image_scale)
    except ValueError as exc:
        raise InputFileError(f"{map_yaml} vs {ref_yaml}", f"--align {align}: {exc}") from None
    stem = f"{Path(map_yaml).stem}_vs_{Path(ref_yaml).stem}"
    out = Path(output_dir)
    metrics_path, overlay_path = write_comparison(comparison, out / f"{stem}.json", out / f"{stem}.png",
                                                  map=str(map_yaml), reference=str(ref_yaml))
    return comparison, metrics_path, overlay_path

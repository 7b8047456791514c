"""Grid geometry: the cells a map covers, fixed by the user or taken from the data's bounds."""

from __future__ import annotations

import math

import numpy as np

from ..model import GridGeometry

#: refuse grids that would not fit in memory (int32 counters, x2, per thread)
MAX_CELLS = 400_000_000

#: the most cells a log-odds grid may have (16 bytes per cell of kernel state; here, not in
#: :mod:`~stages.grid.logodds`, so that a params model can name it without loading the kernels)
LOGODDS_MAX_CELLS = 100_000_000


def fixed_geometry(x_min: float, x_max: float, y_min: float, y_max: float, resolution: float) -> GridGeometry:
    """Grid covering ``[x_min, x_max] × [y_min, y_max]`` (map units) with cells of ``resolution``.

    >>> g = fixed_geometry(0.0, 1.0, 0.0, 0.5, 0.25)
    >>> (g.width, g.height)
    (4, 2)
    """
    if not all(math.isfinite(v) for v in (x_min, x_max, y_min, y_max, resolution)) or not resolution > 0:
        raise ValueError(f"extent x[{x_min:.3g}, {x_max:.3g}] y[{y_min:.3g}, {y_max:.3g}] at resolution "
                         f"{resolution:.3g}: every bound must be finite and the resolution > 0")
    if not (x_max > x_min and y_max > y_min):
        raise ValueError(f"empty extent x[{x_min}, {x_max}] y[{y_min}, {y_max}]")
    w_cells, h_cells = (x_max - x_min) / resolution, (y_max - y_min) / resolution
    if not (math.isfinite(w_cells) and math.isfinite(h_cells)) or w_cells * h_cells > MAX_CELLS * 1e3:
        raise ValueError(f"extent x[{x_min:.3g}, {x_max:.3g}] y[{y_min:.3g}, {y_max:.3g}] at resolution "
                         f"{resolution:.3g} is {w_cells:.3g} x {h_cells:.3g} cells, far too many to allocate")
    width = max(1, math.ceil(w_cells - 1e-9))
    height = max(1, math.ceil(h_cells - 1e-9))
    return GridGeometry(float(x_min), float(y_min), float(resolution), int(width), int(height))


def auto_geometry(xy: np.ndarray, resolution: float, padding: float) -> GridGeometry:
    """Grid over the bounds of ``xy`` (N, 2) plus ``padding`` on every side, snapped to whole cells.

    >>> g = auto_geometry(np.array([[0.1, 0.1], [0.9, 0.4]]), 0.5, 0.0)
    >>> (g.origin_x, g.origin_y, g.width, g.height)
    (0.0, 0.0, 2, 1)
    """
    if xy.size == 0:
        raise ValueError("no points to take the bounds of")
    if not np.isfinite(xy).all():
        raise ValueError("non-finite coordinates (NaN or inf) in the points the extent is taken from")
    with np.errstate(over="ignore", invalid="ignore"):  # 1e308 bounds overflow: fixed_geometry names them
        lo = np.floor((xy.min(axis=0) - padding) / resolution) * resolution
        hi = np.ceil((xy.max(axis=0) + padding) / resolution) * resolution
        hi = np.maximum(hi, lo + resolution)
        return fixed_geometry(lo[0], hi[0], lo[1], hi[1], resolution)

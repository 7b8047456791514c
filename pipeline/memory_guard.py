"""The runner's memory guard: before a grid stage allocates its grid and observation buffers, estimate
the bytes; above the run's ``max_memory`` refuse with one line naming the extent, the points that
stretch it and how to avoid it (:mod:`stages.memory`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.memory import LOGODDS_BYTES, MemoryLimitError, check_memory, counter_bytes, outlier_summary
from stages.model import IGNORED, LaserScans, PointMap

HINT = ("crop the outliers with filter.crop, set a fixed extent (extent: fixed, x_min/x_max/y_min/y_max), "
        "or lower max_range")


def _cloud_xy(cloud: PointMap) -> np.ndarray:
    used = np.unique(cloud.obs_point[cloud.point_class[cloud.obs_point] != IGNORED])
    return np.vstack([cloud.frame_position[:, :2], cloud.points[used, :2]])


def _geometry(params: Any, inputs: dict, logodds: bool):
    from stages.grid import counter_geometry, fixed_geometry

    if params.extent == "fixed":
        return fixed_geometry(params.x_min, params.x_max, params.y_min, params.y_max, params.resolution), None
    if logodds:
        from stages.grid import logodds_geometry  # the log-odds kernels' module: not for a counters stage

        source = inputs.get("scans") if params.source in ("auto", "scans") and inputs.get("scans") is not None \
            else inputs.get("cloud")
        if source is None:
            return None, None
        xy = source.sensor_position[:, :2] if isinstance(source, LaserScans) else _cloud_xy(source)
        return logodds_geometry(source, resolution=params.resolution, padding=params.padding,
                                z_max=params.z_max), xy
    cloud = inputs["cloud"]
    return counter_geometry(cloud, resolution=params.resolution, padding=params.padding), _cloud_xy(cloud)


def check_grid_memory(stage_type: str, params: Any, inputs: dict) -> None:
    """Refuse a ``grid.counters`` / ``grid.logodds`` stage whose grid would not fit the memory limit.

    Other stages, and inputs the stage itself will reject (no frames, wrong frame), pass untouched.
    """
    if stage_type not in ("grid.counters", "grid.logodds"):
        return
    logodds = stage_type == "grid.logodds"
    cloud = inputs.get("cloud")
    if not logodds and (not isinstance(cloud, PointMap) or cloud.n_frames == 0 or cloud.n_observations == 0
                        or cloud.up != "+z"):
        return
    geometry, xy = _geometry(params, inputs, logodds)
    if geometry is None:
        return
    cells = geometry.width * geometry.height
    if logodds:
        need = cells * LOGODDS_BYTES
    else:
        from stages.grid import default_threads

        need = counter_bytes(cells, cloud.n_observations, threads=params.threads or default_threads(),
                             local=params.local_counters)
    g = geometry
    what = (f"a {g.width}x{g.height} grid (extent x[{g.origin_x:.4g}, {g.origin_x + g.width * g.resolution:.4g}] "
            f"y[{g.origin_y:.4g}, {g.origin_y + g.height * g.resolution:.4g}] at {g.resolution:g} per cell)")
    hint = (outlier_summary(xy) + "; " if xy is not None and params.extent != "fixed" else "") + HINT
    check_memory(need, what, hint)


__all__ = ["MemoryLimitError", "check_grid_memory"]

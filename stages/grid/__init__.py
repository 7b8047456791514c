"""Occupancy grids from observations: the grid's cells, the counter model and the log-odds model.

:mod:`~stages.grid.geometry` places the grid (:func:`fixed_geometry`, :func:`auto_geometry`);
:mod:`~stages.grid.counters` ray-casts frame → point rays into visit / occupied counters
(:func:`cast_counters`, :func:`count_observations`); :mod:`~stages.grid.logodds` maps laser scans or
3D points with the inverse range sensor model (:func:`map_logodds`, :func:`cast_logodds`,
:func:`beam_model_logodds`), on the beams of :mod:`~stages.grid.beams`. The compiled numba kernels
live in the private ``_counter_kernels`` and ``_logodds_kernels`` modules.
"""

from ._counter_kernels import END_VISIT, RAY_HIT, RAY_PASS
from ._logodds_kernels import BEAM_FREE, BEAM_HIT
from .beams import Beams, beams_from_cloud, beams_from_scans, scan_beam_lengths
from .counters import cast_counters, count_observations, counter_geometry, default_threads
from .geometry import MAX_CELLS, auto_geometry, fixed_geometry
from .logodds import (
    LOGODDS_MAX_CELLS,
    beam_model_logodds,
    cast_logodds,
    logodds_geometry,
    map_logodds,
    new_state,
    probability_from_logodds,
)

__all__ = [
    "BEAM_FREE", "BEAM_HIT", "END_VISIT", "LOGODDS_MAX_CELLS", "MAX_CELLS", "RAY_HIT", "RAY_PASS", "Beams",
    "auto_geometry", "beam_model_logodds", "beams_from_cloud", "beams_from_scans", "cast_counters",
    "cast_logodds", "count_observations", "counter_geometry", "default_threads", "fixed_geometry",
    "logodds_geometry", "map_logodds", "new_state", "probability_from_logodds", "scan_beam_lengths",
]

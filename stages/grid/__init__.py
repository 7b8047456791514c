"""Occupancy grids from observations: the grid's cells, the counter model and the log-odds model.

:mod:`~stages.grid.geometry` places the grid (:func:`fixed_geometry`, :func:`auto_geometry`);
:mod:`~stages.grid.counters` ray-casts frame → point rays into visit / occupied counters
(:func:`cast_counters`, :func:`count_observations`); :mod:`~stages.grid.logodds` maps laser scans or
3D points with the inverse range sensor model (:func:`map_logodds`, :func:`cast_logodds`,
:func:`beam_model_logodds`), on the beams of :mod:`~stages.grid.beams`. The compiled numba kernels
live in the private ``_counter_kernels`` and ``_logodds_kernels`` modules.

Every name below can be imported from here (``from stages.grid import cast_counters``); each loads its
module on first use, so that ``from stages.grid import fixed_geometry`` (or ``stages.grid.geometry``)
costs no numba import: only the kernels' users compile or load them.

The kernels are compiled once and kept in numba's on-disk cache, in ``$NUMBA_CACHE_DIR`` if set, else in
the user's cache folder ``$XDG_CACHE_HOME/cloudgrid/numba`` (``~/.cache/cloudgrid/numba``), not in
``__pycache__`` beside the installed sources: importing this package sets that default, before any
kernel module is imported (a kernel module cannot be imported without it).
"""

from __future__ import annotations

import os
import sys

from .._lazy import lazy_names


def numba_cache_dir() -> str:
    """Where numba keeps the compiled kernels: ``$NUMBA_CACHE_DIR``, else ``<user cache>/cloudgrid/numba``.

    Examples
    --------
    >>> from unittest import mock
    >>> with mock.patch.dict(os.environ, {"NUMBA_CACHE_DIR": "/fast/numba"}):
    ...     numba_cache_dir()
    '/fast/numba'
    >>> with mock.patch.dict(os.environ, {"NUMBA_CACHE_DIR": "", "XDG_CACHE_HOME": "/home/me/.cache"}):
    ...     numba_cache_dir()
    '/home/me/.cache/cloudgrid/numba'
    """
    return os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "cloudgrid", "numba")


def _use_user_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # the user's choice
    os.environ["NUMBA_CACHE_DIR"] = numba_cache_dir()  # read when numba is imported, and by its compiler
    if "numba" in sys.modules:  # imported before us: its config was read already
        sys.modules["numba"].config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


_use_user_cache()

_MODULES = {
    "_counter_kernels": ("END_VISIT", "RAY_HIT", "RAY_PASS"),
    "_logodds_kernels": ("BEAM_FREE", "BEAM_HIT"),
    "beams": ("Beams", "beams_from_cloud", "beams_from_scans", "scan_beam_lengths"),
    "counters": ("cast_counters", "count_observations", "counter_geometry", "default_threads"),
    "geometry": ("LOGODDS_MAX_CELLS", "MAX_CELLS", "auto_geometry", "fixed_geometry"),
    "logodds": ("beam_model_logodds", "cast_logodds", "logodds_geometry", "map_logodds",
                "new_state", "probability_from_logodds"),
}

__all__, __getattr__, __dir__ = lazy_names(__name__, _MODULES, globals(), extra=("numba_cache_dir",))

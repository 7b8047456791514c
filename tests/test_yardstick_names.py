"""The names ``../shared/bench/vs_project.py`` (the C yardstick of issue 13) imports resolve to the
project's kernel and geometry, with the signature it calls (its log-odds round was skipped without them)."""

from __future__ import annotations

import numpy as np

import stages.grid as grid
from stages.grid.logodds_state import new_state as grid_new_state
from stages.logodds import cast_logodds, new_state
from stages.model import GridGeometry as ModelGeometry
from stages.types import GridGeometry


def test_the_yardstick_call_runs_the_project_kernel() -> None:
    assert cast_logodds is grid.cast_logodds and new_state is grid_new_state and GridGeometry is ModelGeometry
    # vs_project.py's call: positional geometry, state from new_state, half_alpha_cells=0
    geometry = GridGeometry(0.0, 0.0, 0.05, 8, 3)
    origin = np.array([[0, 1]], np.int64)
    ends = np.array([[5, 1], [7, 2]], np.int64)
    indptr = np.array([0, 2], np.int64)
    kind = np.zeros(2, np.uint8)  # both returns
    lo, stamp, cast = new_state(geometry, 0.0)
    cast_logodds(origin, indptr, ends, kind, logodds=lo, stamp=stamp, cast=cast, half_alpha_cells=0.0)
    # the default model: +1 at each return's end cell, -1 on the cells before it (once per frame)
    assert lo[1, 5] == 1.0 and lo[2, 7] == 1.0 and lo[1, 0] == -1.0 and lo[1, 4] == -1.0
    assert lo[0].tolist() == [0.0] * 8

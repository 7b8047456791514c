"""``post.*`` stages: counters → probability of free → ternary map.

Plain functions: :func:`free_probability`, :func:`ternary_from_p_free`.
"""

from __future__ import annotations

import numpy as np
from pydantic import model_validator

from pipeline.registry import StageParams, param, stage

from .types import FREE, OCCUPIED, UNKNOWN, CounterGrid, ProbabilityGrid, TernaryGrid


def free_probability(visit: np.ndarray, occupied: np.ndarray, *, visit_thresh: int = 0) -> np.ndarray:
    """``p_free = 1 - occupied / visit`` where ``visit > visit_thresh``, NaN (unknown) elsewhere.

    Cells that rays only crossed (visited, never hit) get ``p_free = 1``: they are free, not unknown.

    >>> free_probability(np.array([[0, 4, 4]]), np.array([[0, 0, 1]]))
    array([[ nan, 1.  , 0.75]], dtype=float32)
    """
    visit = np.asarray(visit)
    occupied = np.asarray(occupied)
    if visit.shape != occupied.shape:
        raise ValueError(f"visit {visit.shape} and occupied {occupied.shape} differ in shape")
    if visit_thresh < 0:
        raise ValueError(f"visit_thresh must be >= 0 (got {visit_thresh})")
    known = visit > visit_thresh
    p_free = np.full(visit.shape, np.nan, np.float32)
    p_free[known] = 1.0 - occupied[known].astype(np.float64) / visit[known]
    return np.clip(p_free, 0.0, 1.0, out=p_free, where=known)


def ternary_from_p_free(p_free: np.ndarray, *, free_thresh: float = 0.55, occupied_thresh: float = 0.50
                        ) -> np.ndarray:
    """Cut ``p_free`` into :data:`FREE` (``p ≥ free_thresh``), :data:`OCCUPIED` (``p < occupied_thresh``)
    and :data:`UNKNOWN` (in between, or NaN), as int8 (0 / 100 / -1)."""
    if not 0.0 <= occupied_thresh < free_thresh <= 1.0:
        raise ValueError(f"need 0 <= occupied_thresh < free_thresh <= 1 on p_free "
                         f"(got occupied_thresh={occupied_thresh}, free_thresh={free_thresh})")
    cells = np.full(p_free.shape, UNKNOWN, np.int8)
    with np.errstate(invalid="ignore"):
        cells[p_free >= free_thresh] = FREE
        cells[p_free < occupied_thresh] = OCCUPIED
    return cells


class ProbabilityParams(StageParams):
    visit_thresh: int = param(0, ge=0, description="cells with visit <= visit_thresh stay unknown")


@stage("post.probability", version=1, params=ProbabilityParams, inputs=("counters",), outputs=("probability",),
       description="p_free = 1 - occupied/visit; cells rays only crossed are free, unvisited unknown")
def run_probability(inputs: dict, params: ProbabilityParams) -> dict:
    counters: CounterGrid = inputs["counters"]
    p_free = free_probability(counters.visit, counters.occupied, visit_thresh=params.visit_thresh)
    known = np.isfinite(p_free)
    return {"probability": ProbabilityGrid(counters.geometry, p_free, counters.frame_xy),
            "report": {"known_cells": int(known.sum()), "cells": int(p_free.size)}}


class ThresholdParams(StageParams):
    free_thresh: float = param(0.55, ge=0, le=1, description="p_free >= free_thresh → free")
    occupied_thresh: float = param(0.50, ge=0, le=1, description="p_free < occupied_thresh → occupied")

    @model_validator(mode="after")
    def _ordered(self) -> ThresholdParams:
        if self.occupied_thresh >= self.free_thresh:
            raise ValueError(f"'occupied_thresh' ({self.occupied_thresh}) must be < 'free_thresh' "
                             f"({self.free_thresh}): both are on p_free, occupied is the low end")
        return self


@stage("post.threshold", version=1, params=ThresholdParams, inputs=("probability",), outputs=("ternary",),
       description="Ternary map from p_free: free >= free_thresh, occupied < occupied_thresh")
def run_threshold(inputs: dict, params: ThresholdParams) -> dict:
    prob: ProbabilityGrid = inputs["probability"]
    cells = ternary_from_p_free(prob.p_free, free_thresh=params.free_thresh,
                                occupied_thresh=params.occupied_thresh)
    return {"ternary": TernaryGrid(prob.geometry, cells, prob.p_free, prob.frame_xy),
            "report": {"free": int((cells == FREE).sum()), "occupied": int((cells == OCCUPIED).sum()),
                       "unknown": int((cells == UNKNOWN).sum())}}

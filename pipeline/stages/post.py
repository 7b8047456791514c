"""``post.*`` stages: counters → (smoothed) → probability of free → ternary map → boundary recovery.
The algorithms are :mod:`stages.post`."""

from __future__ import annotations

from typing import Literal

from pydantic import model_validator

from pipeline.params import StageParams, param
from pipeline.registry import stage

# the library functions (and NumPy, stages.model) are imported inside the run wrappers: listing or
# validating stages loads none of them

# -- post.probability, post.threshold -------------------------------------------------------------------


class ProbabilityParams(StageParams):
    visit_thresh: int = param(0, ge=0, description="cells with visit <= visit_thresh stay unknown")


@stage("post.probability", version=1, params=ProbabilityParams, inputs=("counters",), outputs=("probability",),
       description="p_free = 1 - occupied/visit; cells rays only crossed are free, unvisited unknown")
def run_probability(inputs: dict, params: ProbabilityParams) -> dict:
    import numpy as np

    from stages.model import CounterGrid, ProbabilityGrid
    from stages.post.probability import free_probability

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
    from stages.model import FREE, OCCUPIED, UNKNOWN, ProbabilityGrid, TernaryGrid
    from stages.post.probability import ternary_from_p_free

    prob: ProbabilityGrid = inputs["probability"]
    cells = ternary_from_p_free(prob.p_free, free_thresh=params.free_thresh,
                                occupied_thresh=params.occupied_thresh)
    return {"ternary": TernaryGrid(prob.geometry, cells, prob.p_free, prob.frame_xy),
            "report": {"free": int((cells == FREE).sum()), "occupied": int((cells == OCCUPIED).sum()),
                       "unknown": int((cells == UNKNOWN).sum())}}


# -- post.smooth ----------------------------------------------------------------------------------------


class SmoothParams(StageParams):
    kernel_size: int = param(3, unit="cells", ge=1, le=101, description="odd Gaussian kernel width")
    sigma: float = param(0.0, unit="cells", ge=0, description="Gaussian std-dev (0: from kernel_size, as OpenCV)")

    @model_validator(mode="after")
    def _odd(self) -> SmoothParams:
        if self.kernel_size % 2 == 0:
            raise ValueError(f"'kernel_size' must be odd (got {self.kernel_size})")
        return self


@stage("post.smooth", version=1, params=SmoothParams, inputs=("counters",), outputs=("counters",),
       description="True 2D Gaussian on the (local) visit and occupied counters")
def run_smooth(inputs: dict, params: SmoothParams) -> dict:
    from stages.model import CounterGrid
    from stages.post.smooth import smooth_counters

    counters: CounterGrid = inputs["counters"]
    visit, occupied = smooth_counters(counters.visit, counters.occupied, kernel_size=params.kernel_size,
                                      sigma=params.sigma)
    return {"counters": CounterGrid(counters.geometry, visit, occupied, counters.frame_xy)}


# -- post.boundary --------------------------------------------------------------------------------------


class BoundaryParams(StageParams):
    method: Literal["canny", "evidence"] = param(
        "canny", description="canny: the source's Canny edges; evidence: free|unknown borders near hits")
    low: float = param(350.0, gt=0, le=2000, description="canny: lower threshold (upper = 2 x low)")
    radius: int = param(2, unit="cells", ge=0, le=50, description="evidence: how near a hit must be")
    min_hits: int = param(2, ge=1, description="evidence: occupied votes a cell needs to count as a hit")


@stage("post.boundary", version=1, params=BoundaryParams, inputs=("ternary",), optional_inputs=("counters",),
       outputs=("ternary",),
       description="Recover obstacles at map borders: Canny edges (source) or evidence-backed borders")
def run_boundary(inputs: dict, params: BoundaryParams) -> dict:
    import numpy as np

    from stages.model import OCCUPIED, TernaryGrid
    from stages.post.boundary import canny_boundary, evidence_boundary

    ternary: TernaryGrid = inputs["ternary"]
    if params.method == "canny":
        edges = canny_boundary(ternary.cells, low=params.low)
    else:
        counters = inputs.get("counters")
        if counters is not None and counters.occupied.shape == ternary.cells.shape:
            evidence = counters.occupied >= params.min_hits
        else:
            with np.errstate(invalid="ignore"):
                evidence = ternary.p_free < 1.0
        edges = evidence_boundary(ternary.cells, evidence, radius=params.radius)
    cells = ternary.cells.copy()
    added = int((edges & (cells != OCCUPIED)).sum())
    cells[edges] = OCCUPIED
    return {"ternary": TernaryGrid(ternary.geometry, cells, ternary.p_free, ternary.frame_xy),
            "report": {"boundary_cells": int(edges.sum()), "newly_occupied": added}}

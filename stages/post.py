"""``post.*`` stages: counters → (smoothed) → probability of free → ternary map → boundary recovery.

Plain functions: :func:`free_probability`, :func:`ternary_from_p_free`, :func:`smooth_counters`,
:func:`canny_boundary`, :func:`evidence_boundary`.
"""

from __future__ import annotations

from typing import Literal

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


# --------------------------------------------------------------------------------------------------
# post.smooth


def smooth_counters(visit: np.ndarray, occupied: np.ndarray, *, kernel_size: int = 3, sigma: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """2D Gaussian smoothing of visit and occupied counters (``cv2.GaussianBlur``, zero outside the grid).

    The source system smoothed each keyframe's local counters before adding them up. Convolution is
    linear, so smoothing the sum of the local counters is *exactly* the sum of the smoothed local
    counters: this function on the summed counters is that method, without keeping one grid per
    keyframe. (The source's C++ node used a k×1 column kernel; this is a true 2D Gaussian.)

    Parameters
    ----------
    kernel_size : int
        Odd kernel width and height, in cells.
    sigma : float
        Standard deviation in cells; 0 derives it from the kernel size as OpenCV does
        (``0.3 * ((k - 1) / 2 - 1) + 0.8``).

    Returns
    -------
    visit, occupied : (H, W) float32
    """
    import cv2

    if kernel_size < 1 or kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be a positive odd number (got {kernel_size})")
    if sigma < 0:
        raise ValueError(f"sigma must be >= 0 (got {sigma})")
    out = []
    for counts in (visit, occupied):
        out.append(cv2.GaussianBlur(np.asarray(counts, np.float32), (kernel_size, kernel_size), sigma,
                                    borderType=cv2.BORDER_CONSTANT))
    return out[0], out[1]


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
    counters: CounterGrid = inputs["counters"]
    visit, occupied = smooth_counters(counters.visit, counters.occupied, kernel_size=params.kernel_size,
                                      sigma=params.sigma)
    return {"counters": CounterGrid(counters.geometry, visit, occupied, counters.frame_xy)}


# --------------------------------------------------------------------------------------------------
# post.boundary


def ternary_grey(cells: np.ndarray) -> np.ndarray:
    """The source system's 8-bit picture of a ternary map: occupied 0, unknown 128, free 255."""
    grey = np.full(cells.shape, 128, np.uint8)
    grey[cells == FREE] = 255
    grey[cells == OCCUPIED] = 0
    return grey


def canny_boundary(cells: np.ndarray, *, low: float = 350.0) -> np.ndarray:
    """Mask of the cells ``cv2.Canny(grey, low, 2·low)`` finds on the ternary map (the source's recovery
    of obstacles lost at free/unknown borders). With 350/700, free|occupied steps are strong edges and
    free|unknown steps weak ones that survive only through hysteresis."""
    import cv2

    return cv2.Canny(ternary_grey(cells), low, 2 * low) > 0


def evidence_boundary(cells: np.ndarray, occupied_evidence: np.ndarray, *, radius: int = 2) -> np.ndarray:
    """Free cells on a free|unknown border that have occupied evidence within ``radius`` cells.

    Our alternative to Canny: only where the rays saw hits near the border (a sparse obstacle lost to
    the visit threshold or to thresholding) is the border closed; a border with no evidence nearby is
    just the end of what the sensor saw, and stays open. Unlike Canny it never touches the inside of
    the map, so it does not thicken obstacles on the free road or mark edges around free islands.
    """
    import cv2

    free = cells == FREE
    unknown = (cells == UNKNOWN).astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    border = free & (cv2.dilate(unknown, cross) > 0)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    near_hit = cv2.dilate(np.asarray(occupied_evidence, np.uint8), disk) > 0
    return border & near_hit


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

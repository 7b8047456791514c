"""From counters to maps: the probability that a cell is free, the ternary map, smoothing, borders.

:func:`free_probability` turns visit / occupied counters into ``p_free``; :func:`ternary_from_p_free`
cuts it into free / occupied / unknown; :func:`smooth_counters` is the Gaussian on the counters; and
:func:`canny_boundary` / :func:`evidence_boundary` find the borders where obstacles were lost
(OpenCV is imported only when those run).
"""

from .boundary import canny_boundary, evidence_boundary, ternary_grey
from .probability import free_probability, ternary_from_p_free
from .smooth import smooth_counters

__all__ = ["canny_boundary", "evidence_boundary", "free_probability", "smooth_counters", "ternary_from_p_free",
           "ternary_grey"]

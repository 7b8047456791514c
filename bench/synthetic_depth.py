"""Shared set-up of the benches on the demo's synthetic building: the scene, its depth points, the scores.

The embedded demo's building (``load.synthetic``, seed 0, 90 Kinect-like depth frames, band 0.10 … 0.60 m).
:func:`depth_cloud` lifts every frame's depth pixels (every ``stride``-th along both axes, or one per block at its
median depth) to map points and classifies them by the band (below: GROUND, in it: OBSTACLE, above: IGNORED),
one frame per depth frame.
:func:`score` runs ``eval.compare`` (:func:`stages.eval.compare_maps`) against the exact truth twice: the solid
truth and the observable truth (``reference_obstacles: surfaces``, as the demo's ``score.*_vs_observable``).
Used by ``bench/octomap_vs_band.py`` and ``bench/free_space_column.py``.
"""

from __future__ import annotations

#: the demo's robot band, metres above the floor (z = 0 in the scene)
BAND = (0.10, 0.60)
#: the scores kept of ``eval.compare``'s metrics
KEYS = ("completeness", "accuracy", "precision", "recall", "f1", "f1_within", "false_free", "thickness",
        "ref_thickness")
#: ``grid.logodds`` params of the 3D-points maps (the demo's cell, range and model)
GRID = {"source": "cloud", "resolution": 0.05, "padding": 0.5, "z_max": 6.0, "alpha": 0.05, "l_occ": 0.85,
        "l_free": -0.4}
#: the free-space band params (``height_reference: map``: the floor is z = 0)
BAND_PARAMS = {"min_obstacle_height": BAND[0], "max_obstacle_height": BAND[1], "height_reference": "map"}


def run_stage(name: str, inputs: dict, **params):
    """Run one registered stage on ``inputs`` with ``params`` (validated as in a config)."""
    from pipeline.registry import get_stage, load_builtin_stages

    load_builtin_stages()
    spec = get_stage(name)
    return spec.run(inputs, spec.params(**params))


def scene(seed: int = 0, **params) -> dict:
    """``load.synthetic``'s outputs for the demo's band (``reference``: the exact truth, observed area)."""
    return run_stage("load.synthetic", {}, seed=seed, min_obstacle_height=BAND[0], max_obstacle_height=BAND[1],
                     **params)


def depth_cloud(depth, stride: int, reduce: str = "sample"):
    """The depth frames as a classified z-up :class:`~stages.model.PointMap`, one frame per depth frame.

    Every ``stride``-th pixel (``reduce="sample"``) or one point per ``stride`` × ``stride`` block at its
    median depth (``"median"``), within 6 m, classified by :data:`BAND` (map z): what the demo's
    ``transform.depth_to_cloud`` makes (:func:`stages.transform.depth_cloud.depth_frames_to_cloud`).
    """
    from stages.transform.depth_cloud import depth_frames_to_cloud

    cloud, _ = depth_frames_to_cloud(depth, pixel_stride=stride, pixel_reduce=reduce, depth_trunc=6.0,
                                     min_obstacle_height=BAND[0], max_obstacle_height=BAND[1], height_reference="map")
    return cloud


def score(ternary, truth) -> dict:
    """``eval.compare`` of ``ternary`` against the solid and the observable truth: ``{"solid": …, "observable": …}``."""
    from stages.eval.metrics import compare_maps

    out = {}
    for name, obstacles in (("solid", "solid"), ("observable", "surfaces")):
        m = compare_maps(ternary, truth, reference_obstacles=obstacles).metrics
        out[name] = {k: round(float(m[k]), 4) for k in KEYS}
    return out

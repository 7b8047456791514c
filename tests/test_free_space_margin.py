"""Free space a robot can trust in a sparse map (issue 10): ``free_margin`` and ``column_free`` on grid.counters.

Every scene is one row of 1 m cells, x from 0 to 10 (cell k spans x k … k + 1), the floor at z = 0, written
out cell by cell as F (free), O (occupied) and U (unknown) after ``post.probability`` / ``post.threshold``.
Run alone, the first test takes about 4 s: it loads numba's cached counter kernels (the suite has loaded them
by then, in tests/test_free_space.py); every scene itself takes milliseconds.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.stages.grid import CountersParams, run_counters
from stages.grid.free_margin import drop_free_near_obstacles
from stages.model import GROUND, OBSTACLE, PointMap
from stages.post.probability import free_probability, ternary_from_p_free

ROW = {"resolution": 1.0, "extent": "fixed", "x_min": 0.0, "x_max": 10.0, "y_min": 0.0, "y_max": 1.0}
CLASS = {0: "F", 100: "O", -1: "U"}


def _cloud(frame_z: list[float], points: list[tuple[float, float, int]], seen_by: list[list[int]],
           **kw) -> PointMap:
    """Frames in cell 0 at (0.5, 0.5, z), points at (x, 0.5, z, class); ``seen_by[f]``: the points of frame f."""
    obs_frame = np.array([f for f, pts in enumerate(seen_by) for _ in pts], np.int32)
    obs_point = np.array([p for pts in seen_by for p in pts], np.int32)
    return PointMap(np.arange(len(frame_z), dtype=float), np.array([[0.5, 0.5, z] for z in frame_z]),
                    np.repeat(np.eye(3)[None], len(frame_z), axis=0), np.array([[x, 0.5, z] for x, z, _ in points]),
                    np.array([c for _, _, c in points], np.uint8), obs_frame, obs_point, **kw)


def _island() -> PointMap:
    """A kitchen island over cells 4 … 6 (top 0.9 m) with keypoints only at its two ends (cells 4 and 6), and
    a wall point in cell 9. Frame 0 sees all three; frames 1 and 2 (the keypoints not matched) see the wall
    only, their rays passing over the island: cells 4 and 6 get 1 hit in 3 visits, cell 5 none."""
    return _cloud([1.5, 1.5, 1.5], [(4.5, 0.9, OBSTACLE), (6.5, 0.9, OBSTACLE), (9.5, 0.5, OBSTACLE)],
                  [[0, 1, 2], [2], [2]])


def _classes(cloud: PointMap, free_thresh: float = 0.55, occupied_thresh: float = 0.50, **params) -> str:
    counters = run_counters({"cloud": cloud}, CountersParams(**ROW, **params))["counters"]
    cells = ternary_from_p_free(free_probability(counters.visit, counters.occupied), free_thresh=free_thresh,
                                occupied_thresh=occupied_thresh)
    return "".join(CLASS[int(c)] for c in cells[0])


def test_the_island_between_its_keypoints_is_free_by_default_and_unknown_with_a_margin():
    cloud = _island()
    # the sparse map's error: passes outvote the ends' single hits, and the middle holds no keypoint
    assert _classes(cloud) == "FFFFFFFFFO"
    # occupied as soon as a keypoint fell in the cell (free only where none ever did): the ends are back
    assert _classes(cloud, free_thresh=1.0, occupied_thresh=0.99) == "FFFFOFOFFO"
    # and no free cell within 1 m of a hit: the island's middle and the cells beside the hits are unknown
    assert _classes(cloud, free_thresh=1.0, occupied_thresh=0.99, free_margin=1.0) == "FFFUOUOUUO"
    # the margin alone leaves the outvoted ends free: it drops visits only of cells without a hit
    assert _classes(cloud, free_margin=1.0) == "FFFUFUFUUO"
    # a margin of 1.5 m (cell centres; the row has no diagonal neighbours) is the same; 2 m reaches cell 2
    assert _classes(cloud, free_thresh=1.0, occupied_thresh=0.99, free_margin=1.5) == "FFFUOUOUUO"
    assert _classes(cloud, free_thresh=1.0, occupied_thresh=0.99, free_margin=2.0) == "FFUUOUOUUO"


def test_the_margin_reports_what_it_dropped_and_zero_is_the_default():
    cloud = _island()
    plain = run_counters({"cloud": cloud}, CountersParams(**ROW))
    zero = run_counters({"cloud": cloud}, CountersParams(**ROW, free_margin=0.0))
    assert np.array_equal(plain["counters"].visit, zero["counters"].visit) and "free_margin" not in zero["report"]
    out = run_counters({"cloud": cloud}, CountersParams(**ROW, free_margin=1.0))
    assert out["report"]["free_margin"] == 1.0 and out["report"]["free_margin_cells"] == 4  # cells 3, 5, 7, 8
    assert out["counters"].visit[0].tolist() == [3, 3, 3, 0, 3, 0, 3, 0, 0, 3]
    assert np.array_equal(out["counters"].occupied, plain["counters"].occupied)  # hits are never touched


def test_the_margin_is_converted_from_metres_with_the_clouds_scale():
    island = _island()
    slam = island.replace(units="slam", scale=2.0)  # 2 m per map unit
    assert _classes(slam, free_margin=2.0, length_units="m") == _classes(island, free_margin=1.0)
    with pytest.raises(ValueError, match="free_margin"):
        run_counters({"cloud": slam.replace(scale=None)}, CountersParams(**ROW, free_margin=2.0, length_units="m"))


def test_drop_free_near_obstacles_on_a_written_out_grid():
    visit = np.full((5, 5), 2)
    visit[0, 0] = 0  # never visited: not counted as dropped
    occupied = np.zeros((5, 5), int)
    occupied[2, 2] = occupied[2, 3] = 1  # two hits side by side: each keeps its counters inside the other's margin
    out, dropped = drop_free_near_obstacles(visit, occupied, 1.0)
    assert out.tolist() == [[0, 2, 2, 2, 2],
                            [2, 2, 0, 0, 2],
                            [2, 0, 2, 2, 0],
                            [2, 2, 0, 0, 2],
                            [2, 2, 2, 2, 2]] and dropped == 6
    out, dropped = drop_free_near_obstacles(visit, occupied, 1.5)  # the diagonals (1.41 cells) too
    assert out.tolist() == [[0, 2, 2, 2, 2],
                            [2, 0, 0, 0, 0],
                            [2, 0, 2, 2, 0],
                            [2, 0, 0, 0, 0],
                            [2, 2, 2, 2, 2]] and dropped == 10
    assert drop_free_near_obstacles(visit, np.zeros_like(occupied), 3.0)[1] == 0  # no hit, nothing to keep off
    assert drop_free_near_obstacles(visit, occupied, 0.0)[0].tolist() == visit.tolist()
    with pytest.raises(ValueError, match="margin_cells must be >= 0"):
        drop_free_near_obstacles(visit, occupied, -1.0)
    with pytest.raises(ValueError, match="differ in shape"):
        drop_free_near_obstacles(visit, occupied[:4], 1.0)


def test_column_free_bottom_keeps_only_cells_where_the_ray_reached_the_bottom_slab():
    # the camera at 1.5 m sees a floor point in cell 9; band 0.1 … 1.2 m in two slabs (0.1 … 0.65, 0.65 … 1.2).
    # Over cells 0, 1 the ray is above the band; over 2 … 4 in the upper slab only; over 5 it crosses 0.65 m;
    # over 6 … 8 it is in the lower slab; cell 9 is the floor point's own cell (bottom slab)
    cloud = _cloud([1.5], [(9.5, 0.0, GROUND)], [[0]])
    band = {"free_space": "column", "band_slabs": 2, "min_obstacle_height": 0.1, "max_obstacle_height": 1.2,
            "height_reference": "map"}
    assert _classes(cloud, **band) == "UUFFFFFFFF"
    assert _classes(cloud, **band, column_free="bottom") == "UUUUUFFFFF"


def test_bad_params_name_the_param():
    with pytest.raises(ValidationError, match="column_free 'bottom' needs free_space: column"):
        CountersParams(column_free="bottom", free_space="band", min_obstacle_height=0.1, max_obstacle_height=1.0)
    with pytest.raises(ValidationError, match="free_margin"):
        CountersParams(free_margin=-0.1)

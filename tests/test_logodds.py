"""grid.logodds: the inverse range sensor model on known beams, and the kernels against pure-Python references."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pipeline
from pipeline.errors import ConfigError, StageError
from stages.grid import (
    BEAM_FREE,
    BEAM_HIT,
    beam_model_logodds,
    beams_from_cloud,
    cast_logodds,
    map_logodds,
    new_state,
    probability_from_logodds,
)
from stages.model import FREE, GROUND, IGNORED, OBSTACLE, OCCUPIED, UNKNOWN, GridGeometry, LaserScans, PointMap
from stages.post import ternary_from_p_free
from stages.transform.scan import yaw_rotations

# -- pure-Python references -----------------------------------------------------------------------------


def reference_line(x0, y0, x1, y1):
    """The source system's Bresenham (steep lines swapped, drawn from the left end, step at 1/2)."""
    steep = abs(y1 - y0) > abs(x1 - x0)
    if steep:
        x0, y0, x1, y1 = y0, x0, y1, x1
    if x0 > x1:
        x0, x1, y0, y1 = x1, x0, y1, y0
    dx, dy = x1 - x0, abs(y1 - y0)
    err, y, cells = 0, y0, []
    for x in range(x0, x1 + 1):
        cells.append((y, x) if steep else (x, y))
        err += 2 * dy
        if err >= dx:
            y += 1 if y0 < y1 else -1
            err -= 2 * dx
    return cells


def reference_logodds(origins, beams_per_frame, width, height, *, l_occ, l_free, l0, half_alpha, l_min, l_max):
    """Per frame: the set of occupied cells (every return's cell, and the cells of the line to
    end + α/2·u within α/2 of the return's distance), then the set of free cells (line cells nearer than
    distance − α/2, or every cell of a no-return line), minus the occupied ones; each cell updated once."""
    logodds = np.full((height, width), l0, float)
    seen = np.zeros((height, width), bool)
    for (ox, oy), beams in zip(origins, beams_per_frame, strict=True):
        occupied, free = set(), set()
        for ex, ey, kind in beams:
            if kind != BEAM_HIT:
                continue
            occupied.add((ex, ey))
            z = math.hypot(ex - ox, ey - oy)
            if half_alpha > 0 and z > 0:
                ux, uy = (ex - ox) / z, (ey - oy) / z
                x1, y1 = math.floor(ex + half_alpha * ux + 0.5), math.floor(ey + half_alpha * uy + 0.5)
                occupied |= {(x, y) for x, y in reference_line(ox, oy, x1, y1)
                             if abs(math.hypot(x - ox, y - oy) - z) <= half_alpha}
        for ex, ey, kind in beams:
            z = math.hypot(ex - ox, ey - oy)
            for x, y in reference_line(ox, oy, ex, ey):
                if kind == BEAM_FREE or ((x, y) != (ex, ey) and math.hypot(x - ox, y - oy) < z - half_alpha):
                    free.add((x, y))
        for cells, delta in ((occupied, l_occ - l0), (free - occupied, l_free - l0)):
            for x, y in cells:
                if 0 <= x < width and 0 <= y < height:
                    logodds[y, x] = min(max(logodds[y, x] + delta, l_min), l_max)
                    seen[y, x] = True
    return logodds, seen


def reference_beam_model(scan_xy, bearings, lengths, hits, beta, half_alpha, width, height, *, l_occ, l_free, l0,
                         l_min, l_max):
    """Thrun's table 9.2, cell by cell, in cell units; the sensor at ``scan_xy``."""
    logodds = np.full((height, width), l0, float)
    seen = np.zeros((height, width), bool)
    for (sx, sy), phis, zs, hs in zip(scan_xy, bearings, lengths, hits, strict=True):
        for iy in range(height):
            for ix in range(width):
                dx, dy = ix + 0.5 - sx, iy + 0.5 - sy
                r = math.hypot(dx, dy)
                phi = math.atan2(dy, dx)
                gaps = [abs((phi - b + math.pi) % (2 * math.pi) - math.pi) for b in phis]
                k = int(np.argmin(gaps))
                if gaps[k] > beta / 2 or r > (zs[k] + half_alpha if hs[k] else zs[k]):
                    continue
                if hs[k] and abs(r - zs[k]) < half_alpha:
                    delta = l_occ - l0
                elif r <= zs[k]:
                    delta = l_free - l0
                else:
                    continue
                logodds[iy, ix] = min(max(logodds[iy, ix] + delta, l_min), l_max)
                seen[iy, ix] = True
    return logodds, seen


def run_kernel(origins, beams_per_frame, width, height, **kw):
    logodds, stamp, cast = new_state(GridGeometry(0.0, 0.0, 1.0, width, height), kw["l0"])
    indptr = np.concatenate([[0], np.cumsum([len(b) for b in beams_per_frame])])
    ends = np.array([(x, y) for beams in beams_per_frame for x, y, _ in beams], np.int64).reshape(-1, 2)
    kinds = np.array([k for beams in beams_per_frame for _, _, k in beams], np.uint8)
    counts = cast_logodds(np.array(origins, np.int64).reshape(-1, 2), indptr, ends, kinds, logodds=logodds,
                          stamp=stamp, cast=cast, l_occ=kw["l_occ"], l_free=kw["l_free"], l0=kw["l0"],
                          half_alpha_cells=kw["half_alpha"], l_min=kw["l_min"], l_max=kw["l_max"])
    return logodds, stamp >= 0, counts


MODEL = {"l_occ": 1.0, "l_free": -1.0, "l0": 0.0, "l_min": -2.0, "l_max": 3.5}


# -- one known beam -----------------------------------------------------------------------------------


def test_single_beam_free_before_occupied_at_unknown_beyond():
    w, h = 30, 5
    logodds, seen, (n_occ, n_free) = run_kernel([(2, 2)], [[(12, 2, BEAM_HIT)]], w, h, half_alpha=0.5, **MODEL)
    p_free = probability_from_logodds(logodds, seen)
    row = p_free[2]
    assert (row[2:12] > 0.5).all() and np.allclose(logodds[2, 2:12], -1.0)  # free before the hit
    assert row[12] < 0.5 and logodds[2, 12] == 1.0  # the hit cell is occupied
    assert np.isnan(row[13:]).all() and np.isnan(row[:2]).all()  # beyond the hit (and behind): unknown
    assert np.isnan(np.delete(p_free, 2, axis=0)).all()
    assert (n_occ, n_free) == (1, 10)
    # thickness: α/2 = 1.5 cells marks the cell before and after the hit too
    thick, _, _ = run_kernel([(2, 2)], [[(12, 2, BEAM_HIT)]], w, h, half_alpha=1.5, **MODEL)
    assert thick[2, 11] == thick[2, 12] == thick[2, 13] == 1.0 and thick[2, 10] == -1.0 and thick[2, 14] == 0.0


def test_clamping_holds_after_1000_updates():
    frames = [[(12, 2, BEAM_HIT)]] * 1000
    logodds, _, (n_occ, n_free) = run_kernel([(2, 2)] * 1000, frames, 30, 5, half_alpha=0.5, **MODEL)
    assert logodds[2, 12] == MODEL["l_max"] and (logodds[2, 2:12] == MODEL["l_min"]).all()
    assert n_occ == 1000 and n_free == 10_000  # one update per cell per frame, every frame
    # clamping keeps the map responsive: three later passes through the clamped cell lower it by 3 exactly
    stamp, cast = np.full((5, 30), -1, np.int32), np.full((5, 30), -1, np.int32)
    cast_logodds(np.array([(2, 2)] * 3), np.arange(4), np.array([(20, 2)] * 3), np.zeros(3, np.uint8),
                 logodds=logodds, stamp=stamp, cast=cast, half_alpha_cells=0.5, **MODEL)
    assert logodds[2, 12] == pytest.approx(MODEL["l_max"] - 3)


def test_max_range_returns_clear_but_do_not_mark():
    w, h = 40, 5
    logodds, seen, (n_occ, _) = run_kernel([(2, 2)], [[(22, 2, BEAM_FREE)]], w, h, half_alpha=1.0, **MODEL)
    assert n_occ == 0 and (logodds <= 0).all()
    assert (logodds[2, 2:23] == -1.0).all() and not seen[2, 23:].any()
    # from scans: +inf (no return) and a reading at or beyond z_max clear clear_range and mark nothing
    ranges = np.array([[np.inf, 50.0, np.nan, 3.0]], np.float32)
    scans = LaserScans(np.zeros(1), np.array([[0.05, 0.05, 0.0]]), yaw_rotations(np.zeros(1)), ranges,
                       -math.pi / 2, math.pi / 3, 0.0, 80.0)
    geometry = GridGeometry(-5.0, -5.0, 0.1, 100, 100)
    logodds, seen, report = map_logodds(scans, geometry, z_max=6.0, clear_range=2.0, alpha=0.1)
    assert report["hits"] == 1 and report["clears"] == 2 and report["skipped"] == 1
    p_free = probability_from_logodds(logodds, seen)
    cells = ternary_from_p_free(p_free, free_thresh=0.6, occupied_thresh=0.4)
    assert (cells == OCCUPIED).sum() == 1  # only the 3 m return
    down = geometry.cell_of(np.array([[0.05, -1.95], [0.05, -2.15]]))  # beam 0 points at -90°: 2 m cleared
    assert cells[down[0, 1], down[0, 0]] == FREE and cells[down[1, 1], down[1, 0]] == UNKNOWN
    nothing, seen0, _ = map_logodds(scans.replace(ranges=ranges[:, :1]), geometry, z_max=6.0, clear_range=0.0)
    assert not seen0.any()


def test_occupied_wins_within_a_frame_and_one_update_per_cell():
    # beam A hits cell (10, 5); beam B passes through it to (20, 5) in the same frame
    logodds, _, (n_occ, n_free) = run_kernel([(0, 5)], [[(10, 5, BEAM_HIT), (20, 5, BEAM_HIT), (20, 5, BEAM_HIT)]],
                                             25, 11, half_alpha=0.5, **MODEL)
    assert logodds[5, 10] == 1.0 and logodds[5, 20] == 1.0
    assert (logodds[5, 0:10] == -1.0).all() and (logodds[5, 11:20] == -1.0).all()
    assert (n_occ, n_free) == (2, 19)


@pytest.mark.parametrize("half_alpha", [0.0, 0.5, 1.0, 1.5, 2.7])
def test_kernel_matches_the_reference_on_random_frames(half_alpha):
    rng = np.random.default_rng(int(half_alpha * 10))
    w, h = 29, 21
    origins, frames = [], []
    for _ in range(12):
        origins.append((int(rng.integers(-3, w + 3)), int(rng.integers(-3, h + 3))))  # some outside the grid
        frames.append([(int(rng.integers(-4, w + 4)), int(rng.integers(-4, h + 4)), int(rng.integers(0, 2)))
                       for _ in range(int(rng.integers(0, 40)))])
    frames[3] = frames[3] + frames[3][:5]  # repeated beams in one frame
    model = {"l_occ": 0.85, "l_free": -0.4, "l0": 0.1, "l_min": -1.0, "l_max": 1.8}
    ref, ref_seen = reference_logodds(origins, frames, w, h, half_alpha=half_alpha, **model)
    got, seen, _ = run_kernel(origins, frames, w, h, half_alpha=half_alpha, **model)
    assert np.array_equal(got, ref)
    assert np.array_equal(seen, ref_seen)


def test_batches_equal_one_pass():
    rng = np.random.default_rng(3)
    origins = rng.integers(0, 20, (30, 2))
    counts = rng.integers(1, 15, 30)
    ends = rng.integers(0, 20, (counts.sum(), 2))
    kinds = rng.integers(0, 2, counts.sum()).astype(np.uint8)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    geometry = GridGeometry(0, 0, 1, 20, 20)
    one = new_state(geometry, 0.0)
    cast_logodds(origins, indptr, ends, kinds, logodds=one[0], stamp=one[1], cast=one[2])
    two = new_state(geometry, 0.0)
    for f0, f1 in ((0, 11), (11, 30)):
        e0, e1 = indptr[f0], indptr[f1]
        cast_logodds(origins[f0:f1], indptr[f0:f1 + 1] - e0, ends[e0:e1], kinds[e0:e1], logodds=two[0], stamp=two[1],
                     cast=two[2], frame_offset=f0)
    assert np.array_equal(one[0], two[0])


# -- the beam (cone) model ------------------------------------------------------------------------------


def room_scans(n: int = 6, beams: int = 61) -> LaserScans:
    """A level 2D laser inside a 6 m × 4 m room (walls at x = 0, 6 and y = 0, 4), exact ranges."""
    rng = np.random.default_rng(5)
    xy = np.column_stack([rng.uniform(1.5, 4.5, n), rng.uniform(1.2, 2.8, n)])
    yaw = rng.uniform(-math.pi, math.pi, n)
    angle_min, inc = -math.pi / 2, math.pi / (beams - 1)
    ranges = np.empty((n, beams), np.float32)
    for s in range(n):
        for b in range(beams):
            a = yaw[s] + angle_min + b * inc
            c, d = math.cos(a), math.sin(a)
            t = [(0 - xy[s, 0]) / c if c < 0 else (6 - xy[s, 0]) / c if c > 0 else np.inf,
                 (0 - xy[s, 1]) / d if d < 0 else (4 - xy[s, 1]) / d if d > 0 else np.inf]
            ranges[s, b] = min(t)
    return LaserScans(np.arange(n, dtype=float), np.column_stack([xy, np.zeros(n)]), yaw_rotations(yaw), ranges,
                      angle_min, inc, 0.0, 20.0)


def test_beam_model_matches_its_reference():
    scans = room_scans(n=2, beams=13)
    scans = scans.replace(ranges=scans.ranges.copy())
    scans.ranges[0, 3] = np.inf  # a no return: cleared for clear_range
    geometry = GridGeometry(-0.5, -0.5, 0.25, 28, 20)
    logodds, stamp, _ = new_state(geometry, 0.0)
    scans.ranges[1, 5] = 6.5  # beyond z_max: cleared for clear_range, not a return
    beam_model_logodds(scans, geometry, logodds=logodds, stamp=stamp, z_max=6.0, clear_range=2.0, alpha=0.3, **MODEL)
    yaw = np.arctan2(scans.sensor_rotation[:, 1, 0], scans.sensor_rotation[:, 0, 0])
    bearings = yaw[:, None] + scans.angles()
    hits = scans.ranges < 6.0
    lengths = np.where(hits, scans.ranges, np.minimum(scans.ranges, 2.0)) / geometry.resolution
    xy = (scans.sensor_position[:, :2] - [geometry.origin_x, geometry.origin_y]) / geometry.resolution
    ref, ref_seen = reference_beam_model(xy, bearings, lengths, hits, scans.angle_increment, 0.3 / 2 / 0.25,
                                         geometry.width, geometry.height, **MODEL)
    assert np.allclose(logodds, ref, atol=1e-12)
    assert np.array_equal(stamp >= 0, ref_seen)


def test_ray_and_beam_variants_agree_on_a_room():
    scans = room_scans(n=8, beams=181)
    geometry = GridGeometry(-0.5, -0.5, 0.05, 140, 100)
    maps = {}
    for variant in ("ray", "beam"):
        logodds, seen, _ = map_logodds(scans, geometry, variant=variant, z_max=10.0, alpha=0.1)
        maps[variant] = ternary_from_p_free(probability_from_logodds(logodds, seen), free_thresh=0.75,
                                            occupied_thresh=0.25)
    both = (maps["ray"] != UNKNOWN) & (maps["beam"] != UNKNOWN)
    assert both.sum() > 0.5 * (maps["ray"] != UNKNOWN).sum()
    assert (maps["ray"][both] == maps["beam"][both]).mean() > 0.97
    # the walls are occupied in both and the room's middle is free
    for cells in maps.values():
        assert cells[geometry.cell_of(np.array([[3.0, 2.0]]))[0][::-1].tolist()[0],
                     geometry.cell_of(np.array([[3.0, 2.0]]))[0][0]] == FREE
        assert (cells == OCCUPIED).sum() > 100


# -- 3D points ------------------------------------------------------------------------------------------


def test_cloud_points_by_class():
    points = np.array([[2.0, 0.0, 0.5], [1.0, 1.0, -1.0], [0.0, 3.0, 2.5], [9.0, 0.0, 0.5]])
    cloud = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], points,
                     np.array([OBSTACLE, GROUND, IGNORED, OBSTACLE], np.uint8), np.zeros(4, np.int32),
                     np.arange(4, dtype=np.int32))
    geometry = GridGeometry(-0.5, -0.5, 1.0, 12, 5)
    beams = beams_from_cloud(cloud, geometry, z_max=5.0, clear_range=3.0)
    assert beams.counts == {"hits": 1, "clears": 2, "ground": 1, "skipped": 1}
    assert beams.kind.tolist() == [BEAM_HIT, BEAM_FREE, BEAM_FREE]
    assert beams.end_cells.tolist() == [[2, 0], [1, 1], [3, 0]]  # the far point clears 3 m only
    logodds, seen, _ = map_logodds(cloud, geometry, z_max=5.0, clear_range=3.0, alpha=0.5)
    assert logodds[0, 2] > 0 and logodds[1, 1] < 0  # the ground point's own cell is free
    assert logodds[0, 3] < 0 and not seen[0, 4:].any()


# -- the stage ------------------------------------------------------------------------------------------


CARMEN = "".join(
    f"FLASER 5 {' '.join(['2.0'] * 5)} {x:.2f} 0.0 0.0 {x:.2f} 0.0 0.0 {t}.0 host {t}.0\n"
    for t, x in enumerate([0.0, 0.0, 0.0, 0.0]))  # a robot standing still, 2 m from walls all round


def test_stage_maps_scans_and_exports_for_nav2(tmp_path, nav2):
    log = tmp_path / "line.log"
    log.write_text(CARMEN)
    config = {"output_dir": str(tmp_path / "out"), "cache_dir": str(tmp_path / "cache"), "stages": [
        {"stage": "load.carmen", "params": {"path": str(log), "max_range": 10.0}},
        {"stage": "grid.logodds", "params": {"resolution": 0.1, "l_free": -0.4}},
        {"stage": "post.threshold", "params": {"free_thresh": 0.75, "occupied_thresh": 0.25}},
        {"stage": "export.map_server", "params": {"path": "map.yaml"}}]}
    result = pipeline.run(config)
    ternary = result.last("ternary")
    g = ternary.geometry
    ahead = g.cell_of(np.array([[2.0, 0.0], [1.2, 0.0]]))  # the return 2 m ahead (4 hits); free before
    assert ternary.cells[ahead[0, 1], ahead[0, 0]] == OCCUPIED
    assert ternary.cells[ahead[1, 1], ahead[1, 0]] == FREE
    loaded = nav2.load_map(tmp_path / "out" / "map.yaml")  # Nav2 reads back what the log-odds map says
    assert np.array_equal(loaded.data, ternary.cells)
    assert loaded.origin == (g.origin_x, g.origin_y, 0.0) and loaded.resolution == 0.1
    report = result.records[1].report
    assert report["source"] == "scans" and report["frames"] == 4 and report["fps"] > 0
    # the scans (with their +inf / NaN ranges) and the map come back from the cache unchanged
    again = pipeline.run(config)
    assert [r.status for r in again.records[:3]] == ["cached"] * 3
    assert np.array_equal(again.last("scans").ranges, result.last("scans").ranges, equal_nan=True)
    assert np.array_equal(again.last("ternary").cells, ternary.cells)


def test_threshold_mapping_from_p_occ():
    # p_occ > 0.75 occupied, p_occ < 0.25 free  ==  p_free < 0.25 occupied, p_free >= 0.75 free
    # (p_free is float32: the cut is exact to ~1e-7)
    l = np.array([[math.log(3) + 1e-4, math.log(3) - 1e-4, 0.0, -math.log(3) + 1e-4, -math.log(3) - 1e-4]])
    cells = ternary_from_p_free(probability_from_logodds(l, np.ones_like(l, bool)), free_thresh=0.75,
                                occupied_thresh=0.25)
    assert cells.tolist() == [[OCCUPIED, UNKNOWN, UNKNOWN, UNKNOWN, FREE]]


@pytest.mark.parametrize("params,message", [
    ({"l_free": 0.5}, "need l_free < l0 < l_occ"),
    ({"l_occ": -0.1}, "need l_free < l0 < l_occ"),
    ({"l_min": 0.5, "l0": 0.2, "l_free": -1.0}, "need l_min < l0 < l_max"),
    ({"extent": "fixed", "x_min": 0.0}, "extent 'fixed' needs x_max, y_min, y_max"),
    ({"x_min": 0.0}, "set extent: fixed"),
    ({"alpha": 0.0}, "param 'alpha'"),
    ({"variant": "cone"}, "param 'variant'"),
])
def test_bad_params_are_config_errors(tmp_path, params, message):
    log = tmp_path / "line.log"
    log.write_text(CARMEN)
    config = {"stages": [{"stage": "load.carmen", "params": {"path": str(log)}},
                         {"stage": "grid.logodds", "params": params}]}
    with pytest.raises(ConfigError) as err:
        pipeline.load_config(config)
    assert message in str(err.value) and "stage 2 'grid.logodds'" in str(err.value)


def test_missing_or_wrong_inputs_are_stage_errors(tmp_path):
    log = tmp_path / "line.log"
    log.write_text(CARMEN)
    base = {"output_dir": str(tmp_path / "out"), "cache_dir": str(tmp_path / "cache")}
    with pytest.raises(StageError, match="needs a 'cloud' input"):
        pipeline.run({**base, "stages": [{"stage": "load.carmen", "params": {"path": str(log)}},
                                         {"stage": "grid.logodds", "params": {"source": "cloud"}}]})
    bad = CARMEN.replace("2.0 0.00 0.0 0.0 0.00 0.0 0.0 2.0", "2.0 0.00 0.0 nan 0.00 0.0 0.0 2.0")
    log.write_text(bad)
    with pytest.raises(pipeline.InputFileError, match=r"line.log:3: pose x y theta is not finite"):
        pipeline.run({**base, "stages": [{"stage": "load.carmen", "params": {"path": str(log)}},
                                         {"stage": "grid.logodds"}]})
    ignored = PointMap(np.zeros(1), np.zeros((1, 3)), np.eye(3)[None], np.ones((1, 3)), np.array([IGNORED], np.uint8),
                       np.zeros(1, np.int32), np.zeros(1, np.int32))
    from pipeline.stages.grid import LogOddsParams, run_logodds

    with pytest.raises(ValueError, match="variant 'beam' needs laser scans"):
        run_logodds({"cloud": ignored}, LogOddsParams(variant="beam"))

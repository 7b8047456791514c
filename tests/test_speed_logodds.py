"""Issue 13: the new log-odds kernel (row bands, packed float32 / float64 cells) gives today's map exactly.

Today's kernel is kept as ``stages.grid._logodds_reference``; these tests compare against it on random
frames, on the demo's synthetic scene and on every shared CARMEN log (realdata).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import stages.grid.logodds as logodds_module
from pipeline.runner import run
from stages.grid import cast_logodds, new_state
from stages.grid._logodds_rays import LONG_LINE, SHIFT, fixed_ratio, frame_flags
from stages.grid._logodds_reference import reference_logodds_kernel
from stages.grid.logodds_compact import CompactGrid, cast_logodds_compact, logodds_table
from stages.grid.logodds_state import exact_in_float32
from stages.model import GridGeometry

ROOT = Path(__file__).resolve().parents[1]
CARMEN = ROOT.parent / "shared" / "data" / "carmen"


def reference_cast(origin_cells, indptr, end_cells, end_kind, *, logodds, stamp, cast, frame_offset=0, l_occ=1.0,
                   l_free=-1.0, l0=0.0, half_alpha_cells=1.0, l_min=-2.0, l_max=3.5, threads=None, rows=None):
    """cast_logodds with today's kernel (float64, separate grids)."""
    o, f = reference_logodds_kernel(np.ascontiguousarray(origin_cells, np.int64), np.asarray(indptr, np.int64),
                                    np.ascontiguousarray(end_cells, np.int64).reshape(-1, 2),
                                    np.asarray(end_kind, np.uint8), logodds, stamp, cast, int(frame_offset),
                                    float(l_occ - l0), float(l_free - l0), float(half_alpha_cells), float(l_min),
                                    float(l_max))
    return int(o), int(f)


def random_frames(rng, w, h):
    n_frames = int(rng.integers(1, 12))
    origins = np.column_stack([rng.integers(-3, w + 3, n_frames), rng.integers(-3, h + 3, n_frames)])
    counts = rng.integers(0, 40, n_frames)
    ends = np.column_stack([rng.integers(-4, w + 4, counts.sum()), rng.integers(-4, h + 4, counts.sum())])
    if len(ends) > 6:
        ends[-3:] = ends[:3]  # repeated beams
    kinds = rng.integers(0, 2, len(ends)).astype(np.uint8)
    return origins, np.concatenate([[0], np.cumsum(counts)]), ends, kinds


def run_reference(frames, geometry, half_alpha, model):
    state = new_state(geometry, model["l0"])
    counts = reference_cast(*frames, logodds=state[0], stamp=state[1], cast=state[2], half_alpha_cells=half_alpha,
                            **model)
    return state, counts


@pytest.mark.parametrize("seed", range(6))
def test_new_kernel_equals_the_reference_for_every_layout_and_thread_count(seed):
    rng = np.random.default_rng(seed)
    model = {"l_occ": 0.85, "l_free": -0.4, "l0": 0.1, "l_min": -1.0, "l_max": 1.8}  # not exact in float32
    for _ in range(25):
        w, h = int(rng.integers(3, 45)), int(rng.integers(3, 45))
        geometry = GridGeometry(0.0, 0.0, 1.0, w, h)
        frames = random_frames(rng, w, h)
        half_alpha = float(rng.choice([0.0, 0.3, 0.5, 1.0, 1.5, 2.7]))
        (ref, ref_stamp, _), ref_counts = run_reference(frames, geometry, half_alpha, model)
        for layout in ("separate", "packed64"):
            for threads in (1, 2, 3):
                got, stamp, cast = new_state(geometry, model["l0"], layout=layout)
                counts = cast_logodds(*frames, logodds=got, stamp=stamp, cast=cast, half_alpha_cells=half_alpha,
                                      threads=threads, **model)
                assert np.array_equal(got, ref) and np.array_equal(stamp >= 0, ref_stamp >= 0)
                assert counts == ref_counts


def test_packed32_is_bit_identical_when_the_model_is_exact_in_float32():
    rng = np.random.default_rng(11)
    model = {"l_occ": 1.0, "l_free": -0.5, "l0": 0.25, "l_min": -2.0, "l_max": 3.5}
    assert exact_in_float32(**model)
    for _ in range(40):
        w, h = int(rng.integers(3, 45)), int(rng.integers(3, 45))
        geometry = GridGeometry(0.0, 0.0, 1.0, w, h)
        frames = random_frames(rng, w, h)
        (ref, _, _), _ = run_reference(frames, geometry, 1.0, model)
        got, stamp, cast = new_state(geometry, model["l0"], layout="packed32")
        cast_logodds(*frames, logodds=got, stamp=stamp, cast=cast, half_alpha_cells=1.0, threads=2, **model)
        assert got.dtype == np.float32 and np.array_equal(got.astype(np.float64), ref)


def test_row_bands_tile_to_the_whole_map():
    rng = np.random.default_rng(4)
    geometry = GridGeometry(0.0, 0.0, 1.0, 40, 37)
    frames = random_frames(rng, 40, 37)
    model = {"l_occ": 0.85, "l_free": -0.4, "l0": 0.0, "l_min": -2.0, "l_max": 3.5}
    (ref, _, _), ref_counts = run_reference(frames, geometry, 1.0, model)
    got, stamp, _ = new_state(geometry, 0.0, layout="packed64")
    totals = np.zeros(2, int)
    for lo, hi in ((0, 5), (5, 20), (20, 37)):
        totals += cast_logodds(*frames, logodds=got, stamp=stamp, cast=np.full(geometry.shape, -1, np.int32),
                               half_alpha_cells=1.0, rows=(lo, hi), **model)
    assert np.array_equal(got, ref) and tuple(totals) == ref_counts


COMPACT_MODEL = {"l_occ": 0.85, "l_free": -0.4, "l0": 0.1, "l_min": -1.0, "l_max": 1.8}  # 44 values, not dyadic


def compact_cast(frames, geometry, half_alpha, threads=1, model=COMPACT_MODEL, batches=((0, None),), **kw):
    """Cast ``frames`` into a new compact grid in the given frame ranges (frame offsets); counts summed."""
    grid = CompactGrid(geometry, logodds_table(**model))
    origins, indptr, ends, kinds = frames
    totals = np.zeros(2, int)
    for f0, f1 in batches:
        f1 = len(origins) if f1 is None else f1
        e = slice(indptr[f0], indptr[f1])
        totals += cast_logodds_compact(origins[f0:f1], indptr[f0:f1 + 1] - indptr[f0], ends[e], kinds[e], grid,
                                       frame_offset=f0, half_alpha_cells=half_alpha,
                                       threads=threads, **kw)
    return grid, tuple(totals)


def test_logodds_table_holds_every_reachable_value_and_its_updates():
    values, occ_next, free_next = logodds_table(0.0, 1.0, -1.0, -2.0, 3.5)
    assert sorted(set(values.tolist())) == [x / 2 for x in range(-4, 8)] and values[0] == values[1] == 0.0
    values, occ_next, free_next = logodds_table(**COMPACT_MODEL)
    d_occ, d_free = 0.85 - 0.1, -0.4 - 0.1
    for i, v in enumerate(values):
        assert values[occ_next[i]] == min(max(v + d_occ, -1.0), 1.8)
        assert values[free_next[i]] == min(max(v + d_free, -1.0), 1.8)
    assert len(set(values[1:].tolist())) == len(values) - 1 == 44  # one index per value (index 0: never updated)
    assert logodds_table(0.0, 1.0, -0.4, -2.0, 3.5) is None  # roundings differ by path: too many values


@pytest.mark.parametrize("seed", range(3))
def test_compact_grid_equals_the_reference_for_every_thread_count(seed):
    rng = np.random.default_rng(20 + seed)
    for _ in range(25):
        w, h = int(rng.integers(3, 45)), int(rng.integers(3, 45))
        geometry = GridGeometry(0.0, 0.0, 1.0, w, h)
        frames = random_frames(rng, w, h)
        half_alpha = float(rng.choice([0.0, 0.3, 0.5, 1.0, 1.5, 2.7]))
        (ref, ref_stamp, _), ref_counts = run_reference(frames, geometry, half_alpha, COMPACT_MODEL)
        for threads in (1, 2, 3):
            grid, counts = compact_cast(frames, geometry, half_alpha, threads)
            assert np.array_equal(grid.logodds(), ref) and np.array_equal(grid.observed(), ref_stamp >= 0)
            assert counts == ref_counts


def test_compact_stamps_are_cleared_every_255_frames_and_at_each_call():
    geometry = GridGeometry(0.0, 0.0, 1.0, 6, 2)
    # frame 0 and frame 255 free the same cells; the 254 frames between see nothing: a stamp kept from
    # frame 0 would read as "updated in this frame" at frame 255 (255 stamps) and block its update
    origins = np.zeros((256, 2), np.int64)
    indptr = np.concatenate([[0], np.full(255, 1), [2]])
    frames = (origins, indptr, np.array([[5, 0], [5, 0]]), np.array([1, 1], np.uint8))
    (ref, _, _), ref_counts = run_reference(frames, geometry, 0.0, COMPACT_MODEL)
    assert ref_counts == (0, 12)
    for threads in (1, 2):
        for batches in (((0, None),), ((0, 100), (100, 255), (255, None))):
            grid, counts = compact_cast(frames, geometry, 0.0, threads, batches=batches)
            assert np.array_equal(grid.logodds(), ref) and counts == ref_counts
    # two calls whose frames lie 255 apart (offsets 45 and 300): cleared at the start of the second call
    one = (np.zeros((1, 2), np.int64), np.array([0, 1]), np.array([[5, 0]]), np.array([1], np.uint8))
    grid = CompactGrid(geometry, logodds_table(**COMPACT_MODEL))
    counts = [cast_logodds_compact(*one, grid, frame_offset=offset, half_alpha_cells=0.0) for offset in (45, 300)]
    assert counts == [(0, 6), (0, 6)] and np.allclose(grid.logodds()[0], 0.1 + 2 * (-0.4 - 0.1))


def test_compact_rows_tile_to_the_whole_map():
    rng = np.random.default_rng(5)
    geometry = GridGeometry(0.0, 0.0, 1.0, 40, 37)
    frames = random_frames(rng, 40, 37)
    (ref, _, _), ref_counts = run_reference(frames, geometry, 1.0, COMPACT_MODEL)
    grid = CompactGrid(geometry, logodds_table(**COMPACT_MODEL))
    totals = np.zeros(2, int)
    for lo, hi in ((0, 5), (5, 20), (20, 37)):
        totals += cast_logodds_compact(*frames, grid, half_alpha_cells=1.0, rows=(lo, hi),
                                       cast=np.full(geometry.shape, -1, np.int32))
    assert np.array_equal(grid.logodds(), ref) and tuple(totals) == ref_counts


def reference_flags(indptr, end_cells, end_kind, width, height):
    """The flags of the former per-cell ``cast`` grid (frame tag, kinds traced), in plain Python."""
    cast, flags = {}, []
    for f in range(len(indptr) - 1):
        for e in range(indptr[f], indptr[f + 1]):
            hit, (x, y) = end_kind[e] == 0, end_cells[e]
            if not (0 <= x < width and 0 <= y < height):
                flags.append(3 if hit else 2)
                continue
            tag, bits = cast.get((x, y), (-1, 0))
            bits, out, free_bit = bits if tag == f else 0, 0, 2 if hit else 4
            if hit and not bits & 1:
                out, bits = out | 1, bits | 1
            if not bits & free_bit:
                out, bits = out | 2, bits | free_bit
            cast[(x, y)] = (f, bits)
            flags.append(out)
    return flags


def test_frame_flags_trace_the_first_of_identical_beams_only():
    rng = np.random.default_rng(7)
    for _ in range(40):
        w, h = int(rng.integers(1, 8)), int(rng.integers(1, 8))  # small grids: many repeated end cells
        origins, indptr, ends, kinds = random_frames(rng, w, h)
        assert frame_flags(indptr, ends, kinds, w, h).tolist() == reference_flags(indptr, ends, kinds, w, h)
    # frames of thousands of beams, many repeated, on a large grid (the hash table: probing across
    # collisions) and on a small one (more beams than cells: the per-cell grid)
    indptr = np.array([0, 3000, 3001, 9000])
    ends = rng.integers(-2, 60, (9000, 2))
    kinds = rng.integers(0, 2, 9000).astype(np.uint8)
    for w, h in ((55, 50), (3000, 2000)):
        assert frame_flags(indptr, ends, kinds, w, h).tolist() == reference_flags(indptr, ends, kinds, w, h)


def test_fixed_point_offsets_are_the_bresenham_offsets_below_the_long_line_limit():
    # cell t of a walk has the minor offset (e + 2 ddy t) // (2 ddx), e in [0, 2 ddx) (a clipped start)
    rng = np.random.default_rng(8)
    for ddx in [1, 2, 3, 7, 1000, LONG_LINE - 1, *rng.integers(1, LONG_LINE, 12).tolist()]:
        t = np.unique(np.concatenate([np.arange(min(ddx + 2, 3000)), np.arange(max(0, ddx - 3000), ddx + 2),
                                      rng.integers(0, ddx + 2, 3000)]))
        for ddy in {0, 1, ddx // 2, ddx - 1, ddx, int(rng.integers(0, ddx + 1))}:
            for e in {0, ddx - 1, ddx, 2 * ddx - 1, int(rng.integers(0, 2 * ddx))}:
                pos, inc = fixed_ratio(e, 2 * ddx), fixed_ratio(2 * ddy, 2 * ddx)
                assert np.array_equal((pos + t * inc) >> SHIFT, (e + 2 * ddy * t) // (2 * ddx)), (ddx, ddy, e)


def test_lines_past_the_fixed_point_limit_walk_by_the_error():
    geometry = GridGeometry(0.0, 0.0, 1.0, 9, 7)
    rng = np.random.default_rng(9)
    far = LONG_LINE + 5  # sensors this far outside: the lines are clipped to the grid
    origins = np.array([[-far, 2], [4, far], [-far, -far + 3], [3, 3]])
    ends = np.column_stack([rng.integers(-1, 10, 40), rng.integers(-1, 8, 40)])
    frames = (origins, np.array([0, 10, 20, 30, 40]), ends, rng.integers(0, 2, 40).astype(np.uint8))
    for half_alpha in (0.0, 1.0):
        (ref, _, _), ref_counts = run_reference(frames, geometry, half_alpha, COMPACT_MODEL)
        for threads in (1, 2):
            grid, counts = compact_cast(frames, geometry, half_alpha, threads)
            assert np.array_equal(grid.logodds(), ref) and counts == ref_counts


def test_float32_exactness_rule():
    assert exact_in_float32(0.0, 1.0, -1.0, -2.0, 3.5)
    assert not exact_in_float32(0.0, 0.85, -0.4, -2.0, 3.5)  # the demo's and CARMEN's models: float64 is used
    assert not exact_in_float32(0.0, 1.0, -1.0, -2.0**30, 3.5)  # sums too large for float32's 24 bits


def map_with_reference(monkeypatch, config, overrides=()):
    """Run ``config`` twice, with the new kernel and with today's; return the two RunResults."""
    new = run(config, overrides=overrides, use_cache=False)
    with monkeypatch.context() as m:
        m.setattr(logodds_module, "logodds_table", lambda *model: None)  # no compact grid
        m.setattr(logodds_module, "cast_logodds", reference_cast)
        real_state = logodds_module.new_state
        m.setattr(logodds_module, "new_state", lambda geometry, l0, layout="separate": real_state(geometry, l0))
        old = run(config, overrides=overrides, use_cache=False)
    return new, old


def assert_same_logodds_maps(new, old):
    names = [r.name for r in new.records if r.stage == "grid.logodds"]
    assert names
    for name in names:
        a, b = new[name]["probability"], old[name]["probability"]
        assert np.array_equal(a.p_free, b.p_free, equal_nan=True)
    for record in new.records:
        if record.stage == "post.threshold":
            assert np.array_equal(new[record.name]["ternary"].cells, old[record.name]["ternary"].cells)


@pytest.mark.parametrize("model", [(), ("depth.logodds.l_occ=1.0", "depth.logodds.l_free=-1.0")],
                         ids=["demo model (packed float64)", "default model (compact grid)"])
def test_demo_scene_maps_are_identical(monkeypatch, tmp_path, model):
    new, old = map_with_reference(monkeypatch, str(ROOT / "pipeline" / "demo.yaml"),
                                  (f"output_dir={tmp_path}", *model))
    assert_same_logodds_maps(new, old)


@pytest.mark.realdata
@pytest.mark.skipif(not CARMEN.is_dir(), reason="../shared/data/carmen is absent")
@pytest.mark.parametrize("log", sorted(p.name for p in CARMEN.glob("*.log.gz")) if CARMEN.is_dir() else [])
def test_carmen_maps_are_identical(monkeypatch, tmp_path, log):
    new, old = map_with_reference(monkeypatch, str(ROOT / "configs" / "carmen_intel.yaml"),
                                  (f"load.carmen.path={CARMEN / log}", f"output_dir={tmp_path}"))
    assert_same_logodds_maps(new, old)

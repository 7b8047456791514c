"""Which exact path the counter kernels take, and the memory the buffers use (issue 16).

The Python part of ``stages/grid/_counter_kernels.py`` chooses between paths that give the same counters
(``tests/test_grid.py`` and ``tests/test_speed_counters.py`` check each against the naive reference), so
only the choice itself and the memory it costs can tell a wrong rule. Documented rules pinned here:

- ``cast_frames_parallel``: global counters are cast in row bands of one set of buffers only on more than
  one thread, with at least two rows per thread (``height >= 2 · n_chunks``), and, by default, when there
  are no more rays than grid cells (``row_bands=None``; ``True`` / ``False`` force the scheme). Otherwise
  (local counters always) the frames are split into ``n_chunks`` chunks, each with its own buffers. The
  band kernel writes the int32 counts itself; chunks of global counters are summed serially for one set
  of buffers on one thread, else in parallel on ``max(chunks, threads)`` parts. ``occupied`` is returned
  without a copy when there is no sum to make (one set of buffers).
- ``CounterBuffers``: the layout of the module docstring: uint16 visits with int32 overflow and int32 hits
  per cell and chunk, and a two-number state per chunk (the global counters' spill budget); local
  counters add two bitmaps of ``ceil(W·H / 64)`` words (with their touched-word lists); unused, they are
  one element.

Fast (tiny grids; the kernels load from numba's cache), for the mutation run (docs/mutation.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from stages.grid import _counter_bands
from stages.grid import _counter_kernels as kernels
from stages.grid._counter_kernels import RAY_HIT, RAY_PASS, CounterBuffers, cast_frames_parallel
from tests.test_grid import _kernel_inputs, reference_counters


def _scene(width: int, height: int, n_rays: int):
    # two frames, from the lower-left and the upper-right cell, with rays to the cells in row-major order
    cells = [(i % width, (i // width) % height, RAY_HIT if i % 3 else RAY_PASS) for i in range(n_rays)]
    origins = [(0, 0), (width - 1, height - 1)]
    rays = [cells[: n_rays // 2], cells[n_rays // 2:]]
    return origins, rays


class _Spy:
    """Record the calls of the kernels ``cast_frames_parallel`` and ``CounterBuffers.counters`` call
    from Python, each still run (so the counters stay exact)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.calls: list[tuple[str, tuple]] = []
        for module, name in ((kernels, "_cast_parallel"), (_counter_bands, "cast_bands"),
                             (_counter_bands, "cast_chunks"), (_counter_bands, "totals"),
                             (_counter_bands, "sum_chunks")):
            monkeypatch.setattr(module, name, self._spy(name, getattr(module, name)))
        calls = self.calls

        class Buffers(CounterBuffers):  # records the kind and the chunks of every set of buffers made
            def __init__(self, *args, **kwargs) -> None:
                super().__init__(*args, **kwargs)
                calls.append(("CounterBuffers", (self.local, len(self.visit))))

        monkeypatch.setattr(kernels, "CounterBuffers", Buffers)

    def _spy(self, name, real):
        def spy(*args):
            self.calls.append((name, args))
            return real(*args)
        return spy

    def names(self) -> list[str]:
        return [name for name, _ in self.calls]

    def args(self, name: str) -> tuple:
        return next(args for called, args in self.calls if called == name)


# (width, height, local, n_chunks, rays, row_bands) -> the scheme, the chunks of buffers, how the chunks'
# counts are summed (None: no separate sum; local counters are summed in NumPy, bands write the counts
# themselves; serial: the cells summed; parallel: the parts), and whether occupied is not a copy
CASES = [
    # the default: bands when rays <= cells (16 rays, 16 cells), 2 threads, 2 rows each
    ((4, 4, False, 2, 16, None), ("bands", 1, None, True)),
    ((4, 4, False, 2, 17, None), ("chunks", 2, ("parallel", 2), False)),  # one ray more than cells
    ((4, 4, False, 2, 40, True), ("bands", 1, None, True)),  # forced, though rays > cells
    ((4, 4, False, 2, 4, False), ("chunks", 2, ("parallel", 2), False)),  # forced off
    ((4, 3, False, 2, 4, None), ("chunks", 2, ("parallel", 2), False)),  # 3 rows < 2 per thread
    ((4, 5, False, 2, 4, None), ("bands", 1, None, True)),  # 5 rows >= 2 per thread
    ((3, 6, False, 3, 6, None), ("bands", 1, None, True)),  # 3 threads, 2 rows each
    ((3, 5, False, 3, 6, None), ("chunks", 3, ("parallel", 3), False)),
    ((4, 4, False, 1, 4, None), ("chunks", 1, ("serial", 16), True)),  # one thread: never bands
    ((4, 4, False, 1, 4, True), ("chunks", 1, ("serial", 16), True)),
    ((2, 64, False, 1, 8, None), ("chunks", 1, ("serial", 128), True)),
    ((2, 65, False, 1, 8, None), ("chunks", 1, ("serial", 130), True)),
    ((4, 4, True, 2, 4, None), ("chunks", 2, None, False)),  # local counters: never bands
    ((4, 4, True, 2, 4, True), ("chunks", 2, None, False)),
    ((4, 4, True, 1, 4, None), ("chunks", 1, None, True)),
]


@pytest.mark.parametrize(("case", "expected"), CASES, ids=["-".join(map(str, c)) for c, _ in CASES])
def test_cast_frames_parallel_takes_the_documented_path(monkeypatch: pytest.MonkeyPatch, case, expected) -> None:
    width, height, local, n_chunks, n_rays, row_bands = case
    scheme, chunks, add, not_a_copy = expected
    origins, rays = _scene(width, height, n_rays)
    inputs = _kernel_inputs(origins, rays)
    reference = reference_counters(origins, rays, width, height, local)
    args = (*inputs, width, height, local, n_chunks)
    # once unspied first: every kernel the spied call runs is compiled (or loaded) for these types
    first = cast_frames_parallel(*args, row_bands=row_bands)
    spy = _Spy(monkeypatch)
    visit, occupied = cast_frames_parallel(*args, row_bands=row_bands)
    for counts in (first, (visit, occupied)):
        assert all(np.array_equal(a, b) and a.dtype == np.int32 for a, b in zip(counts, reference, strict=True))
    casts = [name for name in spy.names() if name in ("_cast_parallel", "cast_bands", "cast_chunks")]
    assert casts == (["cast_bands"] if scheme == "bands" else ["_cast_parallel"] if local else ["cast_chunks"])
    cast_args = spy.args(casts[0])
    # one set of buffers of the counters' kind (the bands' global ones without bitmaps), with its chunks
    assert [args for name, args in spy.calls if name == "CounterBuffers"] == [(local, chunks)]
    if scheme == "bands":
        assert len(cast_args[6]) >= 2 and cast_args[6][0] == 0 and cast_args[6][-1] == height  # the bands
        buffer = cast_args[9]  # occupied of the one set of buffers
        assert cast_args[7].shape == (width * height,) and cast_args[10].shape == (len(cast_args[6]) - 1, 2)
    else:
        buffer = cast_args[8]  # occupied, one row per chunk
        assert cast_args[6].shape == (chunks, width * height) and buffer.shape == (chunks, width * height)
    adds = [(name, args) for name, args in spy.calls if name in ("totals", "sum_chunks")]
    if add is None:
        assert adds == []
    elif add[0] == "serial":
        (name, add_args), = adds
        assert name == "totals" and add_args[-3:] == (0, add[1], False)  # all the cells, written, not added
    else:
        (name, add_args), = adds
        assert name == "sum_chunks" and add_args[-1] == add[1]  # parts
    assert np.shares_memory(occupied, buffer) == not_a_copy


def test_buffers_cast_serially_into_local_counters_vote_once_per_frame() -> None:
    # the online mapper's path: CounterBuffers.cast with local buffers; two rays of one frame cross
    # cells 0..3 of a 5 x 1 grid, each cell gets one visit of that frame (global counters: two)
    inputs = _kernel_inputs([(0, 0)], [[(4, 0, RAY_HIT), (3, 0, RAY_HIT)]])
    for local, visit in ((True, [[1, 1, 1, 1, 1]]), (False, [[2, 2, 2, 2, 1]])):
        buffers = CounterBuffers(5, 1, local)
        buffers.cast(*inputs, 0, 1)
        got_visit, got_occupied = buffers.counters()
        assert got_visit.tolist() == visit and got_occupied.tolist() == [[0, 0, 0, 1, 1]]


@pytest.mark.parametrize(("width", "height", "local", "chunks"),
                         [(8, 8, True, 1), (16, 8, True, 2), (5, 3, True, 3), (8, 8, False, 1), (16, 8, False, 2),
                          (5, 3, False, 1)])
def test_counter_buffers_memory_layout(width: int, height: int, local: bool, chunks: int) -> None:
    size = width * height
    words = -(-size // 64) if local else 1  # one bit a cell, only for local counters
    buffers = CounterBuffers(width, height, local, chunks=chunks)
    layout = {name: (getattr(buffers, name).shape, getattr(buffers, name).dtype) for name in
              ("visit", "over", "occupied", "state", "seen", "hit", "seen_touched", "hit_touched")}
    assert layout == {
        "visit": ((chunks, size), np.uint16), "over": ((chunks, size), np.int32),
        "occupied": ((chunks, size), np.int32), "state": ((chunks, 2), np.int64),
        "seen": ((chunks, words), np.uint64), "hit": ((chunks, words), np.uint64),
        "seen_touched": ((chunks, words), np.int64), "hit_touched": ((chunks, words), np.int64)}
    assert (buffers.width, buffers.height, buffers.local) == (width, height, local)
    assert not buffers.seen.any() and not buffers.hit.any()  # the kernels expect clear bitmaps
    # fresh counters: a whole ray budget before the first spill, over not written (totals skip it)
    assert buffers.state.tolist() == [[_counter_bands.BUDGET, 0]] * chunks
    buffers.state[:] = 7
    buffers.clear()
    assert buffers.state.tolist() == [[_counter_bands.BUDGET, 0]] * chunks

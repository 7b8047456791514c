"""CounterBuffers' copy rule (issue 16, the Python part of stages/grid/_counter_kernels.py).

Rule (``CounterBuffers.counters``): the counters are returned as (height, width) int32; by default they are
copies; with ``copy=False`` and one chunk (the default), ``occupied`` is a view of the buffer. Fast, for the
mutation run (docs/mutation.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from stages.grid._counter_kernels import CounterBuffers


@pytest.mark.parametrize("local", [True, False])
def test_counters_are_copies_unless_asked_otherwise(local: bool) -> None:
    visit = [[1, 2, 3], [70000, 0, 5]]  # 70000 > 65535: the uint16 visits' int32 overflow part
    occupied = [[0, 1, 0], [2, 0, 5]]
    buffers = CounterBuffers(3, 2, local)
    buffers.set_counters(np.array(visit), np.array(occupied))
    v, o = buffers.counters()
    assert v.dtype == np.int32 and o.dtype == np.int32 and v.tolist() == visit and o.tolist() == occupied
    v_view, o_view = buffers.counters(copy=False)
    assert np.shares_memory(o_view, buffers.occupied) and not np.shares_memory(o, buffers.occupied)
    buffers.clear()
    assert o.tolist() == occupied and v.tolist() == visit  # the copies keep their values
    assert o_view.tolist() == [[0, 0, 0], [0, 0, 0]]

"""Fewer cyclic collections while a command or a run lasts, and none over the libraries' objects at exit.

Importing pydantic and the declarations (every command), and Open3D, numba and its typing registries (a
run), makes hundreds of thousands of long-lived objects, which Python's default thresholds walk again in
every full collection (two to three of 0.1–0.2 s each during a cold KITTI 00 run) and once more when the
interpreter exits. :func:`fewer_collections` raises the first threshold for as long as it is entered; the
CLI enters it for the command and the runner for each run, so the two nest.
"""

from __future__ import annotations

import _thread  # (not threading: --help would import it for this one lock)
import atexit
import contextlib
import gc
from collections.abc import Iterator

#: the cyclic collector's first threshold while a command or a run lasts (Python's default is 700)
RUN_GC_THRESHOLD = 50_000
_gc_lock = _thread.allocate_lock()
_gc_state: dict = {"runs": 0, "before": None}  # entries going on (threads, nested), the thresholds before them
_freeze_registered = False


@contextlib.contextmanager
def fewer_collections() -> Iterator[None]:
    """Collect the first generation every ``RUN_GC_THRESHOLD`` allocations while inside; skip the exit's collection.

    The earlier thresholds come back when the last of the entries going on (nested, or runs in threads)
    ends. At exit, an ``atexit`` hook freezes what is left, so the final collection does not walk it (the
    memory goes back to the system with the process).
    """
    global _freeze_registered
    with _gc_lock:
        if not _freeze_registered:  # atexit hooks run before the interpreter's final collection
            atexit.register(gc.freeze)
            _freeze_registered = True
        if _gc_state["runs"] == 0:
            before = _gc_state["before"] = gc.get_threshold()
            gc.set_threshold(max(before[0], RUN_GC_THRESHOLD), *before[1:])
        _gc_state["runs"] += 1
    try:
        yield
    finally:
        with _gc_lock:
            _gc_state["runs"] -= 1
            if _gc_state["runs"] == 0:
                gc.set_threshold(*_gc_state["before"])

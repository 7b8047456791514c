"""A memory budget for large allocations: estimate the bytes before allocating, refuse above the limit.

The limit defaults to half the available RAM; a caller (the pipeline runner) sets another one for the
duration of a run with :func:`memory_limit`. A refusal is a :class:`MemoryLimitError`, a plain
``ValueError`` whose one-line message says what would have been allocated and how to avoid it.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from collections.abc import Iterator

import numpy as np

_LIMIT: contextvars.ContextVar[int | None] = contextvars.ContextVar("cloudgrid_memory_limit", default=None)

#: bytes per cell of one thread's counter buffers (uint16 + int32 visits, int32 hits, bitmaps), local counters
COUNTER_BYTES_LOCAL = 12
#: the same without local counters (transposed visit buffers too)
COUNTER_BYTES_GLOBAL = 18
#: bytes per cell of the results and temporaries besides the per-thread buffers
COUNTER_BYTES_SHARED = 20
#: bytes per observation of the ray buffers (cells, kinds, CSR)
OBSERVATION_BYTES = 48
#: bytes per cell of the log-odds kernel state and its results
LOGODDS_BYTES = 40


class MemoryLimitError(ValueError):
    """An allocation would exceed the memory limit."""


def available_memory() -> int:
    """The RAM available now, in bytes: ``MemAvailable`` of ``/proc/meminfo`` (else the physical RAM), or the
    process's address-space limit (``RLIMIT_AS``) when that is lower.

    >>> 0 < available_memory() <= os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    True
    """
    ram = _ram_available()
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):
        return ram
    return ram if soft == resource.RLIM_INFINITY else min(ram, int(soft))


def _ram_available() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def default_memory_limit() -> int:
    """Half the available RAM, in bytes.

    >>> abs(default_memory_limit() - available_memory() // 2) < 2**28  # (MemAvailable moves a little)
    True
    """
    return available_memory() // 2


def current_memory_limit() -> int:
    """The limit in force: the one set by :func:`memory_limit`, else :func:`default_memory_limit`.

    >>> with memory_limit(1000):
    ...     current_memory_limit()
    1000
    """
    limit = _LIMIT.get()
    return default_memory_limit() if limit is None else limit


@contextlib.contextmanager
def memory_limit(max_bytes: int | None) -> Iterator[None]:
    """Set the memory limit (bytes; None: the default) inside the ``with`` block.

    Blocks nest; leaving one restores the limit outside it:

    >>> with memory_limit(2000):
    ...     with memory_limit(500):
    ...         inner = current_memory_limit()
    ...     inner, current_memory_limit()
    (500, 2000)
    """
    token = _LIMIT.set(max_bytes)
    try:
        yield
    finally:
        _LIMIT.reset(token)


def format_bytes(n: float) -> str:
    """A byte count for people.

    >>> format_bytes(3.5 * 2**30)
    '3.5 GB'
    """
    for unit, size in (("TB", 1 << 40), ("GB", 1 << 30), ("MB", 1 << 20), ("kB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def check_memory(n_bytes: float, what: str, hint: str = "") -> None:
    """Raise :class:`MemoryLimitError` when ``n_bytes`` exceeds the limit in force.

    Parameters
    ----------
    n_bytes : float
        The bytes the allocation needs.
    what : str
        What would be allocated (``"a 19000x19000 grid"``).
    hint : str
        What to do instead, appended to the message.

    Examples
    --------
    The limit itself is allowed; one byte more is refused:

    >>> with memory_limit(2048):
    ...     check_memory(2048, "grid")
    ...     check_memory(2049, "grid", "coarsen")
    Traceback (most recent call last):
    ...
    stages.memory.MemoryLimitError: grid needs about 2 kB, over the memory limit 2 kB (max_memory); coarsen
    """
    limit = current_memory_limit()
    if n_bytes > limit:
        raise MemoryLimitError(f"{what} needs about {format_bytes(n_bytes)}, over the memory limit "
                               f"{format_bytes(limit)} (max_memory){'; ' + hint if hint else ''}")


def counter_bytes(cells: int, observations: int, *, threads: int, local: bool) -> int:
    """Bytes the counter model needs on a grid of ``cells`` cells.

    >>> counter_bytes(1000, 0, threads=2, local=True)
    44000
    """
    per_cell = (COUNTER_BYTES_LOCAL if local else COUNTER_BYTES_GLOBAL) * max(1, threads) + COUNTER_BYTES_SHARED
    return int(cells) * per_cell + int(observations) * OBSERVATION_BYTES


def outlier_summary(xy: np.ndarray, *, keep: float = 0.99) -> str:
    """Which points stretch the bounds of ``xy``: how many lie outside the box of the central ``keep``
    share (per axis, widened by a tenth), their share, and the farthest one.

    >>> xy = np.vstack([np.random.default_rng(0).random((999, 2)), [[1900.0, 1900.0]]])
    >>> outlier_summary(xy)
    '1 of 1000 points (0.1%) lie outside x[-0.0942, 1.1] y[-0.0963, 1.09], the farthest at (1.9e+03, 1.9e+03)'
    """
    xy = np.asarray(xy, np.float64)
    finite = np.isfinite(xy).all(axis=1)
    pts = xy[finite]
    if len(pts) == 0:
        return "no finite points"
    lo, hi = np.quantile(pts, (1 - keep) / 2, axis=0), np.quantile(pts, 1 - (1 - keep) / 2, axis=0)
    margin = (hi - lo) * 0.1
    lo, hi = lo - margin, hi + margin
    outside = ~((xy >= lo) & (xy <= hi)).all(axis=1)
    n_out = int(outside.sum())
    centre = np.median(pts, axis=0)
    far = xy[int(np.argmax(np.where(finite, np.abs(np.where(finite[:, None], xy, 0) - centre).max(axis=1),
                                    np.inf)))]
    return (f"{n_out} of {len(xy)} points ({100 * n_out / len(xy):.2g}%) lie outside "
            f"x[{lo[0]:.3g}, {hi[0]:.3g}] y[{lo[1]:.3g}, {hi[1]:.3g}], the farthest at ({far[0]:.3g}, {far[1]:.3g})")

"""Progress for long library functions: an optional callback, so the library draws nothing itself.

A callback is ``progress(done, total, description)``; the framework (or any caller) decides how to show
it. Library functions accept ``progress: ProgressCallback | None = None`` and report through
:func:`tracked`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

#: ``progress(done, total, description)``: ``done`` of ``total`` items of the step ``description``.
ProgressCallback = Callable[[int, int, str], None]


def tracked(iterable: Iterable[T], *, total: int, description: str,
            progress: ProgressCallback | None) -> Iterator[T]:
    """Yield from ``iterable``, telling ``progress`` (when given) after each item.

    >>> seen = []
    >>> list(tracked("ab", total=2, description="x", progress=lambda d, t, s: seen.append((d, t))))
    ['a', 'b']
    >>> seen
    [(0, 2), (1, 2), (2, 2)]
    """
    if progress is None:
        yield from iterable
        return
    progress(0, total, description)
    for done, item in enumerate(iterable, 1):
        yield item
        progress(done, total, description)

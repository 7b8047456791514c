"""Progress bars for long stages (rich), shown only on an interactive terminal unless forced."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_enabled: bool | None = None  # None: decide from the terminal


def set_progress(enabled: bool | None) -> None:
    """Force progress bars on (True) or off (False); None shows them when stderr is a terminal."""
    global _enabled
    _enabled = enabled


def progress_enabled() -> bool:
    if _enabled is not None:
        return _enabled
    if os.environ.get("CLOUDGRID_PROGRESS") in ("0", "1"):
        return os.environ["CLOUDGRID_PROGRESS"] == "1"
    return sys.stderr.isatty()


def track(iterable: Iterable[T], *, total: int | None = None, description: str = "",
          enabled: bool = True) -> Iterator[T]:
    """Iterate over ``iterable``, drawing a progress bar on stderr when progress is enabled."""
    if not (enabled and progress_enabled()):
        yield from iterable
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    columns = (TextColumn("  {task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(description, total=total)
        for item in iterable:
            yield item
            bar.advance(task)


class _Bars:
    """A ``progress(done, total, description)`` callback drawing one rich bar per description."""

    def __init__(self) -> None:
        self._progress = None
        self._tasks: dict[str, int] = {}

    def __call__(self, done: int, total: int, description: str) -> None:
        if self._progress is None:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            columns = (TextColumn("  {task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
            self._progress = Progress(*columns, console=Console(stderr=True), transient=True)
            self._progress.start()
        if description not in self._tasks:
            self._tasks[description] = self._progress.add_task(description, total=total)
        self._progress.update(self._tasks[description], completed=done, total=total)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


@contextlib.contextmanager
def progress_callback(enabled: bool = True) -> Iterator[Callable[[int, int, str], None] | None]:
    """The callback to hand a library function's ``progress=`` argument: bars on stderr while the block
    runs when progress is enabled, else None (the library then reports nothing)."""
    if not (enabled and progress_enabled()):
        yield None
        return
    bars = _Bars()
    try:
        yield bars
    finally:
        bars.close()

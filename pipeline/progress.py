"""Progress bars for long stages (rich), shown only on an interactive terminal unless forced."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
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

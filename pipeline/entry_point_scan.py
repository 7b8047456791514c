"""Whether an installed distribution may declare an entry-point group, found without ``importlib.metadata``.

pydantic looks for its plug-ins (the ``pydantic`` entry-point group) when it builds its first model:
``importlib.metadata`` and the ``email`` package it imports, then every distribution's metadata. On this
project's venv that is 50–70 ms of ``cloudgrid validate``'s start-up, to find none. The CLI looks first, as
``importlib.metadata`` would, at each ``*.dist-info`` / ``*.egg-info`` folder on ``sys.path``: when no
``entry_points.txt`` names the group, it sets pydantic's documented switch ``PYDANTIC_DISABLE_PLUGINS``
for the command, which then builds its models exactly as it would have (with no plug-in). Anything this
cannot look into (a zip or an egg on the path, a finder of distributions other than the standard one)
counts as a possible plug-in, and pydantic searches as usual; so does a user who set the variable.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

#: the finders on ``sys.meta_path`` whose distributions are the ``*.dist-info`` / ``*.egg-info`` folders on
#: ``sys.path`` (the standard one, and the importlib_metadata backport reading the same folders)
PATH_DISTRIBUTION_FINDERS = ("_frozen_importlib_external", "importlib._bootstrap_external", "importlib_metadata")
#: pydantic's switch (https://docs.pydantic.dev/latest/concepts/plugins/#how-to-use-plugins)
PYDANTIC_DISABLE_PLUGINS = "PYDANTIC_DISABLE_PLUGINS"


def may_declare(group: str) -> bool:
    """False only when no distribution on ``sys.path`` can declare an entry point of ``group``."""
    for finder in sys.meta_path:
        if hasattr(finder, "find_distributions") and finder.__module__ not in PATH_DISTRIBUTION_FINDERS:
            return True
    needle = group.encode()
    for entry in sys.path:
        folder = entry or "."
        if os.path.isfile(folder) or folder.lower().endswith(".egg"):
            return True  # a zip or an egg: read by importlib.metadata in ways not copied here
        try:
            names = os.listdir(folder)
        except OSError:
            continue
        for name in names:
            if name.lower().endswith((".dist-info", ".egg-info")):
                try:
                    with open(os.path.join(folder, name, "entry_points.txt"), "rb") as fh:
                        if needle in fh.read():
                            return True
                except OSError:  # no entry points (or an egg-info file, which has none)
                    continue
    return False


@contextlib.contextmanager
def pydantic_plugin_search_skipped_when_none() -> Iterator[bool]:
    """Inside: ``PYDANTIC_DISABLE_PLUGINS=__all__`` when no distribution may declare a ``pydantic`` entry
    point and the variable is unset (yields whether it set it); the environment is restored on exit."""
    if PYDANTIC_DISABLE_PLUGINS in os.environ or may_declare("pydantic"):
        yield False
        return
    os.environ[PYDANTIC_DISABLE_PLUGINS] = "__all__"
    try:
        yield True
    finally:
        os.environ.pop(PYDANTIC_DISABLE_PLUGINS, None)

"""Open3D without its Plotly viewer at import: ``import open3d`` runs ``open3d.visualization``, which
imports ``draw_plotly`` and with it Dash and Plotly (about a third of Open3D's import time). cloudgrid
draws nothing with them, so :func:`defer_open3d_plotly` puts a stand-in for that one module in
``sys.modules`` before Open3D is imported: its three functions import the real module when first called,
and any other name it is asked for loads the real module at once. Nothing of Open3D's algorithms changes;
only the import of a viewer no stage uses is deferred.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

MODULE = "open3d.visualization.draw_plotly"
#: the names ``open3d.visualization`` imports from it (Open3D 0.17 to 0.20)
FUNCTIONS = ("get_plotly_fig", "draw_plotly", "draw_plotly_server")


def _real() -> types.ModuleType:
    """The real ``draw_plotly`` module (imports Plotly and Dash), in place of the stand-in."""
    module = sys.modules.get(MODULE)
    if isinstance(module, _StandIn):
        parent = sys.modules.get("open3d.visualization")
        # what ``from .draw_plotly import ...`` bound there (importing the submodule rebinds ``draw_plotly``)
        bound = [n for n in FUNCTIONS if getattr(parent, n, None) is getattr(_StandIn, n)] if parent else []
        del sys.modules[MODULE]
        module = importlib.import_module(MODULE)
        for name in bound:
            setattr(parent, name, getattr(module, name))
    return module


def _forward(name: str):
    def call(*args: Any, **kwargs: Any) -> Any:
        return getattr(_real(), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f"Open3D's ``{name}`` (its module, with Plotly and Dash, is imported on this first call)."
    return call


class _StandIn(types.ModuleType):
    """``open3d.visualization.draw_plotly`` until one of its functions is called."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(_real(), name)  # a name we do not know: the real module, now


for _name in FUNCTIONS:
    setattr(_StandIn, _name, staticmethod(_forward(_name)))


def defer_open3d_plotly() -> bool:
    """Install the stand-in unless Open3D is imported already (then it is too late, and harmless).

    Returns whether it was installed. ``CLOUDGRID_OPEN3D_PLOTLY=1`` in the environment turns it off.
    """
    import os

    if os.environ.get("CLOUDGRID_OPEN3D_PLOTLY") == "1" or "open3d" in sys.modules or MODULE in sys.modules:
        return False
    sys.modules[MODULE] = _StandIn(MODULE)
    return True

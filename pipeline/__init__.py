"""cloudgrid's pipeline: config, validation, stage registry, runner, cache and CLI.

>>> import pipeline
>>> result = pipeline.run("configs/kitti00.yaml")            # doctest: +SKIP
>>> result.last("ternary").cells.shape                       # doctest: +SKIP
"""

# numba's on-disk cache of the compiled kernels is the user's cache folder (survives a reinstall), unless
# NUMBA_CACHE_DIR is set: stages.grid sets that default before any kernel module is imported

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .errors import CloudgridError, ConfigError, InputFileError, StageError
from .open3d_plotly import defer_open3d_plotly

if TYPE_CHECKING:
    from .config import load_config
    from .runner import RunResult, run

defer_open3d_plotly()  # a stage that imports Open3D does not import its Plotly/Dash viewer with it

__all__ = ["CloudgridError", "ConfigError", "InputFileError", "RunResult", "StageError", "load_config", "run"]
__version__ = "0.1.0"

#: imported on first use, so that ``cloudgrid --help`` and ``stages`` load neither pydantic nor the runner
_LAZY = {"load_config": "config", "run": "runner", "RunResult": "runner"}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})

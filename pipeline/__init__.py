"""cloudgrid's pipeline: config, validation, stage registry, runner, cache and CLI.

>>> import pipeline
>>> result = pipeline.run("configs/kitti00.yaml")            # doctest: +SKIP
>>> result.last("ternary").cells.shape                       # doctest: +SKIP
"""

import os as _os

# numba's on-disk cache of compiled kernels: in the user's cache folder (survives a reinstall, unlike the
# default __pycache__ next to the installed sources), unless NUMBA_CACHE_DIR is set; it takes effect when
# numba is imported after this, which every entry point (CLI, pipeline.run) does
if "NUMBA_CACHE_DIR" not in _os.environ:
    _os.environ["NUMBA_CACHE_DIR"] = _os.path.join(
        _os.environ.get("XDG_CACHE_HOME") or _os.path.join(_os.path.expanduser("~"), ".cache"), "cloudgrid", "numba")

from .config import load_config
from .errors import CloudgridError, ConfigError, InputFileError, StageError
from .runner import RunResult, run

__all__ = ["CloudgridError", "ConfigError", "InputFileError", "RunResult", "StageError", "load_config", "run"]
__version__ = "0.1.0"

"""cloudgrid's pipeline: config, validation, stage registry, runner, cache and CLI.

>>> import pipeline
>>> result = pipeline.run("configs/kitti00.yaml")            # doctest: +SKIP
>>> result.last("ternary").cells.shape                       # doctest: +SKIP
"""

# numba's on-disk cache of the compiled kernels is the user's cache folder (survives a reinstall), unless
# NUMBA_CACHE_DIR is set: stages.grid sets that default before any kernel module is imported

from .config import load_config
from .errors import CloudgridError, ConfigError, InputFileError, StageError
from .runner import RunResult, run

__all__ = ["CloudgridError", "ConfigError", "InputFileError", "RunResult", "StageError", "load_config", "run"]
__version__ = "0.1.0"

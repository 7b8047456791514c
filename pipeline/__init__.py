"""cloudgrid's pipeline: config, validation, stage registry, runner, cache and CLI.

>>> import pipeline
>>> result = pipeline.run("configs/kitti00.yaml")            # doctest: +SKIP
>>> result.last("ternary").cells.shape                       # doctest: +SKIP
"""

# numba's on-disk cache of the compiled kernels is the user's cache folder (survives a reinstall), unless
# NUMBA_CACHE_DIR is set: stages.grid sets that default before any kernel module is imported

from .config import load_config
from .errors import CloudgridError, ConfigError, InputFileError, StageError
from .open3d_plotly import defer_open3d_plotly
from .runner import RunResult, run

defer_open3d_plotly()  # a stage that imports Open3D does not import its Plotly/Dash viewer with it

__all__ = ["CloudgridError", "ConfigError", "InputFileError", "RunResult", "StageError", "load_config", "run"]
__version__ = "0.1.0"

"""The log-odds kernel under the names the C yardstick imports (``../shared/bench/vs_project.py``:
``from stages.logodds import cast_logodds, new_state``). The kernel lives in :mod:`stages.grid`.
"""

from stages.grid.logodds import cast_logodds
from stages.grid.logodds_state import new_state

__all__ = ["cast_logodds", "new_state"]

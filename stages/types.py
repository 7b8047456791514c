"""The grid's geometry under the name the C yardstick imports (``../shared/bench/vs_project.py``:
``from stages.types import GridGeometry``). The data model lives in :mod:`stages.model`.
"""

from stages.model import GridGeometry

__all__ = ["GridGeometry"]

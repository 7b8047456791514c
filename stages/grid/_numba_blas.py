"""numba's first kernel load without ``import scipy.linalg``: SciPy's BLAS table module, loaded on its own.

When numba first loads a kernel (compiled or from its on-disk cache) it sets up its typing registries, and
one of them (``numba.np.arraymath``, at import) checks that a BLAS exists with
``import scipy.linalg.cython_blas``. That statement runs the package ``scipy.linalg`` first: about 0.25 s
of a cold KITTI 00 run (SciPy's array-API layer, its docstring parser), although no kernel here calls
BLAS (none uses ``np.dot``, ``@`` or ``np.linalg``). The extension module itself loads in about 10 ms.
:func:`preload_blas_table` loads just that extension under its own name, so numba's check (and numba's
BLAS linking, should a kernel ever need it: numba only imports the module and reads its C function table)
find it in ``sys.modules``. ``scipy.linalg`` itself stays importable as usual.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
import sysconfig

NAME = "scipy.linalg.cython_blas"


def preload_blas_table() -> bool:
    """Load ``scipy.linalg.cython_blas`` without its package, unless either is imported already.

    Returns
    -------
    bool
        Whether it was loaded now. Anything unexpected (no SciPy, another layout) leaves the import to
        numba, as before.
    """
    if NAME in sys.modules or "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        return False
    try:
        scipy = importlib.util.find_spec("scipy")
        if scipy is None or scipy.origin is None:
            return False
        suffix = sysconfig.get_config_var("EXT_SUFFIX")
        path = os.path.join(os.path.dirname(scipy.origin), "linalg", "cython_blas" + suffix)
        if not os.path.isfile(path):
            return False
        loader = importlib.machinery.ExtensionFileLoader(NAME, path)
        spec = importlib.util.spec_from_file_location(NAME, path, loader=loader)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except Exception:
        return False
    if not hasattr(module, "__pyx_capi__"):
        return False
    sys.modules[NAME] = module
    return True

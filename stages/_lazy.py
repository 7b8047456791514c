"""One lazy name table for the packages whose modules pull heavy libraries (numba, cv2, Open3D).

A package lists ``module → public names``; :func:`lazy_names` gives it ``__all__``, a module
``__getattr__`` that imports a name's module on first use (then keeps the name as a plain attribute), and
``__dir__``. ``from stages.grid import cast_counters`` works as before, but ``import stages.grid`` costs
nothing until a name is asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_names(package: str, modules: dict[str, tuple[str, ...]], namespace: dict[str, Any], *,
               extra: tuple[str, ...] = ()) -> tuple[list[str], Callable[[str], Any], Callable[[], list[str]]]:
    """``__all__``, ``__getattr__`` and ``__dir__`` for ``package``'s lazy name table.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    modules : dict
        Submodule name → the public names it defines.
    namespace : dict
        The package's ``globals()`` (a name, once imported, is stored there).
    extra : tuple of str
        Public names the package defines itself.

    Returns
    -------
    all_names : list of str
    getattr_ : callable
    dir_ : callable

    Examples
    --------
    >>> ns = {}
    >>> names, get, _ = lazy_names("stages", {"errors": ("InputFileError",)}, ns)
    >>> names, get("InputFileError").__name__, "InputFileError" in ns
    (['InputFileError'], 'InputFileError', True)
    """
    home = {name: module for module, names in modules.items() for name in names}
    all_names = sorted([*home, *extra])

    def getattr_(name: str) -> Any:
        if name not in home:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{home[name]}", package), name)
        namespace[name] = value  # once imported, a plain attribute
        return value

    def dir_() -> list[str]:
        return sorted({*namespace, *all_names})

    return all_names, getattr_, dir_

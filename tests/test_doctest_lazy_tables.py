"""The lazy name tables of ``stages.io``, ``stages.eval`` and ``stages.grid`` (``stages/_lazy.py``) name
only what their modules define: a name listed under the wrong module (as ``Poser`` and
``default_fixed_frame`` were, under ``ros_tf``) would raise on first use, never at import."""

from __future__ import annotations

import importlib

import pytest


@pytest.mark.parametrize("package", ["stages.io", "stages.eval", "stages.grid"])
def test_every_listed_name_resolves_to_its_module(package: str) -> None:
    pkg = importlib.import_module(package)
    missing = []
    for name in pkg.__all__:
        try:
            getattr(pkg, name)
        except (AttributeError, ImportError) as exc:
            missing.append(f"{name}: {exc}")
    assert missing == []

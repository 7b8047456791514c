"""The stage reference, generated ahead: ``cloudgrid stages`` prints it from ``stage_catalogue.json``.

Building the reference imports every declaration module and pydantic (about half a second); printing it
from the catalogue shipped beside this module needs neither. The catalogue is used only when it is
current and complete:

- its ``fingerprint`` matches the sources it was made from (the declarations, the params kinds, the
  registry and the reference's layout), so an edited declaration is listed live until the catalogue is
  made again;
- no installed distribution may declare ``cloudgrid.stages`` entry points (plug-ins, docs/plugins.md):
  their stages are only known by importing them, so then the reference is built live.

``tests/test_startup_catalogue.py`` fails when the catalogue differs from the live reference. Make it
again with::

    python -m pipeline.stage_catalogue
"""

from __future__ import annotations

import json
import os
import sys
import zlib
from pathlib import Path

from .suggest import did_you_mean

ROOT = Path(__file__).resolve().parent
CATALOGUE = ROOT / "stage_catalogue.json"
#: the modules the reference is made from, relative to ``pipeline/`` (a folder: its ``*.py``, recursively)
SOURCES = ("params.py", "registry.py", "stage_docs.py", "stages")
ENTRY_POINT_GROUP = "cloudgrid.stages"  # (as pipeline.registry.ENTRY_POINT_GROUP, which imports pydantic)


def sources_fingerprint() -> str:
    """CRC-32 of the names and contents of :data:`SOURCES`: changes when any of them does."""
    files = []
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            files += [Path(d, f) for d, _, names in os.walk(path) for f in names if f.endswith(".py")]
        else:
            files.append(path)
    crc = 0
    for path in sorted(files):
        crc = zlib.crc32(path.relative_to(ROOT).as_posix().encode() + b"\0" + path.read_bytes() + b"\0", crc)
    return f"{crc:08x}"


def plugins_may_be_installed() -> bool:
    """True unless no distribution on ``sys.path`` can declare a ``cloudgrid.stages`` entry point.

    What ``importlib.metadata`` would read, looked at cheaply
    (:func:`~pipeline.entry_point_scan.may_declare`: each ``*.dist-info`` / ``*.egg-info`` folder's
    ``entry_points.txt`` that names the group). Anything that does not look into (a zip or an egg on the
    path, a finder of distributions other than the standard one) counts as a possible plug-in.
    """
    from .entry_point_scan import may_declare

    return may_declare(ENTRY_POINT_GROUP)


def build_catalogue() -> dict:
    """The reference, built live from the registry (built-in stages only)."""
    from .registry import registered_stages
    from .stage_docs import markdown_reference, text_reference

    stages = registered_stages()
    foreign = [n for n, spec in stages.items() if not spec.module.startswith("pipeline.stages.")]
    if foreign:
        raise RuntimeError(f"plug-in stages are registered ({', '.join(foreign)}): the catalogue lists the "
                           "built-in stages only; make it without the plug-ins installed")
    return {"fingerprint": sources_fingerprint(), "names": list(stages), "text": text_reference(),
            "modules": {name: spec.module for name, spec in stages.items()},
            "stage_text": {name: text_reference(name) for name in stages}, "markdown": markdown_reference()}


def load_catalogue() -> dict | None:
    """The shipped catalogue if it is current and no plug-in may add stages; None otherwise."""
    if plugins_may_be_installed():
        return None
    try:
        catalogue = json.loads(CATALOGUE.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(catalogue, dict) or catalogue.get("fingerprint") != sources_fingerprint():
        return None
    return catalogue


def reference(name: str | None = None, *, markdown: bool = False) -> tuple[str | None, str]:
    """``(text, "")`` of ``cloudgrid stages [NAME] [--markdown]``, or ``(None, error)`` for an unknown
    stage: from the catalogue when it can serve, else built live."""
    catalogue = load_catalogue()
    if catalogue is None:
        from .registry import registered_stages
        from .stage_docs import markdown_reference, text_reference

        names = list(registered_stages())
        if name is not None and name not in names:
            return None, f"unknown stage {name!r}{did_you_mean(name, names)}"
        return (markdown_reference() if markdown else text_reference(name)), ""
    names = catalogue["names"]
    if name is not None and name not in names:
        return None, f"unknown stage {name!r}{did_you_mean(name, names)}"
    if markdown:
        return catalogue["markdown"], ""
    return (catalogue["text"] if name is None else catalogue["stage_text"][name]), ""


def main() -> int:
    """Write :data:`CATALOGUE` from the live registry."""
    CATALOGUE.write_text(json.dumps(build_catalogue(), indent=0, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {CATALOGUE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

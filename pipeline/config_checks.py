"""Checks of a config's run settings and file paths: ``max_memory``, ``allow_outside_output``,
``description``, the output folder, and that outputs stay inside it and never overwrite an input.

Each check reports through ``problem(path, message)`` (the config validation's collector), so every
problem is one line naming the file and line.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .registry import StageParams, did_you_mean, path_role

Problem = Callable[[tuple, str], None]

_SIZE = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([kmgt]?)(i?b)?\s*", re.I)
_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


def parse_memory_size(value: Any) -> int:
    """Bytes of a memory size: an integer (bytes) or a string such as ``"4GB"``, ``"512 MiB"``, ``"2g"``.

    >>> parse_memory_size("1.5 GB")
    1610612736
    """
    if isinstance(value, bool):
        raise ValueError(f"expected a size such as 4GB or a number of bytes (got {value!r})")
    if isinstance(value, int | float):
        if not value > 0 or value != value or value == float("inf"):
            raise ValueError(f"must be > 0 bytes (got {value!r})")
        size = int(value)  # 0.5 is 0 bytes: refused below, as "0.1" is
    else:
        match = _SIZE.fullmatch(value) if isinstance(value, str) else None
        if match is None:
            raise ValueError(f"expected a size such as 4GB or a number of bytes (got {value!r})")
        size = int(float(match.group(1)) * _UNITS[match.group(2).lower()])
    if size <= 0:
        raise ValueError(f"must be > 0 bytes (got {value!r})")
    return size


def run_settings(problem: Problem, data: dict) -> tuple[int | None, bool, str]:
    """``(max_memory, allow_outside_output, description)`` of a raw config, checked."""
    max_memory = None
    if data.get("max_memory") is not None:
        try:
            max_memory = parse_memory_size(data["max_memory"])
        except ValueError as exc:
            problem(("max_memory",), f"'max_memory': {exc}")
    allow = data.get("allow_outside_output", False)
    if not isinstance(allow, bool):
        problem(("allow_outside_output",), f"'allow_outside_output' must be true or false (got {allow!r})")
        allow = False
    description = data.get("description", "")
    if not isinstance(description, str):
        problem(("description",), f"'description' must be a string (got {type(description).__name__})")
        description = ""
    return max_memory, allow, description


def check_output_dir(problem: Problem, out_dir: Path) -> None:
    """The output folder is a folder, or can become one (no file in its way)."""
    for parent in (out_dir, *out_dir.parents):
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                what = "is" if parent == out_dir else f"is inside {parent}, which is"
                problem(("output_dir",), f"'output_dir' {out_dir} {what} a file, not a folder")
            return


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


def check_output_paths(problem: Problem, stages: Sequence[Any], out_dir: Path, allow_outside: bool) -> None:
    """Every output path resolves inside ``out_dir`` (unless ``allow_outside``) and none is a file the run
    reads (an input path of any stage)."""
    real_out = Path(os.path.realpath(out_dir))
    inputs: dict[str, str] = {}
    for sc in stages:
        model = type(sc.params)
        for fname in model.model_fields:
            value = getattr(sc.params, fname)
            if value is not None and path_role(model, fname) in ("input", "input_location"):
                inputs.setdefault(os.path.realpath(value), f"stage '{sc.name}' param '{fname}'")
    for sc in stages:
        model = type(sc.params)
        for fname in model.model_fields:
            value = getattr(sc.params, fname)
            if value is None or path_role(model, fname) != "output":
                continue
            at = ("stages", sc.index, "params", fname)
            real = os.path.realpath(value)
            if not allow_outside and not _inside(Path(real), real_out):
                problem(at, f"stage '{sc.name}': param '{fname}': output {value} is outside output_dir "
                            f"{out_dir} (set 'allow_outside_output: true' to allow it)")
            elif real in inputs:
                problem(at, f"stage '{sc.name}': param '{fname}': output {value} would overwrite a file the run "
                            f"reads ({inputs[real]})")


def format_pydantic_error(err: dict, model: type[StageParams]) -> tuple[str | None, str]:
    """(field, message) for one pydantic error, in our words."""
    loc = [str(p) for p in err.get("loc", ())]
    fieldname = loc[0] if loc else None
    kind = err.get("type", "")
    value = err.get("input")
    if kind == "extra_forbidden":
        renamed = model.renamed_params.get(fieldname or "")
        if renamed is not None and renamed in model.model_fields:
            return fieldname, f"unknown param {fieldname!r}: it was renamed to {renamed!r}"
        return fieldname, f"unknown param {fieldname!r}{did_you_mean(fieldname, model.model_fields)}"
    if kind == "missing":
        return fieldname, "required param is missing"
    msg = err.get("msg", "invalid value")
    msg = msg.removeprefix("Value error, ")
    if fieldname is None:
        return None, msg
    annotation = model.model_fields[fieldname].annotation if fieldname in model.model_fields else None
    type_name = getattr(annotation, "__name__", None) or str(annotation).replace("typing.", "")
    if kind in ("literal_error", "enum"):  # the message already lists the options
        return fieldname, f"{msg[0].lower()}{msg[1:]} (got {value!r})"
    if kind.endswith("_type"):
        return fieldname, f"{msg[0].lower()}{msg[1:]} (got {value!r}; expected {type_name})"
    return fieldname, f"{msg[0].lower()}{msg[1:]} (got {value!r})"


def check_finite(problem: Problem, i: int, params: StageParams, prefix: str) -> None:
    """No param is NaN or infinite: every numeric param of every stage is a finite quantity."""
    for fname in type(params).model_fields:
        value = getattr(params, fname)
        values = value if isinstance(value, tuple | list) else (value,)
        if any(isinstance(x, float) and not math.isfinite(x) for x in values):
            problem(("stages", i, "params", fname), f"{prefix}: param '{fname}': must be a finite number "
                                                      f"(got {value!r})")


def check_input_files(problem: Problem, i: int, params: StageParams, prefix: str) -> None:
    model = type(params)
    for fname in model.model_fields:
        value = getattr(params, fname)
        role = path_role(model, fname)
        if role == "input" and value is not None and not Path(value).is_file():
            problem(("stages", i, "params", fname), f"{prefix}: param '{fname}': input file not found: {value}")
        elif role == "input_location" and value is not None and not Path(value).exists():
            problem(("stages", i, "params", fname), f"{prefix}: param '{fname}': input file or folder not "
                                                      f"found: {value}")

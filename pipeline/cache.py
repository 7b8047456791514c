"""A content-addressed cache of stage outputs.

Key = SHA-256 of sorted JSON of the stage name, its version, its own params (input files by the
SHA-256 of their content, not their path) and the keys of its inputs. An entry is an ``.npz`` of the
output arrays (no pickle) plus a ``.json`` sidecar saying what the key was made of and the SHA-256 of
the ``.npz``; both are written atomically. An entry whose hash does not match, or that cannot be read,
is reported and recomputed, never crashed on.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import os
import shutil
import time
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from stages.io.files import atomic_path, atomic_write_text

from .registry import StageParams, StageSpec, path_role

FORMAT = 2
_ALLOWED_MODULES = ("stages.model",)  # artifact classes the cache may rebuild


def default_cache_dir() -> Path:
    """``$CLOUDGRID_CACHE_DIR``, else ``$XDG_CACHE_HOME/cloudgrid``, else ``~/.cache/cloudgrid``."""
    if os.environ.get("CLOUDGRID_CACHE_DIR"):
        return Path(os.environ["CLOUDGRID_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cloudgrid"


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's content (always read: a size+mtime memo would miss same-size edits)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fingerprint(path: str | Path) -> dict:
    """What a data file or folder contributes to a cache key: a file by its content, a folder by its
    listing (the one place cloudgrid hashes input data)."""
    if os.path.isdir(path):
        return {"listing": folder_listing(path)}
    return {"sha256": file_sha256(path)}


def folder_listing(path: str | Path) -> str:
    """SHA-256 of a folder's file names and sizes (recursively): what is there, cheaply. Stages that read
    the files' content key it themselves (``load.rgbd`` hashes every frame it reads)."""
    digest = hashlib.sha256()
    root = Path(path)
    for p in sorted(root.rglob("*")):
        if p.is_file():
            digest.update(f"{p.relative_to(root).as_posix()}\0{p.stat().st_size}\n".encode())
    return digest.hexdigest()


def key_material(spec: StageSpec, params: StageParams, input_keys: dict[str, str]) -> dict:
    """What a stage's cache key is made of (stored in the sidecar, so a miss can be explained)."""
    dumped = params.model_dump(mode="json")
    for name in type(params).model_fields:
        role = path_role(type(params), name)
        value = getattr(params, name)
        if role in ("input", "input_location") and value is not None:
            dumped[name] = fingerprint(value)
        elif role == "output":
            dumped.pop(name)  # where a result is written does not change it
    material = {"format": FORMAT, "stage": spec.name, "version": spec.version, "params": dumped,
                "inputs": dict(sorted(input_keys.items()))}
    if spec.reads is not None:  # the files the stage reads beyond its path params, in the order it reads them
        material["reads"] = [[os.path.basename(p), fingerprint(p)] for p in spec.reads(params)]
    return material


def stage_key(material: dict) -> str:
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode("utf-8")).hexdigest()


# -- artifacts ⇄ arrays --------------------------------------------------------------------------


def _flatten(obj: Any, prefix: str, arrays: dict, meta: dict) -> None:
    if dataclasses.is_dataclass(obj):
        cls = type(obj)
        meta[prefix] = {"__class__": f"{cls.__module__}.{cls.__qualname__}"}
        for f in dataclasses.fields(obj):
            _flatten(getattr(obj, f.name), f"{prefix}.{f.name}", arrays, meta)
    elif isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError(f"cannot cache object array {prefix}")
        arrays[prefix] = obj
    else:
        json.dumps(obj)  # scalars, strings, lists, dicts of those
        meta[prefix] = {"__value__": obj}


def _rebuild(prefix: str, arrays: dict, meta: dict) -> Any:
    if prefix in arrays:
        return arrays[prefix]
    entry = meta[prefix]
    if "__value__" in entry:
        return entry["__value__"]
    module_name, _, qualname = entry["__class__"].rpartition(".")
    if module_name not in _ALLOWED_MODULES:
        raise ValueError(f"refusing to rebuild class {entry['__class__']}")
    cls = getattr(importlib.import_module(module_name), qualname)
    kwargs = {f.name: _rebuild(f"{prefix}.{f.name}", arrays, meta) for f in dataclasses.fields(cls)}
    return cls(**kwargs)


class Cache:
    """Stage outputs on disk under ``root/<stage name>/<key>.{npz,json}``.

    With ``background``, :meth:`store` writes the ``.npz`` and leaves its SHA-256 and the sidecar to one
    worker thread (the hash releases the GIL: on a second core it overlaps the next stages; a cold KITTI 00
    run hashes about 30 MB); :meth:`wait` finishes them. An entry is complete only with its sidecar, so an
    interrupted run leaves misses, never a wrong hit.
    """

    def __init__(self, root: str | Path, *, background: bool = False) -> None:
        self.root = Path(root)
        self._background = background
        self._executor: ThreadPoolExecutor | None = None
        self._pending: list[tuple[str, Future]] = []

    def _paths(self, stage_name: str, key: str) -> tuple[Path, Path]:
        if not stage_name or "/" in stage_name or "\\" in stage_name or stage_name.startswith(".") \
                or ".." in stage_name:
            raise ValueError(f"stage name {stage_name!r} cannot name a cache folder (no '/', no '..')")
        folder = self.root / stage_name
        return folder / f"{key}.npz", folder / f"{key}.json"

    @staticmethod
    def _remove(path: Path) -> None:
        """Remove a broken entry's file, or whatever stands in its place (a folder, a dangling link)."""
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        except OSError:
            pass

    def load(self, stage_name: str, key: str) -> dict[str, Any] | None:
        """The cached outputs, or None on a miss or a corrupted entry (which is then removed)."""
        data_path, meta_path = self._paths(stage_name, key)
        if not (data_path.exists() and meta_path.exists()):
            return None
        try:
            sidecar = json.loads(meta_path.read_text())
            if sidecar.get("key") != key:  # an entry copied or renamed under another key
                raise ValueError(f"it was made for key {str(sidecar.get('key'))[:12]}…, not {key[:12]}…")
            if sidecar.get("npz_sha256") != file_sha256(data_path):
                raise ValueError("content hash mismatch")
            with np.load(data_path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
            meta = sidecar["meta"]
            return {kind: _rebuild(kind, arrays, meta) for kind in sidecar["outputs"]}
        except Exception as exc:  # a broken entry must never break a run
            warnings.warn(f"cache entry {data_path} is corrupted ({exc}); recomputing", stacklevel=2)
            self._remove(data_path)
            self._remove(meta_path)
            return None

    def store(self, stage_name: str, key: str, outputs: dict[str, Any], material: dict) -> None:
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {}
        for kind, value in outputs.items():
            _flatten(value, kind, arrays, meta)
        data_path, meta_path = self._paths(stage_name, key)
        for path in (data_path, meta_path):  # a folder in an entry's place is not ours to keep
            if path.is_dir() and not path.is_symlink():
                self._remove(path)
        with atomic_path(data_path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        sidecar = {"key": key, "made_of": material, "outputs": sorted(outputs), "meta": meta,
                   "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
        if not self._background:
            self._write_sidecar(data_path, meta_path, sidecar)
        else:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(1, "cloudgrid-cache")
            self._pending.append((stage_name, self._executor.submit(self._write_sidecar, data_path, meta_path,
                                                                    sidecar)))

    @staticmethod
    def _write_sidecar(data_path: Path, meta_path: Path, sidecar: dict) -> None:
        sidecar = {**sidecar, "npz_sha256": file_sha256(data_path)}
        sidecar = {k: sidecar[k] for k in ("key", "made_of", "outputs", "meta", "npz_sha256", "created")}
        atomic_write_text(meta_path, json.dumps(sidecar, indent=1))  # keep the report's own key order

    def wait(self) -> list[tuple[str, OSError]]:
        """Finish the background sidecars (and end the worker); ``(stage name, error)`` of each not written."""
        failed = []
        for stage_name, future in self._pending:
            try:
                future.result()
            except OSError as exc:
                failed.append((stage_name, exc))
        self._pending.clear()
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None
        return failed

"""All-or-nothing outputs: a run's sinks write into a staging folder inside ``output_dir``; only when
every stage succeeded are the files moved into place, each with one ``os.replace`` (no new disk space is
needed, so a full disk fails before the move, not during it). A failed run leaves no file of its own and
the earlier outputs as they were. Disk errors become one line naming the path and the errno."""

from __future__ import annotations

import dataclasses
import errno as errno_codes
import os
import secrets
import shutil
from pathlib import Path
from typing import Any

from stages.model import FileSet

from .config import StageConfig
from .errors import CloudgridError, StageError
from .registry import path_role

STAGING_PREFIX = ".cloudgrid-staging-"


def describe_os_error(exc: OSError, path: str | os.PathLike | None = None) -> str:
    """``path: strerror (errno ENOSPC)`` of an OSError (its own filename when it has one)."""
    where = exc.filename if exc.filename is not None else path
    code = errno_codes.errorcode.get(exc.errno, str(exc.errno)) if exc.errno is not None else "?"
    text = exc.strerror or str(exc) or type(exc).__name__
    return f"{where}: {text} (errno {code})" if where is not None else f"{text} (errno {code})"


class DiskError(CloudgridError):
    """Reading or writing a file failed in the operating system (full disk, read-only, a folder in the way)."""


class Staging:
    """The staging folder of one run and where each staged folder's files go."""

    def __init__(self, output_dir: Path) -> None:
        self.output_dir = Path(output_dir)
        self.root: Path | None = None
        self.moves: list[tuple[Path, Path]] = []  # (staged folder, final folder)
        self._created: list[Path] = []  # folders this run created (removed again on failure when empty)

    def _ensure_root(self) -> Path:
        if self.root is None:
            missing = [p for p in (self.output_dir, *self.output_dir.parents) if not p.exists()]
            try:
                self.output_dir.mkdir(parents=True, exist_ok=True)
                root = self.output_dir / f"{STAGING_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
                root.mkdir()
            except OSError as exc:
                raise DiskError(f"output_dir: {describe_os_error(exc, self.output_dir)}") from None
            self._created = missing
            self.root = root
        return self.root

    def redirect(self, sc: StageConfig) -> StageConfig:
        """``sc`` with its output paths moved into the staging folder (unchanged if it writes none)."""
        model = type(sc.params)
        update: dict[str, str] = {}
        for fname in model.model_fields:
            value = getattr(sc.params, fname)
            if value is None or path_role(model, fname) != "output":
                continue
            staged_dir = self._ensure_root() / str(len(self.moves))
            staged_dir.mkdir()
            self.moves.append((staged_dir, Path(value).parent))
            update[fname] = str(staged_dir / Path(value).name)
        if not update:
            return sc
        return dataclasses.replace(sc, params=sc.params.model_copy(update=update))

    def final_path(self, path: str | os.PathLike) -> str:
        """Where a staged file goes (other paths are returned as they are)."""
        p = Path(path)
        for staged_dir, final_dir in self.moves:
            if p == staged_dir or staged_dir in p.parents:
                return str(final_dir / p.relative_to(staged_dir))
        return str(path)

    def final_text(self, text: str) -> str:
        """``text`` with every staged folder replaced by its final folder."""
        for staged_dir, final_dir in sorted(self.moves, key=lambda m: -len(str(m[0]))):
            text = text.replace(str(staged_dir), str(final_dir))
        return text

    def final_result(self, result: dict[str, Any]) -> dict[str, Any]:
        """A sink's result with the paths of its file set pointing where the files go."""
        files = result.get("files")
        if not isinstance(files, FileSet) or self.root is None:
            return result
        return {**result, "files": FileSet({role: self.final_path(p) for role, p in files.paths.items()})}

    def staged_files(self) -> list[tuple[Path, Path]]:
        """``(staged file, final path)`` of every file the run wrote."""
        pairs = []
        for staged_dir, final_dir in self.moves:
            for p in sorted(staged_dir.rglob("*")):
                if p.is_file() or p.is_symlink():
                    pairs.append((p, final_dir / p.relative_to(staged_dir)))
        return pairs

    def commit(self, read_files: set[str]) -> None:
        """Move every staged file into place; refuse first if one would overwrite a file the run read."""
        if self.root is None:
            return
        pairs = self.staged_files()
        for _, final in pairs:
            if os.path.realpath(final) in read_files:
                raise CloudgridError(f"{final}: an output would overwrite a file the run reads; "
                                     "write it elsewhere (nothing was written)")
        try:
            for staged, final in pairs:
                final.parent.mkdir(parents=True, exist_ok=True)
                try:
                    os.replace(staged, final)
                except OSError as exc:
                    if exc.errno != errno_codes.EXDEV:  # another file system (allow_outside_output)
                        raise
                    shutil.move(staged, final)
        except OSError as exc:
            raise DiskError(f"cannot move an output into place: {describe_os_error(exc)}") from None
        finally:
            shutil.rmtree(self.root, ignore_errors=True)
            self.root = None

    def abort(self) -> None:
        """Remove the staging folder, and the folders the run created if they are empty."""
        if self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)
            self.root = None
        for folder in self._created:  # innermost first
            try:
                folder.rmdir()
            except OSError:
                break


def disk_error(sc: StageConfig, exc: OSError, staging: Staging) -> StageError:
    """The one-line error of an OSError raised inside stage ``sc``, naming the final path."""
    outputs = [getattr(sc.params, f) for f in type(sc.params).model_fields
               if path_role(type(sc.params), f) == "output" and getattr(sc.params, f) is not None]
    fallback = staging.final_path(outputs[0]) if outputs else None
    message = describe_os_error(exc, fallback)
    return StageError(sc.name, staging.final_text(message))

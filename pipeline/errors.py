"""Errors a user sees: one line each, naming the file and line, or the stage and parameter.

The library (``stages``) raises plain ``ValueError`` and :class:`stages.errors.InputFileError`; the
runner turns them into a :class:`StageError` that names the *configured* stage (``sparse.counters``),
so a user can tell which of two stages of the same kind failed.
"""

from __future__ import annotations

from stages.errors import InputFileError


class CloudgridError(Exception):
    """Base of every error cloudgrid reports to a user (the CLI prints it and exits non-zero)."""


class ConfigError(CloudgridError):
    """A pipeline config is malformed: unknown stage or key, wrong type or value, bad wiring."""


class StageError(CloudgridError):
    """A stage failed on valid params because of its data (empty cloud, NaN pose, ...)."""

    def __init__(self, stage: str, message: str) -> None:
        # Exception's own init: a subclass may also be an InputFileError, whose init takes other arguments
        Exception.__init__(self, f"stage '{stage}': {message}")
        self.stage = stage
        self.message = message


class StageInputError(StageError, InputFileError):
    """A stage's input file is missing or malformed: ``stage 'name': path:line: message``."""

    def __init__(self, stage: str, error: InputFileError) -> None:
        StageError.__init__(self, stage, str(error))
        self.path, self.line, self.message = error.path, error.line, error.message

    def __reduce__(self):
        return (_rebuild_stage_input_error, (self.stage, self.path, self.message, self.line))


def _rebuild_stage_input_error(stage: str, path: str, message: str, line: int | None) -> StageInputError:
    return StageInputError(stage, InputFileError(path, message, line))


def as_stage_error(stage: str, exc: BaseException) -> CloudgridError | None:
    """The one-line error of a library exception raised inside stage ``stage`` (None: not ours to word)."""
    if isinstance(exc, CloudgridError):
        return exc
    if isinstance(exc, InputFileError):
        return StageInputError(stage, exc)
    if isinstance(exc, ValueError | RuntimeError):
        return StageError(stage, str(exc))
    return None


__all__ = ["CloudgridError", "ConfigError", "InputFileError", "StageError", "StageInputError", "as_stage_error"]

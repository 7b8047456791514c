"""Errors a user sees: one line each, naming the file and line, or the stage and parameter."""

from __future__ import annotations


class CloudgridError(Exception):
    """Base of every error cloudgrid reports to a user (the CLI prints it and exits non-zero)."""


class ConfigError(CloudgridError):
    """A pipeline config is malformed: unknown stage or key, wrong type or value, bad wiring."""


class InputFileError(CloudgridError, ValueError):
    """An input data file is missing or malformed. The message starts with ``path:line:`` or ``path:``."""

    def __init__(self, path: object, message: str, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
        self.message = message


class StageError(CloudgridError):
    """A stage failed on valid params because of its data (empty cloud, NaN pose, ...)."""

    def __init__(self, stage: str, message: str) -> None:
        super().__init__(f"stage '{stage}': {message}")
        self.stage = stage

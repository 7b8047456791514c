"""The library's errors: plain ``ValueError`` subclasses, so a caller needs nothing of the framework.

Bad data raises :class:`InputFileError` (a file, with its line where one is to blame) or a plain
``ValueError`` naming the parameter and the value. The ``pipeline`` package turns both into its
one-line messages, prefixed with the configured stage name.
"""

from __future__ import annotations


class InputFileError(ValueError):
    """An input data file is missing or malformed. The message starts with ``path:line:`` or ``path:``.

    >>> str(InputFileError("poses.txt", "expected 8 numbers, got 7", line=3))
    'poses.txt:3: expected 8 numbers, got 7'
    """

    def __init__(self, path: object, message: str, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
        self.message = message

    def __reduce__(self):  # keep path and line across process boundaries (batch workers)
        return (type(self), (self.path, self.message, self.line))

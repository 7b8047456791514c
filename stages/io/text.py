"""Numeric text tables parsed with NumPy (no per-line loop): the base of every text reader.

A malformed file raises :class:`~stages.errors.InputFileError` naming ``path:line``.
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import numpy as np

from ..errors import InputFileError

_COMMENT = re.compile(rb"(?m)^[ \t]*#[^\n]*")


def read_bytes(path: str | Path) -> bytes:
    """Read a file's content; ``.gz`` files (or gzip data) are decompressed.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    bytes
        The (decompressed) content.

    Raises
    ------
    InputFileError
        The file is missing, unreadable, or corrupt gzip data.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputFileError(path, "file not found") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None
    if path.suffix == ".gz" or data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError) as exc:
            raise InputFileError(path, f"corrupt gzip data: {exc}") from None
    return data


def read_ragged_table(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a whitespace-separated numeric table whose lines may have different lengths.

    Blank lines and lines starting with ``#`` are skipped.

    Parameters
    ----------
    path : str or Path
        The text file (plain or gzip).

    Returns
    -------
    values : (T,) float64
        All numbers, line after line.
    counts : (L,) int64
        How many numbers each kept line holds; ``values`` splits at ``cumsum(counts)``.
    line_numbers : (L,) int64
        The 1-based line number in the file of each kept line.
    """
    return parse_ragged(read_bytes(path), path)


def parse_ragged(data: bytes, path: str | Path = "<bytes>") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Parse a ragged numeric table already read: :func:`read_ragged_table` on bytes.

    Parameters
    ----------
    data : bytes
        The table's text.
    path : str or Path
        Names the data in errors.

    Returns
    -------
    values, counts, line_numbers : ndarray
        As :func:`read_ragged_table`.

    Examples
    --------
    >>> values, counts, lines = parse_ragged(b"1 2\n# note\n\n3\n")
    >>> values.tolist(), counts.tolist(), lines.tolist()
    ([1.0, 2.0, 3.0], [2, 1], [1, 4])
    """
    if b"#" in data:
        # blank out comment lines but keep their newline so that line numbers stay right
        data = _COMMENT.sub(b"", data)
    buf = np.frombuffer(data, dtype=np.uint8)
    is_space = (buf == 0x20) | (buf == 0x09) | (buf == 0x0A) | (buf == 0x0D) | (buf == 0x0B) | (buf == 0x0C)
    starts = ~is_space
    starts[1:] &= is_space[:-1]
    start_pos = np.flatnonzero(starts)
    newlines_before = np.cumsum(buf == 0x0A)
    # number of newlines strictly before each token start = its 0-based line index
    token_line = newlines_before[start_pos] - (buf[start_pos] == 0x0A)
    tokens = data.split()
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        for k, tok in enumerate(tokens):
            try:
                float(tok)
            except ValueError:
                raise InputFileError(path, f"not a number: {tok.decode(errors='replace')!r}",
                                     int(token_line[k]) + 1) from None
        raise
    if values.size == 0:
        return values, np.zeros(0, np.int64), np.zeros(0, np.int64)
    line_ids, counts = np.unique(token_line, return_counts=True)
    return values, counts.astype(np.int64), line_ids.astype(np.int64) + 1


def read_fixed_table(path: str | Path, n_columns: int | tuple[int, ...], what: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a numeric table with a fixed number of columns.

    Parameters
    ----------
    path : str or Path
        The text file.
    n_columns : int or tuple of int
        The number of columns, or the accepted widths; every line must then have the first width found.
    what : str
        What a row is, for the error messages (``"a TUM pose"``).

    Returns
    -------
    rows : (N, width) float64
        The table.
    line_numbers : (N,) int64
        The 1-based line number of each row.

    Raises
    ------
    InputFileError
        An empty table, a line of another width, or a non-finite value (NaN, inf), naming the line.
    """
    values, counts, lines = read_ragged_table(path)
    if counts.size == 0:
        raise InputFileError(path, f"no {what} rows found (empty file?)")
    accepted = (n_columns,) if isinstance(n_columns, int) else tuple(n_columns)
    width = int(counts[0]) if int(counts[0]) in accepted else accepted[0]
    bad = np.flatnonzero(counts != width)
    if bad.size:
        k = bad[0]
        raise InputFileError(path, f"expected {width} columns for {what}, found {counts[k]}", int(lines[k]))
    rows = values.reshape(-1, width)
    finite = np.isfinite(rows).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise InputFileError(path, f"non-finite value (NaN or inf) in {what}", int(lines[k]))
    return rows, lines

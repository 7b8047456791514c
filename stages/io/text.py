"""Numeric text tables parsed with NumPy (no per-line loop): the base of every text reader.

A malformed file raises :class:`~stages.errors.InputFileError` naming ``path:line``.
"""

from __future__ import annotations

import gzip
import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputFileError

_COMMENT = re.compile(rb"(?m)^[ \t]*#[^\n]*")


def read_bytes(path: str | Path) -> bytes:
    r"""Read a file's content; ``.gz`` files (or gzip data) are decompressed.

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

    Examples
    --------
    >>> import gzip, tempfile
    >>> path = Path(tempfile.mkdtemp()) / "t.txt.gz"
    >>> _ = path.write_bytes(gzip.compress(b"1 2\n"))
    >>> read_bytes(path)
    b'1 2\n'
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


def _decimals(token: bytes) -> int | None:
    """The digits after the decimal point of a plain decimal number (None: another form, e.g. ``1e5``)."""
    body = token.lstrip(b"+-")
    whole, _, fraction = body.partition(b".")
    if not (whole + fraction).isdigit():
        return None
    return len(fraction)


def truncated_tail(data: bytes) -> str | None:
    r"""Why a numeric table that does not end with a newline looks cut inside its last line, or None.

    A writer ends its lines with a newline and writes a column with one precision (``%.6f``). So a file
    that ends without a newline is taken as cut when it ends with a space, or when its last number has
    fewer decimals than the same column has in each of the (up to three) lines before it, all alike.

    Parameters
    ----------
    data : bytes
        The table's text.

    Returns
    -------
    str or None
        The reason, or None when the end looks whole.

    Examples
    --------
    >>> rows = b"1.000000 0.500000\n2.000000 0.250000\n"
    >>> truncated_tail(rows + b"3.000000 0.1250"), truncated_tail(rows + b"3.000000 0.125000")
    ('its last number 0.1250 has 4 decimals, the lines before 6', None)
    >>> truncated_tail(rows + b"3.000000 "), truncated_tail(rows), truncated_tail(b"1 2\n3 4")
    ('it ends with a space', None, None)
    >>> truncated_tail(b"0.25 0.50 0.7")  # one line: its other numbers
    'its last number 0.7 has 1 decimals, the numbers before it 2'

    """
    if not data or data.endswith(b"\n"):
        return None
    if data[-1:] in (b" ", b"\t"):
        return "it ends with a space"
    lines = [ln.split() for ln in data[-8192:].split(b"\n")[-4:]]
    lines = [ln for ln in lines[:-1] if ln and not ln[0].startswith(b"#")] + [lines[-1]]
    last = lines[-1]
    if not last:
        return None
    column, have = len(last) - 1, _decimals(last[-1])
    before = {_decimals(ln[column]) for ln in lines[:-1] if len(ln) > column}
    where = "the lines before"
    if not before and len(last) >= 3:  # a file of one line: its other numbers
        before, where = {_decimals(t) for t in last[:-1]}, "the numbers before it"
    if have is None or len(before) != 1 or None in before or have >= min(before):
        return None
    return f"its last number {last[-1].decode()} has {have} decimals, {where} {before.pop()}"


def refuse_cut_tail(data: bytes, path: str | Path, line: int) -> None:
    r"""Raise InputFileError at ``line`` if :func:`truncated_tail` finds the end of ``data`` cut.

    >>> refuse_cut_tail(b"1.50 2.25\n1.75 2.50", "t.txt", 2)  # whole (no newline, same decimals)
    >>> try:
    ...     refuse_cut_tail(b"1.50 2.25\n1.75 2.5", "t.txt", 2)
    ... except InputFileError as exc:
    ...     print(exc.message[:71])
    the file ends without a newline and its last number 2.5 has 1 decimals,
    """
    reason = truncated_tail(data)
    if reason is not None:
        raise InputFileError(path, f"the file ends without a newline and {reason}: is it truncated? (if the file "
                                   "is complete, end it with a newline)", line)


def read_ragged_table(path: str | Path, *, check_tail: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Read a whitespace-separated numeric table whose lines may have different lengths.

    Blank lines and lines starting with ``#`` are skipped.

    Parameters
    ----------
    path : str or Path
        The text file (plain or gzip).
    check_tail : bool
        Refuse a file whose last line looks cut (:func:`truncated_tail`), naming that line.

    Returns
    -------
    values : (T,) float64
        All numbers, line after line.
    counts : (L,) int64
        How many numbers each kept line holds; ``values`` splits at ``cumsum(counts)``.
    line_numbers : (L,) int64
        The 1-based line number in the file of each kept line.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "t.txt"
    >>> _ = path.write_text("1 2 3\n\n4 5\n")
    >>> values, counts, lines = read_ragged_table(path)
    >>> values.tolist(), counts.tolist(), lines.tolist()
    ([1.0, 2.0, 3.0, 4.0, 5.0], [3, 2], [1, 3])
    """
    data = read_bytes(path)
    table = parse_ragged(data, path)
    if check_tail and table[2].size:
        refuse_cut_tail(data, path, int(table[2][-1]))
    return table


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
    r"""Read a numeric table with a fixed number of columns.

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
        An empty table, a line of another width, a non-finite value (NaN, inf), or a last line that looks
        cut (:func:`truncated_tail`), naming the line.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "t.txt"
    >>> _ = path.write_text("# t x\n0.0 1.5\n0.5 2.5\n")
    >>> rows, lines = read_fixed_table(path, 2, "a sample")
    >>> rows.tolist(), lines.tolist()
    ([[0.0, 1.5], [0.5, 2.5]], [2, 3])
    >>> _ = path.write_text("0.0 1.5\n0.5\n")
    >>> try:
    ...     read_fixed_table(path, 2, "a sample")
    ... except InputFileError as exc:
    ...     print(exc.line, exc.message)
    2 expected 2 columns for a sample, found 1
    """
    data = read_bytes(path)
    values, counts, lines = parse_ragged(data, path)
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
    refuse_cut_tail(data, path, int(lines[-1]))
    return rows, lines


#: the bytes of a table of plain decimal numbers (digits, sign, point, exponent) and ASCII whitespace
PLAIN_NUMBER_BYTES = b"0123456789+-.eE \t\n\r\x0b\x0c"


def parse_plain_table(data: bytes, path: str | Path = "<bytes>") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r""":func:`parse_ragged`, faster on a table of plain decimal numbers; the same result.

    The numbers are parsed in one C pass (``np.fromstring``, correctly rounded like ``float``) and each
    token's line found by a binary search among the newlines. Anything else (a comment, a word, ``nan``, a
    token that is not one number) goes to :func:`parse_ragged`, which names the bad line.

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
    >>> values, counts, lines = parse_plain_table(b"1 2.5 -3e2\n\n4\n")
    >>> values.tolist(), counts.tolist(), lines.tolist()
    ([1.0, 2.5, -300.0, 4.0], [3, 1], [1, 3])
    """
    if data.translate(None, PLAIN_NUMBER_BYTES):  # a byte of anything else
        return parse_ragged(data, path)
    buf = np.frombuffer(data, np.uint8)
    is_space = buf <= 0x20  # of the bytes left, the whitespace ones
    starts = ~is_space
    starts[1:] &= is_space[:-1]
    start_pos = np.flatnonzero(starts)
    if start_pos.size == 0:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
    try:
        with warnings.catch_warnings():  # (NumPy < 2.3 warns, and stops, where NumPy 2.3+ raises)
            warnings.simplefilter("error", DeprecationWarning)
            values = np.fromstring(data, dtype=np.float64, sep=" ")  # any whitespace separates
    except (ValueError, DeprecationWarning):
        values = None
    if values is None or values.size != start_pos.size:  # a token that is not exactly one number
        return parse_ragged(data, path)
    token_line = np.searchsorted(np.flatnonzero(buf == 0x0A), start_pos)  # newlines before each token
    first = np.flatnonzero(np.concatenate([[True], token_line[1:] != token_line[:-1]]))
    counts = np.diff(np.append(first, token_line.size))
    return values, counts.astype(np.int64), token_line[first].astype(np.int64) + 1

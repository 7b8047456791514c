"""The laser lines of a CARMEN log as one ragged table, and what its record readers share.

:mod:`stages.io.carmen` (FLASER / RLASER and the public reader) and :mod:`stages.io.carmen_robotlaser`
(ROBOTLASER1 / ROBOTLASER2) build on it. Logs are plain, gzip or bzip2.
"""

from __future__ import annotations

import bz2
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .text import parse_ragged, read_bytes, refuse_cut_tail

LASERS = ("FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2")
_LASER_LINE = re.compile(rb"(?m)^[ \t]*([A-Z]*LASER[0-9]*)[ \t]+([^\r\n]*)")
# the IPC host name: the word before the last token (the logger timestamp)
_HOST = re.compile(rb"(?<=[ \t])[A-Za-z_][^\s]*(?=[ \t]+\S+[ \t]*$)")


@dataclass(frozen=True)
class LaserTable:
    """The numbers of a log's laser lines: ``values[starts[k]:]`` is line k (``present[k]`` numbers)."""

    values: np.ndarray
    starts: np.ndarray
    present: np.ndarray
    has_host: np.ndarray  # the line ends with ``ipc_timestamp host logger_timestamp``
    file_lines: np.ndarray  # 1-based line in the log of each laser line

    def error(self, path: str | Path, k: int, message: str) -> InputFileError:
        """The error for laser line ``k``, naming its line in the log."""
        return InputFileError(path, message, int(self.file_lines[k]))


def read_log(path: str | Path) -> bytes:
    """The log's text: plain, gzip (by :func:`~stages.io.text.read_bytes`) or bzip2 (``.bz2`` or its magic).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "run.clf.bz2"
    ...     _ = path.write_bytes(bz2.compress(b"FLASER 1 2.5 0 0 0 0 0 0"))
    ...     read_log(path)
    b'FLASER 1 2.5 0 0 0 0 0 0'
    """
    data = read_bytes(path)
    if Path(path).suffix == ".bz2" or data[:3] == b"BZh":
        try:
            data = bz2.decompress(data)
        except (OSError, ValueError, EOFError) as exc:
            raise InputFileError(path, f"corrupt bzip2 data: {exc}") from None
    # a logger ends its lines with a newline and writes a field with one precision: a last line without
    # one whose last number is shorter than the lines above was cut (``100.80`` for ``100.800``)
    refuse_cut_tail(_same_record_tail(data), path, data.count(b"\n") + 1)
    return data


def _same_record_tail(data: bytes) -> bytes:
    """The last line and the (up to three) lines of its record type before it: the columns to compare."""
    if not data or data.endswith(b"\n"):
        return data
    lines = data[-65536:].split(b"\n")
    kind = lines[-1].split(None, 1)[:1]
    same = [ln for ln in lines[:-1] if ln.split(None, 1)[:1] == kind][-3:]
    return b"\n".join([*same, lines[-1]])


def laser_table(data: bytes, path: str | Path, laser: str) -> LaserTable:
    r"""Parse the ``laser`` lines of a log's text into one ragged table (host names dropped).

    Line 1 (with ``ipc_timestamp host logger_timestamp``) keeps 12 numbers, line 3 (without) 10; other
    records are skipped:

    >>> log = b"FLASER 3 1 2 81.91 0.5 0.25 0 0 0 0 12.5 host 12.6\nODOM 1 2 3\nFLASER 3 1 2 3 0.5 0.25 0 0 0 0\n"
    >>> table = laser_table(log, "run.log", "FLASER")
    >>> table.starts.tolist(), table.present.tolist(), table.has_host.tolist(), table.file_lines.tolist()
    ([0, 12], [12, 10], [True, False], [1, 3])
    """
    found = list(_LASER_LINE.finditer(data))
    matches = [m for m in found if m.group(1) == laser.encode()]
    if not matches:
        kinds = sorted({m.group(1).decode() for m in found} & set(LASERS))
        hint = (f"; it has {', '.join(kinds)} lines: choose laser {kinds[0]!r}" if kinds else
                " (a CARMEN log has 'FLASER n r_1 .. r_n x y theta ...' or 'ROBOTLASER1 ...' lines)")
        raise InputFileError(path, f"no {laser} lines{hint}")
    newline_pos = np.flatnonzero(np.frombuffer(data, np.uint8) == 0x0A)
    file_lines = np.searchsorted(newline_pos, np.array([m.start() for m in matches])) + 1
    stripped = [_HOST.subn(b"", m.group(2)) for m in matches]
    payload = b"\n".join(text for text, _ in stripped)
    has_host = np.array([n > 0 for _, n in stripped])
    try:
        values, counts, lines = parse_ragged(payload, path)
    except InputFileError as exc:  # payload line k is the k-th laser line
        raise InputFileError(path, exc.message, int(file_lines[exc.line - 1])) from None
    present = np.zeros(len(matches), np.int64)
    present[lines - 1] = counts
    starts = np.zeros(len(matches), np.int64)
    starts[lines - 1] = np.concatenate([[0], np.cumsum(counts)[:-1]])
    if (present == 0).any():
        k = int(np.flatnonzero(present == 0)[0])
        raise InputFileError(path, f"{laser} line has no numbers", int(file_lines[k]))
    return LaserTable(values, starts, present, has_host, file_lines)


def line_counts(table: LaserTable, path: str | Path, at: np.ndarray, room: np.ndarray, what: str,
            minimum: int) -> np.ndarray:
    r"""The integer counts ``values[at]``: at least ``minimum``, at most ``room`` (the numbers after them).

    >>> table = laser_table(b"FLASER 3 1 2 3 0 0 0 0 0 0\nFLASER 9 1 2\n", "run.log", "FLASER")
    >>> line_counts(table, "run.log", table.starts[:1], table.present[:1] - 1, "beam count", 1).tolist()
    [3]
    >>> line_counts(table, "run.log", table.starts, table.present - 1, "beam count", 1)
    Traceback (most recent call last):
    ...
    stages.errors.InputFileError: run.log:2: beam count 9 is more than the 2 numbers after it
    """
    n = table.values[np.minimum(at, table.values.size - 1)]
    bad = np.flatnonzero((at >= table.starts + table.present) | ~np.isfinite(n) | (n < minimum) | (n != np.round(n)))
    if bad.size:
        k = int(bad[0])
        got = repr(float(n[k])) if at[k] < table.starts[k] + table.present[k] else "nothing"
        kind = "positive" if minimum > 0 else "non-negative"
        raise table.error(path, k, f"{what} must be a {kind} integer (got {got})")
    over = np.flatnonzero(n > room)
    if over.size:
        k = int(over[0])
        raise table.error(path, k, f"{what} {n[k]:g} is more than the {max(int(room[k]), 0)} numbers after it")
    return n.astype(np.int64)


def bad_tail(table: LaserTable, need: np.ndarray) -> tuple[int, str] | None:
    r"""The first line that does not hold ``need`` numbers then ``timestamp host logger_timestamp`` (or,
    without a host name, at most a timestamp), with what should end it; None when all do.

    A line with a host name needs exactly 2 numbers more (its timestamps); one without, 0 or 1:

    >>> table = laser_table(b"FLASER 1 2 0 0 0 0 0 0 7.5 host 7.6\nFLASER 1 2 0 0 0 0 0 0 7.7\n", "run.log", "FLASER")
    >>> bad_tail(table, np.array([8, 8])), bad_tail(table, np.array([9, 9]))
    (None, (0, 'ipc_timestamp host logger_timestamp'))
    """
    present = table.present
    wrong = np.where(table.has_host, present != need + 2, (present < need) | (present > need + 1))
    if not wrong.any():
        return None
    k = int(np.flatnonzero(wrong)[0])
    return k, "ipc_timestamp host logger_timestamp" if table.has_host[k] else "an optional timestamp"


def line_timestamps(table: LaserTable, keep: np.ndarray, at: np.ndarray) -> np.ndarray:
    r"""The number at offset ``at`` of each kept line where it is there and finite, else the line's index.

    >>> table = laser_table(b"FLASER 1 2 0 0 0 0 0 0 7.5 host 7.6\nFLASER 1 2 0 0 0 0 0 0\n", "run.log", "FLASER")
    >>> line_timestamps(table, np.array([0, 1]), np.array([8, 8])).tolist()
    [7.5, 1.0]
    """
    values, starts = table.values, table.starts
    has_ts = table.present[keep] >= at + 1
    times = np.where(has_ts, values[np.minimum(starts[keep] + at, values.size - 1)], np.nan)
    return np.where(np.isfinite(times), times, keep.astype(np.float64))


def encode_ranges(ranges: np.ndarray, max_range: float | np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """REP 117 ranges (float32: ``+inf`` no return at or beyond the max range, NaN invalid) and that range.

    ``max_range`` is one value, one per scan (S, 1), or None: 98 % of the largest reading.

    The default threshold here is 0.98 · 81.91 = 80.2718 m, so 81.91 is a no return; 0 and NaN are invalid:

    >>> ranges, threshold = encode_ranges(np.array([[1.0, 0.0, 81.91, np.nan]]), None)
    >>> ranges.tolist(), round(float(threshold), 4)
    ([[1.0, nan, inf, nan]], 80.2718)
    >>> encode_ranges(np.array([[1.0, 2.0]]), 2.0)[0].tolist()
    [[1.0, inf]]
    """
    largest = float(np.nanmax(ranges)) if np.isfinite(ranges).any() else 0.0
    threshold = np.asarray(0.98 * largest if max_range is None else max_range, np.float64)
    no_return = ranges >= threshold
    with np.errstate(over="ignore"):  # a reading beyond float32 (and so beyond any range) is a no return
        out = ranges.astype(np.float32)
    out[no_return] = np.inf
    out[~np.isfinite(ranges) | (ranges == 0)] = np.nan
    return out, threshold


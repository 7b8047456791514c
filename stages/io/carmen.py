"""CARMEN logs: the ``FLASER`` / ``RLASER`` scans of a 2D laser with their poses (plain or gzip).

Line format: ``FLASER n r_1 … r_n x y theta odom_x odom_y odom_theta [ipc_timestamp host
logger_timestamp]``. Ranges are metres; ``x y theta`` (metres, radians) is the laser pose used as the
sensor pose (in corrected logs, the corrected pose).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..model import LaserScans
from ..transform.scan import beam_report, yaw_rotations
from .text import parse_ragged, read_bytes

_LASER_LINE = re.compile(rb"(?m)^[ \t]*(FLASER|RLASER)[ \t]+([^\r\n]*)")
# the IPC host name: the word before the last token (the logger timestamp)
_HOST = re.compile(rb"(?<=[ \t])[A-Za-z_][^\s]*(?=[ \t]+\S+[ \t]*$)")


def carmen_angle_increment(n_beams: int) -> float:
    """Beam spacing of a CARMEN laser with ``n_beams`` beams starting at −90°.

    1° for 180 or 181 beams, 0.5° for 360 or 361 (CARMEN's and gmapping's convention, so a 180-beam fan
    ends at +89°), otherwise 180° spread evenly over the beams (−90° … +90°).

    Parameters
    ----------
    n_beams : int
        Beams per scan.

    Returns
    -------
    float
        The angle between neighbouring beams, radians.

    Examples
    --------
    >>> round(math.degrees(carmen_angle_increment(181)), 6), round(math.degrees(carmen_angle_increment(5)), 6)
    (1.0, 45.0)
    """
    if n_beams in (180, 181):
        return math.pi / 180
    if n_beams in (360, 361):
        return math.pi / 360
    return math.pi / max(n_beams - 1, 1)


@dataclass(frozen=True)
class _LaserTable:
    """The numbers of a log's laser lines: ``values[starts[k]:]`` is line k (``present[k]`` numbers)."""

    values: np.ndarray
    starts: np.ndarray
    present: np.ndarray
    has_host: np.ndarray  # the line ends with ``ipc_timestamp host logger_timestamp``
    file_lines: np.ndarray  # 1-based line in the log of each laser line


def _laser_table(data: bytes, path: str | Path, laser: str) -> _LaserTable:
    """Parse the ``laser`` lines of a log's text into one ragged table (host names dropped)."""
    matches = [m for m in _LASER_LINE.finditer(data) if m.group(1) == laser.encode()]
    if not matches:
        raise InputFileError(path, f"no {laser} lines (a CARMEN log has 'FLASER n r_1 .. r_n x y theta ...')")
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
    return _LaserTable(values, starts, present, has_host, file_lines)


def _beam_counts(table: _LaserTable, path: str | Path, laser: str) -> tuple[np.ndarray, int]:
    """Numbers each line needs (count, ranges, 6 pose numbers) and the beam count all lines share."""
    n = table.values[table.starts]
    bad_n = np.flatnonzero(~np.isfinite(n) | (n < 1) | (n != np.round(n)))
    if bad_n.size:
        k = int(bad_n[0])
        raise InputFileError(path, f"beam count must be a positive integer (got {n[k]!r})",
                             int(table.file_lines[k]))
    n = n.astype(np.int64)
    need = n + 7  # count, ranges, x y theta, odom x y theta
    present = table.present
    # with a host name: ipc_timestamp host logger_timestamp follow; without: at most a timestamp
    wrong = np.where(table.has_host, present != need + 2, (present < need) | (present > need + 1))
    if wrong.any():
        k = int(np.flatnonzero(wrong)[0])
        tail = "ipc_timestamp host logger_timestamp" if table.has_host[k] else "an optional timestamp"
        raise InputFileError(path, f"{laser} {n[k]} needs {n[k]} ranges, 6 pose numbers and {tail}; found "
                                   f"{present[k] - 1} numbers after the count", int(table.file_lines[k]))
    beams = int(n[0])
    mixed = np.flatnonzero(n != beams)
    if mixed.size:
        k = int(mixed[0])
        raise InputFileError(path, f"{laser} has {n[k]} beams here but {beams} on earlier lines; mixed beam "
                                   "counts are not supported", int(table.file_lines[k]))
    return need, beams


def _scan_rows(table: _LaserTable, need: np.ndarray, beams: int, keep: np.ndarray, path: str | Path
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ranges (S, B), poses ``x y theta`` (S, 3) and timestamps (S,) of the kept lines, checked."""
    values, starts, file_lines = table.values, table.starts, table.file_lines
    idx = starts[keep, None] + 1 + np.arange(beams)[None]
    ranges = values[idx]
    pose = values[starts[keep, None] + 1 + beams + np.arange(3)[None]]
    bad_pose = np.flatnonzero(~np.isfinite(pose).all(axis=1))
    if bad_pose.size:
        raise InputFileError(path, "pose x y theta is not finite (NaN or inf)", int(file_lines[keep[bad_pose[0]]]))
    neg = np.flatnonzero((ranges < 0).any(axis=1))
    if neg.size:
        raise InputFileError(path, "negative range", int(file_lines[keep[neg[0]]]))
    has_ts = table.present[keep] >= need[keep] + 1
    times = np.where(has_ts, values[np.minimum(starts[keep] + need[keep], values.size - 1)], np.nan)
    times = np.where(np.isfinite(times), times, keep.astype(np.float64))
    return ranges, pose, times


def _encode_ranges(ranges: np.ndarray, max_range: float | None) -> tuple[np.ndarray, float]:
    """REP 117 ranges (float32: ``+inf`` no return at or beyond the max range, NaN invalid) and that range."""
    largest = float(np.nanmax(ranges)) if np.isfinite(ranges).any() else 0.0
    threshold = 0.98 * largest if max_range is None else float(max_range)
    no_return = ranges >= threshold
    out = ranges.astype(np.float32)
    out[no_return] = np.inf
    out[~np.isfinite(ranges) | (ranges == 0)] = np.nan
    return out, threshold


def read_carmen(path: str | Path, *, laser: str = "FLASER", max_range: float | None = None, stride: int = 1,
                rear_yaw_offset: float = 0.0) -> tuple[LaserScans, dict]:
    """Read the ``FLASER`` (front) or ``RLASER`` (rear) scans of a CARMEN log (plain or gzip).

    Beams start at −90° (the right) and run counter-clockwise (:func:`carmen_angle_increment`). The beam
    count comes from each line; all lines of one laser must agree. Scans are kept in file order;
    ``scan_time`` is the IPC timestamp (unreliable in some logs; the line's index where it is missing).

    Parameters
    ----------
    path : str or Path
        The log (``.log`` or ``.log.gz``).
    laser : {"FLASER", "RLASER"}
        The front or the rear laser.
    max_range : float, optional
        Readings at or beyond this (metres) are max-range **no returns** (``+inf``). Default: 98 % of
        the largest reading in the log (the sensor's max-range code, e.g. 81.91 m for a SICK LMS, 51.x m
        for a PLS, 32.767 m).
    stride : int
        Keep every n-th scan.
    rear_yaw_offset : float
        Added to ``theta`` for RLASER scans (radians). CARMEN writes the rear laser's own pose (already
        turned by π) on RLASER lines, so the default is 0; use π for a log that wrote the robot pose.

    Returns
    -------
    scans : LaserScans
        Ranges in metres (``+inf`` no return, NaN invalid), each scan at its laser pose (z = 0, a yaw).
    report : dict
        ``scans``, ``beams``, ``returns``, ``no_return``, ``invalid`` (beam counts) and ``max_range`` (m).

    Raises
    ------
    InputFileError
        ``path:line`` for a malformed line (a non-number, a wrong count, a NaN pose, a negative range),
        ``path`` when the log has no such scans or mixes beam counts.
    """
    if laser not in ("FLASER", "RLASER"):
        raise ValueError(f"laser must be 'FLASER' or 'RLASER' (got {laser!r})")
    table = _laser_table(read_bytes(path), path, laser)
    need, beams = _beam_counts(table, path, laser)
    keep = np.arange(0, len(table.starts), stride)
    ranges, pose, times = _scan_rows(table, need, beams, keep, path)
    out, threshold = _encode_ranges(ranges, max_range)
    theta = pose[:, 2] + (rear_yaw_offset if laser == "RLASER" else 0.0)
    position = np.column_stack([pose[:, 0], pose[:, 1], np.zeros(len(pose))])
    scans = LaserScans(times.astype(np.float64), position, yaw_rotations(theta), out, -math.pi / 2,
                       carmen_angle_increment(beams), 0.0, float(threshold))
    report = {**beam_report(scans), "max_range": round(threshold, 3)}
    return scans, report

"""CARMEN logs: the laser scans of a 2D laser with their poses (plain, gzip or bzip2).

Two kinds of laser record are read:

- ``FLASER n r_1 … r_n x y theta odom_x odom_y odom_theta [ipc_timestamp host logger_timestamp]``
  (and ``RLASER``, the rear laser), the old message: beams start at −90° with a spacing that follows
  the beam count (:func:`carmen_angle_increment`);
- ``ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
  remission_mode n r_1 … r_n m rem_1 … rem_m laser_x laser_y laser_theta robot_x robot_y robot_theta
  tv rv forward_safety_dist side_safety_dist turn_axis [timestamp host logger_timestamp]`` (and
  ``ROBOTLASER2``), the newer one, which carries its own beam geometry and max range.

Ranges are metres, angles radians; the laser pose of each record is the sensor pose (in corrected
logs, the corrected pose).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..model import LaserScans
from ..transform.scan import beam_report, yaw_rotations
from .carmen_lines import (
    LASERS,
    LaserTable,
    bad_tail,
    encode_ranges,
    laser_table,
    line_counts,
    line_timestamps,
    read_log,
)
from .carmen_robotlaser import beam_grid, robot_laser_scans

__all__ = ["LASERS", "beam_grid", "carmen_angle_increment", "read_carmen"]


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


def _beam_counts(table: LaserTable, path: str | Path, laser: str) -> tuple[np.ndarray, int]:
    """Numbers each FLASER/RLASER line needs (count, ranges, 6 pose numbers) and the beam count all share."""
    n = line_counts(table, path, table.starts, table.present - 1, "beam count", 1)
    need = n + 7  # count, ranges, x y theta, odom x y theta
    bad = bad_tail(table, need)
    if bad is not None:
        k, tail = bad
        raise table.error(path, k, f"{laser} {n[k]} needs {n[k]} ranges, 6 pose numbers and {tail}; found "
                                   f"{table.present[k] - 1} numbers after the count")
    beams = int(n[0])
    mixed = np.flatnonzero(n != beams)
    if mixed.size:
        k = int(mixed[0])
        raise table.error(path, k, f"{laser} has {n[k]} beams here but {beams} on earlier lines; mixed beam "
                                   "counts are not supported")
    return need, beams


def _scan_rows(table: LaserTable, need: np.ndarray, beams: int, keep: np.ndarray, path: str | Path
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ranges (S, B), poses ``x y theta`` (S, 3) and timestamps (S,) of the kept FLASER lines, checked."""
    values, starts = table.values, table.starts
    ranges = values[starts[keep, None] + 1 + np.arange(beams)[None]]
    pose = values[starts[keep, None] + 1 + beams + np.arange(3)[None]]
    _check_pose_and_ranges(table, path, keep, pose, ranges)
    return ranges, pose, line_timestamps(table, keep, need[keep])


def _check_pose_and_ranges(table: LaserTable, path: str | Path, keep: np.ndarray, pose: np.ndarray,
                           ranges: np.ndarray) -> None:
    """A finite pose and no negative range on every kept line (NaN ranges are invalid beams, not errors)."""
    bad_pose = np.flatnonzero(~np.isfinite(pose).all(axis=1))
    if bad_pose.size:
        raise table.error(path, int(keep[bad_pose[0]]), "pose x y theta is not finite (NaN or inf)")
    neg = np.flatnonzero((ranges < 0).any(axis=1))
    if neg.size:
        raise table.error(path, int(keep[neg[0]]), "negative range")


def read_carmen(path: str | Path, *, laser: str = "FLASER", max_range: float | None = None, stride: int = 1,
                rear_yaw_offset: float = 0.0) -> tuple[LaserScans, dict]:
    r"""Read the scans of one laser of a CARMEN log (plain, gzip or bzip2).

    ``FLASER`` (front) and ``RLASER`` (rear): beams start at −90° (the right) and run counter-clockwise
    (:func:`carmen_angle_increment`); the beam count comes from each line, and all lines of one laser must
    agree. ``ROBOTLASER1`` / ``ROBOTLASER2``: each record gives its own start angle, angular resolution,
    beam count and maximum range, and the laser's pose (used as the sensor pose). Records whose start
    angles differ by a fraction of the resolution (an interlaced laser) share one finer fan
    (:func:`beam_grid`), in which the beams a record lacks are NaN. Scans are kept in file order;
    ``scan_time`` is the IPC timestamp (unreliable in some logs; the line's index where it is missing).

    Parameters
    ----------
    path : str or Path
        The log (``.log``, ``.clf``, or either with ``.gz`` or ``.bz2``).
    laser : {"FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2"}
        Which laser records to read.
    max_range : float, optional
        Readings at or beyond this (metres) are max-range **no returns** (``+inf``). Default: for
        ROBOTLASER records their ``maximum_range``; for FLASER / RLASER 98 % of the largest reading in the
        log (the sensor's max-range code, e.g. 81.91 m for a SICK LMS, 51.x m for a PLS, 32.767 m).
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
        ``scans``, ``beams``, ``returns``, ``no_return``, ``invalid`` (beam counts) and ``max_range`` (m);
        for ROBOTLASER also ``readings`` (the most per record), ``interlace`` (k of :func:`beam_grid`) and
        ``laser_offset`` (the laser's median pose on the robot: x, y in m, yaw in rad).

    Raises
    ------
    InputFileError
        ``path:line`` for a malformed line (a non-number, a wrong count, a NaN pose, a negative range),
        ``path`` when the log has no such scans or mixes beam counts (FLASER) or resolutions (ROBOTLASER).

    Examples
    --------
    Two FLASER scans of 3 beams (−90°, 0°, +90°); the default max range is 98 % of the largest reading
    (0.98 · 81.91 m), so 81.91 is a no return; the second line has no timestamp and gets its index:

    >>> import tempfile
    >>> log = b"FLASER 3 1 2 81.91 0.5 0.25 0 0 0 0 12.5 host 12.6\nFLASER 3 1 2 3 0.5 0.25 0 0 0 0\n"
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "run.log"
    ...     _ = path.write_bytes(log)
    ...     scans, report = read_carmen(path)
    >>> scans.ranges.tolist(), scans.scan_time.tolist(), scans.sensor_position[:, :2].tolist()
    ([[1.0, 2.0, inf], [1.0, 2.0, 3.0]], [12.5, 1.0], [[0.5, 0.25], [0.5, 0.25]])
    >>> round(math.degrees(scans.angle_increment), 6), report["max_range"], report["no_return"]
    (90.0, 80.272, 1)
    """
    if laser not in LASERS:
        raise ValueError(f"laser must be one of {', '.join(map(repr, LASERS))} (got {laser!r})")
    table = laser_table(read_log(path), path, laser)
    keep = np.arange(0, len(table.starts), stride)
    if laser.startswith("ROBOTLASER"):
        return robot_laser_scans(table, path, laser, max_range, keep)
    need, beams = _beam_counts(table, path, laser)
    ranges, pose, times = _scan_rows(table, need, beams, keep, path)
    out, threshold = encode_ranges(ranges, max_range)
    theta = pose[:, 2] + (rear_yaw_offset if laser == "RLASER" else 0.0)
    position = np.column_stack([pose[:, 0], pose[:, 1], np.zeros(len(pose))])
    scans = LaserScans(times.astype(np.float64), position, yaw_rotations(theta), out, -math.pi / 2,
                       carmen_angle_increment(beams), 0.0, float(threshold))
    report = {**beam_report(scans), "max_range": round(float(threshold), 3)}
    return scans, report

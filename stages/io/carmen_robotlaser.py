"""CARMEN ``ROBOTLASER1`` / ``ROBOTLASER2`` records: scans that carry their own beam geometry and max range.

A line's numbers (the host name dropped): 0 laser_type, 1 start_angle, 2 field_of_view,
3 angular_resolution, 4 maximum_range, 5 accuracy, 6 remission_mode, 7 n, 8… the n ranges, 8+n m,
9+n… the m remissions, then 6 pose numbers (laser x y theta, robot x y theta), 5 more (tv rv
forward_safety_dist side_safety_dist turn_axis) and the timestamp. The public reader is
:func:`stages.io.carmen.read_carmen`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..model import LaserScans
from ..transform.scan import beam_report, yaw_rotations
from .carmen_lines import LaserTable, bad_tail, encode_ranges, line_counts, line_timestamps

_MAX_SUBDIVISION = 16  # ROBOTLASER start angles may be offset by 1/k of the resolution (interlaced scans)
_ANGLE_TOLERANCE = 1e-4  # rad: how far a start angle may lie from the common beam grid (records have 6 decimals)
_MAX_GRID_BEAMS = 100_000

@dataclass(frozen=True)
class _RobotLaser:
    """The fields of the kept ROBOTLASER lines (S of them)."""

    readings: np.ndarray  # every kept line's ranges, one after the other, metres
    counts: np.ndarray  # (S,) readings per line
    start: np.ndarray  # (S,) start_angle, rad
    resolution: np.ndarray  # (S,) angular_resolution, rad
    max_range: np.ndarray  # (S,) maximum_range, m
    laser_pose: np.ndarray  # (S, 3) x y theta
    robot_pose: np.ndarray  # (S, 3)
    times: np.ndarray  # (S,)


def _robot_fields(table: LaserTable, path: str | Path, laser: str, keep: np.ndarray) -> _RobotLaser:
    """Check the ROBOTLASER lines' counts, geometry and poses and take the kept lines' fields."""
    starts, present, values = table.starts, table.present, table.values
    short = np.flatnonzero(present < 20)
    if short.size:
        k = int(short[0])
        raise table.error(path, k, f"{laser} needs at least 20 numbers (laser_type start_angle field_of_view "
                                   f"angular_resolution ... n ...); found {present[k]}")
    n = line_counts(table, path, starts + 7, present - 8, "num_readings", 1)
    m = line_counts(table, path, starts + 8 + n, present - 9 - n, "num_remissions", 0)
    need = 20 + n + m
    bad = bad_tail(table, need)
    if bad is not None:
        k, tail = bad
        raise table.error(path, k, f"{laser} with {n[k]} readings and {m[k]} remissions needs {need[k]} numbers "
                                   f"and {tail}; found {present[k]}")
    head = values[starts[:, None] + np.arange(1, 5)[None]]  # start_angle, field_of_view, resolution, max range
    poses = values[(starts + 9 + n + m)[:, None] + np.arange(6)[None]]
    _check_geometry(table, path, laser, head, n)
    counts = n[keep]
    first = np.cumsum(counts) - counts  # where each kept line's readings start in ``flat``
    flat = values[np.repeat(starts[keep] + 8 - first, counts) + np.arange(counts.sum())]
    neg = np.flatnonzero(np.add.reduceat((flat < 0).astype(np.int64), first))
    if neg.size:
        raise table.error(path, int(keep[neg[0]]), "negative range")
    if not np.isfinite(poses[keep]).all():
        k = int(keep[np.flatnonzero(~np.isfinite(poses[keep]).all(axis=1))[0]])
        raise table.error(path, k, "laser or robot pose x y theta is not finite (NaN or inf)")
    return _RobotLaser(flat, counts, head[keep, 0], head[keep, 2], head[keep, 3], poses[keep, :3], poses[keep, 3:],
                       line_timestamps(table, keep, need[keep]))


def _check_geometry(table: LaserTable, path: str | Path, laser: str, head: np.ndarray, n: np.ndarray) -> None:
    """Finite angles, a positive resolution, and a fan of ``n`` beams that fits in the field of view."""
    start, fov, res = head[:, 0], head[:, 1], head[:, 2]
    checks = [((~np.isfinite(head[:, :3])).any(axis=1), "start_angle, field_of_view and angular_resolution must be "
                                                      "finite"),
              (~(res > 0), "angular_resolution must be > 0"),
              ((n - 1) * res > fov + 0.5 * res, "the readings span more than the field of view"),
              (np.abs(start) > 2 * math.pi, "start_angle must lie in [-2π, 2π]")]
    for bad, message in checks:
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise table.error(path, k, f"{laser}: {message} (start_angle {start[k]:g}, field_of_view {fov[k]:g}, "
                                       f"angular_resolution {res[k]:g}, {n[k]} readings)")
    mixed = np.flatnonzero(np.abs(res - res[0]) > 1e-6)
    if mixed.size:
        k = int(mixed[0])
        raise table.error(path, k, f"{laser}: angular_resolution {res[k]:g} here but {res[0]:g} on earlier lines; "
                                   "mixed resolutions are not supported")


def beam_grid(start_angles: np.ndarray, resolution: float) -> tuple[float, int, np.ndarray]:
    """The one beam fan that holds scans whose start angles differ by fractions of their resolution.

    An interlaced laser (a SICK LMS at 1° taking four scans offset by 0.25°) writes a different
    ``start_angle`` on each record. The common fan starts at the smallest start angle and has the finest
    spacing ``resolution / k`` (k ≤ 16) on which every start angle lies within 10⁻⁴ rad.

    Parameters
    ----------
    start_angles : (S,) float
        Each scan's first beam angle, radians.
    resolution : float
        The angle between a scan's neighbouring beams, radians (> 0).

    Returns
    -------
    angle_min : float
        The fan's first angle, radians.
    subdivision : int
        k: a scan's beams are every k-th beam of the fan.
    offsets : (S,) int64
        The fan beam of each scan's first beam.

    Raises
    ------
    ValueError
        No k ≤ 16 fits.

    Examples
    --------
    >>> angle_min, k, offsets = beam_grid(np.radians([-90.0, -89.75, -89.25, -89.5]), math.radians(1.0))
    >>> round(math.degrees(angle_min), 6), k, offsets.tolist()
    (-90.0, 4, [0, 1, 3, 2])
    """
    start = np.asarray(start_angles, np.float64)
    angle_min = float(start.min())
    steps = (start - angle_min) / resolution
    for k in range(1, _MAX_SUBDIVISION + 1):
        offsets = np.round(steps * k)
        if (np.abs(steps * k - offsets) * resolution / k <= _ANGLE_TOLERANCE).all():
            return angle_min, k, offsets.astype(np.int64)
    raise ValueError(f"start angles {np.unique(start).tolist()[:4]} do not lie on a common beam fan of 1/k of the "
                     f"resolution {resolution:g} rad (k <= {_MAX_SUBDIVISION})")


def robot_laser_scans(table: LaserTable, path: str | Path, laser: str, max_range: float | None, keep: np.ndarray
                 ) -> tuple[LaserScans, dict]:
    """The kept ROBOTLASER lines as scans on one beam fan (:func:`beam_grid`); beams a scan lacks are NaN.

    One record: 3 beams 90° apart from −90°, maximum_range 8 m (so the 8.0 reading is a no return), the
    laser 0.1 m ahead of the robot:

    >>> from .carmen_lines import laser_table
    >>> line = (b"ROBOTLASER1 0 -1.570796 3.141593 1.570796 8.0 0.01 0 3 1.0 2.0 8.0 0 "
    ...         b"0.1 0.0 0.0 0.0 0.0 0.0 0 0 0 0 0 5.0 host 5.1")
    >>> table = laser_table(line, "run.clf", "ROBOTLASER1")
    >>> scans, report = robot_laser_scans(table, "run.clf", "ROBOTLASER1", None, np.arange(1))
    >>> scans.ranges.tolist(), scans.scan_time.tolist(), round(math.degrees(scans.angle_min), 3)
    ([[1.0, 2.0, inf]], [5.0], -90.0)
    >>> report["max_range"], report["no_return"], report["laser_offset"]
    (8.0, 1, [0.1, 0.0, 0.0])
    """
    rec = _robot_fields(table, path, laser, keep)
    resolution = float(rec.resolution[0])
    try:
        angle_min, sub, offsets = beam_grid(rec.start, resolution)
    except ValueError as exc:
        raise _off_grid_error(table, path, laser, rec.start, resolution, keep, exc) from None
    width = int((offsets + (rec.counts - 1) * sub).max()) + 1
    if width > _MAX_GRID_BEAMS:
        raise InputFileError(path, f"{laser}: the scans' beams span {width} angles of {resolution / sub:g} rad, "
                                   f"more than {_MAX_GRID_BEAMS}")
    first = np.cumsum(rec.counts) - rec.counts
    beam = np.arange(rec.counts.sum()) - np.repeat(first, rec.counts)
    row = np.repeat(np.arange(len(keep)), rec.counts)
    ranges = np.full((len(keep), width), np.nan)
    ranges[row, np.repeat(offsets, rec.counts) + beam * sub] = rec.readings
    sensor_max = np.where(np.isfinite(rec.max_range) & (rec.max_range > 0), rec.max_range, np.nan)
    if max_range is None and np.isfinite(sensor_max).all():
        max_range = sensor_max[:, None]  # the record's own maximum_range
    out, threshold = encode_ranges(ranges, max_range)
    out[np.isnan(ranges)] = np.nan  # beams a scan lacks stay invalid
    position = np.column_stack([rec.laser_pose[:, :2], np.zeros(len(keep))])
    scans = LaserScans(rec.times, position, yaw_rotations(rec.laser_pose[:, 2]), out.astype(np.float32), angle_min,
                       resolution / sub, 0.0, float(threshold.max()))
    padding = int(out.size - rec.counts.sum())
    report = {**beam_report(scans), "max_range": round(float(threshold.max()), 3), "readings": int(rec.counts.max()),
              "interlace": sub, "laser_offset": _mount(rec.laser_pose, rec.robot_pose)}
    report["invalid"] -= padding
    return scans, report


def _off_grid_error(table: LaserTable, path: str | Path, laser: str, start: np.ndarray, resolution: float,
                    keep: np.ndarray, exc: ValueError) -> InputFileError:
    """The error for start angles on no common fan, naming the first line off every fan with the first line."""
    k = np.arange(1, _MAX_SUBDIVISION + 1)
    steps = (start - start[0])[:, None] / resolution * k
    fits = (np.abs(steps - np.round(steps)) * resolution / k <= _ANGLE_TOLERANCE).any(axis=1)
    if fits.all():  # each line fits with the first, but no one fan holds them all
        return InputFileError(path, f"{laser}: {exc}")
    i = int(np.flatnonzero(~fits)[0])
    return table.error(path, int(keep[i]), f"{laser}: start_angle {start[i]:g} is not the first line's "
                                           f"{start[0]:g} plus a multiple of 1/k of the resolution {resolution:g} rad "
                                           f"(k <= {_MAX_SUBDIVISION}); mixed beam fans are not supported")


def _mount(laser_pose: np.ndarray, robot_pose: np.ndarray) -> list[float]:
    """The laser's median pose in the robot frame: x, y (m), yaw (rad), rounded to mm / mrad."""
    d = laser_pose[:, :2] - robot_pose[:, :2]
    c, s = np.cos(robot_pose[:, 2]), np.sin(robot_pose[:, 2])
    local = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1],
                             np.angle(np.exp(1j * (laser_pose[:, 2] - robot_pose[:, 2])))])
    return [round(float(v), 3) for v in np.median(local, axis=0)]


"""Laser scans: depth images → scans (``transform.depth_to_scan``) and CARMEN logs (``load.carmen``).

A :class:`~stages.types.LaserScans` holds one range per beam (``+inf`` = no return, ``NaN`` = no valid
measurement, as ROS REP 117) and the 3D pose of each scan's sensor; the beams lie in the sensor's x-y
plane, counter-clockwise from its +x axis (REP 103 laser frame: x forward, y left, z up).

Plain functions: :func:`depth_image_scan_geometry`, :func:`depth_rows_to_ranges` (the
``depthimage_to_laserscan`` conversion), :func:`points_to_band_ranges` (the ``pointcloud_to_laserscan``
height band), :func:`depth_to_scans`, :func:`read_carmen`, :func:`carmen_angle_increment`,
:func:`scan_endpoints`.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import model_validator

from pipeline.errors import InputFileError, StageError
from pipeline.progress import track
from pipeline.registry import InputPath, StageParams, param, stage

from .formats import parse_ragged, read_bytes
from .rgbd import clean_depth, depth_to_points, estimate_floor_height
from .types import DepthFrames, LaserScans

#: camera (x right, y down, z forward) → laser (x forward, y left, z up): columns are the laser axes
CAMERA_TO_LASER = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def yaw_rotations(theta: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations about +z by ``theta`` (radians)."""
    c, s = np.cos(theta), np.sin(theta)
    rot = np.zeros((len(theta), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    return rot


def scan_endpoints(scans: LaserScans, ranges: np.ndarray | None = None) -> np.ndarray:
    """(S, B, 3) map-frame end points of every beam at ``ranges`` (metres; default: the scans' own ranges)."""
    r = scans.ranges if ranges is None else ranges
    a = scans.angles()
    local = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # (B, 3) unit beams, sensor frame
    dirs = np.einsum("sij,bj->sbi", scans.sensor_rotation, local)
    with np.errstate(invalid="ignore"):  # an infinite range along a zero axis component
        return scans.sensor_position[:, None, :] + dirs * np.asarray(r, np.float64)[..., None]


# -- depth image → scan (depthimage_to_laserscan) ----------------------------------------------------


def depth_image_scan_geometry(width: int, fx: float, cx: float) -> tuple[float, float, np.ndarray]:
    """``(angle_min, angle_increment, column_bin)`` of ``depthimage_to_laserscan`` for an image ``width``
    pixels wide: the angles of the outermost columns' rays on the row through ``cy``, spread evenly over
    ``width`` beams; column ``u`` goes to beam ``int((-atan((u - cx) / fx) - angle_min) / increment)``
    (truncated, as the ROS node does, so a beam may take two columns or none). Angles in radians."""
    angle_max = math.atan2(cx, fx)  # left-most column (u = 0): positive, counter-clockwise
    angle_min = -math.atan2(width - 1 - cx, fx)
    increment = (angle_max - angle_min) / (width - 1)
    th = -np.arctan2(np.arange(width) - cx, fx)
    column_bin = np.clip(((th - angle_min) / increment).astype(np.int64), 0, width - 1)
    return angle_min, increment, column_bin


def _reduce_bins(r: np.ndarray, bins: np.ndarray, n_bins: int, *, range_min: float, range_max: float,
                 far_as_no_return: bool) -> np.ndarray:
    """Per scan (rows of ``r``), the minimum in-range value per bin; ``+inf`` where only readings beyond
    ``range_max`` fell (if ``far_as_no_return``); NaN where nothing valid fell."""
    n = r.shape[0]
    with np.errstate(invalid="ignore"):
        in_range = (r >= range_min) & (r <= range_max)
        far = r > range_max
    rows = np.broadcast_to(np.arange(n)[:, None], r.shape)
    best = np.full((n, n_bins), np.inf)
    np.minimum.at(best, (rows[in_range], bins[in_range]), r[in_range])
    out = best.astype(np.float32)
    empty = ~np.isfinite(best)
    if far_as_no_return:
        has_far = np.zeros((n, n_bins), bool)
        has_far[rows[far], bins[far]] = True
        out[empty & ~has_far] = np.nan
    else:
        out[empty] = np.nan
    return out


def depth_rows_to_ranges(depth: np.ndarray, *, fx: float, cx: float, cy: float, depth_scale: float,
                         scan_height: int = 1, range_min: float = 0.45, range_max: float = 10.0,
                         far_as_no_return: bool = True) -> tuple[np.ndarray, float, float]:
    """The ROS ``depthimage_to_laserscan`` conversion of depth images to laser ranges.

    The ``scan_height`` image rows starting at ``int(cy - scan_height // 2)`` are used; each pixel of
    column ``u`` with depth ``z`` (metres) gives ``x = (u - cx) z / fx`` and the range ``hypot(x, z)``
    in the camera's x-z plane; each beam keeps the minimum range within ``[range_min, range_max]``.

    Parameters
    ----------
    depth : (F, H, W) or (H, W) uint16 / float32
        Raw depth (``depth_scale`` units per metre); 0, 65535 and non-finite are invalid.
    fx, cx, cy : float
        Intrinsics, pixels.
    scan_height : int
        Number of image rows used.
    range_min, range_max : float
        Valid ranges, metres.
    far_as_no_return : bool
        A beam with no reading in range but some beyond ``range_max`` is a **no return** (``+inf``:
        nothing within the range, so free space); ``depthimage_to_laserscan`` leaves it NaN, which never
        clears anything. Beams without any valid pixel are NaN either way.

    Returns
    -------
    ranges : (F, W) or (W,) float32
        Metres; beam 0 is the right-most column (``angle_min``), counter-clockwise.
    angle_min, angle_increment : float
        Radians.
    """
    single = depth.ndim == 2
    depth = depth[None] if single else depth
    _, h, w = depth.shape
    first = int(cy - scan_height // 2)
    if first < 0 or first + scan_height > h:
        raise ValueError(f"scan_height {scan_height} around cy={cy} leaves the {h}-row image")
    rows = np.stack([clean_depth(d[first:first + scan_height]) for d in depth]).astype(np.float64)
    z = rows / depth_scale  # (F, R, W), 0 = invalid
    x = (np.arange(w) - cx) * z / fx
    r = np.where(z > 0, np.hypot(x, z), np.nan)
    angle_min, increment, column_bin = depth_image_scan_geometry(w, fx, cx)
    n = r.shape[0]
    flat = r.reshape(n, -1)
    bins = np.broadcast_to(np.tile(column_bin, scan_height)[None], flat.shape)
    ranges = _reduce_bins(flat, bins, w, range_min=range_min, range_max=range_max,
                          far_as_no_return=far_as_no_return)
    return (ranges[0] if single else ranges), angle_min, increment


def camera_yaw(rotation: np.ndarray) -> np.ndarray:
    """Heading (radians, about map +z) of cameras with camera→map ``rotation`` (N, 3, 3): the optical
    axis projected on the ground, or the image-up axis when the camera looks straight down or up."""
    fwd = rotation[:, :, 2]
    up_img = -rotation[:, :, 1]
    use = np.hypot(fwd[:, 0], fwd[:, 1]) > 1e-6
    vx = np.where(use, fwd[:, 0], up_img[:, 0])
    vy = np.where(use, fwd[:, 1], up_img[:, 1])
    return np.arctan2(vy, vx)


def points_to_band_ranges(points: np.ndarray, heights: np.ndarray, sensor_xy: np.ndarray, yaw: float, *,
                          min_height: float, max_height: float, angle_min: float, angle_max: float,
                          angle_increment: float, range_min: float, range_max: float,
                          far_as_no_return: bool = True, empty_as_no_return: bool = False) -> np.ndarray:
    """The ``pointcloud_to_laserscan`` height band: one scan from 3D points around a level sensor.

    Points whose height is within ``[min_height, max_height]`` (inclusive; any sign, nothing is dropped
    for being at or below z = 0) are turned into a level scan about the sensor at ``sensor_xy`` heading
    ``yaw``: beam ``int((atan2(y, x) - angle_min) / angle_increment)`` keeps the smallest horizontal
    range ``hypot(x, y)`` within ``[range_min, range_max]``.

    Parameters
    ----------
    points : (N, 3) float
        Map frame, metres.
    heights : (N,) float
        Height of each point for the band (metres; above the floor, the sensor, or the map z).
    sensor_xy : (2,) float
    yaw : float
        Heading of the scan's +x axis, radians.
    far_as_no_return : bool
        A beam whose band points all lie beyond ``range_max`` is a no return (``+inf``).
    empty_as_no_return : bool
        A beam with no band point at all is a no return (``pointcloud_to_laserscan``'s ``use_inf``);
        by default it is NaN (unknown), since a depth camera also leaves beams empty where its depth
        is invalid.

    Returns
    -------
    (B,) float32
        ``B = round((angle_max - angle_min) / angle_increment) + 1`` ranges, metres.
    """
    n_bins = int(round((angle_max - angle_min) / angle_increment)) + 1
    with np.errstate(invalid="ignore"):
        band = (heights >= min_height) & (heights <= max_height)
    d = points[band, :2] - np.asarray(sensor_xy)[None]
    c, s = math.cos(yaw), math.sin(yaw)
    x = c * d[:, 0] + s * d[:, 1]
    y = -s * d[:, 0] + c * d[:, 1]
    angle = np.arctan2(y, x)
    keep = (angle >= angle_min) & (angle <= angle_max)
    bins = ((angle[keep] - angle_min) / angle_increment).astype(np.int64)
    bins = np.minimum(bins, n_bins - 1)
    r = np.hypot(x[keep], y[keep])
    out = _reduce_bins(r[None], bins[None], n_bins, range_min=range_min, range_max=range_max,
                       far_as_no_return=far_as_no_return)[0]
    if empty_as_no_return:
        hit_any = np.zeros(n_bins, bool)
        hit_any[bins] = True
        out[~hit_any] = np.inf
    return out


def depth_to_scans(frames: DepthFrames, *, method: str = "rows", scan_height: int = 1, range_min: float = 0.45,
                   range_max: float = 10.0, far_as_no_return: bool = True, min_height: float | None = None,
                   max_height: float | None = None, height_ref: str = "sensor", floor_height: float | None = None,
                   pixel_stride: int = 2, angle_min: float | None = None, angle_max: float | None = None,
                   angle_increment: float | None = None, empty_as_no_return: bool = False,
                   progress: bool = False) -> tuple[LaserScans, dict]:
    """Turn every depth frame into a laser scan.

    ``method="rows"``: :func:`depth_rows_to_ranges` (``depthimage_to_laserscan``); the scan keeps the
    camera's pose, its plane is the camera's x-z plane (tilted with the camera).
    ``method="band"``: :func:`points_to_band_ranges` on the frame's points (Open3D back-projection,
    every ``pixel_stride``-th pixel); the scan is level, at the camera centre, heading along the optical
    axis projected on the ground. Heights for the band are relative to the camera (``sensor``), above
    the floor (``floor``: ``floor_height`` or estimated from the points) or the map z (``map``).
    Angles default to the camera's field of view as in the rows method (radians).

    Returns
    -------
    scans : LaserScans
    report : dict
        ``scans``, ``beams``, beams with a return (``returns``), ``no_return`` and ``invalid`` beams,
        ``fps``.
    """
    start = time.perf_counter()
    if not frames.has_images:
        raise ValueError("the depth input holds no images: set load.rgbd's 'output' to 'depth' or 'both'")
    n, h, w = frames.depth.shape
    a_min, a_inc, _ = depth_image_scan_geometry(w, frames.fx, frames.cx)
    report: dict = {}
    if method == "rows":
        chunks = []
        step = 32
        for f0 in track(range(0, n, step), total=(n + step - 1) // step, description="depth → scan",
                        enabled=progress):
            r, _, _ = depth_rows_to_ranges(frames.depth[f0:f0 + step], fx=frames.fx, cx=frames.cx, cy=frames.cy,
                                           depth_scale=frames.depth_scale, scan_height=scan_height,
                                           range_min=range_min, range_max=range_max,
                                           far_as_no_return=far_as_no_return)
            chunks.append(r)
        ranges = np.concatenate(chunks)
        rotation = frames.frame_rotation @ CAMERA_TO_LASER
        scans = LaserScans(frames.frame_time.copy(), frames.frame_position.copy(), rotation, ranges,
                           float(a_min), float(a_inc), float(range_min), float(range_max))
    elif method == "band":
        if min_height is None or max_height is None:
            raise ValueError("method 'band' needs 'min_height' and 'max_height'")
        lo = a_min if angle_min is None else angle_min
        hi = a_min + a_inc * (w - 1) if angle_max is None else angle_max
        inc = a_inc if angle_increment is None else angle_increment
        yaw = camera_yaw(frames.frame_rotation)

        def frame_points(f: int) -> np.ndarray:
            pose = np.eye(4)
            pose[:3, :3] = frames.frame_rotation[f]
            pose[:3, 3] = frames.frame_position[f]
            pts, _, _ = depth_to_points(frames.depth[f], fx=frames.fx, fy=frames.fy, cx=frames.cx, cy=frames.cy,
                                        depth_scale=frames.depth_scale, depth_trunc=1e6, pixel_stride=pixel_stride,
                                        camera_to_map=pose)
            return pts

        if height_ref == "floor" and floor_height is None:
            sample = [frame_points(f)[:, 2] for f in range(0, n, max(1, n // 20))]
            floor_height = estimate_floor_height(np.concatenate(sample))
            report["floor_height"] = round(floor_height, 4)
        rows = []
        for f in track(range(n), total=n, description="depth → band scan", enabled=progress):
            pts = frame_points(f)
            if height_ref == "sensor":
                heights = pts[:, 2] - frames.frame_position[f, 2]
            elif height_ref == "floor":
                heights = pts[:, 2] - floor_height
            elif height_ref == "map":
                heights = pts[:, 2]
            else:
                raise ValueError(f"height_ref must be 'sensor', 'floor' or 'map' (got {height_ref!r})")
            rows.append(points_to_band_ranges(pts, heights, frames.frame_position[f, :2], float(yaw[f]),
                                              min_height=min_height, max_height=max_height, angle_min=lo,
                                              angle_max=hi, angle_increment=inc, range_min=range_min,
                                              range_max=range_max, far_as_no_return=far_as_no_return,
                                              empty_as_no_return=empty_as_no_return))
        scans = LaserScans(frames.frame_time.copy(), frames.frame_position.copy(), _yaw_only(yaw),
                           np.stack(rows), float(lo), float(inc), float(range_min), float(range_max))
    else:
        raise ValueError(f"method must be 'rows' or 'band' (got {method!r})")
    report.update(_beam_report(scans))
    report["fps"] = round(n / max(time.perf_counter() - start, 1e-9), 1)
    return scans, report


def _yaw_only(yaw: np.ndarray) -> np.ndarray:
    return yaw_rotations(np.asarray(yaw, np.float64))


def _beam_report(scans: LaserScans) -> dict:
    r = scans.ranges
    return {"scans": scans.n_scans, "beams": scans.n_beams, "returns": int(np.isfinite(r).sum()),
            "no_return": int(np.isposinf(r).sum()), "invalid": int(np.isnan(r).sum())}


class DepthToScanParams(StageParams):
    method: Literal["rows", "band"] = param(
        "rows", description="rows: depthimage_to_laserscan (rows around cy); band: pointcloud_to_laserscan-style "
                            "height band, level scan")
    scan_height: int = param(1, ge=1, le=10000, description="rows: image rows used, centred on cy")
    range_min: float = param(0.45, unit="m", ge=0, description="shorter ranges are dropped")
    range_max: float = param(10.0, unit="m", gt=0, description="longer ranges are dropped")
    far_as_no_return: bool = param(True, description="a beam with readings only beyond range_max is a no "
                                                     "return (+inf, clears free space); false: NaN as the ROS node")
    min_height: float | None = param(None, unit="m", description="band: lowest height kept (required; may be < 0)")
    max_height: float | None = param(None, unit="m", description="band: highest height kept (required)")
    height_ref: Literal["sensor", "floor", "map"] = param(
        "sensor", description="band: heights relative to the camera, above the floor, or the map z")
    floor_height: float | None = param(None, unit="m", description="band, floor: map z of the floor "
                                                                   "(default: estimated)")
    pixel_stride: int = param(2, ge=1, le=64, description="band: every n-th pixel is back-projected")
    angle_min: float | None = param(None, unit="rad", description="band: first beam (default: camera FOV)")
    angle_max: float | None = param(None, unit="rad", description="band: last beam")
    angle_increment: float | None = param(None, unit="rad", gt=0, description="band: beam spacing")
    empty_as_no_return: bool = param(False, description="band: beams with no band point are no returns (+inf)")

    @model_validator(mode="after")
    def _check(self) -> DepthToScanParams:
        if self.range_min >= self.range_max:
            raise ValueError(f"'range_min' ({self.range_min}) must be < 'range_max' ({self.range_max})")
        band_only = ("min_height", "max_height", "floor_height", "angle_min", "angle_max", "angle_increment",
                     "height_ref", "pixel_stride", "empty_as_no_return")
        if self.method == "band":
            if self.min_height is None or self.max_height is None:
                raise ValueError("method 'band' needs both 'min_height' and 'max_height' (no silent default: "
                                 "heights at or below 0 are kept)")
            if self.min_height >= self.max_height:
                raise ValueError(f"'min_height' ({self.min_height}) must be < 'max_height' ({self.max_height})")
            angles = [self.angle_min, self.angle_max]
            if (self.angle_min is None) != (self.angle_max is None):
                raise ValueError("give both 'angle_min' and 'angle_max', or neither")
            if angles[0] is not None and angles[0] >= angles[1]:
                raise ValueError(f"'angle_min' ({self.angle_min}) must be < 'angle_max' ({self.angle_max})")
            if self.floor_height is not None and self.height_ref != "floor":
                raise ValueError("'floor_height' is only used with height_ref 'floor'")
        else:
            set_band = [k for k in band_only if k in self.model_fields_set]
            if set_band:
                raise ValueError(f"{', '.join(set_band)} only apply to method 'band' (method is 'rows')")
        if self.method == "band" and "scan_height" in self.model_fields_set:
            raise ValueError("'scan_height' only applies to method 'rows'")
        return self


@stage("transform.depth_to_scan", version=1, params=DepthToScanParams, inputs=("depth",), outputs=("scans",),
       description="Depth images → laser scans (depthimage_to_laserscan rows, or a height band)")
def run_depth_to_scan(inputs: dict, params: DepthToScanParams) -> dict:
    frames: DepthFrames = inputs["depth"]
    try:
        scans, report = depth_to_scans(
            frames, method=params.method, scan_height=params.scan_height, range_min=params.range_min,
            range_max=params.range_max, far_as_no_return=params.far_as_no_return, min_height=params.min_height,
            max_height=params.max_height, height_ref=params.height_ref, floor_height=params.floor_height,
            pixel_stride=params.pixel_stride, angle_min=params.angle_min, angle_max=params.angle_max,
            angle_increment=params.angle_increment, empty_as_no_return=params.empty_as_no_return, progress=True)
    except ValueError as exc:
        raise StageError("transform.depth_to_scan", str(exc)) from None
    return {"scans": scans, "report": report}


# -- CARMEN logs -----------------------------------------------------------------------------------

_LASER_LINE = re.compile(rb"(?m)^[ \t]*(FLASER|RLASER)[ \t]+([^\r\n]*)")
# the IPC host name: the word before the last token (the logger timestamp)
_HOST = re.compile(rb"(?<=[ \t])[A-Za-z_][^\s]*(?=[ \t]+\S+[ \t]*$)")


def carmen_angle_increment(n_beams: int) -> float:
    """Beam spacing (radians) of a CARMEN laser with ``n_beams`` beams starting at −90°: 1° for 180 or
    181 beams, 0.5° for 360 or 361 (CARMEN's and gmapping's convention, so a 180-beam fan ends at +89°),
    otherwise 180° spread evenly over the beams (−90° … +90°)."""
    if n_beams in (180, 181):
        return math.pi / 180
    if n_beams in (360, 361):
        return math.pi / 360
    return math.pi / max(n_beams - 1, 1)


def read_carmen(path: str | Path, *, laser: str = "FLASER", max_range: float | None = None, stride: int = 1,
                rear_yaw_offset: float = 0.0) -> tuple[LaserScans, dict]:
    """Read the ``FLASER`` (front) or ``RLASER`` (rear) scans of a CARMEN log (plain or gzip).

    Line format: ``FLASER n r_1 … r_n x y theta odom_x odom_y odom_theta [ipc_timestamp host
    logger_timestamp]``. Ranges are metres; ``x y theta`` (metres, radians) is the laser pose used as
    the sensor pose (in corrected logs, the corrected pose). Beams start at −90° (the right) and run
    counter-clockwise (:func:`carmen_angle_increment`). The beam count comes from each line; all lines
    of one laser must agree. Scans are kept in file order; ``scan_time`` is the IPC timestamp (unreliable
    in some logs).

    Parameters
    ----------
    laser : {"FLASER", "RLASER"}
    max_range : float, optional
        Readings at or beyond this (metres) are max-range **no returns** (``+inf``). Default: 98 % of
        the largest reading in the log (the sensor's max-range code, e.g. 81.91 m for a SICK LMS, 51.x m
        for a PLS, 32.767 m).
    stride : int
        Keep every n-th scan.
    rear_yaw_offset : float
        Added to ``theta`` for RLASER scans (radians). CARMEN writes the rear laser's own pose (already
        turned by π) on RLASER lines, so the default is 0; use π for a log that wrote the robot pose.

    Raises
    ------
    InputFileError
        ``path:line`` for a malformed line (a non-number, a wrong count, a NaN pose, a negative range),
        ``path`` when the log has no such scans or mixes beam counts.
    """
    if laser not in ("FLASER", "RLASER"):
        raise ValueError(f"laser must be 'FLASER' or 'RLASER' (got {laser!r})")
    data = read_bytes(path)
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
    n = values[starts]
    bad_n = np.flatnonzero(~np.isfinite(n) | (n < 1) | (n != np.round(n)))
    if bad_n.size:
        k = int(bad_n[0])
        raise InputFileError(path, f"beam count must be a positive integer (got {n[k]!r})", int(file_lines[k]))
    n = n.astype(np.int64)
    need = n + 7  # count, ranges, x y theta, odom x y theta
    # with a host name: ipc_timestamp host logger_timestamp follow; without: at most a timestamp
    wrong = np.where(has_host, present != need + 2, (present < need) | (present > need + 1))
    if wrong.any():
        k = int(np.flatnonzero(wrong)[0])
        tail = "ipc_timestamp host logger_timestamp" if has_host[k] else "an optional timestamp"
        raise InputFileError(path, f"{laser} {n[k]} needs {n[k]} ranges, 6 pose numbers and {tail}; found "
                                   f"{present[k] - 1} numbers after the count", int(file_lines[k]))
    beams = int(n[0])
    mixed = np.flatnonzero(n != beams)
    if mixed.size:
        k = int(mixed[0])
        raise InputFileError(path, f"{laser} has {n[k]} beams here but {beams} on earlier lines; mixed beam "
                                   "counts are not supported", int(file_lines[k]))
    keep = np.arange(0, len(matches), stride)
    idx = starts[keep, None] + 1 + np.arange(beams)[None]
    ranges = values[idx]
    pose = values[starts[keep, None] + 1 + beams + np.arange(3)[None]]
    bad_pose = np.flatnonzero(~np.isfinite(pose).all(axis=1))
    if bad_pose.size:
        raise InputFileError(path, "pose x y theta is not finite (NaN or inf)", int(file_lines[keep[bad_pose[0]]]))
    neg = np.flatnonzero((ranges < 0).any(axis=1))
    if neg.size:
        raise InputFileError(path, "negative range", int(file_lines[keep[neg[0]]]))
    has_ts = present[keep] >= need[keep] + 1
    times = np.where(has_ts, values[np.minimum(starts[keep] + need[keep], values.size - 1)], np.nan)
    times = np.where(np.isfinite(times), times, keep.astype(np.float64))
    largest = float(np.nanmax(ranges)) if np.isfinite(ranges).any() else 0.0
    threshold = 0.98 * largest if max_range is None else float(max_range)
    no_return = ranges >= threshold
    out = ranges.astype(np.float32)
    out[no_return] = np.inf
    out[~np.isfinite(ranges) | (ranges == 0)] = np.nan
    theta = pose[:, 2] + (rear_yaw_offset if laser == "RLASER" else 0.0)
    position = np.column_stack([pose[:, 0], pose[:, 1], np.zeros(len(pose))])
    scans = LaserScans(times.astype(np.float64), position, yaw_rotations(theta), out, -math.pi / 2,
                       carmen_angle_increment(beams), 0.0, float(threshold))
    report = {**_beam_report(scans), "max_range": round(threshold, 3)}
    return scans, report


class CarmenParams(StageParams):
    path: InputPath = param(description="CARMEN log (.log or .log.gz)")
    laser: Literal["FLASER", "RLASER"] = param("FLASER", description="front or rear laser")
    max_range: float | None = param(None, unit="m", gt=0,
                                    description="readings >= this are no returns (default: 98 % of the largest "
                                                "reading, the sensor's max-range code)")
    stride: int = param(1, ge=1, le=100000, description="use every n-th scan")
    rear_yaw_offset: float = param(0.0, unit="rad", description="RLASER: added to theta (0: the line holds the "
                                                                "rear laser's own pose)")

    @model_validator(mode="after")
    def _check(self) -> CarmenParams:
        if "rear_yaw_offset" in self.model_fields_set and self.laser != "RLASER":
            raise ValueError("'rear_yaw_offset' only applies to laser 'RLASER'")
        return self


@stage("load.carmen", version=1, params=CarmenParams, outputs=("scans",),
       description="CARMEN log FLASER/RLASER scans (plain or gzip) with their poses; max-range = no return")
def run_carmen(inputs: dict, params: CarmenParams) -> dict:
    start = time.perf_counter()
    scans, report = read_carmen(params.path, laser=params.laser, max_range=params.max_range, stride=params.stride,
                                rear_yaw_offset=params.rear_yaw_offset)
    report["fps"] = round(scans.n_scans / max(time.perf_counter() - start, 1e-9), 1)
    return {"scans": scans, "report": report}

"""Laser scan geometry: ``depthimage_to_laserscan`` rows and the ``pointcloud_to_laserscan`` band.

A :class:`~stages.model.LaserScans` holds one range per beam (``+inf`` = no return, ``NaN`` = no valid
measurement, as ROS REP 117) and the 3D pose of each scan's sensor; the beams lie in the sensor's x-y
plane, counter-clockwise from its +x axis (REP 103 laser frame: x forward, y left, z up).
:func:`yaw_rotations` is written out rather than taken from ``scipy.spatial.transform`` (whose
quaternion route differs in the last bits).
"""

from __future__ import annotations

import math

import numpy as np

from ..classify.height import height_band_classes
from ..model import OBSTACLE, LaserScans
from .depth import clean_depth

#: camera (x right, y down, z forward) → laser (x forward, y left, z up): columns are the laser axes
CAMERA_TO_LASER = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def yaw_rotations(theta: np.ndarray) -> np.ndarray:
    """Rotations about +z.

    Parameters
    ----------
    theta : (N,) float
        Yaw angles, radians (counter-clockwise).

    Returns
    -------
    (N, 3, 3) float64
        The rotation matrices.

    Examples
    --------
    >>> np.round(yaw_rotations(np.array([np.pi / 2]))[0] @ [1.0, 0.0, 0.0], 12) + 0.0
    array([0., 1., 0.])
    """
    c, s = np.cos(theta), np.sin(theta)
    rot = np.zeros((len(theta), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    return rot


def scan_endpoints(scans: LaserScans, ranges: np.ndarray | None = None) -> np.ndarray:
    """Map-frame end points of every beam.

    Parameters
    ----------
    scans : LaserScans
        The scans and their sensor poses.
    ranges : (S, B) float, optional
        Ranges along the beams, metres; default: the scans' own ranges.

    Returns
    -------
    (S, B, 3) float64
        End points, metres (non-finite where the range is).

    Examples
    --------
    A scan at (1, 0) heading +y (yaw 90°): its first beam, 2 m straight ahead, ends at (1, 2):

    >>> scans = LaserScans(np.zeros(1), np.array([[1.0, 0, 0]]), yaw_rotations(np.array([np.pi / 2])),
    ...                    np.array([[2.0, np.inf]], np.float32), 0.0, np.pi / 2, 0.0, 10.0)
    >>> (scan_endpoints(scans)[0, 0].round(6) + 0.0).tolist()
    [1.0, 2.0, 0.0]
    """
    r = scans.ranges if ranges is None else ranges
    a = scans.angles()
    local = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # (B, 3) unit beams, sensor frame
    dirs = np.einsum("sij,bj->sbi", scans.sensor_rotation, local)
    with np.errstate(invalid="ignore"):  # an infinite range along a zero axis component
        return scans.sensor_position[:, None, :] + dirs * np.asarray(r, np.float64)[..., None]


def beam_report(scans: LaserScans) -> dict:
    """Count the scans' beams by kind.

    Parameters
    ----------
    scans : LaserScans
        Any scans.

    Returns
    -------
    dict
        ``scans``, ``beams`` (per scan), ``returns`` (finite ranges), ``no_return`` (+inf) and
        ``invalid`` (NaN) beams.

    Examples
    --------
    >>> scans = LaserScans(np.zeros(1), np.zeros((1, 3)), yaw_rotations(np.zeros(1)),
    ...                    np.array([[2.0, np.inf, np.nan, 0.5]], np.float32), 0.0, 0.1, 0.0, 10.0)
    >>> beam_report(scans)
    {'scans': 1, 'beams': 4, 'returns': 2, 'no_return': 1, 'invalid': 1}
    """
    r = scans.ranges
    return {"scans": scans.n_scans, "beams": scans.n_beams, "returns": int(np.isfinite(r).sum()),
            "no_return": int(np.isposinf(r).sum()), "invalid": int(np.isnan(r).sum())}


# -- depth image → scan (depthimage_to_laserscan) ----------------------------------------------------


def depth_image_scan_geometry(width: int, fx: float, cx: float) -> tuple[float, float, np.ndarray]:
    """Lay out the beams of ``depthimage_to_laserscan`` for an image ``width`` pixels wide.

    The angles of the outermost columns' rays on the row through ``cy`` are spread evenly over
    ``width`` beams; column ``u`` goes to beam ``int((-atan((u - cx) / fx) - angle_min) / increment)``
    (truncated, as the ROS node does, so a beam may take two columns or none).

    Parameters
    ----------
    width : int
        Image width, pixels.
    fx, cx : float
        Focal length and principal point x, pixels.

    Returns
    -------
    angle_min : float
        Angle of beam 0 (the right-most column), radians.
    angle_increment : float
        Radians between beams.
    column_bin : (W,) int64
        Beam of each image column.

    Examples
    --------
    >>> a_min, inc, bins = depth_image_scan_geometry(3, 1.0, 1.0)
    >>> round(a_min, 6), round(inc, 6), bins.tolist()
    (-0.785398, 0.785398, [2, 1, 0])
    """
    angle_max = math.atan2(cx, fx)  # left-most column (u = 0): positive, counter-clockwise
    angle_min = -math.atan2(width - 1 - cx, fx)
    increment = (angle_max - angle_min) / (width - 1)
    th = -np.arctan2(np.arange(width) - cx, fx)
    column_bin = np.clip(((th - angle_min) / increment).astype(np.int64), 0, width - 1)
    return angle_min, increment, column_bin


def _reduce_bins(r: np.ndarray, bins: np.ndarray, n_bins: int, *, range_min: float, range_max: float,
                 far_as_no_return: bool) -> np.ndarray:
    """Reduce each scan (a row of ``r``) to the minimum in-range value per bin.

    ``+inf`` where only readings beyond ``range_max`` fell (if ``far_as_no_return``); NaN where nothing
    valid fell.
    """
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
    """Convert depth images to laser ranges as the ROS ``depthimage_to_laserscan`` node does.

    The ``scan_height`` image rows starting at ``int(cy - scan_height // 2)`` are used; each pixel of
    column ``u`` with depth ``z`` (metres) gives ``x = (u - cx) z / fx`` and the range ``hypot(x, z)``
    in the camera's x-z plane; each beam keeps the minimum range within ``[range_min, range_max]``.

    Parameters
    ----------
    depth : (F, H, W) or (H, W) uint16 / float32
        Raw depth (``depth_scale`` units per metre); 0, 65535 and non-finite are invalid.
    fx, cx, cy : float
        Intrinsics, pixels.
    depth_scale : float
        Raw units per metre.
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

    Examples
    --------
    Row ``cy = 1`` of a 3-pixel-wide image (``fx = 1``, ``cx = 1``): column 0 at 1 m is √2 away along its ray
    and is beam 2 (the left); column 1 at 20 m is beyond ``range_max``, a no return; column 2 has no depth:

    >>> depth = np.array([[1000, 2000, 0], [1000, 20000, 65535], [0, 0, 0]], np.uint16)
    >>> ranges, angle_min, increment = depth_rows_to_ranges(depth, fx=1.0, cx=1.0, cy=1.0, depth_scale=1000.0)
    >>> [round(float(r), 4) for r in ranges], round(angle_min, 6), round(increment, 6)
    ([nan, inf, 1.4142], -0.785398, 0.785398)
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
    """Heading of cameras about map +z.

    The optical axis projected on the ground, or the image-up axis when the camera looks straight
    down or up.

    Parameters
    ----------
    rotation : (N, 3, 3) float
        Camera→map rotations.

    Returns
    -------
    (N,) float64
        Yaw angles, radians.

    Examples
    --------
    >>> camera_yaw(np.array([[[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]]))  # looking along +x
    array([0.])
    """
    fwd = rotation[:, :, 2]
    up_img = -rotation[:, :, 1]
    use = np.hypot(fwd[:, 0], fwd[:, 1]) > 1e-6
    vx = np.where(use, fwd[:, 0], up_img[:, 0])
    vy = np.where(use, fwd[:, 1], up_img[:, 1])
    return np.arctan2(vy, vx)


def points_to_band_ranges(points: np.ndarray, heights: np.ndarray, sensor_xy: np.ndarray, yaw: float, *,
                          min_obstacle_height: float, max_obstacle_height: float, angle_min: float,
                          angle_max: float, angle_increment: float, range_min: float, range_max: float,
                          far_as_no_return: bool = True, empty_as_no_return: bool = False) -> np.ndarray:
    """Make one level scan from the 3D points in a height band (``pointcloud_to_laserscan``).

    Points in the band (:func:`stages.classify.height.height_band_classes` OBSTACLE: heights within
    ``[min_obstacle_height, max_obstacle_height]``, inclusive; any sign, nothing is dropped for being at
    or below z = 0) are turned into a level scan about the sensor at ``sensor_xy`` heading ``yaw``: beam
    ``int((atan2(y, x) - angle_min) / angle_increment)`` keeps the smallest horizontal range
    ``hypot(x, y)`` within ``[range_min, range_max]``.

    Parameters
    ----------
    points : (N, 3) float
        Map frame, metres.
    heights : (N,) float
        Height of each point for the band (metres; above the floor, the sensor, or the map z).
    sensor_xy : (2,) float
        Sensor position on the map plane, metres.
    yaw : float
        Heading of the scan's +x axis, radians.
    min_obstacle_height, max_obstacle_height : float
        The band, metres.
    angle_min, angle_max, angle_increment : float
        The beams, radians.
    range_min, range_max : float
        Valid ranges, metres.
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

    Examples
    --------
    Beams at 0°, 45°, 90°: beam 0 keeps the nearer of its two points (2 m), beam 1 the point at (1, 1);
    the only point at 90° is 2 m high, above the band, so beam 2 is NaN:

    >>> points = np.array([[2.0, 0, 0.5], [1.0, 1.0, 0.5], [3.0, 0, 0.5], [0, 1.5, 2.0]])
    >>> ranges = points_to_band_ranges(points, points[:, 2], np.zeros(2), 0.0, min_obstacle_height=0.1,
    ...                                max_obstacle_height=1.0, angle_min=0.0, angle_max=np.pi / 2,
    ...                                angle_increment=np.pi / 4, range_min=0.1, range_max=5.0)
    >>> [round(float(r), 4) for r in ranges]
    [2.0, 1.4142, nan]
    """
    n_bins = int(round((angle_max - angle_min) / angle_increment)) + 1
    band = height_band_classes(heights, min_obstacle_height=min_obstacle_height,
                               max_obstacle_height=max_obstacle_height) == OBSTACLE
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

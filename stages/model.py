"""The small set of typed containers every stage speaks.

Every loader turns its input into a :class:`PointMap` (sensor frames + observed points + which frame
observed which point + a class per point); every grid stage produces a :class:`CounterGrid`,
:class:`ProbabilityGrid` or :class:`TernaryGrid` that carries its :class:`GridGeometry`. The containers
are plain frozen dataclasses of NumPy arrays and scalars, so the cache can store them without pickle
and other projects can build them by hand.

Grid conventions (used everywhere in cloudgrid):

- the map frame is right-handed with z up; the grid lies in its x-y plane;
- ``array[iy, ix]`` with ``ix`` along +x and ``iy`` along +y, so **row 0 is the bottom** (y_min) of the
  map; images written for people or for map_server are flipped so that row 0 is the top;
- cell ``(ix, iy)`` covers ``[origin_x + ix*res, origin_x + (ix+1)*res)`` and likewise in y.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

# Point classes (PointMap.point_class).
OBSTACLE = 0  #: adds occupied evidence at its cell, and visits along its ray
GROUND = 1  #: evidence of free floor: visits only, never occupied
IGNORED = 2  #: not used by the grid (e.g. above the robot, filtered out)

# Ternary cell values (TernaryGrid.cells), as in nav_msgs/OccupancyGrid.
FREE = 0
OCCUPIED = 100
UNKNOWN = -1


@dataclass(frozen=True)
class PointMap:
    """Sensor frames, the points they observed, and the links between them.

    Attributes
    ----------
    frame_time : (F,) float64
        Timestamp of each frame (keyframe, depth frame, scan), in seconds or the source's unit.
    frame_position : (F, 3) float64
        Sensor centre of each frame in the map's frame, in map units (metres for metric data).
    frame_rotation : (F, 3, 3) float64
        Sensor→world rotation of each frame (columns are the sensor axes in the world).
    points : (P, 3) float64
        Point positions in the map's frame, in map units.
    point_class : (P,) uint8
        :data:`OBSTACLE`, :data:`GROUND` or :data:`IGNORED` per point.
    obs_frame, obs_point : (E,) int32
        Observation links: frame ``obs_frame[k]`` observed point ``obs_point[k]``. Sorted by frame.
    up : str
        Which axis of this frame points up: ``"+z"`` once a ``transform.*`` stage has put the map in the
        z-up ground frame, or the source's own up axis (ORB-SLAM: ``"-y"``) before.
    units : str
        ``"m"`` for metric data, ``"slam"`` for an arbitrary monocular scale.
    scale : float or None
        Metres per unit of a ``"slam"`` map when known, else None (``observation_range.metres_per_unit``).
    """

    frame_time: np.ndarray
    frame_position: np.ndarray
    frame_rotation: np.ndarray
    points: np.ndarray
    point_class: np.ndarray
    obs_frame: np.ndarray
    obs_point: np.ndarray
    up: str = "+z"
    units: str = "m"
    scale: float | None = None

    def __post_init__(self) -> None:
        n_frames = len(self.frame_time)
        if self.frame_position.shape != (n_frames, 3):
            raise ValueError(f"frame_position must be ({n_frames}, 3), got {self.frame_position.shape}")
        if self.frame_rotation.shape != (n_frames, 3, 3):
            raise ValueError(f"frame_rotation must be ({n_frames}, 3, 3), got {self.frame_rotation.shape}")
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points must be (P, 3), got {self.points.shape}")
        if self.point_class.shape != (len(self.points),):
            raise ValueError(f"point_class must be ({len(self.points)},), got {self.point_class.shape}")
        if self.obs_frame.shape != self.obs_point.shape:
            raise ValueError("obs_frame and obs_point must have the same length")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return len(self.frame_time)

    @property
    def n_points(self) -> int:
        """Number of points."""
        return len(self.points)

    @property
    def n_observations(self) -> int:
        """Number of (frame, point) observations."""
        return len(self.obs_frame)

    def frame_indptr(self) -> np.ndarray:
        """CSR row pointer over frames: observations of frame ``f`` are ``indptr[f]:indptr[f+1]``."""
        counts = np.bincount(self.obs_frame, minlength=self.n_frames)
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def replace(self, **changes) -> PointMap:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def select_points(self, keep: np.ndarray) -> PointMap:
        """The cloud with only the points where ``keep`` (bool mask or indices); links follow them."""
        mask = np.zeros(self.n_points, dtype=bool)
        mask[keep] = True
        return self.merge_points(np.where(mask, np.cumsum(mask) - 1, -1), self.points[mask], self.point_class[mask])

    def merge_points(self, old_to_new: np.ndarray, points: np.ndarray, point_class: np.ndarray) -> PointMap:
        """Re-index points: old point ``i`` becomes new point ``old_to_new[i]`` (-1 = dropped).

        Observations follow their points; when several old points merge into one, the new point is
        observed by the union of their observers (each frame once).
        """
        new_point = np.asarray(old_to_new)[self.obs_point]
        kept = new_point >= 0
        obs_frame, obs_point = sort_observations(self.obs_frame[kept], new_point[kept])
        if obs_frame.size:
            first = np.ones(obs_frame.size, dtype=bool)
            first[1:] = (obs_frame[1:] != obs_frame[:-1]) | (obs_point[1:] != obs_point[:-1])
            obs_frame, obs_point = obs_frame[first], obs_point[first]
        return dataclasses.replace(self, points=np.asarray(points, np.float64),
                                   point_class=np.asarray(point_class, np.uint8),
                                   obs_frame=obs_frame, obs_point=obs_point)

    def observer_mean(self, per_frame: np.ndarray) -> np.ndarray:
        """Mean over each point's observing frames of a per-frame value (NaN for unobserved points)."""
        total = np.bincount(self.obs_point, weights=per_frame[self.obs_frame], minlength=self.n_points)
        count = np.bincount(self.obs_point, minlength=self.n_points)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / count, np.nan)


def sort_observations(obs_frame: np.ndarray, obs_point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the observation links sorted by frame (then point), as int32.

    >>> sort_observations(np.array([1, 0, 1]), np.array([5, 7, 2]))
    (array([0, 1, 1], dtype=int32), array([7, 2, 5], dtype=int32))
    """
    order = np.lexsort((obs_point, obs_frame))
    return obs_frame[order].astype(np.int32), obs_point[order].astype(np.int32)


@dataclass(frozen=True)
class GridGeometry:
    """Where a grid lies in the map frame.

    Attributes
    ----------
    origin_x, origin_y : float
        Map coordinates of the lower-left corner of cell (0, 0), in map units.
    resolution : float
        Cell size, in map units per cell (metres per cell for metric maps).
    width, height : int
        Number of cells along x and along y.
    yaw : float
        Rotation of the lattice about ``(origin_x, origin_y)``, radians counter-clockwise: a map_server
        YAML's ``origin[2]``, kept as metadata as Nav2 keeps it. The methods below work in the
        lattice's own (unrotated) frame; ``eval.compare`` applies the yaw. 0 on every grid cloudgrid builds.
    metres_per_unit : float or None
        The metric scale carried from the cloud (None: unknown, or read from disk); not compared.
    """

    origin_x: float
    origin_y: float
    resolution: float
    width: int
    height: int
    yaw: float = 0.0
    metres_per_unit: float | None = field(default=None, compare=False)

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the NumPy shape of a grid array."""
        return (self.height, self.width)

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell indices ``(ix, iy)`` of map points ``xy`` (N, 2); may fall outside the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([self._index(xy[:, 0], self.origin_x), self._index(xy[:, 1], self.origin_y)], axis=1)

    def _index(self, v: np.ndarray, origin: float) -> np.ndarray:
        # an origin on the lattice of whole cells (automatic extents are) indexes the global lattice, so
        # that grids that differ only by a whole-cell offset put every point in the same cell, even a
        # point exactly on a cell border, where floor((v - origin) / res) would round either way
        k = origin / self.resolution
        if abs(k - round(k)) < 1e-9:
            return np.floor(v / self.resolution).astype(np.int64) - int(round(k))
        return np.floor((v - origin) / self.resolution).astype(np.int64)

    def inside(self, cells: np.ndarray) -> np.ndarray:
        """Boolean mask of the cells ``(ix, iy)`` that lie inside the grid."""
        return (cells[:, 0] >= 0) & (cells[:, 0] < self.width) & (cells[:, 1] >= 0) & (cells[:, 1] < self.height)

    def cell_centres(self, cells: np.ndarray) -> np.ndarray:
        """Map coordinates of the centres of cells ``(ix, iy)``."""
        return np.stack([self.origin_x + (cells[:, 0] + 0.5) * self.resolution,
                         self.origin_y + (cells[:, 1] + 0.5) * self.resolution], axis=1)


@dataclass(frozen=True)
class CounterGrid:
    """Ray-casting evidence: how often each cell was seen and how often it was hit.

    Attributes
    ----------
    geometry : GridGeometry
    visit : (H, W) int32
        Number of (per-keyframe, with local counters) votes of rays that crossed or ended in the cell.
    occupied : (H, W) int32
        Number of votes of obstacle points that fell in the cell; ``occupied <= visit``.
    frame_xy : (F, 2) float64
        Sensor positions on the ground plane, for drawing the trajectory.
    """

    geometry: GridGeometry
    visit: np.ndarray
    occupied: np.ndarray
    frame_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class ProbabilityGrid:
    """Per-cell probability that the cell is free; NaN where unknown.

    Attributes
    ----------
    geometry : GridGeometry
    p_free : (H, W) float32
        ``1 - occupied / visit`` where the cell has enough visits, NaN elsewhere.
    frame_xy : (F, 2) float64
    """

    geometry: GridGeometry
    p_free: np.ndarray
    frame_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class TernaryGrid:
    """A free / occupied / unknown map.

    Attributes
    ----------
    geometry : GridGeometry
    cells : (H, W) int8
        :data:`FREE` (0), :data:`OCCUPIED` (100) or :data:`UNKNOWN` (-1), as nav_msgs/OccupancyGrid.
    p_free : (H, W) float32
        The probabilities the ternary map was cut from (NaN = unknown); kept so exporters can write
        probabilities (map_server ``mode: scale``) and not only the three classes.
    frame_xy : (F, 2) float64
    """

    geometry: GridGeometry
    cells: np.ndarray
    p_free: np.ndarray
    frame_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class FileSet:
    """Files an export stage wrote, by role (``{"yaml": "/abs/map.yaml", "image": ...}``)."""

    paths: dict = field(default_factory=dict)


@dataclass(frozen=True)
class LaserScans:
    """Planar range scans, each with the 3D pose of its sensor (the ``scans`` artifact).

    Each scan lies in the x-y plane of its sensor frame (ROS REP 103 laser frame: x forward, y left,
    z up). Beam ``b`` points at ``angle_min + b * angle_increment`` radians from the sensor's +x axis,
    counter-clockwise about its +z axis. A level 2D laser has ``sensor_rotation`` = a yaw rotation; a
    scan taken from a tilted depth camera keeps the camera's tilt, and the grid stages project its
    beams onto the map's x-y plane.

    Attributes
    ----------
    scan_time : (S,) float64
        Timestamp of each scan (seconds, or the file order where the source's clock is unreliable).
    sensor_position : (S, 3) float64
        Sensor centre in the map frame, metres.
    sensor_rotation : (S, 3, 3) float64
        Sensor→map rotation (columns: the sensor's x, y, z axes in the map frame).
    ranges : (S, B) float32
        Range of each beam along the beam, metres, encoded as ROS ``sensor_msgs/LaserScan`` (REP 117):
        a finite value is a return; ``+inf`` means **no return** (max-range: nothing was hit within the
        sensor's range; the grid clears free space along it and marks nothing occupied); ``NaN`` means
        no valid measurement (ignored).
    angle_min : float
        Angle of beam 0, radians.
    angle_increment : float
        Angle between neighbouring beams, radians (positive: counter-clockwise).
    range_min, range_max : float
        The sensor's valid range, metres; finite ranges lie in ``[range_min, range_max]``.
    units : {"m"}
    """

    scan_time: np.ndarray
    sensor_position: np.ndarray
    sensor_rotation: np.ndarray
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    units: str = "m"

    def __post_init__(self) -> None:
        n = len(self.scan_time)
        if self.sensor_position.shape != (n, 3):
            raise ValueError(f"sensor_position must be ({n}, 3), got {self.sensor_position.shape}")
        if self.sensor_rotation.shape != (n, 3, 3):
            raise ValueError(f"sensor_rotation must be ({n}, 3, 3), got {self.sensor_rotation.shape}")
        if self.ranges.ndim != 2 or self.ranges.shape[0] != n:
            raise ValueError(f"ranges must be ({n}, B), got {self.ranges.shape}")

    @property
    def n_scans(self) -> int:
        """Number of scans."""
        return len(self.scan_time)

    @property
    def n_beams(self) -> int:
        """Beams per scan."""
        return self.ranges.shape[1]

    def angles(self) -> np.ndarray:
        """(B,) beam angles in the sensor frame, radians."""
        return self.angle_min + self.angle_increment * np.arange(self.n_beams)

    def replace(self, **changes) -> LaserScans:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class DepthFrames:
    """Depth images with their camera poses and pinhole intrinsics (the ``depth`` artifact).

    Cameras follow the optical convention: x right, y down, z forward (along the optical axis).

    Attributes
    ----------
    frame_time : (F,) float64
        Timestamp of each frame (seconds, or the frame number where the source has no clock).
    frame_position : (F, 3) float64
        Camera centre in the map frame, metres.
    frame_rotation : (F, 3, 3) float64
        Camera→map rotation.
    depth : (F, H, W) uint16 or float32
        Depth along the optical axis (z, not the ray length) in the source's raw unit:
        ``metres = depth / depth_scale``. ``0`` and non-finite values are invalid (no measurement).
        May be ``(F, 0, 0)`` when the loader was asked for points only.
    depth_scale : float
        Raw units per metre (1000 for millimetres, 5000 for TUM RGB-D, 1 for metres).
    fx, fy, cx, cy : float
        Pinhole intrinsics of the depth camera, pixels (column ``u`` = ``fx * x / z + cx``).
    up : str
        ``"+z"``: the map frame is z up.
    units : {"m"}
    """

    frame_time: np.ndarray
    frame_position: np.ndarray
    frame_rotation: np.ndarray
    depth: np.ndarray
    depth_scale: float
    fx: float
    fy: float
    cx: float
    cy: float
    up: str = "+z"
    units: str = "m"

    def __post_init__(self) -> None:
        n = len(self.frame_time)
        if self.frame_position.shape != (n, 3):
            raise ValueError(f"frame_position must be ({n}, 3), got {self.frame_position.shape}")
        if self.frame_rotation.shape != (n, 3, 3):
            raise ValueError(f"frame_rotation must be ({n}, 3, 3), got {self.frame_rotation.shape}")
        if self.depth.ndim != 3 or self.depth.shape[0] != n:
            raise ValueError(f"depth must be ({n}, H, W), got {self.depth.shape}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return len(self.frame_time)

    @property
    def has_images(self) -> bool:
        """Whether the depth images themselves are kept (not only their poses)."""
        return self.depth.shape[1] > 0 and self.depth.shape[2] > 0

"""3D scans (lidar sweeps, point clouds from a bag, back-projected depth frames) → one cloud, scan by scan.

Each scan arrives as points in its sensor frame with the sensor → map pose. :class:`ScanMapBuilder` keeps
only what the map needs of it, one scan at a time, so memory grows with the kept points, never with the
raw sweeps:

1. **range limits**: points nearer than ``min_range`` or farther than ``max_range`` from the sensor
   (metres, in the sensor frame) are dropped, and so are non-finite points;
2. **map frame**: ``p ↦ R p + t``;
3. **voxel down-sampling** with Open3D (``voxel_down_sample``, ``voxel_size`` metres, map frame);
4. **ground and the height band**: ``ground="ransac"`` finds the scan's floor plane with Open3D RANSAC
   (``segment_plane``, through :func:`stages.transform.floor.find_floor`): a plane within
   ``ground_max_tilt_deg`` of map +z, below the sensor; its inliers become
   :data:`~stages.model.GROUND`. ``ground="band"`` classifies by height with
   :func:`stages.classify.height.height_band_classes`; with RANSAC the band, when given, classifies
   the other points, and heights ``above the floor`` are then distances above the scan's own plane.
   Without either, every point is an :data:`~stages.model.OBSTACLE`.

Every kept point is observed by its scan (the frame), so the result is the same ``cloud`` artifact the
other 3D sources make.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..classify.height import height_band_classes, reference_heights
from ..errors import InputFileError
from ..io.scan_poses import read_poses
from ..io.scans import list_scan_files, match_scans, read_scan_file
from ..model import GROUND, IGNORED, OBSTACLE, PointMap
from ..progress import ProgressCallback, tracked
from .floor import estimate_floor_height, find_floor

GROUND_METHODS = ("none", "ransac", "band")
#: RANSAC planes peeled off per scan looking for the floor (walls and ceilings may be larger)
GROUND_ATTEMPTS = 2
#: RANSAC runs on at most this many of a scan's points (every k-th); the inliers are then taken among all
RANSAC_SAMPLE = 5_000


def _check_options(ground: str, band: tuple | None, min_range: float, max_range: float | None,
                   voxel_size: float) -> None:
    if ground not in GROUND_METHODS:
        raise ValueError(f"ground must be one of {', '.join(GROUND_METHODS)} (got {ground!r})")
    if ground == "band" and band is None:
        raise ValueError("ground 'band' needs the height band: min_obstacle_height and max_obstacle_height")
    if min_range < 0 or (max_range is not None and not min_range < max_range):
        raise ValueError(f"need 0 <= min_range < max_range (got {min_range}, {max_range})")
    if voxel_size < 0:
        raise ValueError(f"voxel_size must be >= 0 (got {voxel_size})")


class ScanMapBuilder:
    """Collects 3D scans one at a time into a :class:`~stages.model.PointMap` (see the module docs).

    Parameters
    ----------
    min_range, max_range : float
        Range limits from the sensor, metres (``max_range`` None: no limit).
    voxel_size : float
        Voxel edge for the per-scan down-sampling, metres (0: off).
    ground : {"none", "ransac", "band"}
        How ground points are found.
    ground_distance : float
        RANSAC inlier distance to the plane, metres.
    ground_max_tilt_deg : float
        Largest tilt of a floor plane from map +z, degrees.
    ground_iterations : int
        RANSAC iterations per plane.
    seed : int
        RANSAC seed (the result is reproducible).
    min_obstacle_height, max_obstacle_height : float, optional
        The height band, metres (both or neither).
    height_reference : {"floor", "sensor", "map"}
        Band heights above the floor, relative to the scan's sensor, or the map z.
    floor_height : float, optional
        Map z of the floor for ``"floor"``; None with RANSAC: each scan's plane.

    Examples
    --------
    >>> b = ScanMapBuilder(max_range=5.0)
    >>> b.add(0.0, np.array([[1.0, 0.0, 0.0], [9.0, 0.0, 0.0]]), np.eye(4))
    >>> cloud, report = b.result()
    >>> cloud.points, report["out_of_range"]
    (array([[1., 0., 0.]]), 1)
    """

    def __init__(self, *, min_range: float = 0.0, max_range: float | None = None, voxel_size: float = 0.0,
                 ground: str = "none", ground_distance: float = 0.05, ground_max_tilt_deg: float = 10.0,
                 ground_iterations: int = 200, seed: int = 0, min_obstacle_height: float | None = None,
                 max_obstacle_height: float | None = None, height_reference: str = "floor",
                 floor_height: float | None = None) -> None:
        band = None if min_obstacle_height is None else (min_obstacle_height, max_obstacle_height)
        _check_options(ground, band, min_range, max_range, voxel_size)
        if ground == "band" and height_reference == "floor" and floor_height is None:
            raise ValueError("height_reference 'floor' without RANSAC needs floor_height (see sample_floor_height)")
        self.min_range, self.max_range, self.voxel_size = min_range, max_range, voxel_size
        self.ground, self.band = ground, band
        self.ransac = {"distance_threshold": ground_distance, "max_tilt_deg": ground_max_tilt_deg,
                       "num_iterations": ground_iterations, "seed": seed, "attempts": GROUND_ATTEMPTS}
        self.height_reference, self.floor_height = height_reference, floor_height
        self._times, self._poses, self._points, self._classes = [], [], [], []
        self._last_plane: tuple[np.ndarray, float] | None = None
        self.counts = {"points_read": 0, "out_of_range": 0, "non_finite": 0, "scans_without_ground": 0}

    def preprocess(self, points: np.ndarray, sensor_to_map: np.ndarray) -> np.ndarray:
        """Steps 1–3 on one scan: its kept points in the map frame, (N, 3) float64."""
        pts = np.asarray(points, np.float64)
        finite = np.isfinite(pts).all(axis=1)
        r2 = np.einsum("ij,ij->i", pts, pts)
        keep = finite & (r2 >= self.min_range ** 2)
        if self.max_range is not None:
            keep &= r2 <= self.max_range ** 2
        self.counts["points_read"] += len(pts)
        self.counts["non_finite"] += int((~finite).sum())
        self.counts["out_of_range"] += int((finite & ~keep).sum())
        # einsum, not @: a BLAS product of a tall (N, 3) array spins up every BLAS thread for nothing
        world = np.einsum("ij,kj->ik", pts[keep], sensor_to_map[:3, :3]) + sensor_to_map[:3, 3]
        if self.voxel_size > 0 and len(world):
            import open3d as o3d

            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(world))
            world = np.asarray(pcd.voxel_down_sample(float(self.voxel_size)).points, np.float64)
        return world

    def classify(self, world: np.ndarray, sensor_z: float) -> np.ndarray:
        """Step 4 on one scan's map-frame points: their classes (N,) uint8."""
        classes = np.full(len(world), OBSTACLE, np.uint8)
        plane = found = None
        if len(world) == 0:
            return classes
        if self.ground == "ransac":
            step = max(1, -(-len(world) // RANSAC_SAMPLE))
            found = find_floor(world[::step], below=sensor_z, **self.ransac)
            if found is None:
                self.counts["scans_without_ground"] += 1
                plane = self._last_plane
            else:
                plane = self._last_plane = (found["normal"], found["offset"])
                found = np.abs(np.einsum("ij,j->i", world, plane[0]) + plane[1]) <= self.ransac["distance_threshold"]
        if self.band is not None:
            if self.height_reference == "floor" and self.floor_height is None:
                if plane is None:  # no plane found yet: this scan's own lowest dense level
                    try:
                        heights = world[:, 2] - estimate_floor_height(world[:, 2])
                    except ValueError as exc:
                        raise ValueError(f"a scan has no floor plane and no floor height ({exc}); give "
                                         "floor_height") from None
                else:
                    heights = np.einsum("ij,j->i", world, plane[0]) + plane[1]
            else:
                heights = reference_heights(world[:, 2], height_reference=self.height_reference,
                                            floor_height=self.floor_height, sensor_z=sensor_z)
            classes = height_band_classes(heights, min_obstacle_height=self.band[0],
                                          max_obstacle_height=self.band[1])
        if found is not None:
            classes[found] = GROUND
        return classes

    def add(self, time: float, points: np.ndarray, sensor_to_map: np.ndarray) -> None:
        """Add one scan: ``points`` (N, 3) in its sensor frame (metres), ``sensor_to_map`` (4, 4)."""
        world = self.preprocess(points, sensor_to_map)
        self._classes.append(self.classify(world, float(sensor_to_map[2, 3])))
        self._points.append(world)
        self._times.append(float(time))
        self._poses.append(np.asarray(sensor_to_map, np.float64))

    def result(self, *, units: str = "m") -> tuple[PointMap, dict]:
        """The cloud of every scan added, and the report (point counts per step and class)."""
        n = len(self._times)
        poses = np.asarray(self._poses, np.float64).reshape(n, 4, 4)
        counts = np.array([len(p) for p in self._points], np.int64)
        points = np.concatenate(self._points) if n else np.zeros((0, 3))
        classes = np.concatenate(self._classes) if n else np.zeros(0, np.uint8)
        cloud = PointMap(np.asarray(self._times, np.float64), poses[:, :3, 3].copy(), poses[:, :3, :3].copy(),
                         points, classes, np.repeat(np.arange(n, dtype=np.int32), counts),
                         np.arange(len(points), dtype=np.int32), up="+z", units=units)
        report = {"scans": n, **self.counts, "points": int(len(points)),
                  "obstacle": int((classes == OBSTACLE).sum()), "ground": int((classes == GROUND).sum()),
                  "ignored": int((classes == IGNORED).sum())}
        if self.ground != "ransac":
            report.pop("scans_without_ground")
        if self.floor_height is not None:
            report["floor_height"] = round(float(self.floor_height), 4)
        return cloud, report


def sample_floor_height(scans: Iterable[tuple[np.ndarray, np.ndarray]], *, min_range: float = 0.0,
                        max_range: float | None = None, voxel_size: float = 0.0) -> float:
    """The floor's map z from a few scans: :func:`~stages.transform.floor.estimate_floor_height` of
    their points after the range limits and the voxel grid.

    Parameters
    ----------
    scans : iterable of (points (N, 3), sensor_to_map (4, 4))
        Sample scans, points in their sensor frame (metres).
    min_range, max_range, voxel_size : float
        As :class:`ScanMapBuilder`.

    Returns
    -------
    float
        The floor height, metres.

    Examples
    --------
    Three of the four points lie on the floor level 1.5 m below the sensor:

    >>> scan = np.array([[1.0, 0, -1.5], [2.0, 0, -1.5], [3.0, 0, -1.5], [1.0, 0, 0.5]])
    >>> sample_floor_height([(scan, np.eye(4))])
    -1.5
    """
    builder = ScanMapBuilder(min_range=min_range, max_range=max_range, voxel_size=voxel_size)
    z = [builder.preprocess(points, pose)[:, 2] for points, pose in scans]
    try:
        return estimate_floor_height(np.concatenate(z) if z else np.zeros(0))
    except ValueError as exc:
        raise ValueError(f"cannot find the floor ({exc}); give 'floor_height'") from None


def sample_indices(n: int, k: int = 8) -> np.ndarray:
    """Up to ``k`` indices spread evenly over ``range(n)``.

    >>> sample_indices(20, 4)
    array([ 0,  6, 13, 19])
    """
    return np.unique(np.linspace(0, max(n - 1, 0), min(n, k)).round().astype(np.int64))


def build_scan_map(scans: Iterable[tuple[float, np.ndarray, np.ndarray]], *, total: int,
                   progress: ProgressCallback | None = None, description: str = "3D scans", **options
                   ) -> tuple[PointMap, dict]:
    """Build the cloud of a sequence of 3D scans, reading them one at a time.

    Parameters
    ----------
    scans : iterable of (time s, points (N, 3) in the sensor frame, sensor_to_map (4, 4))
        The scans, in order; each is dropped once added.
    total : int
        How many there are (for ``progress``).
    progress : ProgressCallback, optional
        Told after each scan.
    description : str
        The step's name for ``progress``.
    **options
        :class:`ScanMapBuilder`'s parameters.

    Returns
    -------
    cloud : PointMap
        Frames = scans (sensor poses), points in the map frame, each observed by its scan.
    report : dict
        ``scans``, ``points_read``, ``out_of_range``, ``non_finite``, ``points`` and the class counts.

    Examples
    --------
    One scan from a sensor 1 m up: the point 50 m away is beyond ``max_range``; of the two kept points
    (map z 0 and 1) the one below the band's 0.1 is ground (class 1), the other an obstacle (class 0):

    >>> pose = np.eye(4)
    >>> pose[2, 3] = 1.0
    >>> scan = np.array([[1.0, 0, -1.0], [2.0, 0, 0.0], [50.0, 0, 0]])
    >>> cloud, report = build_scan_map([(0.0, scan, pose)], total=1, max_range=10.0, min_obstacle_height=0.1,
    ...                                max_obstacle_height=2.0, height_reference="map")
    >>> cloud.points.tolist(), cloud.point_class.tolist(), report["out_of_range"]
    ([[1.0, 0.0, 0.0], [2.0, 0.0, 1.0]], [1, 0], 1)
    """
    builder = ScanMapBuilder(**options)
    for time, points, pose in tracked(scans, total=total, description=description, progress=progress):
        builder.add(time, points, pose)
    return builder.result()


def load_scan_sequence(folder: str | Path, poses: str | Path, *, pattern: str = "*", pose_format: str = "auto",
                       times_path: str | Path | None = None, pose_columns: dict[str, str] | None = None,
                       match: str = "auto", timestamp_tolerance: float = 0.05,
                       sensor_to_body: np.ndarray | None = None, stride: int = 1,
                       progress: ProgressCallback | None = None, **options) -> tuple[PointMap, dict]:
    r"""Load a folder of 3D scans with their poses into one cloud (:mod:`stages.io.scans` formats).

    Parameters
    ----------
    folder : str or Path
        The scans; ``pattern`` globs their names.
    poses : str or Path
        The pose file, body → world (``pose_format``, ``times_path``, ``pose_columns``: see
        :func:`stages.io.scan_poses.read_poses`).
    match, timestamp_tolerance
        How scans find their poses (:func:`stages.io.scans.match_scans`; seconds).
    sensor_to_body : (4, 4) float, optional
        The sensor's mount on the body the poses describe (identity: the poses are the sensor's).
    stride : int
        Use every n-th scan file.
    progress : ProgressCallback, optional
    **options
        :class:`ScanMapBuilder`'s parameters; with the band on ``height_reference="floor"``, no
        ``floor_height`` and no RANSAC, the floor is estimated from up to 8 scans first.

    Returns
    -------
    cloud : PointMap
    report : dict
        The builder's counts, ``pose_format``, ``match`` and ``unmatched_scans``.

    Examples
    --------
    Two XYZ scans of the same two points, the second taken 5 m further along x (KITTI poses, matched
    by index):

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     for k in range(2):
    ...         _ = (Path(d) / f"scan{k}.xyz").write_text("1 0 0\n2 0 0\n")
    ...     _ = (Path(d) / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 5 0 1 0 0 0 0 1 0\n")
    ...     cloud, report = load_scan_sequence(d, Path(d) / "poses.txt")
    >>> cloud.points[:, 0].tolist(), report["pose_format"], report["match"]
    ([1.0, 2.0, 6.0, 7.0], 'kitti', 'index')
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1 (got {stride})")
    paths = list_scan_files(folder, pattern)[::stride]
    times, positions, rotations, fmt = read_poses(poses, pose_format, times_path=times_path, columns=pose_columns)
    index, mode = match_scans(paths, times, len(positions), match=match, tolerance=timestamp_tolerance)
    kept = np.flatnonzero(index >= 0)
    if kept.size == 0:
        raise InputFileError(folder, f"no scan has a pose within {timestamp_tolerance} s (first scan "
                                     f"{paths[0].name}; poses from {times.min():.6f} to {times.max():.6f} s)")
    body = np.tile(np.eye(4), (len(positions), 1, 1))
    body[:, :3, :3], body[:, :3, 3] = rotations, positions
    mount = np.eye(4) if sensor_to_body is None else np.asarray(sensor_to_body, np.float64)
    sensor = body[index[kept]] @ mount
    scan_time = (times[index[kept]] if times is not None else index[kept]).astype(np.float64)
    files = [paths[k] for k in kept]
    if needs_floor_sample(options):
        sample = sample_indices(len(files))
        options["floor_height"] = sample_floor_height(
            ((read_scan_file(files[k]), sensor[k]) for k in sample), min_range=options.get("min_range", 0.0),
            max_range=options.get("max_range"), voxel_size=options.get("voxel_size", 0.0))
    scans = ((scan_time[k], read_scan_file(files[k]), sensor[k]) for k in range(len(files)))
    cloud, report = build_scan_map(scans, total=len(files), progress=progress, description="lidar scans",
                                   **options)
    report.update(pose_format=fmt, match=mode, unmatched_scans=int(len(paths) - kept.size))
    return cloud, report


def needs_floor_sample(options: dict) -> bool:
    """Whether the builder ``options`` need :func:`sample_floor_height` first: a band above an unknown floor
    without RANSAC planes.

    >>> needs_floor_sample({"min_obstacle_height": 0.1}), needs_floor_sample({"min_obstacle_height": 0.1,
    ...                                                                       "floor_height": 0.0})
    (True, False)
    """
    return (options.get("min_obstacle_height") is not None and options.get("ground", "none") != "ransac"
            and options.get("height_reference", "floor") == "floor" and options.get("floor_height") is None)

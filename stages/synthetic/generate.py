"""``load.synthetic`` in one call: the procedural scene, the sensor data asked for, the exact ground truth.

:func:`generate` makes the building (:func:`~stages.synthetic.building.make_scene`), its exact ground
truth (:mod:`stages.synthetic.truth`) and, as asked, the depth frames and laser scans
(:mod:`stages.synthetic.sensors`) and the sparse feature map (:mod:`stages.synthetic.features`), and
records which cells the depth camera saw.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..model import FREE, OCCUPIED, UNKNOWN, DepthFrames, LaserScans, PointMap, TernaryGrid
from .building import Scene, make_scene, raycasting_scene
from .features import feature_map
from .sensors import DepthCamera, cast_laser_scans, render_depth
from .truth import ObservedArea, ground_truth_cells, observable_cells, scene_geometry, ternary_of

# the default depth camera, a Kinect v1 (640 × 480): one instance (DepthCamera is frozen)
_DEFAULT_CAMERA = DepthCamera()


@dataclass(frozen=True)
class Generated:
    """What :func:`generate` makes.

    Attributes
    ----------
    scene : Scene
    cloud : PointMap or None
        The sparse feature map (None unless asked for).
    depth : DepthFrames or None
        The depth frames, uint16 millimetres (None unless asked for).
    scans : LaserScans or None
        The laser scans (None unless asked for).
    truth : TernaryGrid
        The exact ground truth over the whole building.
    observed : (H, W) bool
        Cells of ``truth`` the depth camera saw (all False without depth).
    report : dict
        Counts, the grid, and the seconds each part took (``*_s``).
    observable : TernaryGrid or None
        ``truth`` with only the obstacle surfaces a sensor can see occupied, the inside of solids
        unknown (:func:`~stages.synthetic.truth.observable_cells`).
    """

    scene: Scene
    cloud: PointMap | None
    depth: DepthFrames | None
    scans: LaserScans | None
    truth: TernaryGrid  #: the exact ground truth over the whole building
    observed: np.ndarray  #: (H, W) bool, cells the depth camera saw (all False without depth)
    report: dict
    observable: TernaryGrid | None = None  #: the obstacle surfaces only (insides of solids unknown)


def _timed(timings: dict, report: dict, key: str, make, *args, **kwargs):
    """``make(*args, **kwargs)``'s artifact; its report goes into ``report``, its seconds into ``timings``."""
    t0 = time.perf_counter()
    out, rep = make(*args, **kwargs)
    timings[key] = time.perf_counter() - t0
    report.update(rep)
    return out


def _keyframes(frames: int, keyframes: int) -> np.ndarray:
    """Indices of ``keyframes`` frames spread evenly among ``frames``."""
    return np.unique(np.linspace(0, frames, min(keyframes, frames), endpoint=False).astype(np.int64))


def _truth_report(geometry, cells: np.ndarray, mask: np.ndarray) -> dict:
    g = geometry
    return {"grid": f"{g.width}x{g.height}", "origin": f"{g.origin_x:.3f},{g.origin_y:.3f}",
            "truth_occupied": int((cells == OCCUPIED).sum()), "truth_free": int((cells == FREE).sum()),
            "observed_cells": int(mask.sum())}


def _depth_frames(scene: Scene, rc, camera: DepthCamera, **options) -> tuple[DepthFrames, dict]:
    """:func:`render_depth` of the scene as :class:`~stages.model.DepthFrames` (millimetres), and its report."""
    images, report = render_depth(scene, rc, camera=camera, **options)
    return DepthFrames(scene.times.copy(), scene.positions.copy(), scene.rotations.copy(), images, 1000.0,
                       camera.fx, camera.fy, camera.cx, camera.cy), report


def _observed_truth(scene: Scene, geometry, cells: np.ndarray, observed: ObservedArea, timings: dict,
                    report: dict) -> tuple[np.ndarray, TernaryGrid]:
    """The truth cells the depth camera saw and the observable truth; the report gets their counts."""
    mask = observed.mask & (cells != UNKNOWN)
    report.update(_truth_report(geometry, cells, mask))
    report.update({f"{k}_s": round(v, 3) for k, v in timings.items()})
    observable = ternary_of(observable_cells(cells), geometry, scene.positions[:, :2])
    report["truth_observable_occupied"] = int((observable.cells == OCCUPIED).sum())
    return mask, observable


def generate(*, seed: int = 0, rooms_x: int = 2, rooms_y: int = 2, room_size_x: float = 4.5,
             room_size_y: float = 4.0, wall_height: float = 2.6, door_width: float = 0.9,
             door_height: float = 2.0, frames: int = 90, keyframes: int = 45, camera_height: float = 1.3,
             camera_pitch_deg: float = 12.0, camera: DepthCamera = _DEFAULT_CAMERA, depth_noise: float = 1.0,
             missing_fraction: float = 0.01, max_incidence_deg: float = 85.0, laser_height: float = 0.3,
             laser_beams: int = 360, laser_fov_deg: float = 360.0, laser_range_min: float = 0.1,
             laser_range_max: float = 8.0, laser_noise: float = 0.01, feature_spacing: float = 0.15,
             feature_noise: float = 0.01, outlier_fraction: float = 0.02, feature_max_range: float = 6.0,
             min_observations: int = 2, resolution: float = 0.05, padding: float = 0.5,
             min_obstacle_height: float = 0.1, max_obstacle_height: float = 0.6, make_depth: bool = True,
             make_scans: bool = True, make_cloud: bool = True) -> Generated:
    """Generate the scene, the sensor data asked for, and its exact ground truth.

    Parameters
    ----------
    seed, rooms_x, rooms_y, room_size_x, room_size_y, wall_height, door_width, door_height
        The building: :func:`~stages.synthetic.building.make_scene` (metres).
    frames, camera_height, camera_pitch_deg
        The camera loop: :func:`~stages.synthetic.building.make_scene` (metres, degrees).
    keyframes : int
        Keyframes of the sparse map, spread evenly among the frames.
    camera : DepthCamera
        The depth camera's intrinsics (pixels) and valid range (metres).
    depth_noise, missing_fraction, max_incidence_deg
        :func:`~stages.synthetic.sensors.render_depth` (``noise``).
    laser_height, laser_beams, laser_fov_deg, laser_range_min, laser_range_max, laser_noise
        :func:`~stages.synthetic.sensors.cast_laser_scans` (metres, degrees).
    feature_spacing, feature_noise, outlier_fraction, feature_max_range, min_observations
        :func:`~stages.synthetic.features.feature_map` (metres).
    resolution, padding : float
        The ground-truth grid (metres per cell, metres).
    min_obstacle_height, max_obstacle_height : float
        The robot's band, metres above the floor.
    make_depth, make_scans, make_cloud : bool
        Which sensor data to make.

    Returns
    -------
    Generated

    Examples
    --------
    One room (walls from -0.025 to 4.575 m by -0.025 to 4.075 m), two frames, a 4-beam laser: the truth
    grid covers the building and 0.5 m around it in 5 cm cells from (-0.55, -0.55), 113 × 103 cells:

    >>> g = generate(rooms_x=1, rooms_y=1, frames=2, laser_beams=4, make_depth=False, make_cloud=False)
    >>> g.depth, g.cloud, g.scans.ranges.shape, g.report["laser_returns"], g.report["grid"], g.report["origin"]
    (None, None, (2, 4), 8, '113x103', '-0.550,-0.550')
    """
    timings: dict = {}
    start = time.perf_counter()
    scene = make_scene(seed=seed, rooms_x=rooms_x, rooms_y=rooms_y, room_size_x=room_size_x,
                       room_size_y=room_size_y, wall_height=wall_height, door_width=door_width,
                       door_height=door_height, frames=frames, camera_height=camera_height,
                       camera_pitch_deg=camera_pitch_deg)
    rc = raycasting_scene(scene)
    geometry = scene_geometry(scene, resolution=resolution, padding=padding)
    cells = ground_truth_cells(scene, geometry, min_obstacle_height=min_obstacle_height,
                               max_obstacle_height=max_obstacle_height)
    truth = ternary_of(cells, geometry, scene.positions[:, :2])
    report: dict = {"rooms": len(scene.rooms), "boxes": len(scene.boxes), "frames": frames}
    timings["scene"] = time.perf_counter() - start
    depth = scans = cloud = None
    observed = ObservedArea(geometry, (min_obstacle_height, max_obstacle_height))
    if make_depth:
        depth = _timed(timings, report, "depth", _depth_frames, scene, rc, camera, noise=depth_noise,
                       missing_fraction=missing_fraction, max_incidence_deg=max_incidence_deg, seed=seed,
                       observed=observed)
    if make_scans:
        scans = _timed(timings, report, "scans", cast_laser_scans, scene, rc, height=laser_height,
                       beams=laser_beams, fov_deg=laser_fov_deg, range_min=laser_range_min,
                       range_max=laser_range_max, noise=laser_noise, seed=seed)
    if make_cloud:
        cloud = _timed(timings, report, "cloud", feature_map, scene, rc, _keyframes(frames, keyframes),
                       spacing=feature_spacing, noise=feature_noise, outlier_fraction=outlier_fraction,
                       max_range=feature_max_range, min_observations=min_observations, camera=camera, seed=seed)
    mask, observable = _observed_truth(scene, geometry, cells, observed, timings, report)
    return Generated(scene, cloud, depth, scans, truth, mask, report, observable)

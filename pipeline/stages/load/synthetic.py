"""``load.synthetic`` and ``load.synthetic_room``: generated data with exact ground truth, no files needed.

The generators are plain functions of :mod:`stages.synthetic`: :func:`stages.synthetic.generate` (a
procedural building, its depth frames, laser scans, sparse feature map and exact ground-truth grid) and
:func:`stages.synthetic.make_room_dump` (a small ORB-SLAM-style dump of one room).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

from pydantic import model_validator

from pipeline.params import StageParams, param
from pipeline.registry import stage

if TYPE_CHECKING:
    from stages.synthetic import DepthCamera, Generated
# the generators (Open3D) are imported inside the run wrappers: listing or validating stages loads none of them


class SyntheticParams(StageParams):
    seed: int = param(0, ge=0, description="seed of the furniture, doorways, noise and outliers (deterministic)")
    rooms_x: int = param(2, ge=1, le=3, description="rooms along x")
    rooms_y: int = param(2, ge=1, le=3, description="rooms along y")
    room_size_x: float = param(4.5, unit="m", ge=2.5, le=20, description="room size along x (wall centres)")
    room_size_y: float = param(4.0, unit="m", ge=2.5, le=20, description="room size along y (wall centres)")
    wall_height: float = param(2.6, unit="m", ge=2.0, le=5, description="height of the walls and the ceiling")
    door_width: float = param(0.9, unit="m", ge=0.6, le=2.0, description="doorway width")
    door_height: float = param(2.0, unit="m", ge=1.5, le=4.5, description="doorway height (a lintel above)")
    frames: int = param(90, ge=4, le=2000, description="depth frames and laser scans along the loop")
    keyframes: int = param(45, ge=2, le=2000, description="keyframes of the sparse map (evenly among the frames)")
    camera_height: float = param(1.3, unit="m", ge=0.3, le=2.0, description="camera centre above the floor")
    camera_pitch_deg: float = param(12.0, unit="deg", ge=-30, le=60, description="camera looks this far down")
    width: int = param(640, unit="px", ge=16, le=4096, description="depth image width")
    height: int = param(480, unit="px", ge=16, le=4096, description="depth image height")
    fx: float = param(525.0, unit="px", gt=0, description="focal length x")
    fy: float = param(525.0, unit="px", gt=0, description="focal length y")
    cx: float = param(319.5, unit="px", description="principal point x")
    cy: float = param(239.5, unit="px", description="principal point y")
    depth_min: float = param(0.4, unit="m", ge=0, description="nearest valid depth")
    depth_max: float = param(6.0, unit="m", gt=0, description="farthest valid depth (farther: no return, 0)")
    depth_noise: float = param(1.0, ge=0, le=10, description="scale of the axial noise 0.0012 + 0.0019 (z-0.4)^2 m "
                                                            "(0: exact, still in whole mm)")
    missing_fraction: float = param(0.01, ge=0, le=0.9, description="share of pixels (random) with no return")
    max_incidence_deg: float = param(85.0, unit="deg", gt=0, le=90,
                                     description="surfaces seen more obliquely return nothing")
    laser_height: float = param(0.3, unit="m", gt=0, description="height of the level laser")
    laser_beams: int = param(360, ge=2, le=100000, description="beams per scan")
    laser_fov_deg: float = param(360.0, unit="deg", gt=0, le=360, description="laser field of view")
    laser_range_min: float = param(0.1, unit="m", ge=0, description="nearer returns are invalid (NaN)")
    laser_range_max: float = param(8.0, unit="m", gt=0, description="nothing within: no return (+inf)")
    laser_noise: float = param(0.01, unit="m", ge=0, description="std-dev of the range noise")
    feature_spacing: float = param(0.15, unit="m", gt=0.005, description="feature points along each edge")
    feature_noise: float = param(0.01, unit="m", ge=0, description="std-dev of the map points' position noise")
    outlier_fraction: float = param(0.02, ge=0, le=1, description="badly triangulated extra points, per point")
    feature_max_range: float = param(6.0, unit="m", gt=0.3, description="farthest point a keyframe observes")
    min_observations: int = param(2, ge=1, le=1000, description="points seen by fewer keyframes are dropped")
    resolution: float = param(0.05, unit="m/cell", gt=0.005, le=1.0, description="ground-truth cell size")
    padding: float = param(0.5, unit="m", ge=0, description="ground-truth grid margin around the building")
    min_obstacle_height: float = param(0.1, unit="m", ge=0, description="robot band: lowest obstacle height")
    max_obstacle_height: float = param(0.6, unit="m", gt=0, description="robot band: highest obstacle height")
    reference_area: Literal["observed", "building"] = param(
        "observed", description="ground truth known where the depth camera saw (observed) or everywhere in the "
                                "building")
    truth: Literal["solid", "observable"] = param(
        "solid", description="the reference's obstacles: solid: the whole footprint of every solid in the band; "
                             "observable: only the cells beside free floor, the inside of solids unknown")
    make_depth: bool = param(True, description="render depth frames (else an empty depth artifact)")
    make_scans: bool = param(True, description="cast laser scans (else no scans)")
    make_cloud: bool = param(True, description="make the sparse feature map (else an empty cloud)")

    @model_validator(mode="after")
    def _check(self) -> SyntheticParams:
        if self.door_height >= self.wall_height:
            raise ValueError(f"'door_height' ({self.door_height}) must be < 'wall_height' ({self.wall_height})")
        if self.keyframes > self.frames:
            raise ValueError(f"'keyframes' ({self.keyframes}) must be <= 'frames' ({self.frames})")
        if self.depth_min >= self.depth_max:
            raise ValueError(f"'depth_min' ({self.depth_min}) must be < 'depth_max' ({self.depth_max})")
        if self.laser_range_min >= self.laser_range_max:
            raise ValueError(f"'laser_range_min' ({self.laser_range_min}) must be < 'laser_range_max' "
                             f"({self.laser_range_max})")
        if self.min_obstacle_height >= self.max_obstacle_height:
            raise ValueError(f"'min_obstacle_height' ({self.min_obstacle_height}) must be < "
                             f"'max_obstacle_height' ({self.max_obstacle_height})")
        if self.camera_height >= self.wall_height:
            raise ValueError(f"'camera_height' ({self.camera_height}) must be < 'wall_height' ({self.wall_height})")
        if self.reference_area == "observed" and not self.make_depth:
            raise ValueError("reference_area 'observed' needs the depth frames (make_depth: true), or use "
                             "'building'")
        if self.door_width > min(self.room_size_x, self.room_size_y) - 1.0:
            raise ValueError(f"'door_width' ({self.door_width}) leaves no wall beside the doorway in a "
                             f"{self.room_size_x} x {self.room_size_y} m room")
        return self


def _empty_outputs(out: Generated, camera: DepthCamera, params: SyntheticParams) -> dict:
    """The artifacts not asked for, as empty ones on the scene's frames (a cloud without points, depth
    frames without images, no scans)."""
    import numpy as np

    from stages.model import DepthFrames, LaserScans, PointMap

    scene = out.scene
    n = len(scene.times)
    cloud = out.cloud
    if cloud is None:
        cloud = PointMap(scene.times.copy(), scene.positions.copy(), scene.rotations.copy(), np.zeros((0, 3)),
                         np.zeros(0, np.uint8), np.zeros(0, np.int32), np.zeros(0, np.int32))
    depth = out.depth
    if depth is None:
        depth = DepthFrames(scene.times.copy(), scene.positions.copy(), scene.rotations.copy(),
                            np.zeros((n, 0, 0), np.uint16), 1000.0, camera.fx, camera.fy, camera.cx, camera.cy)
    scans = out.scans
    if scans is None:
        scans = LaserScans(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, params.laser_beams),
                           np.float32), -math.pi, 2 * math.pi / params.laser_beams, params.laser_range_min,
                           params.laser_range_max)
    return {"cloud": cloud, "depth": depth, "scans": scans}


@stage("load.synthetic", version=1, params=SyntheticParams, outputs=("cloud", "depth", "scans", "reference"),
       description="Procedural building (Open3D mesh): Kinect-like depth, laser scans, sparse edge features "
                   "and the exact ground-truth grid")
def run_synthetic(inputs: dict, params: SyntheticParams) -> dict:
    import numpy as np

    from stages.model import UNKNOWN
    from stages.synthetic import DepthCamera, generate, ternary_of

    camera = DepthCamera(params.width, params.height, params.fx, params.fy, params.cx, params.cy,
                         params.depth_min, params.depth_max)
    kwargs = params.model_dump()
    for key in ("width", "height", "fx", "fy", "cx", "cy", "depth_min", "depth_max", "reference_area", "truth"):
        kwargs.pop(key)
    out = generate(camera=camera, **kwargs)
    truth = out.truth if params.truth == "solid" else out.observable
    if params.reference_area == "observed":
        cells = np.where(out.observed, truth.cells, UNKNOWN).astype(np.int8)
        truth = ternary_of(cells, truth.geometry, truth.frame_xy)
    return {**_empty_outputs(out, camera, params), "reference": truth, "report": out.report}


class SyntheticRoomParams(StageParams):
    seed: int = param(0, ge=0, description="random seed (the scene is deterministic given the seed)")
    room_x: float = param(10.0, unit="m", gt=1, description="room size along x")
    room_y: float = param(6.0, unit="m", gt=1, description="room size along y (ground plane)")
    keyframes: int = param(60, ge=3, le=10000, description="keyframes on the loop")
    points: int = param(6000, ge=10, le=10_000_000, description="map points sampled on the walls and boxes")
    noise: float = param(0.01, unit="m", ge=0, description="std-dev of map point position noise")
    max_range: float = param(8.0, unit="m", gt=0, description="farthest point a keyframe observes")


@stage("load.synthetic_room", version=1, params=SyntheticRoomParams, outputs=("cloud",),
       description="A generated ORB-style dump: a room with boxes and a keyframe loop (no data needed)")
def run_synthetic_room(inputs: dict, params: SyntheticRoomParams) -> dict:
    import numpy as np

    from stages.model import OBSTACLE, PointMap
    from stages.synthetic import make_room_dump

    dump = make_room_dump(seed=params.seed, room_x=params.room_x, room_y=params.room_y,
                          n_keyframes=params.keyframes, n_points=params.points, noise=params.noise,
                          max_range=params.max_range)
    cloud = PointMap(dump.times, dump.positions, dump.rotations, dump.points,
                     np.full(len(dump.points), OBSTACLE, np.uint8), dump.obs_frame, dump.obs_point,
                     up="-y", units="m")
    return {"cloud": cloud, "report": {"keyframes": cloud.n_frames, "map_points": cloud.n_points,
                                       "observations": cloud.n_observations}}

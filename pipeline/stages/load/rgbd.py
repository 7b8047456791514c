"""``load.rgbd`` and ``load.rgbd_keypoints``: an RGB-D sequence (7-Scenes, TUM RGB-D, generic) → a cloud.

``load.rgbd`` back-projects the dense depth (:func:`stages.transform.depth.load_rgbd`) and/or keeps the
depth frames; ``load.rgbd_keypoints`` lifts the ORB keypoints of the colour images into a sparse,
SLAM-like map (:func:`stages.transform.keypoint_map.keypoint_map`). The frames are listed by
:mod:`stages.io.rgbd`. Both stages declare the depth, colour and pose files they read (``reads``), so the
cache follows the frames even though ``path`` names a folder, or only one file of the sequence.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Literal

from pydantic import model_validator

from pipeline.params import RgbdSourceParams, param
from pipeline.progress import progress_callback
from pipeline.registry import stage

if TYPE_CHECKING:
    import numpy as np

    from stages.io.rgbd import RgbdSequence
    from stages.transform.keypoints import Intrinsics

# the readers (and NumPy) are imported by the functions that use them: listing or validating stages loads none

# -- shared by both stages ---------------------------------------------------------------------------


def depth_intrinsics(params: RgbdSourceParams) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` of the depth camera: the params, the intrinsics file, or the layout's default."""
    from stages.io.images import read_intrinsics
    from stages.io.rgbd import LAYOUT_DEFAULTS

    if params.fx is not None:
        return params.fx, params.fy, params.cx, params.cy
    if params.intrinsics_file is not None:
        return read_intrinsics(params.intrinsics_file)
    return LAYOUT_DEFAULTS[params.layout][1]


def source_basis(params: RgbdSourceParams) -> np.ndarray:
    """``map = basis @ world``: up is -gravity (``gravity_file`` or ``gravity``), else the ``up`` axis."""
    import numpy as np

    from stages.io.rgbd import LAYOUT_DEFAULTS
    from stages.io.trajectory import read_gravity_down
    from stages.transform.frames import map_basis

    gravity = None
    if params.gravity_file is not None:
        gravity = read_gravity_down(params.gravity_file)
    elif params.gravity is not None:
        gravity = np.asarray(params.gravity, np.float64) / np.linalg.norm(params.gravity)
    default_up = LAYOUT_DEFAULTS[params.layout][2]
    return map_basis(gravity_down=gravity, up=default_up if params.up == "auto" else params.up)


# -- load.rgbd ---------------------------------------------------------------------------------------


class RgbdParams(RgbdSourceParams):
    association: Literal["auto", "timestamp", "order"] = param(
        "auto", description="generic: pair images and poses by timestamp (TUM trajectory, numeric names) or order")
    pixel_stride: int = param(1, ge=1, le=64, description="use every n-th pixel along both image axes")
    voxel_size: float = param(0.0, unit="m", ge=0, description="per-frame voxel down-sampling (0 = off)")
    output: Literal["points", "depth", "both"] = param(
        "points", description="make 3D points (cloud), keep the depth images (depth), or both")

    generic_only: ClassVar[tuple[str, ...]] = ("depth_dir", "association")

    @model_validator(mode="after")
    def _check_output(self) -> RgbdParams:
        if self.has_band and self.output == "depth":
            raise ValueError("the height band classifies points; output 'depth' makes none")
        return self


def rgbd_sequence(params: RgbdParams) -> RgbdSequence:
    """The frames ``load.rgbd`` reads."""
    from stages.io.rgbd import list_sequence

    return list_sequence(params.layout, params.path, depth_dir=params.depth_dir, association=params.association,
                         tolerance=params.timestamp_tolerance, stride=params.stride)


def rgbd_reads(params: RgbdParams) -> list[str]:
    """The depth images and pose files of the sequence, in the order they are read. A sequence that
    cannot be listed gives none: the stage itself then reports what is wrong."""
    try:
        sequence = rgbd_sequence(params)
    except (OSError, ValueError):
        return []
    return [*sequence.depth_paths, *sequence.pose_paths]


@stage("load.rgbd", version=1, params=RgbdParams, outputs=("cloud", "depth"), reads=rgbd_reads,
       description="Depth image sequence + poses (7-Scenes, TUM RGB-D, generic) → 3D points (Open3D) / depth frames")
def run_rgbd(inputs: dict, params: RgbdParams) -> dict:
    from stages.io.rgbd import LAYOUT_DEFAULTS
    from stages.transform.depth import load_rgbd

    sequence = rgbd_sequence(params)
    fx, fy, cx, cy = depth_intrinsics(params)
    basis = source_basis(params)
    with progress_callback() as progress:
        cloud, depth, report = load_rgbd(
            sequence, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=params.depth_scale or LAYOUT_DEFAULTS[params.layout][0],
            depth_trunc=params.depth_trunc, pixel_stride=params.pixel_stride, voxel_size=params.voxel_size,
            basis=basis, points=params.output != "depth", keep_depth=params.output != "points",
            min_obstacle_height=params.min_obstacle_height, max_obstacle_height=params.max_obstacle_height,
            height_reference=params.height_reference, floor_height=params.floor_height, threads=params.threads,
            progress=progress)
    if params.output != "depth" and cloud.n_points == 0:
        raise ValueError(f"no valid depth in {report['frames']} frames (all pixels invalid or "
                         f"beyond depth_trunc {params.depth_trunc} m)")
    if sequence.unmatched:
        report["unmatched_frames"] = sequence.unmatched
    return {"cloud": cloud, "depth": depth, "report": report}


# -- load.rgbd_keypoints -----------------------------------------------------------------------------


class RgbdKeypointsParams(RgbdSourceParams):
    timestamp_tolerance: float = param(0.02, unit="s", ge=0, description="tum: max |t_depth - t_pose|, "
                                                                         "|t_depth - t_colour|")
    color_dir: str = param("rgb", description="generic: colour image folder (paired with the depth by order)")
    color_fx: float | None = param(None, unit="px", gt=0, description="colour camera focal length x (default: "
                                                                      "7scenes 525, else the depth camera's)")
    color_fy: float | None = param(None, unit="px", gt=0, description="colour camera focal length y")
    color_cx: float | None = param(None, unit="px", description="colour camera principal point x")
    color_cy: float | None = param(None, unit="px", description="colour camera principal point y")
    nfeatures: int = param(1000, ge=10, le=100000, description="ORB keypoints per frame")
    fast_threshold: int = param(20, ge=1, le=255, description="ORB FAST corner threshold")
    window: int = param(1, unit="px", ge=0, le=10, description="half size of the depth window at a keypoint")
    max_depth_step: float = param(0.1, unit="m", gt=0, description="drop keypoints whose depth window spans more")
    match_frames: int = param(2, ge=1, le=50, description="match each frame with this many following frames")
    max_hamming: int = param(50, ge=1, le=256, description="largest descriptor distance of a match (bits)")
    merge_distance: float = param(0.05, unit="m", gt=0, description="largest 3D distance of a match")
    min_observations: int = param(2, ge=1, le=1000, description="points seen by fewer frames are dropped")

    generic_only: ClassVar[tuple[str, ...]] = ("depth_dir", "color_dir")

    @model_validator(mode="after")
    def _check_color(self) -> RgbdKeypointsParams:
        names = ["color_fx", "color_fy", "color_cx", "color_cy"]
        given = [k for k in names if getattr(self, k) is not None]
        if given and len(given) != 4:
            missing = [k for k in names if k not in given]
            raise ValueError(f"give all of {', '.join(names)} or none (missing {', '.join(missing)})")
        return self


def keypoints_frames(params: RgbdKeypointsParams) -> tuple[RgbdSequence, tuple[str, ...]]:
    """The frames ``load.rgbd_keypoints`` reads: the depth frames and poses, and their colour images."""
    from stages.io.rgbd import list_sequence
    from stages.io.rgbd_color import list_color_frames

    sequence = list_sequence(params.layout, params.path, depth_dir=params.depth_dir,
                             tolerance=params.timestamp_tolerance, stride=params.stride)
    colors = list_color_frames(params.layout, sequence, params.path, color_dir=params.color_dir,
                               tolerance=params.timestamp_tolerance)
    return sequence, colors


def keypoints_reads(params: RgbdKeypointsParams) -> list[str]:
    """The depth images, colour images and pose files of the sequence, in the order they are read. A
    sequence that cannot be listed gives none: the stage itself then reports what is wrong."""
    try:
        sequence, colors = keypoints_frames(params)
    except (OSError, ValueError):
        return []
    return [*sequence.depth_paths, *colors, *sequence.pose_paths]


def _color_intrinsics(params: RgbdKeypointsParams, depth: Intrinsics) -> Intrinsics:
    """The colour camera: the params, the layout's default, or the depth camera's (registered)."""
    from stages.io.rgbd import COLOR_DEFAULTS
    from stages.transform.keypoints import Intrinsics

    if params.color_fx is not None:
        return Intrinsics(params.color_fx, params.color_fy, params.color_cx, params.color_cy)
    default = COLOR_DEFAULTS[params.layout]
    return Intrinsics(*default) if default else depth


@stage("load.rgbd_keypoints", version=1, params=RgbdKeypointsParams, outputs=("cloud",), reads=keypoints_reads,
       description="RGB-D sequence → OpenCV ORB keypoints lifted with depth and poses, merged into tracks: "
                   "a sparse visual-SLAM-like map")
def run_rgbd_keypoints(inputs: dict, params: RgbdKeypointsParams) -> dict:
    from stages.io.rgbd import LAYOUT_DEFAULTS
    from stages.transform.keypoint_map import keypoint_map
    from stages.transform.keypoints import Intrinsics

    sequence, colors = keypoints_frames(params)
    depth = Intrinsics(*depth_intrinsics(params))
    color = _color_intrinsics(params, depth)
    basis = source_basis(params)
    with progress_callback() as progress:
        cloud, report = keypoint_map(
            sequence, colors, depth=depth, color=color,
            depth_scale=params.depth_scale or LAYOUT_DEFAULTS[params.layout][0], depth_trunc=params.depth_trunc,
            basis=basis, nfeatures=params.nfeatures, fast_threshold=params.fast_threshold, window=params.window,
            max_depth_step=params.max_depth_step, match_frames=params.match_frames, max_hamming=params.max_hamming,
            merge_distance=params.merge_distance, min_observations=params.min_observations,
            min_obstacle_height=params.min_obstacle_height, max_obstacle_height=params.max_obstacle_height,
            height_reference=params.height_reference, floor_height=params.floor_height, threads=params.threads,
            progress=progress)
    if cloud.n_points == 0:
        raise ValueError(f"no keypoint was seen by {params.min_observations} frames in {report['frames']} "
                         "frames (no texture, no valid depth, or poses too far apart: lower "
                         "'min_observations' or raise 'match_frames')")
    if sequence.unmatched:
        report["unmatched_frames"] = sequence.unmatched
    return {"cloud": cloud, "report": report}

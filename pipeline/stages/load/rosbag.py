"""``load.rosbag``: one sensor topic of a ROS 1 or ROS 2 bag, posed by its tf tree or an odometry topic.

LaserScan topics become the ``scans`` artifact, PointCloud2 topics a ``cloud`` (with ``load.scans``'
per-scan filters), depth Image topics ``depth`` frames (and their points as a ``cloud``). The stage
always outputs the three kinds; the ones its topic does not make are empty (no scans, no frames). The
reader is :func:`stages.io.rosbag.read_bag`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, model_validator

from pipeline.params import InputLocation, param
from pipeline.progress import progress_callback
from pipeline.registry import stage

from .scans import LidarFilterParams, RigidTransform, _as_tuple


class StaticTransform(RigidTransform):
    """A mount the bag lacks: the static link ``parent → child`` (``T_parent_child``)."""

    parent: str = param(min_length=1, description="parent frame id (e.g. base_link)")
    child: str = param(min_length=1, description="child frame id (e.g. base_scan)")

    @model_validator(mode="after")
    def _check_frames(self) -> StaticTransform:
        if self.parent.lstrip("/") == self.child.lstrip("/"):
            raise ValueError(f"a static transform from frame {self.child!r} to itself")
        return self


#: the point-cloud options a LaserScan topic does not use, and the params only depth images use
CLOUD_ONLY = ("min_range", "max_range", "voxel_size", "ground", "min_obstacle_height", "max_obstacle_height",
              "height_reference", "floor_height", *LidarFilterParams.ransac_only)
DEPTH_ONLY = ("camera_info_topic", "depth_trunc", "pixel_stride", "depth_output")
#: the params handed to stages.io.rosbag.read_bag as they are
READER_PARAMS = ("camera_info_topic", "pose_source", "odometry_topic", "fixed_frame", "tf_tolerance", "tf_max_speed",
                 "tf_max_turn_rate", "stride", "far_as_no_return", "depth_trunc", "pixel_stride", "depth_output")


class RosbagParams(LidarFilterParams):
    path: InputLocation = param(description="the bag: a ROS 1 .bag file, or a ROS 2 bag folder (or its .db3 / "
                                            ".mcap file)")
    source: Literal["auto", "scan", "points", "depth"] = param(
        "auto", description="read LaserScan (scan), PointCloud2 (points) or depth Image (depth) messages; auto: "
                            "the kind of 'topic', or of the bag's only sensor topic")
    topic: str | None = param(None, min_length=1, description="the sensor topic (default: detected by type)")
    camera_info_topic: str | None = param(None, min_length=1, description="depth: the CameraInfo topic "
                                                                          "(default: detected)")
    pose_source: Literal["tf", "odometry"] = param(
        "tf", description="poses from /tf and /tf_static, or from a nav_msgs/Odometry topic (+ /tf_static)")
    odometry_topic: str | None = param(None, min_length=1, description="odometry: the topic (default: detected)")
    fixed_frame: str | None = param(None, min_length=1, description="the map frame (default: map if the tf tree "
                                                                    "has it, else odom)")
    static_transforms: Annotated[tuple[StaticTransform, ...], BeforeValidator(_as_tuple)] = param(
        (), description="mounts the bag lacks: [{parent, child, xyz, rpy | quaternion}]")
    tf_tolerance: float = param(0.1, unit="s", ge=0, le=3600, description="a stamp this far outside the tf data "
                                                                          "still takes its end value")
    tf_max_speed: float | None = param(None, unit="m/s", gt=0, description="time-stamped tf samples moving "
                                                                      "faster against their neighbours are "
                                                                      "corrupt: left out")
    tf_max_turn_rate: float | None = param(None, unit="rad/s", gt=0, description="likewise for the rotation rate")
    stride: int = param(1, ge=1, le=100_000, description="use every n-th sensor message")
    far_as_no_return: bool = param(True, description="scan: readings beyond range_max are no returns (+inf)")
    depth_trunc: float = param(10.0, unit="m", gt=0, description="depth: deeper pixels are dropped")
    pixel_stride: int = param(1, ge=1, le=64, description="depth: every n-th pixel along both image axes")
    depth_output: Literal["points", "depth", "both"] = param(
        "points", description="depth: make 3D points (cloud), keep the images (depth), or both")
    # a ground robot's map frame has the floor at z = 0 (REP 105)
    height_reference: Literal["floor", "sensor", "map"] = param(
        "map", description="band heights: the map z (ROS: the floor is z = 0), relative to the sensor, or above "
                           "the floor")

    @model_validator(mode="after")
    def _check_source(self) -> RosbagParams:
        given = set(self.model_fields_set)
        if self.source == "scan":
            wrong = [k for k in (*CLOUD_ONLY, *DEPTH_ONLY) if k in given]
            if wrong:
                raise ValueError(f"{', '.join(wrong)} do not apply to source 'scan' (LaserScan)")
        if self.source == "points" and "far_as_no_return" in given:
            raise ValueError("'far_as_no_return' only applies to source 'scan' (LaserScan)")
        if self.source in ("scan", "points"):
            wrong = [k for k in DEPTH_ONLY if k in given]
            if wrong:
                raise ValueError(f"{', '.join(wrong)} only apply to source 'depth'")
        if self.odometry_topic is not None and self.pose_source != "odometry":
            raise ValueError("'odometry_topic' is given but pose_source is 'tf' (set pose_source: odometry)")
        if self.depth_output == "depth" and (self.has_band or self.ground != "none"):
            raise ValueError("depth_output 'depth' makes no points for the band or the ground to classify")
        links = [(t.parent.lstrip("/"), t.child.lstrip("/")) for t in self.static_transforms]
        children = [c for _, c in links]
        twice = sorted({c for c in children if children.count(c) > 1})
        if twice:
            raise ValueError(f"static_transforms give frame {twice[0]!r} more than one parent")
        return self


def rosbag_reads(params: RosbagParams) -> list[str]:
    """The files of a bag folder (ROS 2: metadata and storage files; or the .bag files of a folder), which
    ``path`` keys only by their listing; a .bag file ``path`` is keyed by its content already."""
    from stages.io.rosbag import bag_paths  # (here: listing or validating stages loads no bag reader)

    try:
        paths = bag_paths(params.path)
    except (OSError, ValueError):
        return []
    if not Path(params.path).is_dir():
        return []
    files = []
    for p in paths:
        files.extend(sorted(str(f) for f in Path(p).iterdir() if f.is_file()) if Path(p).is_dir() else [str(p)])
    return files


def _placeholders(n_beams: int = 1) -> dict[str, Any]:
    """Empty artifacts of the kinds the topic does not make."""
    import numpy as np

    from stages.model import DepthFrames, LaserScans, PointMap

    empty = np.zeros(0)
    return {"scans": LaserScans(empty, np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, n_beams), np.float32),
                                0.0, 1.0, 0.0, 1.0),
            "cloud": PointMap(empty, np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, np.uint8),
                              np.zeros(0, np.int32), np.zeros(0, np.int32)),
            "depth": DepthFrames(empty, np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 0, 0), np.uint16), 1000.0,
                                 1.0, 1.0, 0.0, 0.0)}


def _check_kind(params: RosbagParams, topic: str, kind: str) -> None:
    """With source 'auto' the params could not be checked against the topic's kind before: now they are."""
    given = set(params.model_fields_set)
    wrong = [k for k in (*CLOUD_ONLY, *DEPTH_ONLY) if k in given] if kind == "scan" else []
    if kind == "points":
        wrong = [k for k in (*DEPTH_ONLY, "far_as_no_return") if k in given]
    if kind == "depth":
        wrong = [k for k in ("far_as_no_return",) if k in given]
    if wrong:
        from stages.io.rosbag import SENSOR_TYPES

        raise ValueError(f"{', '.join(wrong)} do not apply to {topic}, a {SENSOR_TYPES[kind]} topic")


@stage("load.rosbag", version=1, params=RosbagParams, outputs=("cloud", "scans", "depth"), reads=rosbag_reads,
       description="ROS 1 / ROS 2 bag (rosbags): LaserScan → scans, PointCloud2 → cloud, depth Image → depth, "
                   "posed by /tf (chain lookup, slerp) or odometry")
def run_rosbag(inputs: dict, params: RosbagParams) -> dict:
    from stages.io.rosbag import read_bag, sensor_topic

    topic, kind = sensor_topic(params.path, params.source, params.topic)
    _check_kind(params, topic, kind)
    statics = [(t.parent, t.child, t.matrix()) for t in params.static_transforms]
    kwargs = {k: getattr(params, k) for k in READER_PARAMS}
    options = {} if kind == "scan" or params.depth_output == "depth" else params.filter_options()
    with progress_callback() as progress:
        data, report = read_bag(params.path, source=kind, topic=topic, static_transforms=statics,
                                progress=progress, **kwargs, **options)
    out = _placeholders()
    for name in ("scans", "cloud", "depth"):
        if getattr(data, name) is not None:
            out[name] = getattr(data, name)
    if kind != "scan" and params.depth_output != "depth" and out["cloud"].n_points == 0:
        raise ValueError(f"no points in the {topic} messages (all beyond the range limits?)")
    return {**out, "report": report}

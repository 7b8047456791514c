"""Geometry on clouds, depth images and scans: into the z-up map frame whose x-y plane is the ground.

Frames and rigid moves (:mod:`.frames`), the floor plane and height (:mod:`.floor`), the similarity to a
ground-truth trajectory (:mod:`.similarity`), depth images → points and RGB-D sequences → clouds
(:mod:`.depth`), depth images → laser scans (:mod:`.scan`, :mod:`.depth_scan`), ORB keypoints → a
sparse map (:mod:`.keypoints`, :mod:`.keypoint_map`) and frustum visibility (:mod:`.visibility`).
Open3D and OpenCV are imported only inside the functions that use them.
"""

from .depth import camera_pose, clean_depth, depth_to_points, load_rgbd, poses_in_map
from .depth_scan import depth_to_scans
from .floor import align_floor, estimate_floor_height, find_floor
from .frames import apply_rigid, basis_from_up, map_basis, rotation_between, to_ground_frame, up_axis_basis
from .keypoint_map import keypoint_map
from .keypoints import Intrinsics, color_to_depth_pixels, detect_orb, lift_pixels, match_tracks, sample_depth
from .scan import (
    CAMERA_TO_LASER,
    beam_report,
    camera_yaw,
    depth_image_scan_geometry,
    depth_rows_to_ranges,
    points_to_band_ranges,
    scan_endpoints,
    yaw_rotations,
)
from .similarity import align_to_trajectory, apply_similarity, read_ground_truth, umeyama
from .visibility import frustum_visibility

__all__ = [
    "CAMERA_TO_LASER", "Intrinsics", "align_floor", "align_to_trajectory", "apply_rigid", "apply_similarity",
    "basis_from_up", "beam_report", "camera_pose", "camera_yaw", "clean_depth", "color_to_depth_pixels",
    "depth_image_scan_geometry", "depth_rows_to_ranges", "depth_to_points", "depth_to_scans", "detect_orb",
    "estimate_floor_height", "find_floor", "frustum_visibility", "keypoint_map", "lift_pixels", "load_rgbd",
    "map_basis", "match_tracks", "points_to_band_ranges", "poses_in_map", "read_ground_truth", "rotation_between",
    "sample_depth", "scan_endpoints", "to_ground_frame", "umeyama", "up_axis_basis", "yaw_rotations",
]

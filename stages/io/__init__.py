"""Reading and writing cloudgrid's data files: text tables, trajectories, ORB-SLAM dumps, point clouds,
RGB-D sequences and their images, CARMEN laser logs, 3D scan sequences, ROS bags, and map_server / Nav2
maps, PGM and PNG pictures.

Readers report a malformed file as :class:`~stages.errors.InputFileError` naming ``path:line``; writers
write atomically (:mod:`stages.io.files`). Every name below can be imported from here
(``from stages.io import read_trajectory``); each loads its module on first use, so that importing one
reader costs no OpenCV or YAML import, and so that the readers that use ``stages.transform`` (ORB-SLAM
frustum visibility, CARMEN scan poses) and the transforms that read files import each other without a
cycle.
"""

from __future__ import annotations

from .._lazy import lazy_names

_MODULES = {
    "files": ("atomic_path", "atomic_write_bytes", "atomic_write_text"),
    "text": ("parse_ragged", "read_bytes", "read_fixed_table", "read_ragged_table"),
    "trajectory": ("associate_timestamps", "match_timestamps", "quaternion_xyzw_to_matrix", "read_gravity_down",
                   "read_kitti_trajectory", "read_pose_matrix", "read_pose_table", "read_trajectory",
                   "read_tum_trajectory", "sniff_trajectory_format"),
    "orbslam": ("load_orbslam_dump", "load_trajectory_and_cloud", "read_orbslam_map_points"),
    "pointcloud": ("read_obj_vertices", "read_point_cloud"),
    "rgbd": ("COLOR_DEFAULTS", "COLOR_SUFFIXES", "DEPTH_SUFFIXES", "LAYOUT_DEFAULTS", "RgbdSequence",
             "list_7scenes", "list_generic", "list_sequence", "list_tum", "read_depth_list"),
    "images": ("read_depth_image", "read_gray", "read_intrinsics"),
    "carmen": ("carmen_angle_increment", "read_carmen"),
    "map_reader": ("map_server_occupancy", "map_trajectory_path", "read_map_server", "read_map_trajectory"),
    "map_yaml": ("MAP_MODES", "read_map_yaml"),
    "rgbd_color": ("list_color_frames",),
    "map_writer": ("FREE_GREY", "OCCUPIED_GREY", "UNKNOWN_GREY", "check_trinary_thresholds", "map_server_image",
                   "map_server_yaml", "pgm_bytes", "write_map_npz", "write_map_server", "write_pgm"),
    "png": ("PREVIEW_COLOURS", "START_BGR", "TRAJECTORY_BGR", "png_bytes", "preview_image", "write_png"),
    "scans": ("SCAN_SUFFIXES", "list_scan_files", "match_scans", "read_scan_file", "scan_file_indices",
              "scan_file_times"),
    "scan_poses": ("POSE_FORMATS", "POSE_ROLES", "read_column_poses", "read_matrix_poses", "read_poses",
                   "sniff_pose_format"),
    "rosbag": ("CAMERA_INFO_TYPE", "SENSOR_TYPES", "Bag", "BagData", "Topic", "bag_paths", "choose_camera_info",
               "choose_topic", "read_bag", "sensor_topic"),
    "ros_poses": ("ODOMETRY_TYPE", "TF_TYPES", "Poser", "default_fixed_frame", "read_tf"),
    "ros_messages": ("DEPTH_ENCODINGS", "POINTFIELD_TYPES", "camera_intrinsics", "depth_image", "header_stamp",
                     "laserscan_geometry", "laserscan_ranges", "odometry_transform", "pointcloud2_xyz",
                     "stamp_seconds", "tf_transforms"),
    "ros_topics": ("read_depth_frames", "read_laser_scans", "read_point_clouds"),
    "ros_tf": ("JUMP_WINDOW", "MAX_COORDINATE", "TfBuffer", "jump_outliers", "rigid_matrix"),
}

__all__, __getattr__, __dir__ = lazy_names(__name__, _MODULES, globals())

"""Synthetic data with exact ground truth. :func:`generate` (``load.synthetic``) builds a procedural
building of rooms, doorways and furniture (:mod:`~stages.synthetic.building`,
:mod:`~stages.synthetic.furniture`, :mod:`~stages.synthetic.path`), renders Kinect-like depth frames and
casts laser scans (:mod:`~stages.synthetic.sensors`) and samples ORB-like feature points
(:mod:`~stages.synthetic.features`) from a camera loop through it, and rasterises its exact occupancy
for a robot's height band (:mod:`~stages.synthetic.truth`). :func:`make_room_dump`
(``load.synthetic_room``, :mod:`~stages.synthetic.room`) is the small ORB-SLAM-style dump of one room
with boxes, written by :func:`write_orbslam_dump`. Everything is deterministic for a seed; Open3D is
imported only when a scene is cast.
"""

from .building import (
    STRUCTURE,
    TRIANGLES_PER_BOX,
    Scene,
    box_corners,
    cast_rays,
    make_scene,
    raycasting_scene,
    scene_mesh,
    scene_mesh_arrays,
)
from .features import feature_map, observe_features, sample_edge_features
from .furniture import Piece, door_approaches, place_furniture, place_sockets
from .generate import Generated, generate
from .layout import LATTICE, OFFSET, SLAB, WALL_THICKNESS, RoomLayout, room_layout, room_order, snap
from .path import camera_loop, camera_rotations
from .room import (
    CAMERA_HEIGHT,
    MAP_TO_ORB,
    WALL_HEIGHT,
    SyntheticDump,
    keyframe_loop,
    make_room_dump,
    room_boxes,
    rotation_to_quaternion_xyzw,
    write_orbslam_dump,
)
from .sensors import DepthCamera, cast_laser_scans, depth_noise_sigma, render_depth
from .truth import ObservedArea, ground_truth_cells, scene_geometry, ternary_of

__all__ = [
    "CAMERA_HEIGHT", "LATTICE", "MAP_TO_ORB", "OFFSET", "SLAB", "STRUCTURE", "TRIANGLES_PER_BOX", "WALL_HEIGHT",
    "WALL_THICKNESS", "DepthCamera", "Generated", "ObservedArea", "Piece", "RoomLayout", "Scene", "SyntheticDump",
    "box_corners", "camera_loop", "camera_rotations", "cast_laser_scans", "cast_rays", "depth_noise_sigma",
    "door_approaches", "feature_map", "generate", "ground_truth_cells", "keyframe_loop", "make_room_dump",
    "make_scene", "observe_features", "place_furniture", "place_sockets", "raycasting_scene", "render_depth",
    "room_boxes", "room_layout", "room_order", "rotation_to_quaternion_xyzw", "sample_edge_features",
    "scene_geometry", "scene_mesh", "scene_mesh_arrays", "snap", "ternary_of", "write_orbslam_dump",
]

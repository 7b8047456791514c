"""load.rosbag: ROS 1 and ROS 2 bags written with rosbags' own writers from the synthetic scene, awkward
messages, and the real oko bag (../shared/data, skipped when absent).

The round trips publish the scene's exact poses: ``odom → base_link`` on ``/tf`` (the robot on the floor,
heading along the path) and the two mounts ``base_link → laser`` and ``base_link → camera`` on
``/tf_static``. The map from each bag must equal, cell for cell, the map from the same data loaded
directly (the scene's LaserScans / DepthFrames and their points).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="load.rosbag needs the 'rosbags' package (pip install rosbags)")

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from pipeline.errors import ConfigError, StageError
from pipeline.runner import run
from pipeline.stages.load.rosbag import RosbagParams
from stages.errors import InputFileError
from stages.grid.logodds import logodds_geometry, map_logodds
from stages.io.ros_messages import depth_image, laserscan_ranges, pointcloud2_xyz
from stages.io.ros_tf import TfBuffer, jump_outliers, rigid_matrix
from stages.io.rosbag import read_bag
from stages.synthetic.generate import generate
from stages.synthetic.sensors import DepthCamera
from stages.transform.depth import depth_to_points
from stages.transform.lidar import build_scan_map

T0 = 1_700_000_000.0  # the bags' clock starts here (seconds)
CAMERA = DepthCamera(160, 120, 131.25, 131.25, 79.5, 59.5, 0.4, 6.0)
LASER_HEIGHT = 0.3
FORMATS = ["ros1", "ros2-sqlite3", "ros2-mcap"]


@pytest.fixture(scope="module")
def scene():
    return generate(seed=1, rooms_x=1, rooms_y=2, frames=16, camera=CAMERA, laser_beams=180, make_cloud=False)


# -- writing bags with rosbags ---------------------------------------------------------------------------


class BagWriter:
    """rosbags' ROS 1 or ROS 2 writer with message building by type: ``with BagWriter(path, fmt) as w``."""

    def __init__(self, path: Path, fmt: str) -> None:
        self.ros1 = fmt == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.store.types:  # the Noetic store has no tf2_msgs
            self.store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                   "tf2_msgs/msg/TFMessage"))
        if self.ros1:
            self.writer = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if fmt.endswith("mcap") else StoragePlugin.SQLITE3
            self.writer = Writer2(path, version=9, storage_plugin=plugin)
        self.connections: dict[str, object] = {}

    def __enter__(self) -> BagWriter:
        self.writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()

    def msg(self, msgtype: str, **fields):
        return self.store.types[msgtype](**fields)

    def header(self, stamp: float, frame: str):
        sec = int(math.floor(stamp))
        time = self.msg("builtin_interfaces/msg/Time", sec=sec, nanosec=int(round((stamp - sec) * 1e9)))
        extra = {"seq": 0} if self.ros1 else {}
        return self.msg("std_msgs/msg/Header", stamp=time, frame_id=frame, **extra)

    def write(self, topic: str, msgtype: str, stamp: float, message) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        data = (self.store.serialize_ros1(message, msgtype) if self.ros1
                else self.store.serialize_cdr(message, msgtype))
        self.writer.write(self.connections[topic], int(round(stamp * 1e9)), data)

    def transform(self, stamp: float, parent: str, child: str, matrix: np.ndarray):
        q = Rotation.from_matrix(matrix[:3, :3]).as_quat()
        t = matrix[:3, 3]
        return self.msg(
            "geometry_msgs/msg/TransformStamped", header=self.header(stamp, parent), child_frame_id=child,
            transform=self.msg("geometry_msgs/msg/Transform",
                               translation=self.msg("geometry_msgs/msg/Vector3", x=t[0], y=t[1], z=t[2]),
                               rotation=self.msg("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3])))

    def write_tf(self, stamp: float, links: list[tuple[str, str, np.ndarray]], static: bool = False) -> None:
        msg = self.msg("tf2_msgs/msg/TFMessage", transforms=[self.transform(stamp, *link) for link in links])
        self.write("/tf_static" if static else "/tf", "tf2_msgs/msg/TFMessage", stamp, msg)

    def laser_scan(self, stamp: float, frame: str, ranges: np.ndarray, angle_min: float, increment: float,
                   range_min: float, range_max: float):
        n = len(ranges)
        return self.msg("sensor_msgs/msg/LaserScan", header=self.header(stamp, frame), angle_min=angle_min,
                        angle_max=angle_min + increment * (n - 1), angle_increment=increment, time_increment=0.0,
                        scan_time=0.0, range_min=range_min, range_max=range_max,
                        ranges=np.asarray(ranges, np.float32), intensities=np.zeros(0, np.float32))

    def point_cloud(self, stamp: float, frame: str, points: np.ndarray, *, padded: bool = False):
        """A PointCloud2: x y z float32 (packed), or with padding, an intensity field and a 32-byte step."""
        n = len(points)
        field = self.store.types["sensor_msgs/msg/PointField"]
        if padded:
            step = 32
            fields = [field(name="intensity", offset=0, datatype=7, count=1),
                      field(name="x", offset=8, datatype=7, count=1), field(name="y", offset=12, datatype=7, count=1),
                      field(name="z", offset=16, datatype=7, count=1)]
            rec = np.zeros(n, np.dtype({"names": ["i", "x", "y", "z"], "formats": ["<f4"] * 4,
                                        "offsets": [0, 8, 12, 16], "itemsize": step}))
            rec["i"] = 7.0
        else:
            step = 12
            fields = [field(name=c, offset=4 * k, datatype=7, count=1) for k, c in enumerate("xyz")]
            rec = np.zeros(n, np.dtype({"names": list("xyz"), "formats": ["<f4"] * 3}))
        rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
        return self.msg("sensor_msgs/msg/PointCloud2", header=self.header(stamp, frame), height=1, width=n,
                        fields=fields, is_bigendian=False, point_step=step, row_step=step * n,
                        data=np.frombuffer(rec.tobytes(), np.uint8), is_dense=not np.isnan(points).any())

    def image(self, stamp: float, frame: str, depth: np.ndarray, encoding: str = "16UC1"):
        h, w = depth.shape
        data = np.ascontiguousarray(depth).view(np.uint8).reshape(-1)
        return self.msg("sensor_msgs/msg/Image", header=self.header(stamp, frame), height=h, width=w,
                        encoding=encoding, is_bigendian=0, step=data.size // h, data=data)

    def camera_info(self, stamp: float, frame: str, w: int, h: int, fx: float, fy: float, cx: float, cy: float):
        k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], np.float64)
        roi = self.msg("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0,
                       do_rectify=False)
        p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], np.float64)
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        matrices = dict(zip(names, (np.zeros(5), k, np.eye(3).reshape(-1), p), strict=True))
        return self.msg("sensor_msgs/msg/CameraInfo", header=self.header(stamp, frame), height=h, width=w,
                        distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi, **matrices)


def yaw_matrix(yaw: float, xyz=(0.0, 0.0, 0.0)) -> np.ndarray:
    return rigid_matrix(xyz, rpy=(0.0, 0.0, yaw))


def scene_links(scene):
    """The robot poses (odom → base_link) and the mounts of the laser and the camera."""
    heading = scene.scene.heading()
    base = [yaw_matrix(h, (x, y, 0.0)) for h, (x, y) in zip(heading, scene.depth.frame_position[:, :2], strict=True)]
    camera = np.eye(4)
    camera[:3, :3] = yaw_matrix(heading[0])[:3, :3].T @ scene.depth.frame_rotation[0]
    camera[2, 3] = scene.depth.frame_position[0, 2]
    return base, yaw_matrix(0.0, (0.0, 0.0, LASER_HEIGHT)), camera


def camera_points(scene, f: int) -> np.ndarray:
    d = scene.depth
    return depth_to_points(d.depth[f], fx=d.fx, fy=d.fy, cx=d.cx, cy=d.cy, depth_scale=d.depth_scale,
                           depth_trunc=6.0)[0]


def write_scene_bag(path: Path, fmt: str, scene, *, padded_points: bool = True) -> Path:
    """The scene's scans, depth images, camera info and camera points, posed by /tf and /tf_static."""
    base, laser, camera = scene_links(scene)
    s, d = scene.scans, scene.depth
    with BagWriter(path, fmt) as w:
        w.write_tf(T0, [("base_link", "laser", laser), ("base_link", "camera", camera)], static=True)
        for f, stamp in enumerate(T0 + d.frame_time):
            w.write_tf(stamp, [("odom", "base_link", base[f])])
            w.write("/scan", "sensor_msgs/msg/LaserScan", stamp,
                    w.laser_scan(stamp, "laser", s.ranges[f], s.angle_min, s.angle_increment, s.range_min,
                                 s.range_max))
            w.write("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", stamp,
                    w.camera_info(stamp, "camera", CAMERA.width, CAMERA.height, d.fx, d.fy, d.cx, d.cy))
            w.write("/camera/depth/image_raw", "sensor_msgs/msg/Image", stamp, w.image(stamp, "camera", d.depth[f]))
            pts = camera_points(scene, f).astype(np.float32)
            if padded_points:  # NaN points, as a driver writes for pixels without depth
                pts = np.insert(pts, np.arange(0, len(pts), 97), np.nan, axis=0)
            w.write("/camera/points", "sensor_msgs/msg/PointCloud2", stamp,
                    w.point_cloud(stamp, "camera", pts, padded=padded_points))
    return path


@pytest.fixture(scope="module", params=FORMATS)
def scene_bag(request, scene, tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / ("scene.bag" if request.param == "ros1" else "scene")
    return write_scene_bag(path, request.param, scene)


def grid_of(source, z_max: float = 8.0):
    geometry = logodds_geometry(source, resolution=0.05, padding=0.5, z_max=z_max)
    logodds, observed, _ = map_logodds(source, geometry, z_max=z_max)
    return geometry, logodds, observed


def assert_same_map(a, b) -> None:
    (ga, la, oa), (gb, lb, ob) = grid_of(a), grid_of(b)
    assert ga == gb
    assert np.array_equal(oa, ob)
    assert np.array_equal(la, lb)
    assert oa.sum() > 1000


# -- round trips -----------------------------------------------------------------------------------------


def test_laser_scans_round_trip(scene, scene_bag):
    data, report = read_bag(scene_bag, topic="/scan")
    assert report["kind"] == "scan" and report["fixed_frame"] == "odom" and report["no_pose"] == 0
    scans, direct = data.scans, scene.scans
    assert np.array_equal(np.nan_to_num(scans.ranges, posinf=-1), np.nan_to_num(direct.ranges, posinf=-1))
    assert np.allclose(scans.sensor_position, direct.sensor_position, atol=1e-9)
    assert np.allclose(scans.sensor_rotation, direct.sensor_rotation, atol=1e-9)
    assert np.allclose(scans.scan_time - T0, direct.scan_time, atol=1e-6)
    assert_same_map(scans, direct)


def test_depth_images_round_trip(scene, scene_bag):
    options = {"voxel_size": 0.05, "min_range": 0.4, "max_range": 6.0}
    data, report = read_bag(scene_bag, topic="/camera/depth/image_raw", depth_output="both", depth_trunc=6.0,
                            **options)
    depth, direct = data.depth, scene.depth
    assert report["kind"] == "depth" and report["frames"] == direct.n_frames
    assert np.array_equal(depth.depth, direct.depth) and depth.depth_scale == 1000.0
    assert (depth.fx, depth.fy, depth.cx, depth.cy) == (direct.fx, direct.fy, direct.cx, direct.cy)
    assert np.allclose(depth.frame_position, direct.frame_position, atol=1e-9)
    assert np.allclose(depth.frame_rotation, direct.frame_rotation, atol=1e-9)
    poses = np.tile(np.eye(4), (direct.n_frames, 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = direct.frame_rotation, direct.frame_position
    cloud, _ = build_scan_map(((t, camera_points(scene, f), poses[f]) for f, t in enumerate(direct.frame_time)),
                              total=direct.n_frames, **options)
    assert data.cloud.n_points == cloud.n_points
    assert_same_map(data.cloud, cloud)


def test_point_clouds_round_trip(scene, scene_bag):
    options = {"voxel_size": 0.05, "ground": "band", "min_obstacle_height": 0.1, "max_obstacle_height": 0.6,
               "height_reference": "map"}
    data, report = read_bag(scene_bag, topic="/camera/points", **options)
    d = scene.depth
    assert report["kind"] == "points" and report["non_finite"] > 0  # the NaN points, dropped
    poses = np.tile(np.eye(4), (d.n_frames, 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = d.frame_rotation, d.frame_position
    direct, _ = build_scan_map(((t, camera_points(scene, f).astype(np.float32), poses[f])
                                for f, t in enumerate(d.frame_time)), total=d.n_frames, **options)
    assert data.cloud.n_points == direct.n_points
    assert np.array_equal(data.cloud.point_class, direct.point_class)
    assert_same_map(data.cloud, direct)


SYNTHETIC = {"seed": 1, "rooms_x": 1, "rooms_y": 2, "frames": 16, "width": 160, "height": 120, "fx": 131.25,
             "fy": 131.25, "cx": 79.5, "cy": 59.5, "laser_beams": 180, "make_cloud": False, "keyframes": 8}
TAIL = [{"stage": "grid.logodds", "params": {"resolution": 0.05, "z_max": 8.0}},
        {"stage": "post.threshold", "params": {"free_thresh": 0.75, "occupied_thresh": 0.25}}]


@pytest.mark.parametrize("path", ["scan", "depth_to_scan"])
def test_pipeline_run_of_a_bag_equals_load_synthetic(scene, tmp_path, path):
    """Through the runner: a ROS 2 (mcap) bag maps exactly as load.synthetic's own artifacts, for the laser
    scans and for the depth images taking the RGB-D path (transform.depth_to_scan)."""
    bag = write_scene_bag(tmp_path / "scene", "ros2-mcap", scene)
    if path == "scan":
        load = {"stage": "load.rosbag", "params": {"path": str(bag), "topic": "/scan"}}
        middle = []
    else:
        load = {"stage": "load.rosbag", "params": {"path": str(bag), "topic": "/camera/depth/image_raw",
                                                   "depth_output": "depth"}}
        middle = [{"stage": "transform.depth_to_scan", "params": {"method": "rows", "range_max": 6.0}}]
    from_bag = run({"output_dir": str(tmp_path / "a"), "stages": [load, *middle, *TAIL]}, use_cache=False,
                   echo=None)
    direct = run({"output_dir": str(tmp_path / "b"), "stages": [
        {"stage": "load.synthetic", "params": SYNTHETIC}, *middle, *TAIL]}, use_cache=False, echo=None)
    a, b = from_bag.last("ternary"), direct.last("ternary")
    assert a.geometry == b.geometry and np.array_equal(a.cells, b.cells)
    assert (a.cells == 100).sum() > 100


# -- awkward messages ------------------------------------------------------------------------------------


def write_small_bag(path: Path, fmt: str = "ros2-sqlite3", *, encoding: str = "16UC1", tf: bool = True,
                    static: bool = True, odometry: bool = False) -> Path:
    """Three scans of a square room in frame 'laser', an image, and tf (odom → base_link → laser)."""
    with BagWriter(path, fmt) as w:
        if static:
            w.write_tf(T0, [("base_link", "laser", yaw_matrix(0.0, (0.1, 0.0, 0.2)))], static=True)
        for k in range(3):
            stamp = T0 + k
            pose = yaw_matrix(0.3 * k, (0.5 * k, 0.0, 0.0))
            if tf:
                w.write_tf(stamp, [("odom", "base_link", pose)])
            if odometry:
                q = Rotation.from_matrix(pose[:3, :3]).as_quat()
                cov = np.zeros(36)
                w.write("/odom", "nav_msgs/msg/Odometry", stamp, w.msg(
                    "nav_msgs/msg/Odometry", header=w.header(stamp, "odom"), child_frame_id="base_link",
                    pose=w.msg("geometry_msgs/msg/PoseWithCovariance", covariance=cov, pose=w.msg(
                        "geometry_msgs/msg/Pose",
                        position=w.msg("geometry_msgs/msg/Point", x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]),
                        orientation=w.msg("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3]))),
                    twist=w.msg("geometry_msgs/msg/TwistWithCovariance", covariance=cov, twist=w.msg(
                        "geometry_msgs/msg/Twist", linear=w.msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0),
                        angular=w.msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0)))))
            ranges = np.full(90, 2.0, np.float32)
            ranges[::10] = np.inf
            w.write("/scan", "sensor_msgs/msg/LaserScan", stamp,
                    w.laser_scan(stamp, "laser", ranges, -math.pi, 2 * math.pi / 90, 0.1, 5.0))
            image = np.full((4, 6), 1500, np.uint16) if encoding == "16UC1" else np.zeros((4, 18), np.uint8)
            w.write("/camera/image", "sensor_msgs/msg/Image", stamp, w.image(stamp, "laser", image, encoding))
            w.write("/camera/camera_info", "sensor_msgs/msg/CameraInfo", stamp,
                    w.camera_info(stamp, "laser", 6, 4, 5.0, 5.0, 2.5, 1.5))
    return path


def test_odometry_poses_equal_tf_poses(tmp_path):
    a = write_small_bag(tmp_path / "tf", tf=True)
    b = write_small_bag(tmp_path / "odom", tf=False, odometry=True)
    scans_tf, _ = read_bag(a, topic="/scan")
    scans_odom, report = read_bag(b, topic="/scan", pose_source="odometry")
    assert report["odometry_topic"] == "/odom"
    assert np.allclose(scans_tf.scans.sensor_position, scans_odom.scans.sensor_position, atol=1e-12)
    assert np.allclose(scans_tf.scans.sensor_position[1], [0.5 + 0.1 * math.cos(0.3), 0.1 * math.sin(0.3), 0.2])


def test_pointcloud2_with_padding_nans_and_other_layouts():
    class Field:
        def __init__(self, name, offset, datatype):
            self.name, self.offset, self.datatype, self.count = name, offset, datatype, 1

    class Msg:
        pass

    # 2 rows of 3 points, float64 z, big-endian, a padded point (20 bytes) and a padded row (64 bytes)
    dtype = np.dtype({"names": ["x", "y", "z"], "formats": [">f4", ">f4", ">f8"], "offsets": [4, 0, 8],
                      "itemsize": 20})
    pts = np.array([[1, 2, 3], [4, 5, np.nan], [7, 8, 9], [10, 11, 12], [np.inf, 0, 0], [13, 14, 15]], float)
    rows = np.zeros((2, 64), np.uint8)
    for r in range(2):
        rec = np.zeros(3, dtype)
        rec["x"], rec["y"], rec["z"] = pts[3 * r:3 * r + 3].T
        rows[r, :60] = np.frombuffer(rec.tobytes(), np.uint8)
    msg = Msg()
    msg.fields = [Field("y", 0, 7), Field("x", 4, 7), Field("z", 8, 8), Field("rgb", 16, 6)]
    msg.width, msg.height, msg.point_step, msg.row_step, msg.is_bigendian = 3, 2, 20, 64, True
    msg.data, msg.is_dense = rows.reshape(-1), True  # claims dense, yet has NaN / inf
    xyz, dropped = pointcloud2_xyz(msg)
    assert dropped == 2
    assert np.array_equal(xyz, pts[np.isfinite(pts).all(axis=1)])
    msg.fields = [Field("x", 0, 7), Field("y", 4, 7)]
    with pytest.raises(ValueError, match=r"no field 'z' \(its fields: x, y\)"):
        pointcloud2_xyz(msg)
    msg.fields = [Field("x", 0, 7), Field("y", 4, 7), Field("z", 18, 7)]
    with pytest.raises(ValueError, match="beyond point_step 20"):
        pointcloud2_xyz(msg)
    msg.fields, msg.data = [Field("x", 4, 7), Field("y", 0, 7), Field("z", 8, 8)], rows.reshape(-1)[:100]
    with pytest.raises(ValueError, match="need 124"):
        pointcloud2_xyz(msg)


def test_depth_image_encodings():
    class Img:
        pass

    img = Img()
    img.height, img.width, img.encoding, img.is_bigendian, img.step = 2, 3, "32FC1", 1, 16  # padded rows
    data = np.zeros((2, 16), np.uint8)
    values = np.array([[1.5, np.nan, 0.0], [2.0, 3.0, 4.0]], ">f4")
    data[:, :12] = values.view(np.uint8).reshape(2, 12)
    img.data = data.reshape(-1)
    depth, scale = depth_image(img)
    assert scale == 1.0 and depth.dtype == np.float32 and depth.dtype.isnative
    assert np.array_equal(depth, values.astype(np.float32), equal_nan=True)
    img.encoding = "rgb8"
    with pytest.raises(ValueError, match="image encoding 'rgb8' is not a depth encoding"):
        depth_image(img)


def test_laserscan_range_encoding():
    class Scan:
        ranges = np.array([0.05, 1.0, 7.0, np.inf, -np.inf, np.nan, 0.0], np.float32)
        range_min, range_max = 0.1, 5.0

    r = laserscan_ranges(Scan())
    assert r[1] == 1.0 and np.isposinf(r[2]) and np.isposinf(r[3])
    assert np.isnan(r[[0, 4, 5, 6]]).all()
    assert np.isnan(laserscan_ranges(Scan(), far_as_no_return=False)[2])


def test_unsupported_image_encoding_in_a_bag(tmp_path):
    bag = write_small_bag(tmp_path / "rgb", encoding="rgb8")
    with pytest.raises(ValueError, match="image encoding 'rgb8' is not a depth encoding"):
        read_bag(bag, topic="/camera/image")


def test_bag_without_the_requested_topic(tmp_path):
    bag = write_small_bag(tmp_path / "small.bag", "ros1")
    with pytest.raises(ValueError, match=r"topic '/velodyne_points' is not in the bag; it holds: /camera/camera_info "
                                         r"sensor_msgs/msg/CameraInfo \(3\), .*/scan sensor_msgs/msg/LaserScan \(3\)"):
        read_bag(bag, topic="/velodyne_points")
    with pytest.raises(ValueError, match="the bag has no PointCloud2 topic; it holds: "):
        read_bag(bag, source="points")
    with pytest.raises(ValueError, match=r"several LaserScan or PointCloud2 or Image topics \(/scan, /camera/image\)"):
        read_bag(bag)
    with pytest.raises(ValueError, match="topic '/tf' is tf2_msgs/msg/TFMessage, not a LaserScan"):
        read_bag(bag, topic="/tf")


def test_not_a_bag(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InputFileError, match="notes.txt: not a ROS bag: expected a .bag file"):
        read_bag(tmp_path / "notes.txt")
    (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 64)
    with pytest.raises(InputFileError, match="broken.bag: cannot (open|read) the bag"):
        read_bag(tmp_path / "broken.bag")


def test_tf_tree_with_a_missing_link(tmp_path):
    bag = write_small_bag(tmp_path / "nomount", static=False)
    with pytest.raises(ValueError) as err:
        read_bag(bag, topic="/scan")
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("no transform from frame 'laser' to 'odom': 'laser' is in no tf link (the bag has: "
                              "odom → base_link); give its mount as static_transforms: [{parent: base_link, "
                              "child: laser,")
    data, _ = read_bag(bag, topic="/scan", static_transforms=[("base_link", "laser", yaw_matrix(0.0, (0.1, 0, 0.2)))])
    assert data.scans.n_scans == 3
    with pytest.raises(ValueError, match="the bag has no tf data to place /scan"):
        read_bag(write_small_bag(tmp_path / "notf", tf=False, static=False), topic="/scan")


def test_tf_buffer_chains_interpolation_and_errors():
    tf = TfBuffer()
    for k, stamp in enumerate((0.0, 2.0)):
        tf.add("/odom", "base_link", [2.0 * k, 0.0, 0.0], Rotation.from_euler("z", 90 * k, degrees=True).as_quat(),
               stamp=stamp)
    tf.add("base_link", "laser", [1.0, 0.0, 0.0], [0, 0, 0, 1])
    tf.add("map", "odom", [0.0, 1.0, 0.0], [0, 0, 0, 1])
    T, ok = tf.lookup("map", "laser", np.array([1.0, 5.0]), tolerance=0.5)
    assert ok.tolist() == [True, False]
    yaw = Rotation.from_matrix(T[0, :3, :3]).as_euler("xyz", degrees=True)[2]
    assert yaw == pytest.approx(45.0)  # slerp half way
    assert np.allclose(T[0, :3, 3], [1.0 + math.cos(math.pi / 4), 1.0 + math.sin(math.pi / 4), 0.0])
    back, _ = tf.lookup("laser", "map", np.array([1.0]))  # the inverse chain
    assert np.allclose(back[0] @ T[0], np.eye(4))
    other, _ = tf.lookup("base_link", "laser", np.array([99.0]))  # static links hold at any time
    assert np.allclose(other[0, :3, 3], [1.0, 0.0, 0.0])
    tf.add("world", "gps", [0, 0, 0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match="the link between 'world' .* and 'map'"):
        tf.lookup("map", "gps", np.array([1.0]))
    with pytest.raises(ValueError, match="frame 'laser' has two parents: 'base_link' .* and 'odom'"):
        tf.add("odom", "laser", [0, 0, 0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match="both static .* and time-stamped"):
        tf.add("base_link", "laser", [0, 0, 0], [0, 0, 0, 1], stamp=1.0)


def test_jump_outliers_leave_out_corrupt_samples():
    t = np.arange(20) * 0.2
    xyz = np.c_[1.0 + 0.05 * t, np.zeros(20), np.zeros(20)]
    rot = Rotation.from_euler("z", (0.2 * t)[:, None])
    xyz[5:7, 0] = 1e-42  # a half-written message, twice
    quat = rot.as_quat()
    quat[12] = [0, 0, 0, 1]  # the yaw replaced by 0
    rot = Rotation.from_quat(quat)
    out = jump_outliers(t, xyz, rot, max_speed=0.5, max_turn_rate=1.0)
    assert np.flatnonzero(out).tolist() == [5, 6, 12]
    assert not jump_outliers(t, xyz, rot).any()  # no limits: nothing is checked
    tf = TfBuffer(max_speed=0.5, max_turn_rate=1.0)
    for k in range(20):
        tf.add("odom", "base", xyz[k], quat[k], stamp=t[k])
    tf.add("odom", "base", [1e30, 0, 0], [0, 0, 0, 1], stamp=10.0)  # absurd: always left out
    T, ok = tf.lookup("odom", "base", np.array([1.1]))
    assert tf.rejected() == 4 and np.allclose(T[0, :3, 3], [1.055, 0, 0])


# -- params ----------------------------------------------------------------------------------------------

BAD_PARAMS = [
    ({"source": "lidar"}, "source"),
    ({"topic": ""}, "topic"),
    ({"source": "scan", "camera_info_topic": "/info"}, "camera_info_topic do not apply to source 'scan'"),
    ({"source": "scan", "voxel_size": 0.1}, "voxel_size do not apply to source 'scan'"),
    ({"source": "points", "depth_trunc": 3.0}, "depth_trunc only apply to source 'depth'"),
    ({"source": "points", "far_as_no_return": False}, "'far_as_no_return' only applies to source 'scan'"),
    ({"pose_source": "gps"}, "pose_source"),
    ({"odometry_topic": "/odom"}, "'odometry_topic' is given but pose_source is 'tf'"),
    ({"fixed_frame": ""}, "fixed_frame"),
    ({"static_transforms": [{"child": "laser"}]}, "parent"),
    ({"static_transforms": [{"parent": "base", "child": "/base"}]}, "from frame '/base' to itself"),
    ({"static_transforms": [{"parent": "a", "child": "b", "rpy": [0, 0, 0], "quaternion": [0, 0, 0, 1]}]},
     "not both"),
    ({"static_transforms": [{"parent": "a", "child": "b", "quaternion": [0, 0, 0, 0]}]}, "not all 0"),
    ({"static_transforms": [{"parent": "a", "child": "b", "xyz": [0, 0]}]}, "3 numbers"),
    ({"static_transforms": [{"parent": "a", "child": "b", "xyz": [0, 0, float("nan")]}]}, "finite"),
    ({"static_transforms": [{"parent": "a", "child": "b"}, {"parent": "c", "child": "b"}]}, "more than one parent"),
    ({"static_transforms": [{"parent": "a", "child": "b", "scale": 2}]}, "scale"),
    ({"tf_tolerance": -0.1}, "tf_tolerance"),
    ({"tf_max_speed": 0.0}, "tf_max_speed"),
    ({"tf_max_turn_rate": -1.0}, "tf_max_turn_rate"),
    ({"stride": 0}, "stride"),
    ({"depth_trunc": 0.0}, "depth_trunc"),
    ({"pixel_stride": 0}, "pixel_stride"),
    ({"depth_output": "images"}, "depth_output"),
    ({"depth_output": "depth", "ground": "ransac"}, "depth_output 'depth' makes no points"),
    ({"height_reference": "ceiling"}, "height_reference"),
    ({"min_range": -1.0}, "min_range"),
    ({"min_range": 2.0, "max_range": 1.0}, r"'min_range' \(2.0\) must be < 'max_range' \(1.0\)"),
    ({"voxel_size": -0.1}, "voxel_size"),
    ({"ground": "plane"}, "ground"),
    ({"ground": "band"}, "ground 'band' needs the band"),
    ({"min_obstacle_height": 0.1, "max_obstacle_height": 1.0}, "ground is 'none'"),
    ({"ground_distance": 0.0, "ground": "ransac"}, "ground_distance"),
    ({"ground_max_tilt_deg": 90.0, "ground": "ransac"}, "ground_max_tilt_deg"),
    ({"ground_iterations": 5, "ground": "ransac"}, "ground_iterations"),
    ({"seed": -1, "ground": "ransac"}, "seed"),
    ({"seed": 3}, "seed only apply to ground 'ransac'"),
    ({"floor_height": 0.0}, "is only used with height_reference .floor."),
    ({"height_reference": "floor", "floor_height": 0.0}, "only apply with the height band"),
]


@pytest.mark.parametrize(("change", "message"), BAD_PARAMS)
def test_bad_params_are_refused(tmp_path, change, message):
    with pytest.raises(ValueError, match=message):
        RosbagParams(path=str(tmp_path), **change)


def test_params_through_the_config(tmp_path):
    config = {"output_dir": str(tmp_path / "out"), "stages": [
        {"stage": "load.rosbag", "params": {"path": str(tmp_path), "stride": 0}},
        {"stage": "grid.logodds"}, {"stage": "post.threshold"}]}
    with pytest.raises(ConfigError, match="load.rosbag': param 'stride'"):
        run(config, use_cache=False, echo=None)


def test_auto_source_checks_the_params_against_the_topic(tmp_path):
    bag = write_small_bag(tmp_path / "small")
    config = {"output_dir": str(tmp_path / "out"), "stages": [
        {"stage": "load.rosbag", "params": {"path": str(bag), "topic": "/scan", "voxel_size": 0.1}},
        {"stage": "grid.logodds"}, {"stage": "post.threshold"}]}
    with pytest.raises(StageError, match="stage 'load.rosbag': voxel_size do not apply to /scan, a "
                                         "sensor_msgs/msg/LaserScan topic"):
        run(config, use_cache=False, echo=None)


# -- the real oko bag ------------------------------------------------------------------------------------


@pytest.mark.realdata
def test_oko_bag_needs_its_mount_then_maps(shared_data, tmp_path):
    bag = shared_data / "rosbags" / "oko_slam" / "real_data_lidarandodom1.bag"
    plain = {"output_dir": str(tmp_path / "plain"), "stages": [
        {"stage": "load.rosbag", "params": {"path": str(bag)}}, {"stage": "grid.logodds"},
        {"stage": "post.threshold"}]}
    with pytest.raises(StageError) as err:
        run(plain, use_cache=False, echo=None)
    assert str(err.value).startswith("stage 'load.rosbag': no transform from frame 'base_scan' to 'odom': "
                                     "'base_scan' is in no tf link (the bag has: odom → base_link); give its mount "
                                     "as static_transforms: [{parent: base_link, child: base_scan,")
    config = Path(__file__).resolve().parents[1] / "configs" / "rosbag_oko.yaml"
    result = run(config, output_dir=tmp_path / "map", use_cache=False, echo=None)
    report = result["load.rosbag"]["report"]
    assert report["scans"] == 290 and report["beams"] == 64 and report["tf_rejected"] > 0
    cells = result.last("ternary").cells
    assert (cells == 0).sum() > 2000 and (cells == 100).sum() > 500
    position = result.last("ternary").frame_xy
    assert np.abs(np.diff(position, axis=0)).max() < 0.05  # no jump left from the corrupt odometry samples

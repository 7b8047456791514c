"""A small synthetic ORB-style dump: a room with boxes and a keyframe loop, made with Open3D.

It is the embedded default (``cloudgrid demo``) and a fixture for tests: the scene is known exactly,
so results can be checked against it. Points are sampled on the walls and boxes (what a feature-based
SLAM system sees); each keyframe observes the points inside its frustum and range that are not hidden
behind another surface (Open3D ``RaycastingScene``).

The dump is written in the ORB-SLAM world convention (x right, **y down**, z forward, up = −y), so it
goes through the same ``transform.ground_frame`` step as a real ORB-SLAM dump.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: map (z up) → ORB-SLAM world (y down): world = (x, -z, y)
MAP_TO_ORB = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

WALL_HEIGHT = 2.5  # m
WALL_THICKNESS = 0.1  # m
CAMERA_HEIGHT = 1.2  # m


@dataclass(frozen=True)
class SyntheticDump:
    """A generated ORB-SLAM-style dump: keyframes, map points and which keyframe observed which point.

    Positions, rotations and points are in the ORB-SLAM world (x right, y down, z forward), metres;
    ``boxes`` are the scene's solids in the z-up map frame.
    """

    times: np.ndarray  # (F,) s
    positions: np.ndarray  # (F, 3) ORB world, m
    rotations: np.ndarray  # (F, 3, 3) camera→world
    points: np.ndarray  # (P, 3) ORB world, m
    obs_frame: np.ndarray  # (E,) int32
    obs_point: np.ndarray  # (E,) int32
    boxes: np.ndarray  # (B, 6) obstacle boxes in the z-up map frame: x0 y0 z0 x1 y1 z1, walls included


def room_boxes(room_x: float, room_y: float) -> np.ndarray:
    """Axis-aligned solid boxes (x0, y0, z0, x1, y1, z1) of the scene in the z-up map frame, metres.

    Four walls, then the island (1.2 × 0.8 m, 0.9 m high) at the room's centre, a cabinet and a shelf:

    >>> boxes = room_boxes(4.0, 3.0)
    >>> len(boxes), boxes[0].tolist(), boxes[4].tolist()
    (7, [-0.1, -0.1, 0.0, 4.1, 0.0, 2.5], [1.4, 1.1, 0.0, 2.6, 1.9, 0.9])
    """
    t, h = WALL_THICKNESS, WALL_HEIGHT
    walls = [
        (-t, -t, 0, room_x + t, 0, h),
        (-t, room_y, 0, room_x + t, room_y + t, h),
        (-t, 0, 0, 0, room_y, h),
        (room_x, 0, 0, room_x + t, room_y, h),
    ]
    cx, cy = room_x / 2, room_y / 2
    furniture = [
        (cx - 0.6, cy - 0.4, 0, cx + 0.6, cy + 0.4, 0.9),  # island in the loop
        (room_x - 0.9, 0.2, 0, room_x - 0.3, 0.8, 1.2),  # cabinet in a corner
        (0.3, room_y - 0.9, 0, 1.1, room_y - 0.3, 1.8),  # shelf in the opposite corner
    ]
    return np.array(walls + furniture, dtype=np.float64)


def _box_mesh(boxes: np.ndarray):
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh()
    for x0, y0, z0, x1, y1, z1 in boxes:
        part = o3d.geometry.TriangleMesh.create_box(x1 - x0, y1 - y0, z1 - z0)
        part.translate((x0, y0, z0))
        mesh += part
    return mesh


def keyframe_loop(room_x: float, room_y: float, n_keyframes: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera centres (F, 3) and camera→map rotations (F, 3, 3) on an ellipse, looking ahead.

    The ellipse's semi-axes are 0.3 × the room (3 m and 1.8 m for 10 × 6 m), about its centre (5, 3):

    >>> positions, rotations = keyframe_loop(10.0, 6.0, 4)
    >>> positions.round(3).tolist()
    [[8.0, 3.0, 1.2], [5.0, 4.8, 1.2], [2.0, 3.0, 1.2], [5.0, 1.2, 1.2]]
    """
    angle = np.linspace(0, 2 * np.pi, n_keyframes, endpoint=False)
    a, b = 0.3 * room_x, 0.3 * room_y
    cx, cy = room_x / 2, room_y / 2
    positions = np.stack([cx + a * np.cos(angle), cy + b * np.sin(angle),
                          np.full_like(angle, CAMERA_HEIGHT)], axis=1)
    # tangent of the ellipse (CCW), turned 35° inwards so that the camera sees the island and the walls
    heading = np.arctan2(b * np.cos(angle), -a * np.sin(angle)) + np.radians(35.0)
    forward = np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=1)
    right = np.stack([np.sin(heading), -np.cos(heading), np.zeros_like(heading)], axis=1)
    down = np.tile([0.0, 0.0, -1.0], (n_keyframes, 1))
    rotations = np.stack([right, down, forward], axis=2)  # columns: camera x, y, z in the map
    return positions, rotations


def make_room_dump(*, seed: int = 0, room_x: float = 10.0, room_y: float = 6.0, n_keyframes: int = 60,
                   n_points: int = 6000, noise: float = 0.01, max_range: float = 8.0,
                   fov_deg: float = 90.0) -> SyntheticDump:
    """Generate the synthetic room dump (deterministic for a given ``seed``).

    Parameters
    ----------
    room_x, room_y : float
        Room size on the ground, metres.
    n_keyframes : int
        Keyframes on an elliptic loop at 1.2 m height, looking along the direction of travel.
    n_points : int
        Points sampled uniformly on the walls and furniture, before visibility.
    noise : float
        Standard deviation of the Gaussian noise added to point positions, metres.
    max_range : float
        Farthest distance a keyframe observes, metres.
    fov_deg : float
        Horizontal and vertical field of view, degrees.

    Examples
    --------
    The dump is in the ORB-SLAM world (y down): the first keyframe, at map (8, 3, 1.2), is at (8, −1.2, 3):

    >>> dump = make_room_dump(n_keyframes=4, n_points=200)
    >>> dump.positions[0].round(3).tolist(), len(dump.times), bool((np.diff(dump.obs_frame) >= 0).all())
    ([8.0, -1.2, 3.0], 4, True)
    """
    rng = np.random.default_rng(seed)
    boxes = room_boxes(room_x, room_y)
    mesh = _box_mesh(boxes)
    points = _sample_vertical_faces(mesh, n_points, rng)
    positions, rotations = keyframe_loop(room_x, room_y, n_keyframes)
    obs_frame, obs_point = _visible_points(mesh, points, positions, rotations, fov_deg=fov_deg,
                                           max_range=max_range)
    noisy = points + rng.normal(0.0, noise, points.shape) if noise > 0 else points
    times = np.round(np.arange(n_keyframes) * 0.1, 6)
    order = np.lexsort((obs_point, obs_frame))
    return SyntheticDump(times, positions @ MAP_TO_ORB.T, MAP_TO_ORB @ rotations, noisy @ MAP_TO_ORB.T,
                         obs_frame[order].astype(np.int32), obs_point[order].astype(np.int32), boxes)


def _sample_vertical_faces(mesh, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """``n_points`` uniform samples on the mesh's vertical faces (no floor, no box tops), kept 5 cm off
    the floor and the wall tops.
    """
    # Poisson-disk-free uniform sampling with our own RNG so the scene does not depend on Open3D's seed
    vertices = np.asarray(mesh.vertices)
    triangles = np.asarray(mesh.triangles)
    tri = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vertical = np.abs(normals[:, 2]) < 1e-9 * np.maximum(np.linalg.norm(normals, axis=1), 1)
    weights = np.where(vertical, area, 0.0)  # features on vertical faces only: no floor, no box tops
    pick = rng.choice(len(tri), size=n_points, p=weights / weights.sum())
    u, v = rng.random(n_points), rng.random(n_points)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    chosen = tri[pick]
    points = chosen[:, 0] + u[:, None] * (chosen[:, 1] - chosen[:, 0]) + v[:, None] * (chosen[:, 2] - chosen[:, 0])
    return points[(points[:, 2] > 0.05) & (points[:, 2] < WALL_HEIGHT - 0.05)]


def _visible_points(mesh, points: np.ndarray, positions: np.ndarray, rotations: np.ndarray, *, fov_deg: float,
                    max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Which keyframe sees which point (in its frustum and range, not hidden behind a surface):
    ``obs_frame, obs_point`` in frame order.
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    tan_half = np.tan(np.radians(fov_deg) / 2)
    frames, seen_points, rays = [], [], []
    for f in range(len(positions)):
        rel = points - positions[f]
        cam = rel @ rotations[f]
        dist = np.linalg.norm(rel, axis=1)
        z = cam[:, 2]
        cand = np.flatnonzero((z > 0.1) & (np.abs(cam[:, 0]) <= tan_half * z)
                              & (np.abs(cam[:, 1]) <= tan_half * z) & (dist <= max_range))
        frames.append(np.full(cand.size, f))
        seen_points.append(cand)
        rays.append(np.hstack([np.repeat(positions[f][None], cand.size, 0), rel[cand] / dist[cand, None]]))
    frames_a, cand_a, rays_a = np.concatenate(frames), np.concatenate(seen_points), np.concatenate(rays)
    hit = scene.cast_rays(o3d.core.Tensor(rays_a.astype(np.float32)))["t_hit"].numpy()
    dist = np.linalg.norm(points[cand_a] - positions[frames_a], axis=1)
    visible = hit >= dist - 0.02  # the first surface along the ray is the point's own
    return frames_a[visible], cand_a[visible]


def rotation_to_quaternion_xyzw(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4) in x, y, z, w order of rotation matrices (N, 3, 3).

    >>> rotation_to_quaternion_xyzw(np.array([np.eye(3), np.diag([1.0, -1, -1])])).tolist()  # half a turn about x
    [[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]]
    """
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rotations).as_quat()  # scipy's order is x, y, z, w


def write_orbslam_dump(dump: SyntheticDump, folder: str | Path, name: str = "synthetic") -> tuple[Path, Path]:
    """Write ``<name>_key_frame_trajectory.txt`` (TUM) and ``<name>_map_pts_and_keyframes.txt``.

    One keyframe at time 0.5 seeing one of two points (a point line lists the times of its keyframes):

    >>> import tempfile
    >>> points = np.array([[0.0, 0, 1], [4, 5, 6]])
    >>> dump = SyntheticDump(np.array([0.5]), np.array([[1.0, 2, 3]]), np.eye(3)[None], points,
    ...                      np.zeros(1, np.int32), np.array([1], np.int32), np.zeros((0, 6)))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     trajectory, points = write_orbslam_dump(dump, d)
    ...     print(trajectory.read_text() + points.read_text(), end="")
    0.500000 1.0000000 2.0000000 3.0000000 0.0000000 0.0000000 0.0000000 1.0000000
    0.000000 0.000000 1.000000
    4.000000 5.000000 6.000000 0.500000
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    quats = rotation_to_quaternion_xyzw(dump.rotations)
    traj = folder / f"{name}_key_frame_trajectory.txt"
    rows = np.hstack([dump.times[:, None], dump.positions, quats])
    np.savetxt(traj, rows, fmt="%.6f %.7f %.7f %.7f %.7f %.7f %.7f %.7f")
    pts = folder / f"{name}_map_pts_and_keyframes.txt"
    order = np.argsort(dump.obs_point, kind="stable")
    obs_point, obs_frame = dump.obs_point[order], dump.obs_frame[order]
    bounds = np.searchsorted(obs_point, np.arange(len(dump.points) + 1))
    lines = []
    for p in range(len(dump.points)):  # writing a fixture, not a hot path
        stamps = " ".join(f"{dump.times[f]:.6f}" for f in obs_frame[bounds[p]:bounds[p + 1]])
        x, y, z = dump.points[p]
        lines.append(f"{x:.6f} {y:.6f} {z:.6f} {stamps}".rstrip())
    pts.write_text("\n".join(lines) + "\n")
    return traj, pts

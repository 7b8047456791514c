"""The simulated depth camera and laser of ``load.synthetic``, cast into the scene with Open3D
``RaycastingScene`` (the sparse map's features are :mod:`stages.synthetic.features`).

- **depth frames** (:func:`render_depth`): a Kinect-v1-like pinhole camera (640 × 480, fx = fy = 525,
  cx = 319.5, cy = 239.5). Noise model (Nguyen, Izadi & Lovell 2012, axial noise of the Kinect):
  ``z_noisy = z + N(0, σ(z))`` with ``σ(z) = 0.0012 + 0.0019 (z − 0.4)²`` metres (``noise`` scales σ),
  quantised to millimetres (uint16, ``depth_scale`` 1000). **No return** (0) where nothing lies within
  ``depth_min``–``depth_max`` (0.4–6 m); **missing returns** (0) at a random ``missing_fraction`` of the
  pixels and where the ray meets the surface at more than ``max_incidence_deg`` from its normal (grazing
  surfaces return nothing on a structured-light sensor).
- **laser scans** (:func:`cast_laser_scans`): a level laser ``height`` up on the same path, heading
  along it, ``beams`` beams over ``fov_deg``, Gaussian range noise; nothing within ``range_max`` is a
  no return (``+inf``).

Each sensor draws from its own generator (``default_rng([seed, k])``), so one can be switched off
without changing the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import LaserScans
from .building import TRIANGLES_PER_BOX, Scene, cast_rays, raycasting_scene
from .truth import ObservedArea


def depth_noise_sigma(z: np.ndarray) -> np.ndarray:
    """Axial depth noise of a Kinect v1 (Nguyen et al. 2012), metres: ``0.0012 + 0.0019 (z - 0.4)^2``.

    >>> float(np.round(depth_noise_sigma(np.array(3.0)), 5))
    0.01404
    """
    return 0.0012 + 0.0019 * (np.asarray(z, np.float64) - 0.4) ** 2


@dataclass(frozen=True)
class DepthCamera:
    """Pinhole intrinsics (pixels) and valid range (metres) of the simulated depth camera."""

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    depth_min: float = 0.4
    depth_max: float = 6.0


def _pixel_rays(camera: DepthCamera) -> tuple[np.ndarray, np.ndarray]:
    """The camera-frame ray of every pixel, row-major, with z = 1 (``(H W, 3)``), and 1 / its length."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    cam_dirs = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1).reshape(-1, 3)
    return cam_dirs, (1.0 / np.linalg.norm(cam_dirs, axis=1)).astype(np.float32)


def render_depth(scene: Scene, rc=None, *, camera: DepthCamera = DepthCamera(), noise: float = 1.0,
                 missing_fraction: float = 0.01, max_incidence_deg: float = 85.0, seed: int = 0,
                 observed: ObservedArea | None = None) -> tuple[np.ndarray, dict]:
    """Render the scene's depth frames (uint16 millimetres along the optical axis, 0 = no depth).

    Parameters
    ----------
    scene : Scene
    rc : RaycastingScene, optional
        :func:`raycasting_scene` of ``scene`` (made here if not given).
    camera : DepthCamera
        Intrinsics (pixels) and valid range (metres).
    noise : float
        Scale of the axial noise :func:`depth_noise_sigma` (0: exact depth, still quantised to mm).
    missing_fraction : float
        Share of the pixels (random) that return nothing.
    max_incidence_deg : float
        Surfaces seen at a larger angle from their normal return nothing, degrees.
    seed : int
        Seed of the noise and the dropout.

    Returns
    -------
    depth : (F, H, W) uint16
        Millimetres; 0 = no return or missing.
    report : dict
        ``depth_pixels``, ``valid_depth``, ``no_return`` (nothing within range),
        ``missing_returns`` (dropped: random dropout + grazing angle).

    Examples
    --------
    A 3 × 3 camera 2 m from a wall: every pixel is 2000 mm deep (along the axis: corner rays are 2.03 m):

    >>> import dataclasses
    >>> from .building import make_scene
    >>> wall, look_x = np.array([[2.0, -1, 0, 2.1, 1, 1]]), np.array([[[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]])
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1), boxes=wall, labels=("wall",),
    ...                             positions=np.array([[0.0, 0, 0.5]]), rotations=look_x)
    >>> depth, report = render_depth(scene, camera=DepthCamera(3, 3, 8.0, 8.0, 1.0, 1.0), noise=0.0,
    ...                              missing_fraction=0.0)
    >>> depth[0].tolist(), report["valid_depth"]
    ([[2000, 2000, 2000], [2000, 2000, 2000], [2000, 2000, 2000]], 9)
    """
    import open3d as o3d

    rc = raycasting_scene(scene) if rc is None else rc
    rng = np.random.default_rng([seed, 1])
    h, w = camera.height, camera.width
    cam_dirs, inv_norm = _pixel_rays(camera)
    # the observed area is taken from every 2nd pixel along both axes (rays 1-2 cm apart at 6 m)
    sub = ((np.arange(h)[:, None] % 2 == 0) & (np.arange(w)[None, :] % 2 == 0)).reshape(-1)
    n_frames = len(scene.positions)
    depth = np.zeros((n_frames, h, w), np.uint16)
    cos_max = np.float32(math.cos(math.radians(max_incidence_deg)))
    is_floor = np.array([lab == "floor" for lab in scene.labels])
    counts = {"no_return": 0, "missing_returns": 0}
    rays = np.empty((h * w, 6), np.float32)
    for f in range(n_frames):
        rays[:, :3] = scene.positions[f]
        rays[:, 3:] = np.einsum("nj,ij->ni", cam_dirs, scene.rotations[f])
        ans = rc.cast_rays(o3d.core.Tensor.from_numpy(rays))
        z = ans["t_hit"].numpy()  # the camera-frame ray has z = 1: the ray parameter is the depth
        in_range = np.isfinite(z) & (z >= camera.depth_min) & (z <= camera.depth_max)
        if observed is not None:
            pick = in_range & sub
            box = ans["primitive_ids"].numpy()[pick].astype(np.int64) // TRIANGLES_PER_BOX
            hits = rays[pick, :3].astype(np.float64) + rays[pick, 3:] * z[pick, None].astype(np.float64)
            observed.add(hits, is_floor[box])
        cos_inc = np.abs(np.einsum("ij,ij->i", ans["primitive_normals"].numpy(), rays[:, 3:])) * inv_norm
        dropped = in_range & ((rng.random(z.size, dtype=np.float32) < missing_fraction) | (cos_inc < cos_max))
        sigma = depth_noise_sigma(np.where(in_range, z, np.float32(0.0))).astype(np.float32)
        noisy = z + np.float32(noise) * sigma * rng.standard_normal(z.size, dtype=np.float32)
        keep = in_range & ~dropped
        mm = np.zeros(z.size, np.uint16)
        mm[keep] = np.clip(np.rint(noisy[keep] * 1000.0), 1, 65534)
        depth[f] = mm.reshape(h, w)
        counts["no_return"] += int((~in_range).sum())
        counts["missing_returns"] += int(dropped.sum())
    total = int(depth.size)
    return depth, {"depth_pixels": total, "valid_depth": int(np.count_nonzero(depth)), **counts}


def cast_laser_scans(scene: Scene, rc=None, *, height: float = 0.3, beams: int = 360, fov_deg: float = 360.0,
                     range_min: float = 0.1, range_max: float = 8.0, noise: float = 0.01,
                     seed: int = 0) -> tuple[LaserScans, dict]:
    """Level laser scans along the camera path, ``height`` metres up, heading along the path.

    Beams are spread evenly over ``fov_deg`` centred on the heading (360°: one full turn, starting
    behind the robot); ranges get Gaussian noise ``noise`` (metres). Nothing within ``range_max`` is a
    no return (``+inf``); a return nearer than ``range_min`` is invalid (NaN).

    Parameters
    ----------
    scene : Scene
    rc : RaycastingScene, optional
        :func:`~stages.synthetic.building.raycasting_scene` of ``scene`` (made here if not given).
    height : float
        Height of the laser above the floor, metres.
    beams : int
        Beams per scan.
    fov_deg : float
        Field of view, degrees.
    range_min, range_max : float
        Valid range, metres.
    noise : float
        Standard deviation of the range noise, metres.
    seed : int
        Seed of the noise.

    Returns
    -------
    scans : LaserScans
    report : dict
        ``scans``, ``beams``, ``laser_returns``, ``laser_no_return``.

    Examples
    --------
    A wall 2 m ahead of the one pose: of 4 beams (behind, right, ahead, left) only the one ahead returns:

    >>> import dataclasses
    >>> from .building import make_scene
    >>> wall, look_x = np.array([[2.0, -1, 0, 2.1, 1, 1]]), np.array([[[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]])
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1), boxes=wall, labels=("wall",),
    ...                             positions=np.array([[0.0, 0, 0.5]]), rotations=look_x)
    >>> scans, report = cast_laser_scans(scene, beams=4, noise=0.0)
    >>> [round(float(r), 4) for r in scans.ranges[0]], report["laser_returns"]
    ([inf, inf, 2.0, inf], 1)
    """
    rc = raycasting_scene(scene) if rc is None else rc
    rng = np.random.default_rng([seed, 2])
    fov = math.radians(fov_deg)
    full = fov_deg >= 360.0
    increment = fov / beams if full else fov / max(beams - 1, 1)
    angle_min = -math.pi if full else -fov / 2
    angles = angle_min + increment * np.arange(beams)
    heading = scene.heading()
    n = len(heading)
    world = heading[:, None] + angles[None, :]
    dirs = np.stack([np.cos(world), np.sin(world), np.zeros_like(world)], axis=-1).reshape(-1, 3)
    sensor = np.column_stack([scene.positions[:, :2], np.full(n, height)])
    t_hit, _, _ = cast_rays(rc, np.repeat(sensor, beams, axis=0), dirs)
    r = t_hit.astype(np.float64).reshape(n, beams)
    hit = np.isfinite(r) & (r <= range_max)
    noisy = r + noise * rng.standard_normal(r.shape)
    ranges = np.where(hit, noisy, np.inf).astype(np.float32)
    ranges[hit & (noisy < range_min)] = np.nan
    rot = np.zeros((n, 3, 3))
    c, s = np.cos(heading), np.sin(heading)
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    scans = LaserScans(scene.times.copy(), sensor, rot, ranges, float(angle_min), float(increment),
                       float(range_min), float(range_max))
    return scans, {"scans": n, "beams": beams, "laser_returns": int(np.isfinite(ranges).sum()),
                   "laser_no_return": int(np.isposinf(ranges).sum())}

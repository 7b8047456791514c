"""The simulated sensors of ``load.synthetic``, cast into the scene with Open3D ``RaycastingScene``.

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
- **sparse map points** (:func:`feature_map`): ORB-like features lie where the image has corners, so the
  points are sampled on the boxes' **edges** (every ``spacing`` metres, randomly shifted) and
  **corners**, not on their faces. A keyframe observes a point when it lies in its image, within
  0.3 m–``max_range`` and is not hidden behind another surface (a ray cast to it hits nothing nearer).
  Points seen by fewer than ``min_observations`` keyframes are dropped, as a SLAM system culls them.
  The kept points get Gaussian position noise, and ``outlier_fraction`` more points are badly
  triangulated copies: a point moved along the ray of its first observer to 0.5–0.85 or 1.15–1.5 times
  its distance, with the same observers.

Each sensor draws from its own generator (``default_rng([seed, k])``), so one can be switched off
without changing the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import OBSTACLE, LaserScans, PointMap, sort_observations
from .building import _BOX_EDGES, TRIANGLES_PER_BOX, Scene, cast_rays, raycasting_scene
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
    """
    import open3d as o3d

    rc = raycasting_scene(scene) if rc is None else rc
    rng = np.random.default_rng([seed, 1])
    h, w = camera.height, camera.width
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    cam_dirs = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1).reshape(-1, 3)
    inv_norm = (1.0 / np.linalg.norm(cam_dirs, axis=1)).astype(np.float32)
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


def sample_edge_features(scene: Scene, *, spacing: float = 0.15, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Feature-like points on the edges and corners of the scene's boxes (not the slabs).

    Each edge gets a point every ``spacing`` metres, starting at a random offset; every corner is a
    point too.

    Parameters
    ----------
    scene : Scene
    spacing : float
        Metres between points along an edge.
    seed : int
        Seed of the offsets.

    Returns
    -------
    points : (N, 3) float64
        Metres.
    box : (N,) int64
        The box each point lies on.

    Examples
    --------
    With a spacing longer than every edge, a box gives its 8 corners and one point on each of 4 edges:

    >>> import dataclasses
    >>> from .building import make_scene
    >>> wall, look_x = np.array([[2.0, -1, 0, 2.1, 1, 1]]), np.array([[[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]])
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1), boxes=wall, labels=("wall",),
    ...                             positions=np.array([[0.0, 0, 0.5]]), rotations=look_x)
    >>> points, box = sample_edge_features(scene, spacing=5.0)
    >>> len(points), points[:2].tolist(), set(box.tolist())
    (12, [[2.0, -1.0, 0.0], [2.1, -1.0, 0.0]], {0})
    """
    rng = np.random.default_rng([seed, 3])
    labels = np.array(scene.labels)
    keep = np.flatnonzero(~np.isin(labels, ("floor", "ceiling")))
    pts, owner = [], []
    k = np.arange(8)
    bits = np.stack([k & 1, (k >> 2) & 1, (k >> 1) & 1], axis=1).astype(bool)
    for b in keep:
        lo, hi = scene.boxes[b, :3], scene.boxes[b, 3:]
        corners = np.where(bits, hi, lo)
        pts.append(corners)
        owner.append(np.full(8, b))
        for a, c in _BOX_EDGES:
            p, q = corners[a], corners[c]
            length = float(np.linalg.norm(q - p))
            s = np.arange(rng.uniform(0, spacing), length, spacing)
            if s.size:
                pts.append(p + (s / length)[:, None] * (q - p))
                owner.append(np.full(s.size, b))
    return np.concatenate(pts), np.concatenate(owner)


def observe_features(points: np.ndarray, positions: np.ndarray, rotations: np.ndarray, rc, *,
                     camera: DepthCamera = DepthCamera(), min_range: float = 0.3, max_range: float = 6.0,
                     tolerance: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Which keyframe sees which point: in its image, within range and not hidden.

    A point is hidden when the ray from the camera centre to it hits a surface more than ``tolerance``
    (+ 0.5 % of the distance) metres before it.

    Parameters
    ----------
    points : (N, 3) float
        Metres.
    positions, rotations : (K, 3), (K, 3, 3) float
        Keyframe camera centres (metres) and camera→map rotations.
    rc : RaycastingScene
        The scene to test occlusion against.
    camera : DepthCamera
        The image bounds (pixels).
    min_range, max_range, tolerance : float
        Metres.

    Returns
    -------
    obs_frame, obs_point : (E,) int32
        Sorted by frame.

    Examples
    --------
    Behind the wall 2 m ahead (point 0) is hidden, behind the camera (point 3) out of view:

    >>> import dataclasses
    >>> from .building import make_scene
    >>> wall, look_x = np.array([[2.0, -1, 0, 2.1, 1, 1]]), np.array([[[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]])
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1), boxes=wall, labels=("wall",),
    ...                             positions=np.array([[0.0, 0, 0.5]]), rotations=look_x)
    >>> points = np.array([[3.0, 0, 0.5], [1.0, 0, 0.5], [1.0, 0.2, 0.5], [-1.0, 0, 0.5]])
    >>> frames, seen = observe_features(points, scene.positions, scene.rotations, raycasting_scene(scene))
    >>> frames.tolist(), seen.tolist()
    ([0, 0], [1, 2])
    """
    frames, cands, dirs, dists = [], [], [], []
    for f in range(len(positions)):
        rel = points - positions[f]
        cam = np.einsum("ni,ij->nj", rel, rotations[f])
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = camera.fx * cam[:, 0] / z + camera.cx
            v = camera.fy * cam[:, 1] / z + camera.cy
        dist = np.linalg.norm(rel, axis=1)
        ok = np.flatnonzero((z > 0.05) & (u >= 0) & (u <= camera.width - 1) & (v >= 0) & (v <= camera.height - 1)
                            & (dist >= min_range) & (dist <= max_range))
        frames.append(np.full(ok.size, f))
        cands.append(ok)
        dirs.append(rel[ok] / dist[ok, None])
        dists.append(dist[ok])
    frame_a, cand_a = np.concatenate(frames), np.concatenate(cands)
    dist_a = np.concatenate(dists)
    t_hit, _, _ = cast_rays(rc, positions[frame_a], np.concatenate(dirs))
    visible = t_hit >= dist_a - tolerance - 0.005 * dist_a
    return sort_observations(frame_a[visible], cand_a[visible])


def feature_map(scene: Scene, rc, keyframes: np.ndarray, *, spacing: float = 0.15, noise: float = 0.01,
                outlier_fraction: float = 0.02, max_range: float = 6.0, min_observations: int = 2,
                camera: DepthCamera = DepthCamera(), seed: int = 0) -> tuple[PointMap, dict]:
    """The sparse ORB-like map seen from the ``keyframes`` (frame indices) of the scene's path.

    Points on edges and corners (:func:`sample_edge_features`), observed by the keyframes that see
    them (:func:`observe_features`), culled below ``min_observations``, with position noise ``noise``
    (metres) and ``outlier_fraction`` badly triangulated copies (see the module docs). All points are
    OBSTACLE; classify them with ``classify.height``.

    Parameters
    ----------
    scene : Scene
    rc : RaycastingScene
        :func:`~stages.synthetic.building.raycasting_scene` of ``scene``.
    keyframes : (K,) int
        Frame indices of the keyframes.
    spacing, noise, max_range : float
        Metres.
    outlier_fraction : float
        Outliers per kept point.
    min_observations : int
        Points seen by fewer keyframes are dropped.
    camera : DepthCamera
    seed : int
        Seed of the features, the noise and the outliers.

    Returns
    -------
    cloud : PointMap
        Keyframes and points in the z-up map frame, metres.
    report : dict
        ``keyframes``, ``map_points``, ``outliers``, ``observations``.
    """
    rng = np.random.default_rng([seed, 4])
    points, _ = sample_edge_features(scene, spacing=spacing, seed=seed)
    positions, rotations = scene.positions[keyframes], scene.rotations[keyframes]
    obs_frame, obs_point = observe_features(points, positions, rotations, rc, camera=camera, max_range=max_range)
    seen = np.bincount(obs_point, minlength=len(points))
    keep = seen >= min_observations
    new_index = np.where(keep, np.cumsum(keep) - 1, -1)
    use = keep[obs_point]
    obs_frame, obs_point = obs_frame[use], new_index[obs_point[use]]
    points = points[keep]
    n_true = len(points)
    if noise > 0:
        points = points + rng.normal(0.0, noise, points.shape)
    n_out = int(round(outlier_fraction * n_true))
    if n_out and n_true:
        points, obs_frame, obs_point = _add_outliers(points, obs_frame, obs_point, positions, n_out, rng)
    obs_frame, obs_point = sort_observations(obs_frame, obs_point)
    cloud = PointMap(scene.times[keyframes].copy(), positions.copy(), rotations.copy(), points,
                     np.full(len(points), OBSTACLE, np.uint8), obs_frame, obs_point, up="+z", units="m")
    return cloud, {"keyframes": int(len(keyframes)), "map_points": int(len(points)), "outliers": n_out,
                   "observations": int(len(obs_frame))}


def _add_outliers(points: np.ndarray, obs_frame: np.ndarray, obs_point: np.ndarray, positions: np.ndarray,
                  n_out: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Append ``n_out`` badly triangulated copies of random points: each moved along the ray of its
    first observer to 0.5–0.85 or 1.15–1.5 times its distance, observed by its source's observers.
    """
    n_true = len(points)
    source = rng.choice(n_true, size=n_out, replace=n_out > n_true)
    order = np.argsort(obs_point, kind="stable")
    first_pos = np.searchsorted(obs_point[order], np.arange(n_true))
    first = obs_frame[order][first_pos]
    factor = np.where(rng.random(n_out) < 0.5, rng.uniform(0.5, 0.85, n_out), rng.uniform(1.15, 1.5, n_out))
    centre = positions[first[source]]
    outliers = centre + factor[:, None] * (points[source] - centre)
    # each outlier is observed by its source point's observers
    by_point = np.argsort(obs_point, kind="stable")
    starts = np.searchsorted(obs_point[by_point], source)
    ends = np.searchsorted(obs_point[by_point], source, side="right")
    extra_f = np.concatenate([obs_frame[by_point][a:b] for a, b in zip(starts, ends, strict=True)])
    extra_p = np.repeat(n_true + np.arange(n_out), ends - starts)
    points = np.vstack([points, outliers])
    obs_frame, obs_point = np.concatenate([obs_frame, extra_f]), np.concatenate([obs_point, extra_p])
    return points, obs_frame, obs_point

"""The sparse map points of ``load.synthetic``: ORB-like features seen from the keyframes of the path.

ORB-like features lie where the image has corners, so the points are sampled on the boxes' **edges**
(every ``spacing`` metres, randomly shifted) and **corners**, not on their faces. A keyframe observes a
point when it lies in its image, within 0.3 m–``max_range`` and is not hidden behind another surface (a
ray cast to it hits nothing nearer). Points seen by fewer than ``min_observations`` keyframes are
dropped, as a SLAM system culls them. The kept points get Gaussian position noise, and
``outlier_fraction`` more points are badly triangulated copies: a point moved along the ray of its first
observer to 0.5–0.85 or 1.15–1.5 times its distance, with the same observers. The features draw from
their own generators (``default_rng([seed, 3])`` and ``[seed, 4]``), apart from the other sensors'
(:mod:`stages.synthetic.sensors`).
"""

from __future__ import annotations

import numpy as np

from ..model import OBSTACLE, PointMap, sort_observations
from .building import _BOX_EDGES, Scene, cast_rays
from .sensors import DepthCamera

#: the default camera (:class:`~stages.synthetic.sensors.DepthCamera`'s defaults, a Kinect v1)
KINECT = DepthCamera()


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
                     camera: DepthCamera = KINECT, min_range: float = 0.3, max_range: float = 6.0,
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
    >>> from .building import make_scene, raycasting_scene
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
                camera: DepthCamera = KINECT, seed: int = 0) -> tuple[PointMap, dict]:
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

    Examples
    --------
    One keyframe 2 m before a wall: of the 12 feature points of
    :func:`sample_edge_features`'s example, the 7 on the near face (x = 2) are seen, the 5 on the far
    face (x = 2.1) are hidden by the wall; asking for 2 observers drops them all:

    >>> import dataclasses
    >>> from .building import make_scene, raycasting_scene
    >>> wall, look_x = np.array([[2.0, -1, 0, 2.1, 1, 1]]), np.array([[[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]])
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1), boxes=wall, labels=("wall",),
    ...                             positions=np.array([[0.0, 0, 0.5]]), rotations=look_x)
    >>> rc, kf = raycasting_scene(scene), np.array([0])
    >>> cloud, report = feature_map(scene, rc, kf, spacing=5.0, noise=0.0, outlier_fraction=0.0, min_observations=1)
    >>> report, sorted(set(cloud.points[:, 0].tolist()))
    ({'keyframes': 1, 'map_points': 7, 'outliers': 0, 'observations': 7}, [2.0])
    >>> feature_map(scene, rc, kf, spacing=5.0, outlier_fraction=0.0)[1]["map_points"]
    0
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

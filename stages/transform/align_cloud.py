"""A point cloud saved in another frame than its keyframe trajectory: detect it, and estimate the similarity.

A trajectory + cloud pair (ORB-SLAM3's keyframe TUM file and an OBJ of map points) must share one world
frame; when the two files come from different runs or maps they do not, and the grid casts rays from
cameras that see nothing. :func:`cloud_offset` measures it (the median distance from a map point to the
nearest keyframe, in keyframe spacings: 2.7 … 3.7 on the shared ORB-SLAM2/3 runs whose files belong
together, 82 on ORB-SLAM3 run A); :func:`fit_cloud_to_trajectory` estimates the similarity that puts the
trajectory back into the cloud's streets and corridors.

The fit works in the ground plane (the trajectory's ``up`` axis is taken as the cloud's too; a monocular
SLAM world is a camera frame, so a second run's world differs from the first by a turn about the vertical,
a shift and a scale). It rasterises the keyframe path and the cloud, blurs both and finds, for each
candidate turn and scale, the shift of greatest normalised cross-correlation by FFT (coarse grid of turns
and scales, then a finer one around the best candidates). The height offset is the one under which the
most points fall inside the cameras' vertical field of view.
"""

from __future__ import annotations

import numpy as np

from .align_height import _height_offset, _level
from .align_search import _search, _turn
from .frames import up_axis_basis

#: a cloud whose median point lies farther than this many keyframe spacings from every keyframe may not
#: be in the trajectory's frame (the shared runs whose files belong together: 2.7 … 9.0 with their keyframes,
#: but 37 for the TUM fr3 dump and EuRoC's cloud with its every-frame trajectory; run A: 82) ...
OFFSET_LIMIT = 20.0
#: ... and is not when also fewer than this fraction of its points lie in the field of view of one of their
#: ten nearest keyframes (the shared pairs that belong together: 0.29 … 1.00; run A: 0.07)
VIEW_LIMIT = 0.2


def keyframe_spacing(positions: np.ndarray) -> float:
    """The median distance between consecutive distinct keyframe positions (0 with fewer than two).

    >>> keyframe_spacing(np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0.3, 0, 0]]))
    0.15
    """
    steps = np.linalg.norm(np.diff(np.asarray(positions, np.float64), axis=0), axis=1)
    steps = steps[steps > 0]
    return float(np.median(steps)) if steps.size else 0.0


def cloud_offset(points: np.ndarray, positions: np.ndarray, *, sample: int = 20_000) -> float:
    """How far the cloud lies from its trajectory: the median point-to-nearest-keyframe distance, in spacings.

    Parameters
    ----------
    points : (P, 3) float
        The cloud.
    positions : (F, 3) float
        Keyframe positions, same frame and units.
    sample : int
        At most this many points are measured (an even stride through the cloud).

    Returns
    -------
    float
        In keyframe spacings (:func:`keyframe_spacing`); ``nan`` when the spacing is 0.

    Examples
    --------
    >>> track = np.c_[np.arange(10) * 0.1, np.zeros(10), np.zeros(10)]
    >>> round(cloud_offset(track + [0, 0.3, 0], track), 6)   # every point 3 spacings beside the path
    3.0
    """
    from scipy.spatial import cKDTree

    spacing = keyframe_spacing(positions)
    if spacing <= 0:
        return float("nan")
    points = np.asarray(points, np.float64)
    subset = points[:: max(1, len(points) // sample)]
    distance, _ = cKDTree(np.asarray(positions, np.float64)).query(subset)
    return float(np.median(distance) / spacing)


def cloud_in_view(points: np.ndarray, positions: np.ndarray, rotations: np.ndarray, *, fov_x_deg: float = 90.0,
                  fov_y_deg: float = 70.0, neighbours: int = 10, sample: int = 20_000) -> float:
    """The fraction of the cloud's points inside the field of view of at least one of their nearest keyframes.

    Parameters
    ----------
    points : (P, 3) float
        The cloud.
    positions, rotations : (F, 3), (F, 3, 3) float
        Keyframe centres and camera→world rotations (cameras look along +z, y down).
    fov_x_deg, fov_y_deg : float
        Full fields of view (no range limit).
    neighbours : int
        How many nearest keyframes of each point are asked.
    sample : int
        At most this many points are measured (an even stride).

    Returns
    -------
    float
        0 … 1.

    Examples
    --------
    >>> cams = np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)]
    >>> ahead = cams + [0, 0, 2.0]   # in front of the cameras (they look along +z)
    >>> still = np.tile(np.eye(3), (5, 1, 1))
    >>> cloud_in_view(ahead, cams, still), cloud_in_view(cams - [0, 0, 2.0], cams, still)
    (1.0, 0.0)
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, np.float64)[:: max(1, len(points) // sample)]
    positions, rotations = np.asarray(positions, np.float64), np.asarray(rotations, np.float64)
    _, near = cKDTree(positions).query(points, k=min(neighbours, len(positions)))
    near = near.reshape(len(points), -1)
    cam = np.einsum("nkji,nkj->nki", rotations[near], points[:, None, :] - positions[near])  # R^T (p - c)
    z = cam[..., 2]
    seen = ((z > 0) & (np.abs(cam[..., 0]) <= np.tan(np.radians(fov_x_deg) / 2) * z)
            & (np.abs(cam[..., 1]) <= np.tan(np.radians(fov_y_deg) / 2) * z))
    return float(seen.any(axis=1).mean())


def place_cloud(points: np.ndarray, positions: np.ndarray, rotations: np.ndarray, *, up: str,
                cloud_frame: str = "trajectory", fov_y_deg: float = 70.0, refine: bool = True
                ) -> tuple[np.ndarray, dict]:
    """Put a cloud into its trajectory's frame: trust it, or estimate the similarity when it is detectably off.

    Parameters
    ----------
    points : (P, 3) float
        The cloud.
    positions, rotations : (F, 3), (F, 3, 3) float
        The keyframes (camera centres, camera→world rotations).
    up : str
        The trajectory world's up axis.
    cloud_frame : {"trajectory", "auto", "estimate"}
        ``trajectory``: the cloud is in the trajectory's frame (nothing changes); ``auto``: so is it, unless
        its :func:`cloud_offset` exceeds :data:`OFFSET_LIMIT` and :func:`cloud_in_view` is under
        :data:`VIEW_LIMIT`, in which case the similarity is estimated (:func:`fit_cloud_to_trajectory`) and
        applied, with a warning; ``estimate``: always estimated.
    fov_y_deg : float
        Vertical field of view (the fit's height offset).
    refine : bool
        When the similarity was estimated: also shift the cloud stretch by stretch so that the path runs
        on its road and through no obstacle (:func:`~stages.transform.align_stretch.refine_by_stretch`:
        the other run's drift, which one similarity cannot undo).

    Returns
    -------
    points : (P, 3) float64
        The cloud in the trajectory's frame and units.
    report : dict
        ``cloud_offset`` (in keyframe spacings, before) and ``cloud_frame`` (``trajectory`` or
        ``estimated``); ``cloud_in_view`` when the offset was over the limit; when estimated also
        ``cloud_offset_after``, ``cloud_scale``, ``cloud_yaw_deg``, ``cloud_tilt_deg``, ``cloud_shift``
        and ``cloud_fit_score`` / ``cloud_fit_runner_up``; with ``refine`` also ``cloud_refine_*`` (the
        refinement's report, or ``cloud_refine_skipped`` with the reason when it could not be made).

    Warns
    -----
    UserWarning
        When ``auto`` found the cloud off its trajectory (naming ``cloud_frame``).

    Examples
    --------
    >>> track = np.c_[np.arange(10) * 0.1, np.zeros(10), np.zeros(10)]
    >>> placed, report = place_cloud(track + [0, 0, 0.3], track, np.tile(np.eye(3), (10, 1, 1)), up="-y",
    ...                              cloud_frame="auto")
    >>> report
    {'cloud_offset': 3.0, 'cloud_frame': 'trajectory'}
    """
    import warnings

    if cloud_frame not in ("trajectory", "auto", "estimate"):
        raise ValueError(f"cloud_frame must be 'trajectory', 'auto' or 'estimate' (got {cloud_frame!r})")
    points = np.asarray(points, np.float64)
    offset = cloud_offset(points, positions)
    report = {"cloud_offset": round(offset, 3), "cloud_frame": "trajectory"}
    if cloud_frame == "trajectory" or (cloud_frame == "auto" and not offset > OFFSET_LIMIT):
        return points, report
    in_view = cloud_in_view(points, positions, rotations)
    report["cloud_in_view"] = round(in_view, 3)
    if cloud_frame == "auto" and in_view >= VIEW_LIMIT:
        return points, report
    fit = fit_cloud_to_trajectory(points, positions, rotations, up=up, fov_y_deg=fov_y_deg)
    moved = fit["scale"] * points @ fit["rotation"].T + fit["translation"]
    moved, refined = _refined(moved, positions, up) if refine else (moved, {})
    after = cloud_offset(moved, positions)
    report.update({"cloud_frame": "estimated", "cloud_offset_after": round(after, 3),
                   "cloud_scale": round(fit["scale"], 6), "cloud_yaw_deg": round(fit["yaw_deg"], 2),
                   "cloud_tilt_deg": round(fit["tilt_deg"], 2),
                   "cloud_shift": [round(float(v), 4) for v in fit["translation"]],
                   "cloud_fit_score": round(fit["coarse_score"], 3), "cloud_fit_runner_up": round(fit["runner_up"], 3),
                   **{f"cloud_refine_{key}": value for key, value in refined.items()}})
    if cloud_frame == "auto":
        warnings.warn(f"the cloud is not in its trajectory's frame (its median point lies {offset:.0f} keyframe "
                      f"spacings from every keyframe): a similarity was estimated (scale {fit['scale']:.4g}, turn "
                      f"{fit['yaw_deg']:.1f} deg about {up}) and applied, leaving {after:.1f} spacings; save the "
                      "trajectory and the map points from the same run and map, or set cloud_frame: trajectory",
                      stacklevel=2)
    return moved, report


def _refined(moved: np.ndarray, positions: np.ndarray, up: str) -> tuple[np.ndarray, dict]:
    """:func:`~stages.transform.align_stretch.refine_by_stretch` in the z-up map frame, and its report (or why it
    could not be made: no floor under the cameras, no camera height to work in).
    """
    from .align_stretch import refine_by_stretch

    basis = up_axis_basis(up)  # map = basis @ world; orthonormal: world = map @ basis
    try:
        moved_map, report = refine_by_stretch(moved @ basis.T, np.asarray(positions, np.float64) @ basis.T)
    except ValueError as error:
        return moved, {"skipped": f"not refined stretch by stretch: {error}"}
    return moved_map @ basis, report


def fit_cloud_to_trajectory(points: np.ndarray, positions: np.ndarray, rotations: np.ndarray, *, up: str,
                            fov_y_deg: float = 70.0, max_range: float | None = None) -> dict:
    """Estimate the similarity ``trajectory frame ≈ s R cloud + t`` that puts the path into the cloud's streets.

    Parameters
    ----------
    points : (P, 3) float
        The cloud, in its own frame and units.
    positions : (F, 3) float
        Keyframe positions (F ≥ 3, not all at one place).
    rotations : (F, 3, 3) float
        Camera→world rotations of the keyframes (for the height offset).
    up : str
        The trajectory world's up axis (``"-y"`` for ORB-SLAM), taken as the cloud's.
    fov_y_deg : float
        Vertical field of view, for the height offset.
    max_range : float, optional
        Visible distance for the height offset (default: 10 keyframe spacings).

    Returns
    -------
    dict
        ``scale``, ``rotation`` (3, 3), ``translation`` (3,): apply as ``s * points @ R.T + t``;
        ``yaw_deg`` (the turn about ``up``), ``tilt_deg`` (the levelling turn, :mod:`.align_height`),
        ``score`` (the normalised cross-correlation of the blurred path and cloud images at the fit,
        0 … 1, on the finest cells), ``coarse_score`` (the same on the coarse cells) and ``runner_up``
        (the best coarse score of a candidate more than 20° or 20 % of scale away: close to
        ``coarse_score`` means ambiguous).

    Examples
    --------
    A street grid with a path along its streets, the cloud turned by 90°, scaled by 2 and shifted:

    >>> rng = np.random.default_rng(0)
    >>> path = np.concatenate([np.c_[np.linspace(0, 20, 200), np.zeros(200)],
    ...                        np.c_[np.full(150, 20), np.linspace(0, 15, 150)],
    ...                        np.c_[np.linspace(20, 5, 150), np.full(150, 15)]])
    >>> walls = np.concatenate([path + [0, 1], path - [0, 1], path + [1, 0], path - [1, 0]])
    >>> walls += rng.normal(0, 0.1, walls.shape)
    >>> positions = np.c_[path[:, 0], np.zeros(len(path)), path[:, 1]]
    >>> cloud3 = np.c_[walls[:, 0], rng.normal(0, 0.3, len(walls)), walls[:, 1]]
    >>> turn = np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]])   # 90° about y
    >>> moved = 2.0 * cloud3 @ turn.T + [5.0, 0.0, -3.0]
    >>> fit = fit_cloud_to_trajectory(moved, positions, np.tile(np.eye(3), (len(path), 1, 1)), up="-y")
    >>> back = fit["scale"] * moved @ fit["rotation"].T + fit["translation"]
    >>> bool(np.median(np.abs(back - cloud3)[:, [0, 2]]) < 0.2), round(fit["scale"], 1)
    (True, 0.5)
    """
    basis = up_axis_basis(up)  # map = basis @ world: rows x, y (ground plane), z (up)
    path = np.asarray(positions, np.float64) @ basis.T
    cloud = np.asarray(points, np.float64) @ basis.T
    spacing = keyframe_spacing(positions)
    if spacing <= 0 or len(path) < 3:
        raise ValueError("the trajectory needs three keyframes at distinct places to fit the cloud to it")
    dense = _densify(path[:, :2], spacing)
    yaw, scale, offset_xy, score, coarse = _ground_fit(dense, cloud[:, :2], spacing)
    far = [c[3] for c in coarse if abs(_wrap(c[0] - yaw)) > np.radians(20) or abs(np.log(c[1] / scale)) > 0.2]
    turn = np.eye(3)
    turn[:2, :2] = _turn(yaw)
    moved = scale * cloud @ turn.T
    moved[:, :2] += offset_xy
    level, pivot = _level(moved, path, spacing)
    moved = (moved - pivot) @ level.T + pivot
    height = _height_offset(moved, path, basis, np.asarray(rotations, np.float64), fov_y_deg,
                            10 * spacing if max_range is None else max_range)
    # map frame: q -> level (scale turn q + offset - pivot) + pivot + height z
    offset = level @ (np.array([*offset_xy, 0.0]) - pivot) + pivot + [0.0, 0.0, height]
    rotation = basis.T @ level @ turn @ basis
    return {"scale": float(scale), "rotation": rotation, "translation": basis.T @ offset,
            "yaw_deg": float(np.degrees(_wrap(yaw))), "score": float(score),
            "tilt_deg": float(np.degrees(np.arccos(np.clip(level[2, 2], -1.0, 1.0)))),
            "coarse_score": float(coarse[0][3]), "runner_up": float(max(far)) if far else 0.0}


def _ground_fit(dense: np.ndarray, cloud_xy: np.ndarray, spacing: float) -> tuple:
    """``(yaw, scale, offset, score, coarse candidates)`` of ``path ≈ scale R(yaw) cloud + offset`` in the plane:
    coarse turns and scales over the whole cloud, then two finer levels around the best candidates.
    """
    lo, hi = np.percentile(cloud_xy, [2, 98], axis=0)
    flat = cloud_xy[np.all((cloud_xy >= lo) & (cloud_xy <= hi), axis=1)]
    flat = flat[:: max(1, len(flat) // 40_000)]
    pivot = np.median(flat, axis=0)
    radius = float(np.median(np.linalg.norm(flat - pivot, axis=1)))
    if radius <= 0:
        raise ValueError("the cloud's points all lie at one place: no similarity can be fitted to it")
    scale0 = float(np.median(np.linalg.norm(dense - np.median(dense, axis=0), axis=1))) / radius
    start = (0.0, scale0, np.median(dense, axis=0) - scale0 * pivot)
    coarse = _refine(dense, flat, [start], cell=12 * spacing, sigma=1.0, yaws=np.arange(0, 360, 6.0),
                     scales=np.exp(np.linspace(np.log(0.55), np.log(1.8), 11)), crop=None, keep=660)
    middle = _refine(dense, flat, coarse[:4], cell=3 * spacing, sigma=1.5, yaws=np.arange(-3, 3.1, 3.0),
                     scales=np.exp(np.linspace(-0.12, 0.12, 3)), crop=20 * spacing, keep=1)
    fine = _refine(dense, flat, sorted(middle, key=lambda c: -c[3])[:2], cell=1.5 * spacing, sigma=2.0,
                   yaws=np.arange(-1.0, 1.1, 1.0), scales=np.exp(np.linspace(-0.03, 0.03, 3)),
                   crop=10 * spacing, keep=1)
    if not fine:
        raise ValueError("no turn and scale puts the trajectory into the cloud (the cloud is far off every path)")
    yaw, scale, offset_xy, score = max(fine, key=lambda c: c[3])
    return yaw, scale, offset_xy, score, coarse


def _wrap(angle: float) -> float:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _densify(xy: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline through ``xy`` sampled every half spacing (jumps longer than 20 spacings left open)."""
    pieces = [xy[:1]]
    for a, b in zip(xy[:-1], xy[1:], strict=True):
        length = float(np.linalg.norm(b - a))
        if 0 < length <= 20 * spacing:
            steps = int(np.ceil(2 * length / spacing))
            pieces.append(a + np.outer(np.arange(1, steps + 1) / steps, b - a))
        else:
            pieces.append(b[None])
    return np.concatenate(pieces)


def _refine(path: np.ndarray, cloud: np.ndarray, candidates: list, *, cell: float, sigma: float, yaws: np.ndarray,
            scales: np.ndarray, crop: float | None, keep: int) -> list[tuple[float, float, np.ndarray, float]]:
    """Around each candidate ``(yaw, scale, offset, ...)`` (``path ≈ scale R(yaw) cloud + offset``), turns of
    ``yaws`` degrees and scalings of ``scales`` about the path's centre; the best ``keep`` of each, composed.
    """
    centre = np.median(path, axis=0)
    out = []
    for yaw, scale, offset, *_ in candidates:
        first = scale * cloud @ _turn(yaw).T + offset
        if crop is not None:
            first = first[np.all((first >= path.min(axis=0) - crop) & (first <= path.max(axis=0) + crop), axis=1)]
        if len(first) < 10:
            continue
        for yaw2, scale2, shift2, score in _search(path, first, centre, cell=cell, sigma=sigma,
                                                   yaws=np.radians(yaws), scales=scales)[:keep]:
            # p = s2 R2 (s R q + o - c) + t2
            out.append((yaw + yaw2, scale * scale2, scale2 * _turn(yaw2) @ (offset - centre) + shift2, score))
    out.sort(key=lambda c: -c[3])
    return out

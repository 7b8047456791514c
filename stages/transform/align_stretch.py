"""The placed cloud refined stretch by stretch: the drive's corridor empty, its road under it.

One similarity (:func:`~stages.transform.align_cloud.fit_cloud_to_trajectory`) cannot undo another run's drift:
along some stretches of ORB-SLAM3 run A the placed street lies a few metres to one side of the path, so
its kerb and parked cars fall on the cells the car drove through. :func:`refine_by_stretch` corrects that
with one shift in the ground plane per stretch of keyframes, found from two things every camera carried
by a vehicle over a floor implies: nothing stood where the camera passed (no point between ½ and 2 camera
heights above the floor within 1 camera height of the path), and the floor it drove on lies under it
(the points below ½ camera height lie within 2 camera heights of the path). The shift of each stretch
maximises the share of its floor points inside the road corridor minus twice the share of its obstacle
points inside the vehicle's corridor, minus a small price for the shift's length (a straight street does
not fix a shift along it: the price keeps that at 0). The shifts are blended from stretch to stretch by
keyframe index, and each point moves with its nearest keyframe.
"""

from __future__ import annotations

import numpy as np

#: keyframes per stretch (stretches overlap by half)
STRETCH = 60
#: the largest shift searched, in camera heights
REACH = 4.0
#: fewer points than this in a stretch: no shift
MIN_POINTS = 30
#: the corridors' raster (cells of half a camera height around the path) may have at most this many cells
MAX_CELLS = 8_000_000


def refine_by_stretch(points: np.ndarray, path: np.ndarray, camera_height: float | None = None, *,
                      stretch: int = STRETCH, reach: float = REACH) -> tuple[np.ndarray, dict]:
    """Shift the cloud stretch by stretch so that the path runs on its road and through no obstacle.

    Parameters
    ----------
    points : (P, 3) float
        The cloud, in the z-up map frame, placed near the path.
    path : (F, 3) float
        Keyframe positions, same frame (F >= 2).
    camera_height : float, optional
        The cameras' height above the floor, map units (> 0); default: found from the points within one
        keyframe spacing of a keyframe (:func:`~stages.classify.floor_band.camera_height` of their drops
        below it).
    stretch : int
        Keyframes per stretch.
    reach : float
        Largest shift, in camera heights.

    Returns
    -------
    moved : (P, 3) float64
        The cloud, each point shifted in x, y with its nearest keyframe.
    report : dict
        ``camera_height`` (map units), ``stretches``, ``stretch_shift_median`` and ``stretch_shift_max`` (in
        camera heights), and
        ``stretch_score_before`` / ``stretch_score_after`` (the mean score over the stretches, 0 shift
        and the found ones).

    Raises
    ------
    ValueError
        When ``camera_height <= 0``, or it is not given and too few points lie under the keyframes, or the
        path spans more than :data:`MAX_CELLS` cells of half a camera height (a camera height that small is
        no vehicle's over its floor).

    Examples
    --------
    A straight street (camera height 1, kerbs 1.5 to either side) whose kerbs and road lie 1.0 to the side
    of the path, so that one kerb is 0.5 from it:

    >>> rng = np.random.default_rng(0)
    >>> x = rng.uniform(0, 30, 3000)
    >>> side = rng.choice([-1.5, 1.5], 3000)
    >>> walls = np.c_[x, side + rng.normal(0, 0.05, 3000), rng.uniform(0.6, 2.5, 3000)]
    >>> road = np.c_[rng.uniform(0, 30, 3000), rng.uniform(-1.2, 1.2, 3000), np.zeros(3000)]
    >>> cloud = np.concatenate([walls, road]) + [0, 1.0, 0]
    >>> path = np.c_[np.arange(0, 30, 0.25), np.zeros(120), np.full(120, 1.0)]
    >>> moved, report = refine_by_stretch(cloud, path, 1.0)
    >>> round(float(np.median(moved[:, 1] - cloud[:, 1])), 1)
    -1.0
    """
    points, path = np.asarray(points, np.float64), np.asarray(path, np.float64)
    h = _camera_height(points, path) if camera_height is None else float(camera_height)
    if not h > 0:
        raise ValueError(f"camera height must be > 0 (got {camera_height})")
    nearest, kind, ij, corridors, cell = _point_kinds(points, path, h, reach * h)
    keep = np.flatnonzero(kind >= 0)
    keep = keep[np.argsort(nearest[keep], kind="stable")]
    centres = np.arange(stretch // 2, len(path), max(1, stretch // 2))
    if centres.size == 0:
        centres = np.array([len(path) // 2])
    bounds = np.searchsorted(nearest[keep], np.c_[centres - stretch // 2, centres + stretch // 2])
    lag = int(np.ceil(reach * h / cell))
    shifts, before, after = np.zeros((len(centres), 2)), [], []
    for k, (lo, hi) in enumerate(bounds):
        offset, s0, s1 = _stretch_shift(ij[keep[lo:hi]], kind[keep[lo:hi]], corridors, lag, reach * h / cell)
        shifts[k] = offset * cell
        before.append(s0)
        after.append(s1)
    frames = np.arange(len(path))
    per_frame = np.c_[np.interp(frames, centres, shifts[:, 0]), np.interp(frames, centres, shifts[:, 1])]
    moved = points.copy()
    moved[:, :2] += per_frame[nearest]
    length = np.linalg.norm(shifts, axis=1) / h
    return moved, {"camera_height": round(h, 6), "stretches": int(len(centres)),
                   "stretch_shift_median": round(float(np.median(length)), 3),
                   "stretch_shift_max": round(float(length.max()), 3),
                   "stretch_score_before": round(float(np.mean(before)), 4),
                   "stretch_score_after": round(float(np.mean(after)), 4)}


def _point_kinds(points: np.ndarray, path: np.ndarray, h: float, reach: float) -> tuple:
    """``(nearest keyframe, kind, cell, corridors, cell size)`` of each point: kind 0 a floor point (under
    ½ ``h`` above the floor under its nearest keyframe), 1 an obstacle point (½ … 2 ``h``), -1 neither or
    too far from the path to reach a corridor within ``reach``; its cell on the corridors' raster.
    """
    from scipy.spatial import cKDTree

    corridors, origin, cell, owner = _corridors(path[:, :2], h, reach)
    ij = np.floor((points[:, :2] - origin) / cell).astype(np.int64)
    inside = np.all((ij >= 0) & (ij < corridors.shape[::-1]), axis=1)
    nearest = np.empty(len(points), np.int64)
    nearest[inside] = owner[ij[inside, 1], ij[inside, 0]]  # the keyframe of the nearest path cell
    thin = max(1, len(path) // 400)  # far points: the nearest of every few keyframes (the shifts vary slowly)
    nearest[~inside] = cKDTree(path[::thin, :2]).query(points[~inside, :2])[1] * thin
    near = inside.copy()
    near[inside] = corridors[ij[inside, 1], ij[inside, 0]] >= 4  # within reach + 3 h: may reach a corridor
    above = h - (path[nearest, 2] - points[:, 2])  # height above the floor under the nearest keyframe
    kind = np.full(len(points), -1)
    kind[near & (above < 0.5 * h)] = 0
    kind[near & (above >= 0.5 * h) & (above <= 2.0 * h)] = 1
    return nearest, kind, ij, corridors, cell


def _camera_height(points: np.ndarray, path: np.ndarray) -> float:
    """The most frequent drop below the nearest keyframe of the points within one keyframe spacing of it."""
    from scipy.spatial import cKDTree

    from ..classify.floor_band import camera_height
    from .align_cloud import keyframe_spacing

    sample = points[:: max(1, len(points) // 50_000)]
    distance, nearest = cKDTree(path[:, :2]).query(sample[:, :2], distance_upper_bound=keyframe_spacing(path))
    close = np.isfinite(distance)
    try:
        return camera_height(path[nearest[close], 2] - sample[close, 2])[0]
    except ValueError as error:  # floor_band's own hint names its param, which the caller here does not have
        raise ValueError(str(error).removesuffix("; give 'camera_height'")) from None


def _corridors(path: np.ndarray, h: float, reach: float) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """``(masks, origin, cell, owner)`` on cells of ``h / 2`` around the path: bit 0 set within 2 ``h`` of it (the
    road), bit 1 within 1 ``h`` (the vehicle's corridor), bit 2 within ``reach`` + 3 ``h``; ``owner`` the index
    of the keyframe nearest each cell (of the path sampled four times a step).
    """
    from scipy import ndimage

    cell = h / 2
    margin = 2 * reach + 4.0 * h  # a near point (within reach + 3 h) shifted by up to reach stays inside
    origin = path.min(axis=0) - margin
    shape = tuple(np.ceil((path.max(axis=0) + margin - origin) / cell).astype(np.int64)[::-1] + 1)
    if shape[0] * shape[1] > MAX_CELLS:
        raise ValueError(f"the path spans {shape[1]} x {shape[0]} cells of half the camera height ({h:.4g}), more "
                         f"than {MAX_CELLS}: too small a camera height for the extent to refine by stretch")
    steps = np.linspace(0.0, 1.0, 4, endpoint=False)
    dense = np.concatenate([(path[:-1, None] + steps[None, :, None] * np.diff(path, axis=0)[:, None]).reshape(-1, 2),
                            path[-1:]])
    frame = np.r_[np.repeat(np.arange(len(path) - 1), len(steps)) + np.tile(np.rint(steps), len(path) - 1),
                  len(path) - 1].astype(np.int64)
    free = np.ones(shape, bool)
    ij = np.floor((dense - origin) / cell).astype(np.int64)
    free[ij[:, 1], ij[:, 0]] = False
    label = np.zeros(shape, np.int32)
    label[ij[:, 1], ij[:, 0]] = frame
    distance, (rows, cols) = ndimage.distance_transform_edt(free, return_indices=True)
    distance *= cell
    masks = ((distance <= 2.0 * h).astype(np.uint8) | ((distance <= 1.0 * h).astype(np.uint8) << 1)
             | ((distance <= reach + 3.0 * h).astype(np.uint8) << 2))
    return masks, origin, cell, label[rows, cols]


def _stretch_shift(cells: np.ndarray, kind: np.ndarray, corridors: np.ndarray, lag: int, reach: float
                   ) -> tuple[np.ndarray, float, float]:
    """``(shift in cells, score at 0, score at the shift)`` of one stretch's floor (kind 0) and obstacle (1)
    points, for every whole-cell shift within ``reach`` cells.
    """
    counts = np.bincount(kind, minlength=2)
    if counts.sum() < MIN_POINTS:
        return np.zeros(2), 0.0, 0.0
    # one entry per (cell, kind), weighted by its points: far fewer lookups per shift
    width = corridors.shape[1]
    key, per_key = np.unique((cells[:, 1] * width + cells[:, 0]) * 2 + kind, return_counts=True)
    kind, flat = key % 2, key // 2
    weight = per_key * np.where(kind == 0, 1.0 / max(counts[0], 1), -2.0 / max(counts[1], 1))
    bit = np.where(kind == 0, 1, 2).astype(np.uint8)
    offsets = np.arange(-lag, lag + 1)
    dx, dy = np.meshgrid(offsets, offsets)
    dx, dy = dx.ravel(), dy.ravel()
    length = np.hypot(dx, dy)
    inside = length <= reach
    dx, dy, length = dx[inside], dy[inside], length[inside]
    # the corridors' margin keeps every shifted near point inside the raster
    hit = (corridors.ravel()[flat[None, :] + (dy * width + dx)[:, None]] & bit) > 0
    score = hit @ weight - 0.2 * length / reach
    best = int(np.argmax(score))
    zero = int(np.flatnonzero((dx == 0) & (dy == 0))[0])
    return np.array([dx[best], dy[best]], np.float64), float(score[zero]), float(score[best])

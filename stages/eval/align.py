"""Alignment: the 2D transform that takes a map into its reference's frame.

:func:`similarity_from_trajectories` fits the two maps' trajectories frame by frame (Umeyama);
:func:`align_by_image` overlays their occupied cells (OpenCV ECC). Both return a 3 × 3 homogeneous
matrix, map-plane point of the map → map-plane point of the reference, and a report of the fit.
"""

from __future__ import annotations

import math
from typing import Literal

import cv2
import numpy as np

from ..model import OCCUPIED, GridGeometry, TernaryGrid
from .resample import _apply, _pixel_matrix, known_bounds, lattice_covering, resample_cells, transform_scale


def similarity_from_trajectories(map_xy: np.ndarray, ref_xy: np.ndarray, *, estimate_scale: bool = True
                                 ) -> tuple[np.ndarray, dict]:
    """The 2D similarity map → reference from two trajectories matched frame by frame (Umeyama).

    Parameters
    ----------
    map_xy, ref_xy : (F, 2) float
        Sensor positions of the same F frames, in the map's and in the reference's frame and units.
    estimate_scale : bool
        Estimate the scale (a monocular map); False: a rigid transform.

    Returns
    -------
    transform : (3, 3) float64
    report : dict
        ``scale``, ``rotation_deg``, ``translation`` and ``rmse`` (reference units) of the fit.

    Examples
    --------
    The reference's trajectory is the map's turned by 90°, doubled and shifted by (1, 1):

    >>> transform, report = similarity_from_trajectories(np.array([[0, 0], [1, 0], [1, 1.0]]),
    ...                                                  np.array([[1, 1], [1, 3], [-1, 3.0]]))
    >>> (transform.round(6) + 0.0).tolist()
    [[0.0, -2.0, 1.0], [2.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    >>> round(report["scale"], 6), round(report["rotation_deg"], 6), round(report["rmse"], 6)
    (2.0, 90.0, 0.0)
    """
    from ..transform.similarity import umeyama

    a, b = np.asarray(map_xy, np.float64), np.asarray(ref_xy, np.float64)
    if len(a) == 0 or len(b) == 0:
        raise ValueError("similarity alignment needs both maps' trajectories (frame_xy), and "
                         f"{'the map' if len(a) == 0 else 'the reference'} carries none")
    if a.shape != b.shape:
        raise ValueError(f"similarity alignment matches the trajectories frame by frame, but the map has "
                         f"{len(a)} frames and the reference {len(b)}: build both from the same frames, or "
                         "align the cloud with transform.align_trajectory (by timestamp) and compare with "
                         "align none")
    scale, rotation, translation = umeyama(a, b, with_scale=estimate_scale)
    transform = np.eye(3)
    transform[:2, :2] = scale * rotation
    transform[:2, 2] = translation
    rmse = float(np.sqrt(np.mean(np.sum((_apply(transform, a) - b) ** 2, axis=1))))
    return transform, {"scale": scale, "rotation_deg": float(np.degrees(np.arctan2(rotation[1, 0], rotation[0, 0]))),
                       "translation": [float(translation[0]), float(translation[1])], "rmse": rmse}


# -- image alignment (ECC) ---------------------------------------------------------------------------------


def _structure_image(cells: np.ndarray) -> np.ndarray:
    """What image alignment matches: the occupied cells, as float32."""
    return (cells == OCCUPIED).astype(np.float32)


def _ecc(template: np.ndarray, image: np.ndarray, warp: np.ndarray, motion: int, iterations: int,
         sigma: float) -> tuple[float, np.ndarray] | None:
    t = cv2.GaussianBlur(template, (0, 0), sigma)
    i = cv2.GaussianBlur(image, (0, 0), sigma)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-5)
    try:
        score, warp = cv2.findTransformECC(t, i, warp.astype(np.float32), motion, criteria, None, 1)
    except cv2.error:
        return None
    return float(score), warp


def _quarter_turn_matrix(shape: tuple[int, int], quarter: int) -> np.ndarray:
    """Pixel ``(x, y)`` of an image → its pixel in ``np.rot90(image, quarter)`` (3 × 3)."""
    q, (h, w) = np.eye(3), shape
    for _ in range(quarter % 4):  # one turn: x' = y, y' = w - 1 - x, and the width becomes the height
        q = np.array([[0, 1, 0], [-1, 0, w - 1], [0, 0, 1.0]]) @ q
        h, w = w, h
    return q


def _ecc_turned(template: np.ndarray, image: np.ndarray, warp: np.ndarray, quarter: int, motion: int,
                iterations: int, sigma: float) -> tuple[float, np.ndarray] | None:
    """:func:`_ecc` on ``image`` turned by ``quarter`` × 90° first (exactly, ``np.rot90``), ``warp`` in and
    out in the unturned image's pixels. OpenCV's Euclidean ECC recovers its angle with ``asin``, so it
    only converges for rotations within ±90°: the quarter turns bring the rest within ±45°.
    """
    q = _quarter_turn_matrix(image.shape, quarter)
    turned_warp = (q @ np.vstack([warp, [0, 0, 1]]))[:2]
    found = _ecc(template, np.ascontiguousarray(np.rot90(image, quarter)), turned_warp, motion, iterations, sigma)
    if found is None:
        return None
    return found[0], (np.linalg.inv(q) @ np.vstack([found[1].astype(np.float64), [0, 0, 1]]))[:2]


def _structure_on_lattice(grid: TernaryGrid, res: float) -> tuple[GridGeometry, np.ndarray]:
    """The map's own lattice at ``res`` around its known cells (4 cells of margin), and its occupied
    cells resampled onto it.
    """
    g = grid.geometry
    lo, hi = known_bounds(grid.cells, g)
    lattice = lattice_covering(lo - 4 * res, hi + 4 * res, res, anchor=(g.origin_x, g.origin_y))
    return lattice, _structure_image(resample_cells(grid.cells, g, lattice))


def _pyramid(img: np.ndarray, levels: int) -> list[np.ndarray]:
    """``img`` and ``levels`` halvings of it (INTER_AREA), finest first."""
    out = [img]
    for _ in range(levels):
        out.append(cv2.resize(out[-1], ((out[-1].shape[1] + 1) // 2, (out[-1].shape[0] + 1) // 2),
                              interpolation=cv2.INTER_AREA))
    return out


def _centroid(img: np.ndarray) -> np.ndarray:
    """Weighted centroid ``(x, y)`` of the non-zero pixels, pixels."""
    iy, ix = np.nonzero(img > 0)
    w = img[iy, ix]
    return np.array([np.average(ix, weights=w), np.average(iy, weights=w)])


def _coarse_search(map_img: np.ndarray, ref_img: np.ndarray, angle_step_deg: float
                   ) -> tuple[float, np.ndarray, int]:
    """Euclidean ECC on the coarsest level from a start every ``angle_step_deg`` about the centroids:
    the best ``(score, warp, quarter)`` (warp: reference pixel → map pixel).
    """
    c_map, c_ref = _centroid(map_img), _centroid(ref_img)
    best: tuple[float, np.ndarray, int] | None = None
    for angle in np.arange(0.0, 360.0, angle_step_deg):
        c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
        rot = np.array([[c, -s], [s, c]])
        warp = np.hstack([rot, (c_map - rot @ c_ref)[:, None]])  # reference pixel → map pixel
        quarter = int(round(angle / 90.0)) % 4
        found = _ecc_turned(ref_img, map_img, warp, quarter, cv2.MOTION_EUCLIDEAN, 60, 2.0)
        if found is not None and (best is None or found[0] > best[0]):
            best = (*found, quarter)
    if best is None:
        raise ValueError("image alignment failed: ECC converged from no starting rotation")
    return best


def _refine(map_pyr: list[np.ndarray], ref_pyr: list[np.ndarray], score: float, warp: np.ndarray, quarter: int,
            motion_type: int) -> tuple[float, np.ndarray]:
    """Refine the coarse ``warp`` level by level up to full resolution (``motion_type`` at the finest)."""
    levels = len(map_pyr) - 1
    for level in range(levels - 1, -1, -1):
        warp = warp.copy()
        warp[:, 2] = (warp[:, 2] + 0.5) * 2 - 0.5  # cell centres of the finer level
        found = _ecc_turned(ref_pyr[level], map_pyr[level], warp, quarter,
                            motion_type if level == 0 else cv2.MOTION_EUCLIDEAN, 100, 1.5 if level else 1.0)
        if found is not None:
            score, warp = found
    if motion_type != cv2.MOTION_EUCLIDEAN and levels == 0:
        found = _ecc_turned(ref_pyr[0], map_pyr[0], warp, quarter, motion_type, 100, 1.0)
        if found is not None:
            score, warp = found
    return score, warp


def _warp_to_transform(warp: np.ndarray, map_lattice: GridGeometry, ref_lattice: GridGeometry, score: float
                       ) -> tuple[np.ndarray, dict]:
    """The map-plane transform map → reference of an ECC ``warp`` (reference pixel → map pixel), and
    the report of the alignment.
    """
    w3 = np.vstack([warp.astype(np.float64), [0, 0, 1]])
    ref_to_map = np.linalg.inv(_pixel_matrix(map_lattice)) @ w3 @ _pixel_matrix(ref_lattice)
    transform = np.linalg.inv(ref_to_map)
    a = transform[:2, :2]
    return transform, {"score": score, "scale": transform_scale(transform),
                       "rotation_deg": float(np.degrees(math.atan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1]))),
                       "translation": [float(transform[0, 2]), float(transform[1, 2])]}


def align_by_image(map_grid: TernaryGrid, reference: TernaryGrid, *, resolution: float | None = None,
                   motion: Literal["euclidean", "affine"] = "euclidean", angle_step_deg: float = 10.0,
                   min_score: float = 0.2) -> tuple[np.ndarray, dict]:
    """The transform map → reference that best overlays their occupied cells (OpenCV ECC).

    Both maps are resampled to ``resolution`` (default: the coarser of the two) on their own lattices.
    ECC (``cv2.findTransformECC``) is a local method, so it starts from rotations every
    ``angle_step_deg`` about the occupied cells' centroids on an image of at most ~160 cells, keeps the
    start of highest correlation, and refines it level by level up to full resolution. The maps must
    share their units (a metric map and a metric reference); ``affine`` also absorbs a moderate scale.

    Parameters
    ----------
    map_grid, reference : TernaryGrid
        The map to align and the map it is aligned to.
    resolution : float, optional
        Cell size of the images matched, map units per cell.
    motion : {"euclidean", "affine"}
        The ECC motion model of the finest level.
    angle_step_deg : float
        Step of the starting rotations, degrees.
    min_score : float
        The alignment fails below this correlation.

    Returns
    -------
    transform : (3, 3) float64
        Map-plane point of the map → map-plane point of the reference.
    report : dict
        ``score`` (the enhanced correlation coefficient, 1 = identical), ``scale``, ``rotation_deg``,
        ``translation``.

    Raises
    ------
    ValueError
        A map with fewer than 3 occupied cells, or no start converging to a correlation ``min_score``.

    Examples
    --------
    The same walls in two maps whose origins differ by (0.3, −0.2): the map is moved back by that:

    >>> cells = np.full((20, 20), -1, np.int8)
    >>> cells[2:18, 2:18] = 0
    >>> cells[5, 5:15] = cells[5:15, 5] = cells[12, 8:11] = 100
    >>> ref = TernaryGrid(GridGeometry(0.0, 0.0, 0.1, 20, 20), cells, np.zeros((20, 20), np.float32))
    >>> run = TernaryGrid(GridGeometry(0.3, -0.2, 0.1, 20, 20), cells, np.zeros((20, 20), np.float32))
    >>> transform, report = align_by_image(run, ref, angle_step_deg=90.0)
    >>> (transform.round(2) + 0.0).tolist(), round(report["score"], 2)
    ([[1.0, 0.0, -0.3], [0.0, 1.0, 0.2], [0.0, 0.0, 1.0]], 1.0)
    """
    res = resolution or max(map_grid.geometry.resolution, reference.geometry.resolution)
    map_lattice, map_img = _structure_on_lattice(map_grid, res)
    ref_lattice, ref_img = _structure_on_lattice(reference, res)
    if map_img.sum() < 3 or ref_img.sum() < 3:
        raise ValueError("image alignment needs occupied cells in both maps (one has fewer than 3)")
    motion_type = {"euclidean": cv2.MOTION_EUCLIDEAN, "affine": cv2.MOTION_AFFINE}[motion]
    levels = max(0, math.ceil(math.log2(max(*map_img.shape, *ref_img.shape) / 160)))
    map_pyr, ref_pyr = _pyramid(map_img, levels), _pyramid(ref_img, levels)
    score, warp, quarter = _coarse_search(map_pyr[-1], ref_pyr[-1], angle_step_deg)
    score, warp = _refine(map_pyr, ref_pyr, score, warp, quarter, motion_type)
    if score < min_score:
        raise ValueError(f"image alignment failed: the best overlay correlates only {score:.2f} "
                         f"(< {min_score}); the maps share too little structure")
    return _warp_to_transform(warp, map_lattice, ref_lattice, score)

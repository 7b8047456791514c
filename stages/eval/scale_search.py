"""Image alignment with an unknown scale: a map in metres onto a picture in pixels (a published map).

:func:`align_by_image_scale` searches scale × rotation coarsely with OpenCV's Euclidean ECC
(``cv2.findTransformECC``) on small images, then refines the scale on the reference's full resolution
(a parabola through the correlations of neighbouring scales) and the rotation and translation with ECC.
The scale found is reported as map units per reference pixel (metres per pixel of a metric map).
"""

from __future__ import annotations

import math
from typing import Literal

import cv2
import numpy as np

from ..model import UNKNOWN, GridGeometry, TernaryGrid
from .align import _ecc_turned, _structure_on_lattice, _warp_to_transform
from .resample import _pixel_matrix

#: the coarse search matches images of at most about this many pixels across
COARSE_PIXELS = 80


def _known_area(grid: TernaryGrid) -> float:
    """Area of the known cells, squared map units."""
    return float((grid.cells != UNKNOWN).sum()) * grid.geometry.resolution ** 2


class _ScaledMaps:
    """The map's occupied cells at any scale: one fine picture, shrunk by ``cv2.resize`` (INTER_AREA)."""

    def __init__(self, map_grid: TernaryGrid) -> None:
        self.lattice, self.image = _structure_on_lattice(map_grid, map_grid.geometry.resolution)
        self._made: dict = {}

    def at(self, ref_res: float, scale: float) -> tuple[GridGeometry, np.ndarray]:
        """Cells ``ref_res`` reference units wide at ``scale`` (reference units per map unit): the lattice
        (map units) and the occupied share of each cell.
        """
        if (ref_res, scale) not in self._made:
            g = self.lattice
            f = min(1.0, g.resolution * scale / ref_res)  # new cells per old cell
            img = self.image if f == 1.0 else cv2.resize(self.image, (0, 0), fx=f, fy=f,
                                                          interpolation=cv2.INTER_AREA)
            self._made[ref_res, scale] = GridGeometry(g.origin_x, g.origin_y, g.resolution / f, img.shape[1],
                                                      img.shape[0]), img
        return self._made[ref_res, scale]


def _warp_of(transform: np.ndarray, map_lattice: GridGeometry, ref_lattice: GridGeometry) -> np.ndarray:
    """The ECC warp (reference pixel → map pixel, 2 × 3) of a map → reference ``transform``."""
    return (_pixel_matrix(map_lattice) @ np.linalg.inv(transform) @ np.linalg.inv(_pixel_matrix(ref_lattice)))[:2]


def _quarter(warp: np.ndarray) -> int:
    return int(round(math.degrees(math.atan2(warp[1, 0], warp[0, 0])) / 90.0)) % 4


def _with_scale(transform: np.ndarray, scale: float, centre: np.ndarray) -> np.ndarray:
    """``transform``'s rotation at ``scale``, mapping the map point ``centre`` where ``transform`` does."""
    a = transform[:2, :2]
    angle = math.atan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1])
    rot = scale * np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    out = np.eye(3)
    out[:2, :2] = rot
    out[:2, 2] = a @ centre + transform[:2, 2] - rot @ centre
    return out


def _ecc_at(maps: _ScaledMaps, ref_lattice: GridGeometry, ref_img: np.ndarray, transform: np.ndarray,
            scale: float, centre: np.ndarray, motion: int, iterations: int, sigma: float
            ) -> tuple[float, np.ndarray] | None:
    """ECC of the map at ``scale`` against the reference, started from ``transform`` (its rotation, and
    the reference point of ``centre``): (score, transform map → reference), or None.
    """
    map_lattice, map_img = maps.at(ref_lattice.resolution, scale)
    if map_img.sum() < 3:
        return None
    warp = _warp_of(_with_scale(transform, scale, centre), map_lattice, ref_lattice)
    found = _ecc_turned(ref_img, map_img, warp, _quarter(warp), motion, iterations, sigma)
    if found is None:
        return None
    return found[0], _warp_to_transform(found[1], map_lattice, ref_lattice, found[0])[0]


def _correlation_search(map_img: np.ndarray, ref_img: np.ndarray, angle_step_deg: float
                        ) -> list[tuple[float, np.ndarray]]:
    """For each start rotation, the translation of the turned ``map_img`` of highest cross-correlation with
    ``ref_img`` (by FFT, ``scipy.fft``; normalised by both images' norms): (score, map pixel → reference
    pixel, 3 × 3).
    """
    from scipy import fft

    h, w = map_img.shape
    side = int(math.ceil(math.hypot(h, w))) + 2
    rh, rw = ref_img.shape
    shape = (fft.next_fast_len(rh + side), fft.next_fast_len(rw + side))
    ref_f = fft.rfft2(ref_img, shape)
    ref_norm = float(np.linalg.norm(ref_img))
    out = []
    for angle in np.arange(0.0, 360.0, angle_step_deg):
        turn = np.vstack([cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), float(angle), 1.0), [0, 0, 1]])
        turn[:2, 2] += (side - w) / 2, (side - h) / 2  # onto a side × side canvas, centred
        turned = cv2.warpAffine(map_img, turn[:2], (side, side), flags=cv2.INTER_LINEAR)
        norm = float(np.linalg.norm(turned))
        if norm == 0:
            continue
        corr = fft.irfft2(ref_f * np.conj(fft.rfft2(turned, shape)), shape)
        dy, dx = np.unravel_index(int(np.argmax(corr)), shape)
        dy, dx = (dy - shape[0] if dy >= rh else dy), (dx - shape[1] if dx >= rw else dx)
        shift = np.array([[1.0, 0, dx], [0, 1, dy], [0, 0, 1]])
        out.append((float(corr.max()) / (norm * ref_norm), shift @ turn))
    return out


def _coarse(maps: _ScaledMaps, reference: TernaryGrid, scales: np.ndarray, angle_step_deg: float,
            centre: np.ndarray, keep: int = 4) -> tuple[float, np.ndarray]:
    """Scale × rotation × translation by normalised cross-correlation on small blurred images; the ``keep``
    best starts refined by Euclidean ECC at scales a quarter step apart on images twice as large.
    """
    rg = reference.geometry
    span = max(rg.width, rg.height)
    ref_lattice, ref_img = _structure_on_lattice(reference, rg.resolution * max(1.0, span / COARSE_PIXELS))
    ref_blur = cv2.GaussianBlur(ref_img, (0, 0), 1.0)
    candidates = []
    for scale in scales:
        map_lattice, map_img = maps.at(ref_lattice.resolution, float(scale))
        if map_img.sum() < 3 or max(map_img.shape) > 4 * span:
            continue
        for score, pixel in _correlation_search(cv2.GaussianBlur(map_img, (0, 0), 1.0), ref_blur, angle_step_deg):
            transform = np.linalg.inv(_pixel_matrix(ref_lattice)) @ pixel @ _pixel_matrix(map_lattice)
            candidates.append((score, float(scale), transform))
    if not candidates:
        raise ValueError("image alignment failed: no scale leaves occupied cells to match")
    candidates.sort(key=lambda c: -c[0])
    step = math.log(scales[1] / scales[0]) if len(scales) > 1 else 0.1
    ref_lattice, ref_img = _structure_on_lattice(reference, rg.resolution * max(1.0, span / (2 * COARSE_PIXELS)))
    best: tuple[float, np.ndarray] | None = None
    for _, found_scale, transform in candidates[:keep]:
        for scale in found_scale * np.exp(np.arange(-2, 3) * step / 4):
            found = _ecc_at(maps, ref_lattice, ref_img, transform, float(scale), centre, cv2.MOTION_EUCLIDEAN,
                            60, 1.5)
            if found is not None and (best is None or found[0] > best[0]):
                best = found
    if best is None:
        raise ValueError("image alignment failed: ECC converged from none of the best starts")
    return best


def _parabola_peak(x: np.ndarray, y: np.ndarray) -> float:
    """The x of the vertex of the parabola through the best point and its two neighbours (or the best x)."""
    i = int(np.argmax(y))
    if i == 0 or i == len(x) - 1:
        return float(x[i])
    (x0, x1, x2), (y0, y1, y2) = x[i - 1:i + 2], y[i - 1:i + 2]
    denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denom
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / denom
    return float(-b / (2 * a)) if a < 0 else float(x[i])


def _start_scales(map_grid: TernaryGrid, reference: TernaryGrid, scale_ratio: float, scale_step: float
                  ) -> tuple[float, np.ndarray]:
    """The known-area estimate of the scale, and the coarse search's scales within ``÷ / × scale_ratio``."""
    start = math.sqrt(_known_area(reference) / _known_area(map_grid))
    n = max(2, math.ceil(math.log(scale_ratio) / math.log1p(scale_step)))
    return start, start * np.exp(np.linspace(-math.log(scale_ratio), math.log(scale_ratio), 2 * n + 1))


def _refine_scale(maps: _ScaledMaps, ref_lattice: GridGeometry, ref_img: np.ndarray, found: tuple[float, np.ndarray],
                  centre: np.ndarray, scale_step: float) -> tuple[float, np.ndarray, float]:
    """``found`` (score, transform) refined at the reference's resolution: ECC at seven scales around its
    scale, the parabola through their correlations, twice: (score, transform, scale).
    """
    score, transform = found
    scale = math.sqrt(abs(np.linalg.det(transform[:2, :2])))
    for sigma, divisions in ((1.0, 12), (0.5, 36)):  # a wide blur finds the peak, a narrow one sharpens it
        fine = scale * np.exp(np.arange(-3, 4) * math.log1p(scale_step) / divisions)
        results = [_ecc_at(maps, ref_lattice, ref_img, transform, float(s), centre, cv2.MOTION_EUCLIDEAN, 100,
                           sigma) for s in fine]
        scores = np.array([-1.0 if r is None else r[0] for r in results])
        if scores.max() > -1:
            score, transform = results[int(np.argmax(scores))]
            scale = math.exp(_parabola_peak(np.log(fine), scores))
    return score, transform, scale


def align_by_image_scale(map_grid: TernaryGrid, reference: TernaryGrid, *, scale_ratio: float = 2.0,
                         scale_step: float = 0.1, angle_step_deg: float = 10.0,
                         motion: Literal["euclidean", "affine"] = "euclidean", min_score: float = 0.2
                         ) -> tuple[np.ndarray, dict]:
    """The similarity (or affine) map → reference that best overlays their occupied cells, scale unknown.

    The starting scale is the square root of the ratio of the two maps' known areas; the coarse search
    tries scales within ``÷ / × scale_ratio`` of it, ``scale_step`` apart (relative), each from start
    rotations every ``angle_step_deg`` (:func:`stages.eval.align._coarse_search`) on images of about
    :data:`COARSE_PIXELS` pixels (FFT cross-correlation over every translation), the best starts by ECC
    on images twice as large. The best is refined on the reference's own resolution: ECC at seven
    scales around it, a parabola through the correlations gives the scale (twice: blurred by 1 pixel,
    then by half a pixel, finer steps), and a last ECC (``motion``) at that scale gives the rotation and
    translation.

    Parameters
    ----------
    map_grid, reference : TernaryGrid
        The map (any units, e.g. metres) and the reference (any units, e.g. pixels of a picture).
    scale_ratio : float
        How far (a factor) the scale may be from the known-area estimate.
    scale_step : float
        Relative step of the coarse scale search.
    angle_step_deg : float
        Step of the starting rotations, degrees.
    motion : {"euclidean", "affine"}
        The last ECC: a similarity at the scale found, or an affine started from it.
    min_score : float
        The alignment fails below this correlation.

    Returns
    -------
    transform : (3, 3) float64
        Map-plane point of the map → map-plane point of the reference.
    report : dict
        ``score``, ``scale`` (reference units per map unit), ``ref_pixel_size`` (map units per reference
        cell: metres per pixel of a metric map against a picture), ``rotation_deg``, ``translation``,
        ``scale_start`` (the known-area estimate).

    Raises
    ------
    ValueError
        Bad search settings, maps without occupied cells, or no overlay correlating ``min_score``.

    Examples
    --------
    A room in 5 cm cells, and its picture at 10 cm per pixel with a 4-pixel white margin (which puts
    the known-area estimate at 14.1 pixels per metre): the search finds 10 pixels per metre, and the
    map's origin at pixel (4, 4):

    >>> from ..model import FREE, OCCUPIED
    >>> c = np.full((16, 24), FREE, np.int8)
    >>> c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = c[4:8, 4:9] = c[10:12, 14:20] = OCCUPIED
    >>> grid = lambda c, res: TernaryGrid(GridGeometry(0.0, 0.0, res, c.shape[1], c.shape[0]), c, np.float32(c == 0))
    >>> room, picture = grid(np.kron(c, np.ones((2, 2), np.int8)), 0.05), grid(np.pad(c, 4, constant_values=FREE), 1.0)
    >>> _, report = align_by_image_scale(room, picture, scale_ratio=1.5, scale_step=0.2, angle_step_deg=90.0)
    >>> round(report["scale_start"], 1), round(report["scale"], 2), np.round(report["translation"], 2).tolist()
    (14.1, 10.0, [4.0, 4.0])
    """
    if not scale_ratio > 1 or not 0 < scale_step < 1:
        raise ValueError(f"scale_ratio must be > 1 and scale_step in (0, 1) (got {scale_ratio}, {scale_step})")
    start, scales = _start_scales(map_grid, reference, scale_ratio, scale_step)
    iy, ix = np.nonzero(map_grid.cells != UNKNOWN)
    centre = map_grid.geometry.cell_centres(np.stack([ix, iy], axis=1)).mean(axis=0)
    maps = _ScaledMaps(map_grid)
    ref_lattice, ref_img = _structure_on_lattice(reference, reference.geometry.resolution)
    coarse = _coarse(maps, reference, scales, angle_step_deg, centre)
    score, transform, scale = _refine_scale(maps, ref_lattice, ref_img, coarse, centre, scale_step)
    motion_type = {"euclidean": cv2.MOTION_EUCLIDEAN, "affine": cv2.MOTION_AFFINE}[motion]
    found = _ecc_at(maps, ref_lattice, ref_img, transform, scale, centre, motion_type, 100, 1.0)
    if found is not None:
        score, transform = found
    if score < min_score:
        raise ValueError(f"image alignment failed: the best overlay correlates only {score:.2f} "
                         f"(< {min_score}); the maps share too little structure")
    _, report = _warp_to_transform(_warp_of(transform, map_grid.geometry, reference.geometry), map_grid.geometry,
                                   reference.geometry, score)
    return transform, {**report, "ref_pixel_size": reference.geometry.resolution / report["scale"],
                       "scale_start": start}

"""The FFT search of :func:`~stages.transform.align_cloud.fit_cloud_to_trajectory`: for each candidate turn and
scale of the cloud, the shift of greatest normalised cross-correlation between the blurred binary rasters of
the keyframe path and of the cloud, in the ground plane.
"""

from __future__ import annotations

import numpy as np


def _turn(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _search(target: np.ndarray, source: np.ndarray, pivot: np.ndarray, *, cell: float, sigma: float,
            yaws: np.ndarray, scales: np.ndarray) -> list[tuple[float, float, np.ndarray, float]]:
    """Candidates ``(yaw, scale, shift, score)``, best first, with ``target ≈ scale R(yaw) (source - pivot) + shift``.

    For each turn and scale, the shift is the FFT's peak of the cross-correlation of the blurred binary
    rasters (the blur applied in the frequency domain, to the target twice); the score is the peak over
    the two blurred images' norms. The transforms are SciPy's, in single precision (NumPy's computes in
    double: four times the time on these binary images), on the smallest fast size that holds both rasters
    without wrapping.
    """
    from scipy import fft

    lo, hi = target.min(axis=0), target.max(axis=0)
    reach = float(np.percentile(np.linalg.norm(source - pivot, axis=1), 99)) * float(scales.max())
    # the smallest size with only 2, 3 and 5 as factors (a power of two could be up to twice it each way)
    size = fft.next_fast_len(int(np.ceil((max(hi - lo) + 2 * reach) / cell + 8 * sigma)), real=True)
    size += size % 2  # even: the middle and the half spectrum as for a power of two
    origin = (lo + hi) / 2 - size * cell / 2
    freq_y = np.fft.fftfreq(size)[:, None]
    freq_x = np.fft.rfftfreq(size)[None, :]
    # a Gaussian's transfer function
    blur = np.exp(-2 * (np.pi * sigma) ** 2 * (freq_y ** 2 + freq_x ** 2)).astype(np.float32)
    target_f = fft.rfft2(_binary(target, origin, cell, size)) * blur
    weight = np.ones(size // 2 + 1)
    weight[1:(size + 1) // 2] = 2.0  # rfft2 keeps half the spectrum: Parseval's weights
    target_norm = np.sqrt(float((np.abs(target_f) ** 2 * weight).sum(dtype=np.float64)) / size ** 2)
    target_f = np.conj(target_f) * blur
    power = (blur.astype(np.float64) ** 2 * weight).astype(np.float32)  # |blur|^2 with Parseval's weights
    middle = np.full(2, size // 2)
    # the rasters are binary: one point per cell of a quarter of the finest cell the search draws
    quantum = cell / (2 * float(scales.max()))
    cells = np.floor((source - pivot) / quantum).astype(np.int64)
    low = cells.min(axis=0)
    cells -= low
    width = int(cells[:, 1].max()) + 1
    key = np.unique(cells[:, 0] * width + cells[:, 1])
    source = (np.c_[key // width, key % width] + low + 0.5) * quantum + pivot
    found = []
    for yaw in yaws:
        turned = (source - pivot) @ _turn(yaw).T
        images_f = fft.rfft2(_binary_stack(turned, scales, -middle * cell, cell, size))
        norms = np.sqrt(((images_f.real ** 2 + images_f.imag ** 2) * power).sum(axis=(1, 2), dtype=np.float64)
                        / size ** 2)
        corr = fft.irfft2(images_f * target_f, s=(size, size))  # corr[k] = sum_x image[x + k] target[x]
        flat_corr = corr.reshape(len(scales), -1)
        peaks = np.argmax(flat_corr, axis=1)
        for scale, peak, value, norm in zip(scales, peaks, flat_corr[np.arange(len(scales)), peaks], norms,
                                            strict=True):
            if norm == 0:
                continue
            lag = (np.array(np.unravel_index(int(peak), (size, size))) + size // 2) % size - size // 2
            score = float(value) / (norm * target_norm)
            found.append((float(yaw), float(scale), origin + (middle - lag) * cell, score))
    found.sort(key=lambda c: -c[3])
    return found


def _binary_stack(xy: np.ndarray, scales: np.ndarray, origin: np.ndarray, cell: float, size: int) -> np.ndarray:
    """``np.stack([_binary(scale * xy, origin, cell, size) for scale in scales])``, in one pass (the same cells:
    the same arithmetic per coordinate, written into one flat array).
    """
    scale = np.asarray(scales, np.float64)[:, None]
    ix = np.floor((scale * xy[None, :, 0] - origin[0]) / cell)
    iy = np.floor((scale * xy[None, :, 1] - origin[1]) / cell)
    inside = (ix >= 0) & (ix < size) & (iy >= 0) & (iy < size)
    flat = (np.arange(len(scales))[:, None] * size + ix) * size + iy  # exact: far below 2 ** 53
    images = np.zeros(len(scales) * size * size, np.float32)
    images[flat[inside].astype(np.int64)] = 1.0
    return images.reshape(len(scales), size, size)


def _binary(xy: np.ndarray, origin: np.ndarray, cell: float, size: int) -> np.ndarray:
    idx = np.floor((xy - origin) / cell).astype(np.int64)
    idx = idx[np.all((idx >= 0) & (idx < size), axis=1)]
    image = np.zeros((size, size), np.float32)
    image[idx[:, 0], idx[:, 1]] = 1.0
    return image

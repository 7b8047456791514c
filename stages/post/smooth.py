"""Gaussian smoothing of the counters (the source system smoothed each keyframe's local counters)."""

from __future__ import annotations

import numpy as np


def smooth_counters(visit: np.ndarray, occupied: np.ndarray, *, kernel_size: int = 3, sigma: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Smooth visit and occupied counters with a 2D Gaussian (``cv2.GaussianBlur``, zero outside the grid).

    The source system smoothed each keyframe's local counters before adding them up. Convolution is
    linear, so smoothing the sum of the local counters is *exactly* the sum of the smoothed local
    counters: this function on the summed counters is that method, without keeping one grid per
    keyframe. (The source's C++ node used a k×1 column kernel; this is a true 2D Gaussian.)

    Parameters
    ----------
    visit, occupied : (H, W) array
        Counters (votes).
    kernel_size : int
        Odd kernel width and height, in cells.
    sigma : float
        Standard deviation in cells; 0 derives it from the kernel size as OpenCV does
        (``0.3 * ((k - 1) / 2 - 1) + 0.8``).

    Returns
    -------
    visit, occupied : (H, W) float32
        The smoothed counters (votes).

    Examples
    --------
    A 3-cell kernel with sigma 0 has OpenCV's weights 1/4, 1/2, 1/4 per axis, so one cell of 4 visits
    spreads to 1 at the centre, 0.5 beside it and 0.25 at the corners (the total is kept):

    >>> visit = np.zeros((3, 3))
    >>> visit[1, 1] = 4
    >>> v, o = smooth_counters(visit, visit / 2)
    >>> v.tolist(), float(o.sum())
    ([[0.25, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 0.25]], 2.0)
    """
    import cv2

    if kernel_size < 1 or kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be a positive odd number (got {kernel_size})")
    if sigma < 0:
        raise ValueError(f"sigma must be >= 0 (got {sigma})")
    out = []
    for counts in (visit, occupied):
        out.append(cv2.GaussianBlur(np.asarray(counts, np.float32), (kernel_size, kernel_size), sigma,
                                    borderType=cv2.BORDER_CONSTANT))
    return out[0], out[1]

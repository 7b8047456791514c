"""The compiled kernels of the log-odds model (numba, nopython, cached); see :mod:`stages.grid.logodds`.

- :func:`cloud_beams`: the beams of a point cloud's observations (one per observation);
- :func:`logodds_band` / :func:`logodds_bands` (in :mod:`._logodds_packed`): the ray variant, each beam traced
  on the grid (Bresenham), serial or in exact row bands;
- :func:`beam_kernel`: the source system's per-cell cone model (scans only).

With clamping the result depends on the order of the frames: every kernel applies them in order.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..model import GROUND, IGNORED, OBSTACLE
from ._logodds_packed import logodds_band, logodds_bands
from ._logodds_rays import BEAM_FREE, BEAM_HIT, frame_flags

__all__ = ["BEAM_FREE", "BEAM_HIT", "beam_kernel", "cloud_beams", "frame_flags", "logodds_band", "logodds_bands"]



@numba.njit(cache=True, nogil=True)
def cloud_beams(frame_position, points, point_class, obs_frame, obs_point, origin_x, origin_y, resolution,
                 z_max, clear_range):
    """Return the end cell, kind and frame of every usable observation, and the counts.

    The counts are hits, clears, ground, skipped; see :func:`stages.grid.beams_from_cloud`.
    """
    n = obs_frame.shape[0]
    end_cells = np.empty((n, 2), np.int64)
    kind = np.empty(n, np.uint8)
    frame = np.empty(n, np.int64)
    counts = np.zeros(4, np.int64)  # hits, clears, ground, skipped
    m = 0
    for k in range(n):
        f = obs_frame[k]
        i = obs_point[k]
        cls = point_class[i]
        if cls == IGNORED:
            counts[3] += 1
            continue
        dx = points[i, 0] - frame_position[f, 0]
        dy = points[i, 1] - frame_position[f, 1]
        dz = points[i, 2] - frame_position[f, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        x = points[i, 0]
        y = points[i, 1]
        if dist >= z_max:
            if clear_range <= 0.0:
                counts[3] += 1
                continue
            scale = min(dist, clear_range) / dist
            x = frame_position[f, 0] + dx * scale
            y = frame_position[f, 1] + dy * scale
            kind[m] = BEAM_FREE
            counts[1] += 1
        elif cls == OBSTACLE:
            kind[m] = BEAM_HIT
            counts[0] += 1
        else:  # GROUND
            kind[m] = BEAM_FREE
            counts[1] += 1
        if cls == GROUND:
            counts[2] += 1
        end_cells[m, 0] = int(math.floor((x - origin_x) / resolution))
        end_cells[m, 1] = int(math.floor((y - origin_y) / resolution))
        frame[m] = f
        m += 1
    return end_cells[:m], kind[:m], frame[:m], counts




@numba.njit(cache=True, nogil=True)
def beam_kernel(sensor, bearing, length, is_hit, beta, half_alpha, logodds, stamp, frame_offset,  # noqa: C901
                 d_occ, d_free, l_min, l_max):
    """Apply the per-cell cone model of every scan to ``logodds`` in place.

    See :func:`stages.grid.beam_model_logodds`.
    """
    height, width = logodds.shape
    n_occ = 0
    n_free = 0
    for s in range(sensor.shape[0]):
        tag = frame_offset + s
        sx = sensor[s, 0]
        sy = sensor[s, 1]
        valid = np.flatnonzero(np.isfinite(length[s]))
        if valid.size == 0:
            continue
        ref = bearing[s, valid[0]]
        rel = np.empty(valid.size)
        reach = 0.0
        for i in range(valid.size):
            b = valid[i]
            rel[i] = (bearing[s, b] - ref + math.pi) % (2 * math.pi) - math.pi
            r = length[s, b] + (half_alpha if is_hit[s, b] else 0.0)
            if r > reach:
                reach = r
        order = np.argsort(rel)
        rel_sorted = rel[order]
        beam_sorted = valid[order]
        x_lo = max(0, int(math.floor(sx - reach)) - 1)
        x_hi = min(width - 1, int(math.floor(sx + reach)) + 1)
        y_lo = max(0, int(math.floor(sy - reach)) - 1)
        y_hi = min(height - 1, int(math.floor(sy + reach)) + 1)
        for iy in range(y_lo, y_hi + 1):
            for ix in range(x_lo, x_hi + 1):
                dx = ix + 0.5 - sx
                dy = iy + 0.5 - sy
                r = math.sqrt(dx * dx + dy * dy)
                if r > reach:
                    continue
                phi = (math.atan2(dy, dx) - ref + math.pi) % (2 * math.pi) - math.pi
                # the nearest beam in bearing: a neighbour in sorted order, wrapping around the circle
                k = np.searchsorted(rel_sorted, phi)
                best = -1
                gap = 1e300
                for c in ((k - 1) % rel_sorted.size, k % rel_sorted.size):
                    g = abs((phi - rel_sorted[c] + math.pi) % (2 * math.pi) - math.pi)
                    if g < gap:
                        gap = g
                        best = c
                if gap > beta / 2:
                    continue
                b = beam_sorted[best]
                z = length[s, b]
                hit = is_hit[s, b]
                if r > (z + half_alpha if hit else z):
                    continue
                if hit and abs(r - z) < half_alpha:
                    delta = d_occ
                    flag = 1
                    n_occ += 1
                elif r <= z:
                    delta = d_free
                    flag = 0
                    n_free += 1
                else:
                    continue
                stamp[iy, ix] = tag * 2 + flag
                value = logodds[iy, ix] + delta
                logodds[iy, ix] = min(max(value, l_min), l_max)
    return n_occ, n_free

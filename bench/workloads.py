"""The benchmark workloads, generated (seeded) so that every run measures the same rays.

W1: 1000 keyframes × 1000 points at 0.5–30 m in random directions, 5 cm cells (a sparse SLAM map).
W2: 2000 scans × 640 beams at 0.4–6 m over a 58° fan, 5 cm cells (a Kinect-like depth scan stream).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Workload:
    name: str
    description: str
    origin_cells: np.ndarray  # (F, 2) int64
    indptr: np.ndarray  # (F + 1,) int64
    end_cells: np.ndarray  # (E, 2) int64
    width: int
    height: int
    origins_m: np.ndarray  # (F, 2) float, metres
    ends_m: np.ndarray  # (E, 2) float, metres
    resolution: float

    @property
    def rays(self) -> int:
        return len(self.end_cells)

    def cell_updates(self) -> int:
        """Cells on all rays (both ends counted), i.e. what a global-counter kernel increments."""
        starts = np.repeat(self.origin_cells, np.diff(self.indptr), axis=0)
        return int((np.abs(self.end_cells - starts).max(axis=1) + 1).sum())


def _grid(origins: np.ndarray, ends: np.ndarray, resolution: float):
    lo = np.minimum(origins.min(axis=0), ends.min(axis=0))
    hi = np.maximum(origins.max(axis=0), ends.max(axis=0))
    width, height = (np.floor((hi - lo) / resolution).astype(int) + 1)
    return (np.floor((origins - lo) / resolution).astype(np.int64),
            np.floor((ends - lo) / resolution).astype(np.int64), int(width), int(height))


def w1(seed: int = 0, frames: int = 1000, points: int = 1000, resolution: float = 0.05) -> Workload:
    rng = np.random.default_rng(seed)
    origins = rng.uniform(-10, 10, (frames, 2))
    r = rng.uniform(0.5, 30.0, (frames, points))
    a = rng.uniform(0, 2 * np.pi, (frames, points))
    ends = (origins[:, None, :] + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)).reshape(-1, 2)
    oc, ec, w, h = _grid(origins, ends, resolution)
    return Workload("W1", f"{frames} keyframes x {points} points at 0.5-30 m, {resolution * 100:.0f} cm cells",
                    oc, np.arange(frames + 1, dtype=np.int64) * points, ec, w, h, origins, ends, resolution)


def w2(seed: int = 0, scans: int = 2000, beams: int = 640, resolution: float = 0.05) -> Workload:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 4 * np.pi, scans)
    origins = np.stack([8 * np.cos(t / 2), 5 * np.sin(t)], axis=1)  # a figure-eight through a 16 x 10 m area
    heading = np.arctan2(np.gradient(origins[:, 1]), np.gradient(origins[:, 0]))
    fan = np.radians(58.0)
    angles = heading[:, None] + np.linspace(-fan / 2, fan / 2, beams)[None, :]
    r = rng.uniform(0.4, 6.0, (scans, beams))
    ends = (origins[:, None, :] + np.stack([r * np.cos(angles), r * np.sin(angles)], axis=-1)).reshape(-1, 2)
    oc, ec, w, h = _grid(origins, ends, resolution)
    return Workload("W2", f"{scans} scans x {beams} beams at 0.4-6 m, {resolution * 100:.0f} cm cells",
                    oc, np.arange(scans + 1, dtype=np.int64) * beams, ec, w, h, origins, ends, resolution)

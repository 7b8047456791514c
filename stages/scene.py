"""``load.synthetic``: a procedural indoor scene, its sensors and its exact ground-truth map.

The scene is a building of ``rooms_x × rooms_y`` rooms on a grid, made of axis-aligned solid boxes
(an Open3D triangle mesh, 12 triangles per box): a floor slab (top at z = 0), a ceiling slab, 10 cm
walls with doorways (a lintel spans each doorway above ``door_height``), and furniture of several
heights placed against the walls with a seeded random generator:

==========  ==============================================================================  ===========
piece       boxes                                                                             top (m)
==========  ==============================================================================  ===========
table       four 5 cm legs and a 4 cm top; a robot lower than 0.71 m fits under it            0.75
shelf       plinth (0–0.10 m), two sides, a back and four boards: nothing fits under it      1.80
cabinet     one solid block                                                                   0.90
sofa        seat block and a back rest                                                        0.45 / 0.85
crate       a low box (a laser at 0.3 m passes over it, the depth camera sees it)             0.20
radiator    a thin block hung on a wall, 0.15–0.65 m                                         0.65
socket      a 8 × 2 × 8 cm plate on a wall at 0.3 m (texture for the feature points)          0.34
==========  ==============================================================================  ===========

Room 0 always holds a table and room 1 (room 0 in a one-room building) always a shelf. Every face lies
on the 5 cm lattice shifted by 2.5 cm, so that for ground-truth cells of 5 cm (or any multiple) no face
lies on a cell border, where the cell a surface belongs to would be a matter of rounding (the sockets'
fronts, 2 cm off their wall, stay inside the wall face's own cell).

A camera loop runs through the rooms and their doorways (a ring of rooms; out and back along two
lanes for a row of rooms; an oval in a single room), smoothed (Chaikin) and sampled evenly by arc
length. The camera is ``camera_height`` up, looks along the path and ``camera_pitch_deg`` down.

From the scene, with Open3D ``RaycastingScene``:

- **depth frames** (``depth``): a Kinect-v1-like pinhole camera (640 × 480, fx = fy = 525,
  cx = 319.5, cy = 239.5). Noise model (Nguyen, Izadi & Lovell 2012, axial noise of the Kinect):
  ``z_noisy = z + N(0, σ(z))`` with ``σ(z) = 0.0012 + 0.0019 (z − 0.4)²`` metres (``depth_noise``
  scales σ), quantised to millimetres (uint16, ``depth_scale`` 1000). **No return** (0) where nothing
  lies within ``depth_min``–``depth_max`` (0.4–6 m); **missing returns** (0) at a random
  ``missing_fraction`` of the pixels and where the ray meets the surface at more than
  ``max_incidence_deg`` from its normal (grazing surfaces return nothing on a structured-light
  sensor).
- **laser scans** (``scans``): a level laser ``laser_height`` up on the same path, heading along it,
  ``laser_beams`` beams over ``laser_fov_deg``, Gaussian range noise ``laser_noise``; nothing within
  ``laser_range_max`` is a no return (``+inf``).
- **sparse map points** (``cloud``): ORB-like features lie where the image has corners, so the points
  are sampled on the boxes' **edges** (every ``feature_spacing`` metres, randomly shifted) and
  **corners**, not on their faces. A keyframe (every ``frames / keyframes``-th frame) observes a point
  when it lies in its image, within 0.3 m–``feature_max_range`` and is not hidden behind another
  surface (a ray cast to it hits nothing nearer). Points seen by fewer than ``min_observations``
  keyframes are dropped, as a SLAM system culls them. The kept points get Gaussian position noise
  (``feature_noise``), and ``outlier_fraction`` more points are badly triangulated copies: a point
  moved along the ray of its first observer to 0.5–0.85 or 1.15–1.5 times its distance, with the same
  observers.
- **the exact ground truth** (``reference``): a cell is OCCUPIED when any solid whose height range
  meets the robot's band ``[min_obstacle_height, max_obstacle_height]`` covers part of it (the
  boxes' footprints are rasterised, every cell the footprint overlaps with a positive area); FREE when
  it lies on the building's floor otherwise; UNKNOWN outside the building. So with a band up to 0.6 m
  the table's legs are occupied and the floor under its top is free; with a band up to 0.8 m the whole
  table is occupied. The grid is the building's bounds plus ``padding``, snapped to whole cells
  (:func:`stages.grid.auto_geometry`), so a map made with the same resolution lies on the same lattice.
  With ``reference_area: observed`` (the default) cells the depth camera did not see are UNKNOWN too:
  a cell is **observed** when a noise-free depth ray within the valid range ends on the floor in it, or
  on a solid surface in it at a height within the band (counting the pixels a random dropout or a
  grazing angle loses: the sensor looked there). Completeness against this reference is the
  completeness of the observed area.

Plain functions: :func:`make_scene`, :func:`scene_mesh`, :func:`render_depth`, :func:`cast_laser_scans`,
:func:`sample_edge_features`, :func:`observe_features`, :func:`scene_geometry`,
:func:`ground_truth_cells`, :func:`depth_noise_sigma`, :func:`generate`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import model_validator

from pipeline.errors import StageError
from pipeline.registry import StageParams, param, stage

from .grid import auto_geometry
from .types import (
    FREE,
    OBSTACLE,
    OCCUPIED,
    UNKNOWN,
    DepthFrames,
    GridGeometry,
    LaserScans,
    PointMap,
    TernaryGrid,
    sort_observations,
)

LATTICE = 0.05  #: m: every face of the scene lies on this lattice ...
OFFSET = 0.025  #: m: ... shifted by this much along x and y
WALL_THICKNESS = 0.1  # m
SLAB = 0.05  # m: thickness of the floor and ceiling slabs
TRIANGLES_PER_BOX = 12

#: triangles of a box over its 8 corners (corner k: x = k & 1, z = (k >> 1) & 1, y = (k >> 2) & 1),
#: outward normals; the same table as Open3D's ``create_box``
_BOX_TRIANGLES = np.array([[4, 7, 5], [4, 6, 7], [0, 2, 4], [2, 6, 4], [0, 1, 2], [1, 3, 2],
                           [1, 5, 7], [1, 7, 3], [2, 3, 7], [2, 7, 6], [0, 4, 1], [1, 4, 5]])
#: the 12 edges of a box, as pairs of corners
_BOX_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 4], [1, 5], [2, 6], [3, 7],
                       [0, 2], [1, 3], [4, 6], [5, 7]])

STRUCTURE = ("floor", "ceiling", "wall", "lintel")


def snap(value: float) -> float:
    """``value`` (metres) rounded to the :data:`LATTICE`."""
    return round(value / LATTICE) * LATTICE


@dataclass(frozen=True)
class Scene:
    """A generated building: its boxes and the camera loop through it.

    Attributes
    ----------
    boxes : (B, 6) float64
        Solid axis-aligned boxes ``x0 y0 z0 x1 y1 z1``, metres, z up, floor top at z = 0.
    labels : tuple of str
        What each box is: ``floor``, ``ceiling``, ``wall``, ``lintel`` or a furniture part
        (``table_leg``, ``table_top``, ``shelf``, ``cabinet``, ``sofa``, ``crate``, ``radiator``,
        ``socket``).
    piece : (B,) int64
        Furniture piece each box belongs to (-1 for the building itself).
    piece_kind : tuple of str
        Kind of each furniture piece (``table``, ``shelf``, ...).
    piece_room : (N,) int64
        Room of each furniture piece.
    rooms : (R, 4) float64
        Interior of each room, ``x0 y0 x1 y1``, metres.
    doors : (D, 4) float64
        Floor footprint of each doorway opening, ``x0 y0 x1 y1``, metres.
    footprint : (4,) float64
        The building's outer bounds ``x0 y0 x1 y1`` (outer faces of the outer walls), metres.
    path : (P, 2) float64
        The smoothed closed camera path on the floor, metres (densely sampled, for checks).
    positions : (F, 3) float64
        Camera centres, metres.
    rotations : (F, 3, 3) float64
        Camera→map rotations (columns: camera x right, y down, z forward in the map).
    times : (F,) float64
        Frame times, seconds (the camera moves at 0.5 m/s).
    """

    boxes: np.ndarray
    labels: tuple[str, ...]
    piece: np.ndarray
    piece_kind: tuple[str, ...]
    piece_room: np.ndarray
    rooms: np.ndarray
    doors: np.ndarray
    footprint: np.ndarray
    path: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    times: np.ndarray
    wall_height: float = 2.6
    seed: int = 0

    def boxes_of(self, *labels: str) -> np.ndarray:
        """The boxes with one of ``labels``."""
        return self.boxes[np.isin(np.array(self.labels), labels)]

    def piece_boxes(self, kind: str) -> list[np.ndarray]:
        """The boxes of every furniture piece of ``kind``, one array per piece."""
        return [self.boxes[self.piece == k] for k, pk in enumerate(self.piece_kind) if pk == kind]

    def heading(self) -> np.ndarray:
        """(F,) heading of each camera about +z, radians."""
        forward = self.rotations[:, :, 2]
        return np.arctan2(forward[:, 1], forward[:, 0])


# -- building ----------------------------------------------------------------------------------------


def _room_order(rooms_x: int, rooms_y: int) -> tuple[list[tuple[int, int]], bool]:
    """Rooms in the order the loop visits them, and whether the order is a ring (else out and back)."""
    if rooms_x >= 2 and rooms_y >= 2:
        ring = [(i, 0) for i in range(rooms_x)] + [(rooms_x - 1, j) for j in range(1, rooms_y)]
        ring += [(i, rooms_y - 1) for i in range(rooms_x - 2, -1, -1)] + [(0, j) for j in range(rooms_y - 2, 0, -1)]
        return ring, True
    if rooms_x == 1 and rooms_y == 1:
        return [(0, 0)], False
    chain = [(i, 0) for i in range(rooms_x)] if rooms_y == 1 else [(0, j) for j in range(rooms_y)]
    return chain, False


def _chaikin(points: np.ndarray, iterations: int, closed: bool = True) -> np.ndarray:
    for _ in range(iterations):
        nxt = np.roll(points, -1, axis=0) if closed else points[1:]
        cur = points if closed else points[:-1]
        q = 0.75 * cur + 0.25 * nxt
        r = 0.25 * cur + 0.75 * nxt
        points = np.stack([q, r], axis=1).reshape(-1, 2)
    return points


def _resample_closed(points: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``n`` points evenly spaced by arc length on the closed polyline, their unit tangents, the length."""
    loop = np.vstack([points, points[:1]])
    seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    t = np.arange(n) * total / n
    x = np.interp(t, s, loop[:, 0])
    y = np.interp(t, s, loop[:, 1])
    ahead = (t + 0.5) % total  # heading: towards the path 0.5 m ahead, a smooth "looking ahead"
    ax = np.interp(ahead, s, loop[:, 0])
    ay = np.interp(ahead, s, loop[:, 1])
    d = np.stack([ax - x, ay - y], axis=1)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.stack([x, y], axis=1), d, total


def camera_rotations(heading: np.ndarray, pitch: float) -> np.ndarray:
    """(F, 3, 3) camera→map rotations of cameras heading ``heading`` (radians about +z) and looking
    ``pitch`` radians below the horizon (camera x right, y down, z forward)."""
    c, s = np.cos(heading), np.sin(heading)
    forward = np.stack([c * math.cos(pitch), s * math.cos(pitch), np.full_like(c, -math.sin(pitch))], axis=1)
    right = np.stack([s, -c, np.zeros_like(c)], axis=1)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=2)


def _rect_distance(points: np.ndarray, rect: np.ndarray) -> np.ndarray:
    """Distance (metres) of 2D ``points`` (N, 2) to the rectangle ``x0 y0 x1 y1`` (0 inside)."""
    dx = np.maximum(np.maximum(rect[0] - points[:, 0], points[:, 0] - rect[2]), 0.0)
    dy = np.maximum(np.maximum(rect[1] - points[:, 1], points[:, 1] - rect[3]), 0.0)
    return np.hypot(dx, dy)


def _overlap(a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
    return bool(a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin)


def _piece_boxes(kind: str, rng: np.random.Generator) -> tuple[list[tuple], list[str], float, float]:
    """Boxes of a furniture piece in its own frame (x along the wall, y away from it, z up), their
    labels, and the footprint (width along the wall, depth). All sizes on the lattice."""
    if kind == "table":
        w, d, top, leg = float(rng.choice([1.0, 1.2, 1.4])), float(rng.choice([0.7, 0.8])), 0.75, 0.05
        z_top = top - 0.04
        boxes = [(x, y, 0.0, x + leg, y + leg, z_top) for x in (0.05, w - 0.05 - leg) for y in (0.05, d - 0.05 - leg)]
        return boxes + [(0.0, 0.0, z_top, w, d, top)], ["table_leg"] * 4 + ["table_top"], w, d
    if kind == "shelf":
        w, d, h, side = float(rng.choice([0.8, 0.9, 1.0, 1.2])), 0.4, 1.8, 0.05
        boxes = [(0.0, 0.0, 0.0, w, d, 0.1),  # plinth: nothing gets under the shelf
                 (0.0, 0.0, 0.0, side, d, h), (w - side, 0.0, 0.0, w, d, h),  # sides
                 (0.0, 0.0, 0.0, w, 0.05, h)]  # back, against the wall
        boxes += [(side, 0.0, z, w - side, d, z + 0.05) for z in (0.45, 0.85, 1.25, 1.75)]  # boards; the top
        return boxes, ["shelf"] * len(boxes), w, d
    if kind == "cabinet":
        w, d = float(rng.choice([0.6, 0.8, 1.0])), 0.5
        return [(0.0, 0.0, 0.0, w, d, 0.9)], ["cabinet"], w, d
    if kind == "sofa":
        w, d = float(rng.choice([1.6, 1.8, 2.0])), 0.85
        return [(0.0, 0.0, 0.0, w, d, 0.45), (0.0, 0.0, 0.45, w, 0.2, 0.85)], ["sofa", "sofa"], w, d
    if kind == "crate":
        w = float(rng.choice([0.4, 0.5]))
        return [(0.0, 0.0, 0.0, w, w, 0.2)], ["crate"], w, w
    if kind == "radiator":
        w = float(rng.choice([0.8, 1.0, 1.2]))
        return [(0.0, 0.0, 0.15, w, 0.1, 0.65)], ["radiator"], w, 0.1
    raise ValueError(f"unknown furniture kind {kind!r}")


def _place(local: list[tuple], w: float, d: float, side: str, along: float, gap: float, room: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """World boxes and footprint of a piece standing ``gap`` metres off wall ``side`` of ``room``,
    ``along`` metres from the room's lower corner along that wall."""
    x0, y0, x1, y1 = room
    out = []
    for bx0, by0, bz0, bx1, by1, bz1 in local:
        if side == "S":
            b = (x0 + along + bx0, y0 + gap + by0, x0 + along + bx1, y0 + gap + by1)
        elif side == "N":
            b = (x0 + along + bx0, y1 - gap - by1, x0 + along + bx1, y1 - gap - by0)
        elif side == "W":
            b = (x0 + gap + by0, y0 + along + bx0, x0 + gap + by1, y0 + along + bx1)
        else:  # "E"
            b = (x1 - gap - by1, y0 + along + bx0, x1 - gap - by0, y0 + along + bx1)
        out.append((b[0], b[1], bz0, b[2], b[3], bz1))
    boxes = np.array(out, np.float64)
    foot = np.array([boxes[:, 0].min(), boxes[:, 1].min(), boxes[:, 3].max(), boxes[:, 4].max()])
    return boxes, foot


def make_scene(*, seed: int = 0, rooms_x: int = 2, rooms_y: int = 2, room_size_x: float = 4.5,
               room_size_y: float = 4.0, wall_height: float = 2.6, door_width: float = 0.9,
               door_height: float = 2.0, frames: int = 90, camera_height: float = 1.3,
               camera_pitch_deg: float = 12.0, clearance: float = 0.55) -> Scene:
    """Generate the building, its furniture and the camera loop (deterministic for a ``seed``).

    Parameters
    ----------
    seed : int
        Seed of the furniture kinds, sizes and places, and of the doorways' places along their walls.
    rooms_x, rooms_y : int
        Rooms along x and y (1–3 each).
    room_size_x, room_size_y : float
        Wall-centre to wall-centre size of a room, metres (snapped to 5 cm).
    wall_height, door_width, door_height : float
        Metres.
    frames : int
        Camera poses on the loop, evenly spaced by arc length.
    camera_height : float
        Height of the camera centre above the floor, metres.
    camera_pitch_deg : float
        How far the camera looks below the horizon, degrees.
    clearance : float
        Furniture keeps at least this distance from the camera path, metres.

    Returns
    -------
    Scene
    """
    if not (1 <= rooms_x <= 3 and 1 <= rooms_y <= 3):
        raise ValueError(f"rooms_x and rooms_y must be 1..3 (got {rooms_x}, {rooms_y})")
    if frames < 1:
        raise ValueError(f"frames must be >= 1 (got {frames})")
    if not door_height < wall_height:
        raise ValueError(f"door_height ({door_height}) must be < wall_height ({wall_height})")
    rng = np.random.default_rng(seed)
    sx, sy, t = snap(room_size_x), snap(room_size_y), WALL_THICKNESS
    dw = snap(door_width)
    if min(sx, sy) < 2.5:
        raise ValueError(f"rooms must be at least 2.5 m across (got {sx} x {sy} m)")
    xs = OFFSET + sx * np.arange(rooms_x + 1)  # wall centre lines
    ys = OFFSET + sy * np.arange(rooms_y + 1)
    h = wall_height
    boxes: list[tuple] = []
    labels: list[str] = []

    def add(box, label):
        boxes.append(tuple(float(v) for v in box))
        labels.append(label)

    foot = np.array([xs[0] - t / 2, ys[0] - t / 2, xs[-1] + t / 2, ys[-1] + t / 2])
    add((foot[0], foot[1], -SLAB, foot[2], foot[3], 0.0), "floor")
    add((foot[0], foot[1], h, foot[2], foot[3], h + SLAB), "ceiling")
    rooms = np.array([[xs[i] + t / 2, ys[j] + t / 2, xs[i + 1] - t / 2, ys[j + 1] - t / 2]
                      for j in range(rooms_y) for i in range(rooms_x)])

    def room_index(i, j):
        return j * rooms_x + i

    order, ring = _room_order(rooms_x, rooms_y)
    links = list(zip(order, order[1:] + (order[:1] if ring else []), strict=False))
    door_of: dict[frozenset, np.ndarray] = {}
    # walls: vertical lines x = xs[k] for each row j, horizontal lines y = ys[k] for each column i
    for k in range(rooms_x + 1):
        for j in range(rooms_y):
            lo, hi = ys[j] - t / 2, ys[j + 1] + t / 2
            pair = frozenset({(k - 1, j), (k, j)})
            if 0 < k < rooms_x and any(frozenset(link) == pair for link in links):
                centre = snap(0.5 * (ys[j] + ys[j + 1]) - OFFSET + rng.uniform(-0.2, 0.2) * (sy - t)) + OFFSET
                d_lo, d_hi = centre - dw / 2, centre + dw / 2
                door_of[pair] = np.array([xs[k] - t / 2, d_lo, xs[k] + t / 2, d_hi])
                add((xs[k] - t / 2, lo, 0.0, xs[k] + t / 2, d_lo, h), "wall")
                add((xs[k] - t / 2, d_hi, 0.0, xs[k] + t / 2, hi, h), "wall")
                add((xs[k] - t / 2, d_lo, door_height, xs[k] + t / 2, d_hi, h), "lintel")
            else:
                add((xs[k] - t / 2, lo, 0.0, xs[k] + t / 2, hi, h), "wall")
    for k in range(rooms_y + 1):
        for i in range(rooms_x):
            lo, hi = xs[i] - t / 2, xs[i + 1] + t / 2
            pair = frozenset({(i, k - 1), (i, k)})
            if 0 < k < rooms_y and any(frozenset(link) == pair for link in links):
                centre = snap(0.5 * (xs[i] + xs[i + 1]) - OFFSET + rng.uniform(-0.2, 0.2) * (sx - t)) + OFFSET
                d_lo, d_hi = centre - dw / 2, centre + dw / 2
                door_of[pair] = np.array([d_lo, ys[k] - t / 2, d_hi, ys[k] + t / 2])
                add((lo, ys[k] - t / 2, 0.0, d_lo, ys[k] + t / 2, h), "wall")
                add((d_hi, ys[k] - t / 2, 0.0, hi, ys[k] + t / 2, h), "wall")
                add((d_lo, ys[k] - t / 2, door_height, d_hi, ys[k] + t / 2, h), "lintel")
            else:
                add((lo, ys[k] - t / 2, 0.0, hi, ys[k] + t / 2, h), "wall")
    doors = np.array(list(door_of.values())) if door_of else np.zeros((0, 4))

    # -- the loop: room centres and the doorways between them (0.6 m before and after each doorway)
    def centre(room):
        r = rooms[room_index(*room)]
        return np.array([(r[0] + r[2]) / 2, (r[1] + r[3]) / 2])

    def door_points(a, b, lane=0.0):
        door = door_of[frozenset({a, b})]
        mid = np.array([(door[0] + door[2]) / 2, (door[1] + door[3]) / 2])
        normal = np.array([b[0] - a[0], b[1] - a[1]], np.float64)
        side = np.array([-normal[1], normal[0]])
        mid = mid + lane * side
        return [mid - 0.6 * normal, mid, mid + 0.6 * normal]

    way: list[np.ndarray] = []
    if len(order) == 1:
        r = rooms[0]
        c = centre(order[0])
        ax, ay = 0.15 * (r[2] - r[0]), 0.15 * (r[3] - r[1])  # a small oval: room for furniture at the walls
        angle = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        way = list(np.stack([c[0] + ax * np.cos(angle), c[1] + ay * np.sin(angle)], axis=1))
    elif ring:
        middle = 0.5 * (foot[:2] + foot[2:])
        for a, b in links:
            r = rooms[room_index(*a)]
            c = centre(a)
            outward = np.sign(c - middle) * 0.22 * np.array([r[2] - r[0], r[3] - r[1]])
            way.append(c + outward)  # deeper into the room than its centre: the loop sees more of it
            way.extend(door_points(a, b))
    else:  # a row of rooms: out along one lane, back along the other
        axis = np.array([1.0, 0.0]) if rooms_y == 1 else np.array([0.0, 1.0])
        side = np.array([-axis[1], axis[0]])
        lane = 0.22 * (sy if rooms_y == 1 else sx)
        for a, b in links:
            way.append(centre(a) - lane * side)
            way.extend(door_points(a, b, lane=-0.15))
        way.append(centre(order[-1]) - lane * side + 0.25 * lane * axis)
        way.append(centre(order[-1]) + lane * side + 0.25 * lane * axis)
        for a, b in reversed(links):
            way.append(centre(b) + lane * side)
            way.extend(door_points(b, a, lane=-0.15))  # b → a: its own left lane is our right one
        way.append(centre(order[0]) + lane * side - 0.25 * lane * axis)
        way.append(centre(order[0]) - lane * side - 0.25 * lane * axis)
    smooth = _chaikin(np.array(way), 4)
    xy, direction, length = _resample_closed(smooth, frames)
    dense, _, _ = _resample_closed(smooth, max(64, int(length / 0.05)))
    heading = np.arctan2(direction[:, 1], direction[:, 0])
    positions = np.column_stack([xy, np.full(frames, camera_height)])
    rotations = camera_rotations(heading, math.radians(camera_pitch_deg))
    times = np.round(np.arange(frames) * (length / frames) / 0.5, 6)

    # -- furniture: against the walls, clear of the path and the doorways
    approach = [np.array([d[0] - 0.8, d[1] - 0.8, d[2] + 0.8, d[3] + 0.8]) for d in doors]
    furniture_rooms = list(range(len(rooms)))
    wanted: list[tuple[int, str]] = [(0, "table"), (1 % len(rooms), "shelf")]
    extra_kinds = ["cabinet", "sofa", "crate", "radiator", "crate", "shelf", "table", "cabinet"]
    deck = [str(k) for k in rng.permutation(extra_kinds)]  # every kind appears somewhere in a big enough building
    for k, room in enumerate(furniture_rooms):
        for j in range(2):
            wanted.append((room, deck[(2 * k + j) % len(deck)]))
    piece_kind: list[str] = []
    piece_room: list[int] = []
    piece_of_box = [-1] * len(boxes)
    placed: list[np.ndarray] = []
    for room, kind in wanted:
        r = rooms[room]
        required = len(piece_kind) < 2  # the table of room 0 and the shelf of room 1
        for _attempt in range(200):
            local, part_labels, w, d = _piece_boxes(kind, rng)
            side = str(rng.choice(["S", "N", "W", "E"]))
            wall_len = (r[2] - r[0]) if side in ("S", "N") else (r[3] - r[1])
            if w + 0.2 > wall_len:
                continue
            along = snap(rng.uniform(0.1, wall_len - w - 0.1))
            gap = 0.0 if kind in ("shelf", "radiator", "sofa", "cabinet") else snap(rng.uniform(0.05, 0.4))
            wboxes, fp = _place(local, w, d, side, along, gap, r)
            if _rect_distance(dense, fp).min() < clearance:
                continue
            if any(_overlap(fp, a) for a in approach):
                continue
            if any(_overlap(fp, p, 0.15) for p in placed):
                continue
            placed.append(fp)
            piece_kind.append(kind)
            piece_room.append(room)
            for b, lab in zip(wboxes, part_labels, strict=True):
                add(b, lab)
                piece_of_box.append(len(piece_kind) - 1)
            break
        else:
            if required:
                raise ValueError(f"room {room} ({r[2] - r[0]:.2f} x {r[3] - r[1]:.2f} m) has no place for the "
                                 f"{kind} clear of the camera path; make the rooms larger")
    # sockets: small plates on the walls at 0.3 m, texture for the feature points
    for room in furniture_rooms:
        r = rooms[room]
        for _ in range(int(rng.integers(2, 5))):
            side = str(rng.choice(["S", "N", "W", "E"]))
            wall_len = (r[2] - r[0]) if side in ("S", "N") else (r[3] - r[1])
            along = snap(rng.uniform(0.2, wall_len - 0.3))
            sock = [(0.0, 0.0, 0.26, 0.1, 0.02, 0.34)]
            wboxes, fp = _place(sock, 0.1, 0.02, side, along, 0.0, r)
            if any(_overlap(fp, p, 0.05) for p in placed) or any(_overlap(fp, a) for a in approach):
                continue
            add(wboxes[0], "socket")
            piece_kind.append("socket")
            piece_room.append(room)
            piece_of_box.append(len(piece_kind) - 1)
    return Scene(np.array(boxes), tuple(labels), np.array(piece_of_box, np.int64), tuple(piece_kind),
                 np.array(piece_room, np.int64), rooms, doors, foot, dense, positions, rotations,
                 times.astype(np.float64), float(h), int(seed))


def scene_mesh_arrays(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8B, 3) and triangles (12B, 3) of the boxes; triangle ``k`` belongs to box ``k // 12``."""
    boxes = np.asarray(boxes, np.float64)
    k = np.arange(8)
    bits = np.stack([k & 1, (k >> 2) & 1, (k >> 1) & 1], axis=1)  # x, y, z bits of each corner
    lo, hi = boxes[:, None, :3], boxes[:, None, 3:]
    vertices = np.where(bits[None].astype(bool), hi, lo).reshape(-1, 3)
    triangles = (_BOX_TRIANGLES[None] + 8 * np.arange(len(boxes))[:, None, None]).reshape(-1, 3)
    return vertices, triangles.astype(np.int32)


def scene_mesh(scene: Scene):
    """The scene as an Open3D (legacy) triangle mesh with vertex normals computed."""
    import open3d as o3d

    vertices, triangles = scene_mesh_arrays(scene.boxes)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles))
    mesh.compute_triangle_normals()
    return mesh


def raycasting_scene(scene: Scene):
    """An Open3D ``RaycastingScene`` of the scene (one geometry; primitive ``k`` is box ``k // 12``)."""
    import open3d as o3d

    vertices, triangles = scene_mesh_arrays(scene.boxes)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32)))
    return rc


def _cast(rc, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import open3d as o3d

    rays = np.hstack([origins, directions]).astype(np.float32)
    ans = rc.cast_rays(o3d.core.Tensor(rays))
    return ans["t_hit"].numpy(), ans["primitive_ids"].numpy(), ans["primitive_normals"].numpy()


# -- sensors -------------------------------------------------------------------------------------------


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


@dataclass
class _Observed:
    """Cells of the ground-truth grid the depth camera saw (see the module docs)."""

    geometry: GridGeometry
    band: tuple[float, float]
    mask: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.mask = np.zeros(self.geometry.shape, bool)

    def add(self, points: np.ndarray, on_floor: np.ndarray) -> None:
        z = points[:, 2]
        use = on_floor | ((z >= self.band[0]) & (z <= self.band[1]))
        cells = self.geometry.cell_of(points[use, :2])
        cells = cells[self.geometry.inside(cells)]
        self.mask[cells[:, 1], cells[:, 0]] = True


def render_depth(scene: Scene, rc=None, *, camera: DepthCamera = DepthCamera(), noise: float = 1.0,
                 missing_fraction: float = 0.01, max_incidence_deg: float = 85.0, seed: int = 0,
                 observed: _Observed | None = None) -> tuple[np.ndarray, dict]:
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
    t_hit, _, _ = _cast(rc, np.repeat(sensor, beams, axis=0), dirs)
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
    point too. Returns the points (N, 3) and the box each lies on (N,).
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

    Returns
    -------
    obs_frame, obs_point : (E,) int32
        Sorted by frame.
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
    t_hit, _, _ = _cast(rc, positions[frame_a], np.concatenate(dirs))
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
        source = rng.choice(n_true, size=n_out, replace=n_out > n_true)
        first = np.full(n_true, -1)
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
    obs_frame, obs_point = sort_observations(obs_frame, obs_point)
    cloud = PointMap(scene.times[keyframes].copy(), positions.copy(), rotations.copy(), points,
                     np.full(len(points), OBSTACLE, np.uint8), obs_frame, obs_point, up="+z", units="m")
    return cloud, {"keyframes": int(len(keyframes)), "map_points": int(len(points)), "outliers": n_out,
                   "observations": int(len(obs_frame))}


# -- ground truth ----------------------------------------------------------------------------------------


def scene_geometry(scene: Scene, *, resolution: float = 0.05, padding: float = 0.5) -> GridGeometry:
    """The ground-truth grid: the building's outer bounds plus ``padding`` (metres), snapped to whole
    cells of ``resolution`` (so any grid of that resolution with a whole-cell origin shares its lattice)."""
    f = scene.footprint
    return auto_geometry(np.array([[f[0], f[1]], [f[2], f[3]]]), resolution, padding)


def _cell_span(lo: float, hi: float, origin: float, resolution: float, n: int) -> tuple[int, int]:
    """Cells ``[a, b)`` that the interval ``[lo, hi]`` overlaps with a positive length."""
    a = math.floor((lo - origin) / resolution + 1e-6)
    b = math.ceil((hi - origin) / resolution - 1e-6)
    return max(a, 0), min(b, n)


def ground_truth_cells(scene: Scene, geometry: GridGeometry, *, min_obstacle_height: float,
                       max_obstacle_height: float) -> np.ndarray:
    """The exact occupancy of the scene for a robot's height band, rasterised on ``geometry``.

    A cell is :data:`OCCUPIED` when the footprint of a solid box whose height range ``[z0, z1]`` meets
    ``[min_obstacle_height, max_obstacle_height]`` (metres, closed intervals; the floor slab never
    counts) overlaps the cell with a positive area; :data:`FREE` when it overlaps the building's
    footprint otherwise; :data:`UNKNOWN` outside the building.

    Returns
    -------
    (H, W) int8
    """
    if not min_obstacle_height < max_obstacle_height:
        raise ValueError(f"min_obstacle_height ({min_obstacle_height}) must be < max_obstacle_height "
                         f"({max_obstacle_height})")
    g = geometry
    cells = np.full(g.shape, UNKNOWN, np.int8)
    f = scene.footprint
    x0, x1 = _cell_span(f[0], f[2], g.origin_x, g.resolution, g.width)
    y0, y1 = _cell_span(f[1], f[3], g.origin_y, g.resolution, g.height)
    cells[y0:y1, x0:x1] = FREE
    for box, label in zip(scene.boxes, scene.labels, strict=True):
        if label == "floor" or box[5] < min_obstacle_height or box[2] > max_obstacle_height:
            continue
        x0, x1 = _cell_span(box[0], box[3], g.origin_x, g.resolution, g.width)
        y0, y1 = _cell_span(box[1], box[4], g.origin_y, g.resolution, g.height)
        cells[y0:y1, x0:x1] = OCCUPIED
    return cells


def ternary_of(cells: np.ndarray, geometry: GridGeometry, frame_xy: np.ndarray) -> TernaryGrid:
    """A TernaryGrid of ground-truth ``cells`` (p_free 1 / 0 / NaN)."""
    p_free = np.where(cells == FREE, 1.0, np.where(cells == OCCUPIED, 0.0, np.nan)).astype(np.float32)
    return TernaryGrid(geometry, cells, p_free, np.asarray(frame_xy, np.float64))


# -- everything at once ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Generated:
    """What :func:`generate` makes."""

    scene: Scene
    cloud: PointMap | None
    depth: DepthFrames | None
    scans: LaserScans | None
    truth: TernaryGrid  #: the exact ground truth over the whole building
    observed: np.ndarray  #: (H, W) bool, cells the depth camera saw (all False without depth)
    report: dict


def generate(*, seed: int = 0, rooms_x: int = 2, rooms_y: int = 2, room_size_x: float = 4.5,
             room_size_y: float = 4.0, wall_height: float = 2.6, door_width: float = 0.9,
             door_height: float = 2.0, frames: int = 90, keyframes: int = 45, camera_height: float = 1.3,
             camera_pitch_deg: float = 12.0, camera: DepthCamera = DepthCamera(), depth_noise: float = 1.0,
             missing_fraction: float = 0.01, max_incidence_deg: float = 85.0, laser_height: float = 0.3,
             laser_beams: int = 360, laser_fov_deg: float = 360.0, laser_range_min: float = 0.1,
             laser_range_max: float = 8.0, laser_noise: float = 0.01, feature_spacing: float = 0.15,
             feature_noise: float = 0.01, outlier_fraction: float = 0.02, feature_max_range: float = 6.0,
             min_observations: int = 2, resolution: float = 0.05, padding: float = 0.5,
             min_obstacle_height: float = 0.1, max_obstacle_height: float = 0.6, make_depth: bool = True,
             make_scans: bool = True, make_cloud: bool = True) -> Generated:
    """Generate the scene and the sensor data asked for, and its exact ground truth (see the module docs;
    parameters as :class:`SyntheticParams`, metres and degrees)."""
    timings = {}
    start = time.perf_counter()
    scene = make_scene(seed=seed, rooms_x=rooms_x, rooms_y=rooms_y, room_size_x=room_size_x,
                       room_size_y=room_size_y, wall_height=wall_height, door_width=door_width,
                       door_height=door_height, frames=frames, camera_height=camera_height,
                       camera_pitch_deg=camera_pitch_deg)
    rc = raycasting_scene(scene)
    geometry = scene_geometry(scene, resolution=resolution, padding=padding)
    cells = ground_truth_cells(scene, geometry, min_obstacle_height=min_obstacle_height,
                               max_obstacle_height=max_obstacle_height)
    truth = ternary_of(cells, geometry, scene.positions[:, :2])
    report: dict = {"rooms": len(scene.rooms), "boxes": len(scene.boxes), "frames": frames}
    timings["scene"] = time.perf_counter() - start
    depth = scans = cloud = None
    observed = _Observed(geometry, (min_obstacle_height, max_obstacle_height))
    if make_depth:
        t0 = time.perf_counter()
        images, rep = render_depth(scene, rc, camera=camera, noise=depth_noise, missing_fraction=missing_fraction,
                                   max_incidence_deg=max_incidence_deg, seed=seed, observed=observed)
        depth = DepthFrames(scene.times.copy(), scene.positions.copy(), scene.rotations.copy(), images, 1000.0,
                            camera.fx, camera.fy, camera.cx, camera.cy)
        report.update(rep)
        timings["depth"] = time.perf_counter() - t0
    if make_scans:
        t0 = time.perf_counter()
        scans, rep = cast_laser_scans(scene, rc, height=laser_height, beams=laser_beams, fov_deg=laser_fov_deg,
                                      range_min=laser_range_min, range_max=laser_range_max, noise=laser_noise,
                                      seed=seed)
        report.update(rep)
        timings["scans"] = time.perf_counter() - t0
    if make_cloud:
        t0 = time.perf_counter()
        kf = np.unique(np.linspace(0, frames, min(keyframes, frames), endpoint=False).astype(np.int64))
        cloud, rep = feature_map(scene, rc, kf, spacing=feature_spacing, noise=feature_noise,
                                 outlier_fraction=outlier_fraction, max_range=feature_max_range,
                                 min_observations=min_observations, camera=camera, seed=seed)
        report.update(rep)
        timings["cloud"] = time.perf_counter() - t0
    mask = observed.mask & (cells != UNKNOWN)
    g = geometry
    report.update({"grid": f"{g.width}x{g.height}", "origin": f"{g.origin_x:.3f},{g.origin_y:.3f}",
                   "truth_occupied": int((cells == OCCUPIED).sum()), "truth_free": int((cells == FREE).sum()),
                   "observed_cells": int(mask.sum())})
    report.update({f"{k}_s": round(v, 3) for k, v in timings.items()})
    return Generated(scene, cloud, depth, scans, truth, mask, report)


# -- the stage -------------------------------------------------------------------------------------------


class SyntheticParams(StageParams):
    seed: int = param(0, ge=0, description="seed of the furniture, doorways, noise and outliers (deterministic)")
    rooms_x: int = param(2, ge=1, le=3, description="rooms along x")
    rooms_y: int = param(2, ge=1, le=3, description="rooms along y")
    room_size_x: float = param(4.5, unit="m", ge=2.5, le=20, description="room size along x (wall centres)")
    room_size_y: float = param(4.0, unit="m", ge=2.5, le=20, description="room size along y (wall centres)")
    wall_height: float = param(2.6, unit="m", ge=2.0, le=5, description="height of the walls and the ceiling")
    door_width: float = param(0.9, unit="m", ge=0.6, le=2.0, description="doorway width")
    door_height: float = param(2.0, unit="m", ge=1.5, le=4.5, description="doorway height (a lintel above)")
    frames: int = param(90, ge=4, le=2000, description="depth frames and laser scans along the loop")
    keyframes: int = param(45, ge=2, le=2000, description="keyframes of the sparse map (evenly among the frames)")
    camera_height: float = param(1.3, unit="m", ge=0.3, le=2.0, description="camera centre above the floor")
    camera_pitch_deg: float = param(12.0, unit="deg", ge=-30, le=60, description="camera looks this far down")
    width: int = param(640, unit="px", ge=16, le=4096, description="depth image width")
    height: int = param(480, unit="px", ge=16, le=4096, description="depth image height")
    fx: float = param(525.0, unit="px", gt=0, description="focal length x")
    fy: float = param(525.0, unit="px", gt=0, description="focal length y")
    cx: float = param(319.5, unit="px", description="principal point x")
    cy: float = param(239.5, unit="px", description="principal point y")
    depth_min: float = param(0.4, unit="m", ge=0, description="nearest valid depth")
    depth_max: float = param(6.0, unit="m", gt=0, description="farthest valid depth (farther: no return, 0)")
    depth_noise: float = param(1.0, ge=0, le=10, description="scale of the axial noise 0.0012 + 0.0019 (z-0.4)^2 m "
                                                            "(0: exact, still in whole mm)")
    missing_fraction: float = param(0.01, ge=0, le=0.9, description="share of pixels (random) with no return")
    max_incidence_deg: float = param(85.0, unit="deg", gt=0, le=90,
                                     description="surfaces seen more obliquely return nothing")
    laser_height: float = param(0.3, unit="m", gt=0, description="height of the level laser")
    laser_beams: int = param(360, ge=2, le=100000, description="beams per scan")
    laser_fov_deg: float = param(360.0, unit="deg", gt=0, le=360, description="laser field of view")
    laser_range_min: float = param(0.1, unit="m", ge=0, description="nearer returns are invalid (NaN)")
    laser_range_max: float = param(8.0, unit="m", gt=0, description="nothing within: no return (+inf)")
    laser_noise: float = param(0.01, unit="m", ge=0, description="std-dev of the range noise")
    feature_spacing: float = param(0.15, unit="m", gt=0.005, description="feature points along each edge")
    feature_noise: float = param(0.01, unit="m", ge=0, description="std-dev of the map points' position noise")
    outlier_fraction: float = param(0.02, ge=0, le=1, description="badly triangulated extra points, per point")
    feature_max_range: float = param(6.0, unit="m", gt=0.3, description="farthest point a keyframe observes")
    min_observations: int = param(2, ge=1, le=1000, description="points seen by fewer keyframes are dropped")
    resolution: float = param(0.05, unit="m/cell", gt=0.005, le=1.0, description="ground-truth cell size")
    padding: float = param(0.5, unit="m", ge=0, description="ground-truth grid margin around the building")
    min_obstacle_height: float = param(0.1, unit="m", ge=0, description="robot band: lowest obstacle height")
    max_obstacle_height: float = param(0.6, unit="m", gt=0, description="robot band: highest obstacle height")
    reference_area: Literal["observed", "building"] = param(
        "observed", description="ground truth known where the depth camera saw (observed) or everywhere in the "
                                "building")
    make_depth: bool = param(True, description="render depth frames (else an empty depth artifact)")
    make_scans: bool = param(True, description="cast laser scans (else no scans)")
    make_cloud: bool = param(True, description="make the sparse feature map (else an empty cloud)")

    @model_validator(mode="after")
    def _check(self) -> SyntheticParams:
        if self.door_height >= self.wall_height:
            raise ValueError(f"'door_height' ({self.door_height}) must be < 'wall_height' ({self.wall_height})")
        if self.keyframes > self.frames:
            raise ValueError(f"'keyframes' ({self.keyframes}) must be <= 'frames' ({self.frames})")
        if self.depth_min >= self.depth_max:
            raise ValueError(f"'depth_min' ({self.depth_min}) must be < 'depth_max' ({self.depth_max})")
        if self.laser_range_min >= self.laser_range_max:
            raise ValueError(f"'laser_range_min' ({self.laser_range_min}) must be < 'laser_range_max' "
                             f"({self.laser_range_max})")
        if self.min_obstacle_height >= self.max_obstacle_height:
            raise ValueError(f"'min_obstacle_height' ({self.min_obstacle_height}) must be < "
                             f"'max_obstacle_height' ({self.max_obstacle_height})")
        if self.camera_height >= self.wall_height:
            raise ValueError(f"'camera_height' ({self.camera_height}) must be < 'wall_height' ({self.wall_height})")
        if self.reference_area == "observed" and not self.make_depth:
            raise ValueError("reference_area 'observed' needs the depth frames (make_depth: true), or use "
                             "'building'")
        if self.door_width > min(self.room_size_x, self.room_size_y) - 1.0:
            raise ValueError(f"'door_width' ({self.door_width}) leaves no wall beside the doorway in a "
                             f"{self.room_size_x} x {self.room_size_y} m room")
        return self


@stage("load.synthetic", version=1, params=SyntheticParams, outputs=("cloud", "depth", "scans", "reference"),
       description="Procedural building (Open3D mesh): Kinect-like depth, laser scans, sparse edge features "
                   "and the exact ground-truth grid")
def run_synthetic(inputs: dict, params: SyntheticParams) -> dict:
    camera = DepthCamera(params.width, params.height, params.fx, params.fy, params.cx, params.cy,
                         params.depth_min, params.depth_max)
    kwargs = params.model_dump()
    for key in ("width", "height", "fx", "fy", "cx", "cy", "depth_min", "depth_max", "reference_area"):
        kwargs.pop(key)
    try:
        out = generate(camera=camera, **kwargs)
    except ValueError as exc:
        raise StageError("load.synthetic", str(exc)) from None
    scene = out.scene
    n = len(scene.times)
    cloud = out.cloud
    if cloud is None:
        cloud = PointMap(scene.times.copy(), scene.positions.copy(), scene.rotations.copy(), np.zeros((0, 3)),
                         np.zeros(0, np.uint8), np.zeros(0, np.int32), np.zeros(0, np.int32))
    depth = out.depth
    if depth is None:
        depth = DepthFrames(scene.times.copy(), scene.positions.copy(), scene.rotations.copy(),
                            np.zeros((n, 0, 0), np.uint16), 1000.0, camera.fx, camera.fy, camera.cx, camera.cy)
    scans = out.scans
    if scans is None:
        scans = LaserScans(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, params.laser_beams),
                           np.float32), -math.pi, 2 * math.pi / params.laser_beams, params.laser_range_min,
                           params.laser_range_max)
    truth = out.truth
    if params.reference_area == "observed":
        cells = np.where(out.observed, truth.cells, UNKNOWN).astype(np.int8)
        truth = ternary_of(cells, truth.geometry, truth.frame_xy)
    return {"cloud": cloud, "depth": depth, "scans": scans, "reference": truth, "report": out.report}

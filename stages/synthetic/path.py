"""The camera loop of the procedural building: through the rooms and their doorways.

A ring of rooms is visited in turn, deeper into each room than its centre; a row of rooms out along one
lane and back along the other; a single room on a small oval. The waypoints are smoothed (Chaikin) and
sampled evenly by arc length; each camera looks at the path 0.5 m ahead, ``camera_pitch_deg`` down.
"""

from __future__ import annotations

import math

import numpy as np

from .layout import RoomLayout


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
    """Camera→map rotations of level cameras turned by ``heading`` and tilted down by ``pitch``.

    Parameters
    ----------
    heading : (F,) float
        Radians about +z.
    pitch : float
        Radians below the horizon.

    Returns
    -------
    (F, 3, 3) float64
        Columns: camera x right, y down, z forward, in the map.

    Examples
    --------
    Heading +y (90°), 30° down: x right is map +x, z forward is (0, cos 30°, −sin 30°):

    >>> rotation = camera_rotations(np.array([np.pi / 2]), np.radians(30.0))[0]
    >>> (rotation.round(4) + 0.0).tolist()
    [[1.0, 0.0, 0.0], [0.0, -0.5, 0.866], [0.0, -0.866, -0.5]]
    """
    c, s = np.cos(heading), np.sin(heading)
    forward = np.stack([c * math.cos(pitch), s * math.cos(pitch), np.full_like(c, -math.sin(pitch))], axis=1)
    right = np.stack([s, -c, np.zeros_like(c)], axis=1)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=2)


def _door_points(door_of: dict, a: tuple, b: tuple, lane: float = 0.0) -> list[np.ndarray]:
    """Waypoints 0.6 m before, in and 0.6 m after the doorway from room ``a`` to room ``b``."""
    door = door_of[frozenset({a, b})]
    mid = np.array([(door[0] + door[2]) / 2, (door[1] + door[3]) / 2])
    normal = np.array([b[0] - a[0], b[1] - a[1]], np.float64)
    side = np.array([-normal[1], normal[0]])
    mid = mid + lane * side
    return [mid - 0.6 * normal, mid, mid + 0.6 * normal]


def _oval_waypoints(layout: RoomLayout, order: list) -> list[np.ndarray]:
    r = layout.rooms[0]
    c = layout.centre(order[0])
    ax, ay = 0.15 * (r[2] - r[0]), 0.15 * (r[3] - r[1])  # a small oval: room for furniture at the walls
    angle = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    return list(np.stack([c[0] + ax * np.cos(angle), c[1] + ay * np.sin(angle)], axis=1))


def _ring_waypoints(layout: RoomLayout, links: list, door_of: dict) -> list[np.ndarray]:
    way: list[np.ndarray] = []
    middle = 0.5 * (layout.foot[:2] + layout.foot[2:])
    for a, b in links:
        r = layout.rooms[layout.room_index(*a)]
        c = layout.centre(a)
        outward = np.sign(c - middle) * 0.22 * np.array([r[2] - r[0], r[3] - r[1]])
        way.append(c + outward)  # deeper into the room than its centre: the loop sees more of it
        way.extend(_door_points(door_of, a, b))
    return way


def _row_waypoints(layout: RoomLayout, order: list, links: list, door_of: dict) -> list[np.ndarray]:
    """A row of rooms: out along one lane, back along the other."""
    way: list[np.ndarray] = []
    axis = np.array([1.0, 0.0]) if layout.rooms_y == 1 else np.array([0.0, 1.0])
    side = np.array([-axis[1], axis[0]])
    lane = 0.22 * (layout.sy if layout.rooms_y == 1 else layout.sx)
    for a, b in links:
        way.append(layout.centre(a) - lane * side)
        way.extend(_door_points(door_of, a, b, lane=-0.15))
    way.append(layout.centre(order[-1]) - lane * side + 0.25 * lane * axis)
    way.append(layout.centre(order[-1]) + lane * side + 0.25 * lane * axis)
    for a, b in reversed(links):
        way.append(layout.centre(b) + lane * side)
        way.extend(_door_points(door_of, b, a, lane=-0.15))  # b → a: its own left lane is our right one
    way.append(layout.centre(order[0]) + lane * side - 0.25 * lane * axis)
    way.append(layout.centre(order[0]) - lane * side - 0.25 * lane * axis)
    return way


def _waypoints(layout: RoomLayout, order: list, ring: bool, links: list, door_of: dict) -> list[np.ndarray]:
    """The loop's corners: room centres and the doorways between them (0.6 m before and after each)."""
    if len(order) == 1:
        return _oval_waypoints(layout, order)
    if ring:
        return _ring_waypoints(layout, links, door_of)
    return _row_waypoints(layout, order, links, door_of)


def camera_loop(layout: RoomLayout, order: list[tuple[int, int]], ring: bool, links: list, door_of: dict, *,
                frames: int, camera_height: float, camera_pitch_deg: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The camera loop through the rooms and their doorways, smoothed (Chaikin) and sampled evenly.

    Parameters
    ----------
    layout : RoomLayout
    order, ring
        :func:`~stages.synthetic.layout.room_order`.
    links : list of (room, room)
        Consecutive rooms of the loop (a doorway joins each pair).
    door_of : dict
        Doorway footprint ``x0 y0 x1 y1`` (metres) by ``frozenset`` of its two rooms.
    frames : int
        Camera poses, evenly spaced by arc length.
    camera_height : float
        Metres above the floor.
    camera_pitch_deg : float
        Degrees below the horizon.

    Returns
    -------
    path : (P, 2) float64
        The loop sampled every ~5 cm, metres.
    positions : (F, 3) float64
        Camera centres, metres.
    rotations : (F, 3, 3) float64
        Camera→map, looking along the path.
    times : (F,) float64
        Seconds, at 0.5 m/s.

    Examples
    --------
    The oval of a single 4 × 4 m room: 4 cameras 1.3 m up, as far apart along the loop as in time
    (0.5 m/s), all in the room:

    >>> from .layout import room_layout, room_order
    >>> layout, (order, ring) = room_layout(1, 1, 4.0, 4.0), room_order(1, 1)
    >>> path, positions, rotations, times = camera_loop(layout, order, ring, [], {}, frames=4, camera_height=1.3,
    ...                                                 camera_pitch_deg=10.0)
    >>> times.tolist(), positions[:, 2].tolist(), bool((np.abs(positions[:, :2] - 2.025) < 1.0).all())
    ([0.0, 1.80279, 3.60558, 5.40837], [1.3, 1.3, 1.3, 1.3], True)
    """
    way = _waypoints(layout, order, ring, links, door_of)
    smooth = _chaikin(np.array(way), 4)
    xy, direction, length = _resample_closed(smooth, frames)
    dense, _, _ = _resample_closed(smooth, max(64, int(length / 0.05)))
    heading = np.arctan2(direction[:, 1], direction[:, 0])
    positions = np.column_stack([xy, np.full(frames, camera_height)])
    rotations = camera_rotations(heading, math.radians(camera_pitch_deg))
    times = np.round(np.arange(frames) * (length / frames) / 0.5, 6)
    return dense, positions, rotations, times

"""The procedural building's lattice and its grid of rooms.

Every face of the building lies on the 5 cm :data:`LATTICE` shifted by :data:`OFFSET` (2.5 cm), so
that for ground-truth cells of 5 cm (or any multiple) no face lies on a cell border, where the cell a
surface belongs to would be a matter of rounding. The rooms lie on a ``rooms_x × rooms_y`` grid of wall
centre lines; the camera loop visits them in :func:`room_order`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LATTICE = 0.05  #: m: every face of the scene lies on this lattice ...
OFFSET = 0.025  #: m: ... shifted by this much along x and y
WALL_THICKNESS = 0.1  # m
SLAB = 0.05  # m: thickness of the floor and ceiling slabs


def snap(value: float) -> float:
    """``value`` (metres) rounded to the :data:`LATTICE`.

    Parameters
    ----------
    value : float
        Metres.

    Returns
    -------
    float
        Metres, a multiple of :data:`LATTICE`.

    >>> round(snap(0.93), 6)
    0.95
    """
    return round(value / LATTICE) * LATTICE


@dataclass(frozen=True)
class RoomLayout:
    """The rooms' grid.

    Attributes
    ----------
    rooms_x, rooms_y : int
        Rooms along x and y.
    sx, sy : float
        Wall-centre to wall-centre size of a room, metres.
    xs, ys : (rooms_x + 1,), (rooms_y + 1,) float64
        Wall centre lines, metres.
    rooms : (R, 4) float64
        Interior ``x0 y0 x1 y1`` of room ``j * rooms_x + i``, metres.
    foot : (4,) float64
        The building's outer bounds, metres.
    """

    rooms_x: int
    rooms_y: int
    sx: float
    sy: float
    xs: np.ndarray
    ys: np.ndarray
    rooms: np.ndarray
    foot: np.ndarray

    def room_index(self, i: int, j: int) -> int:
        """Row of room ``(i, j)`` in :attr:`rooms`."""
        return j * self.rooms_x + i

    def centre(self, room: tuple[int, int]) -> np.ndarray:
        """Centre ``(x, y)`` of room ``(i, j)``'s interior, metres."""
        r = self.rooms[self.room_index(*room)]
        return np.array([(r[0] + r[2]) / 2, (r[1] + r[3]) / 2])


def room_layout(rooms_x: int, rooms_y: int, sx: float, sy: float) -> RoomLayout:
    """The grid of ``rooms_x × rooms_y`` rooms of ``sx × sy`` metres (wall centres) on the lattice.

    Parameters
    ----------
    rooms_x, rooms_y : int
    sx, sy : float
        Metres, on the lattice.

    Returns
    -------
    RoomLayout

    Examples
    --------
    Two rooms of 4 × 3 m: wall centres at x = 0.025, 4.025, 8.025; interiors 5 cm inside them:

    >>> layout = room_layout(2, 1, 4.0, 3.0)
    >>> layout.xs.round(3).tolist(), layout.rooms.round(3).tolist()
    ([0.025, 4.025, 8.025], [[0.075, 0.075, 3.975, 2.975], [4.075, 0.075, 7.975, 2.975]])
    """
    t = WALL_THICKNESS
    xs = OFFSET + sx * np.arange(rooms_x + 1)  # wall centre lines
    ys = OFFSET + sy * np.arange(rooms_y + 1)
    foot = np.array([xs[0] - t / 2, ys[0] - t / 2, xs[-1] + t / 2, ys[-1] + t / 2])
    rooms = np.array([[xs[i] + t / 2, ys[j] + t / 2, xs[i + 1] - t / 2, ys[j + 1] - t / 2]
                      for j in range(rooms_y) for i in range(rooms_x)])
    return RoomLayout(rooms_x, rooms_y, sx, sy, xs, ys, rooms, foot)


def room_order(rooms_x: int, rooms_y: int) -> tuple[list[tuple[int, int]], bool]:
    """Rooms in the order the loop visits them, and whether the order is a ring (else out and back).

    Parameters
    ----------
    rooms_x, rooms_y : int

    Returns
    -------
    order : list of (i, j)
    ring : bool

    >>> room_order(2, 2)
    ([(0, 0), (1, 0), (1, 1), (0, 1)], True)
    """
    if rooms_x >= 2 and rooms_y >= 2:
        ring = [(i, 0) for i in range(rooms_x)] + [(rooms_x - 1, j) for j in range(1, rooms_y)]
        ring += [(i, rooms_y - 1) for i in range(rooms_x - 2, -1, -1)] + [(0, j) for j in range(rooms_y - 2, 0, -1)]
        return ring, True
    if rooms_x == 1 and rooms_y == 1:
        return [(0, 0)], False
    chain = [(i, 0) for i in range(rooms_x)] if rooms_y == 1 else [(0, j) for j in range(rooms_y)]
    return chain, False

"""Furniture of the procedural building, placed against the walls with a seeded random generator.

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

Room 0 always holds a table and room 1 (room 0 in a one-room building) always a shelf. Pieces keep
clear of the camera path and of the doorways' approaches, and of each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import snap

SIDES = ["S", "N", "W", "E"]
#: kinds that stand against their wall (the others stand a random gap off it)
_AGAINST_WALL = ("shelf", "radiator", "sofa", "cabinet")
_EXTRA_KINDS = ["cabinet", "sofa", "crate", "radiator", "crate", "shelf", "table", "cabinet"]


@dataclass(frozen=True)
class Piece:
    """A placed piece of furniture: its kind, room, world boxes (N, 6), their labels and its footprint
    ``x0 y0 x1 y1`` (metres).
    """

    kind: str
    room: int
    boxes: np.ndarray
    labels: list[str]
    footprint: np.ndarray


def _rect_distance(points: np.ndarray, rect: np.ndarray) -> np.ndarray:
    """Distance (metres) of 2D ``points`` (N, 2) to the rectangle ``x0 y0 x1 y1`` (0 inside)."""
    dx = np.maximum(np.maximum(rect[0] - points[:, 0], points[:, 0] - rect[2]), 0.0)
    dy = np.maximum(np.maximum(rect[1] - points[:, 1], points[:, 1] - rect[3]), 0.0)
    return np.hypot(dx, dy)


def _overlap(a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
    return bool(a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin)


def _piece_boxes(kind: str, rng: np.random.Generator) -> tuple[list[tuple], list[str], float, float]:
    """Boxes of a furniture piece in its own frame (x along the wall, y away from it, z up), their
    labels, and the footprint (width along the wall, depth). All sizes on the lattice.
    """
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
    ``along`` metres from the room's lower corner along that wall.
    """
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


def _wall_length(room: np.ndarray, side: str) -> float:
    return (room[2] - room[0]) if side in ("S", "N") else (room[3] - room[1])


def door_approaches(doors: np.ndarray) -> list[np.ndarray]:
    """The doorways' footprints grown by 0.8 m: no furniture stands there.

    Parameters
    ----------
    doors : (D, 4) float
        Doorway floor footprints ``x0 y0 x1 y1``, metres.

    Returns
    -------
    list of (4,) float64

    Examples
    --------
    >>> door_approaches(np.array([[1.0, 2.0, 1.9, 2.1]]))[0].round(2).tolist()
    [0.2, 1.2, 2.7, 2.9]
    """
    return [np.array([d[0] - 0.8, d[1] - 0.8, d[2] + 0.8, d[3] + 0.8]) for d in doors]


def _wanted(n_rooms: int, rng: np.random.Generator) -> list[tuple[int, str]]:
    """The pieces to place, ``(room, kind)``: room 0's table, room 1's shelf, then two from a shuffled
    deck in every room (every kind appears somewhere in a big enough building).
    """
    wanted: list[tuple[int, str]] = [(0, "table"), (1 % n_rooms, "shelf")]
    deck = [str(k) for k in rng.permutation(_EXTRA_KINDS)]
    for k, room in enumerate(range(n_rooms)):
        for j in range(2):
            wanted.append((room, deck[(2 * k + j) % len(deck)]))
    return wanted


def _attempt(kind: str, room: int, r: np.ndarray, path: np.ndarray, approach: list, placed: list,
             clearance: float, rng: np.random.Generator) -> Piece | None:
    """One random try at placing ``kind`` in room ``r``: the piece, or None where it does not fit."""
    local, part_labels, w, d = _piece_boxes(kind, rng)
    side = str(rng.choice(SIDES))
    wall_len = _wall_length(r, side)
    if w + 0.2 > wall_len:
        return None
    along = snap(rng.uniform(0.1, wall_len - w - 0.1))
    gap = 0.0 if kind in _AGAINST_WALL else snap(rng.uniform(0.05, 0.4))
    wboxes, fp = _place(local, w, d, side, along, gap, r)
    if _rect_distance(path, fp).min() < clearance:
        return None
    if any(_overlap(fp, a) for a in approach):
        return None
    if any(_overlap(fp, p, 0.15) for p in placed):
        return None
    return Piece(kind, room, wboxes, part_labels, fp)


def place_furniture(rooms: np.ndarray, path: np.ndarray, approach: list[np.ndarray], clearance: float,
                    rng: np.random.Generator) -> list[Piece]:
    """Place the furniture of every room against its walls (up to 200 random tries a piece).

    Parameters
    ----------
    rooms : (R, 4) float
        Room interiors ``x0 y0 x1 y1``, metres.
    path : (P, 2) float
        The camera path, metres; pieces stay ``clearance`` metres from it.
    approach : list of (4,) float
        :func:`door_approaches`; pieces stay out of them.
    clearance : float
        Metres.
    rng : numpy.random.Generator
        The scene's generator (drawn from in a fixed order).

    Returns
    -------
    list of Piece

    Raises
    ------
    ValueError
        If room 0's table or room 1's shelf finds no place.

    Examples
    --------
    Two rooms and a path through them: room 0 gets its table, room 1 its shelf, every piece stays
    ``clearance`` (0.55 m) off the path:

    >>> rooms = np.array([[0.0, 0.0, 4.0, 3.0], [4.1, 0, 8.1, 3.0]])
    >>> path = np.array([[2.0, 1.5], [6.0, 1.5]])
    >>> pieces = place_furniture(rooms, path, [], 0.55, np.random.default_rng(0))
    >>> [(p.kind, p.room) for p in pieces][:2], all(_rect_distance(path, p.footprint).min() >= 0.55 for p in pieces)
    ([('table', 0), ('shelf', 1)], True)
    """
    pieces: list[Piece] = []
    for room, kind in _wanted(len(rooms), rng):
        r = rooms[room]
        required = len(pieces) < 2  # the table of room 0 and the shelf of room 1
        for _ in range(200):
            piece = _attempt(kind, room, r, path, approach, [p.footprint for p in pieces], clearance, rng)
            if piece is not None:
                pieces.append(piece)
                break
        else:
            if required:
                raise ValueError(f"room {room} ({r[2] - r[0]:.2f} x {r[3] - r[1]:.2f} m) has no place for the "
                                 f"{kind} clear of the camera path; make the rooms larger")
    return pieces


def place_sockets(rooms: np.ndarray, placed: list[np.ndarray], approach: list[np.ndarray],
                  rng: np.random.Generator) -> list[Piece]:
    """Small plates on the walls at 0.3 m, 2 to 4 tries a room: texture for the feature points.

    Parameters
    ----------
    rooms : (R, 4) float
        Room interiors, metres.
    placed : list of (4,) float
        Footprints of the furniture (sockets keep 5 cm from them).
    approach : list of (4,) float
        :func:`door_approaches`.
    rng : numpy.random.Generator
        The scene's generator.

    Returns
    -------
    list of Piece

    Examples
    --------
    Each plate is 2 cm thick and spans 0.26 to 0.34 m in height; each room gets 2 to 4:

    >>> rooms = np.array([[0.0, 0.0, 4.0, 3.0], [4.1, 0, 8.1, 3.0]])
    >>> sockets = place_sockets(rooms, [], [], np.random.default_rng(0))
    >>> sorted({(round(b[2], 2), round(b[5], 2), round(min(b[3] - b[0], b[4] - b[1]), 3)) for s in sockets
    ...         for b in s.boxes.tolist()}), [s.room for s in sockets]
    ([(0.26, 0.34, 0.02)], [0, 0, 0, 0, 1, 1, 1, 1])
    """
    sockets: list[Piece] = []
    for room in range(len(rooms)):
        r = rooms[room]
        for _ in range(int(rng.integers(2, 5))):
            side = str(rng.choice(SIDES))
            along = snap(rng.uniform(0.2, _wall_length(r, side) - 0.3))
            wboxes, fp = _place([(0.0, 0.0, 0.26, 0.1, 0.02, 0.34)], 0.1, 0.02, side, along, 0.0, r)
            if any(_overlap(fp, p, 0.05) for p in placed) or any(_overlap(fp, a) for a in approach):
                continue
            sockets.append(Piece("socket", room, wboxes[:1], ["socket"], fp))
    return sockets


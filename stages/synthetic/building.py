"""The procedural building of ``load.synthetic``: rooms, walls with doorways, furniture, a camera loop.

The scene is a building of ``rooms_x × rooms_y`` rooms on a grid, made of axis-aligned solid boxes: a
floor slab (top at z = 0), a ceiling slab, 10 cm walls with doorways (a lintel spans each doorway above
``door_height``), and furniture of several heights placed against the walls with a seeded random
generator (:mod:`stages.synthetic.furniture`).

Every face lies on the lattice of :mod:`stages.synthetic.lattice` (the sockets' fronts, 2 cm off their
wall, stay inside the wall face's own cell).

A camera loop runs through the rooms and their doorways (a ring of rooms; out and back along two lanes
for a row of rooms; an oval in a single room), smoothed (Chaikin) and sampled evenly by arc length. The
camera is ``camera_height`` up, looks along the path and ``camera_pitch_deg`` down.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .furniture import Piece, door_approaches, place_furniture, place_sockets
from .layout import OFFSET, SLAB, WALL_THICKNESS, RoomLayout, room_layout, room_order, snap
from .path import camera_loop

STRUCTURE = ("floor", "ceiling", "wall", "lintel")
TRIANGLES_PER_BOX = 12

#: triangles of a box over its 8 corners (corner k: x = k & 1, z = (k >> 1) & 1, y = (k >> 2) & 1),
#: outward normals; the same table as Open3D's ``create_box``
_BOX_TRIANGLES = np.array([[4, 7, 5], [4, 6, 7], [0, 2, 4], [2, 6, 4], [0, 1, 2], [1, 3, 2],
                           [1, 5, 7], [1, 7, 3], [2, 3, 7], [2, 7, 6], [0, 4, 1], [1, 4, 5]])
#: the 12 edges of a box, as pairs of corners
_BOX_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 4], [1, 5], [2, 6], [3, 7],
                       [0, 2], [1, 3], [4, 6], [5, 7]])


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


@dataclass
class _Boxes:
    """The boxes of the scene as they are added: box, label, furniture piece (-1: the building)."""

    boxes: list[tuple] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    piece: list[int] = field(default_factory=list)

    def add(self, box, label: str, piece: int = -1) -> None:
        self.boxes.append(tuple(float(v) for v in box))
        self.labels.append(label)
        self.piece.append(piece)


# -- walls and doorways ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _WallSpec:
    height: float
    door_height: float
    door_width: float


def _wall(out: _Boxes, across: float, a0: float, a1: float, size: float, vertical: bool, door: bool,
          rng: np.random.Generator, spec: _WallSpec) -> np.ndarray | None:
    """One wall between wall centres ``a0`` and ``a1`` along it, on the line ``across`` (x for a
    ``vertical`` wall, y otherwise), with a doorway at a random place if ``door``: the doorway's floor
    footprint, or None.
    """
    t, h = WALL_THICKNESS, spec.height
    c0, c1 = across - t / 2, across + t / 2
    lo, hi = a0 - t / 2, a1 + t / 2

    def box(start: float, end: float, z0: float) -> tuple:
        return (c0, start, z0, c1, end, h) if vertical else (start, c0, z0, end, c1, h)

    if not door:
        out.add(box(lo, hi, 0.0), "wall")
        return None
    centre = snap(0.5 * (a0 + a1) - OFFSET + rng.uniform(-0.2, 0.2) * (size - t)) + OFFSET
    d_lo, d_hi = centre - spec.door_width / 2, centre + spec.door_width / 2
    out.add(box(lo, d_lo, 0.0), "wall")
    out.add(box(d_hi, hi, 0.0), "wall")
    out.add(box(d_lo, d_hi, spec.door_height), "lintel")
    return np.array([c0, d_lo, c1, d_hi]) if vertical else np.array([d_lo, c0, d_hi, c1])


def _walls(out: _Boxes, layout: RoomLayout, links: list, rng: np.random.Generator, spec: _WallSpec
           ) -> dict[frozenset, np.ndarray]:
    """Every wall, with a doorway between the rooms the loop links: the doorways by room pair."""
    xs, ys, rooms_x, rooms_y = layout.xs, layout.ys, layout.rooms_x, layout.rooms_y
    linked = {frozenset(link) for link in links}
    door_of: dict[frozenset, np.ndarray] = {}
    # vertical lines x = xs[k] for each row j, then horizontal lines y = ys[k] for each column i
    for k in range(rooms_x + 1):
        for j in range(rooms_y):
            pair = frozenset({(k - 1, j), (k, j)})
            door = _wall(out, xs[k], ys[j], ys[j + 1], layout.sy, True, 0 < k < rooms_x and pair in linked, rng, spec)
            if door is not None:
                door_of[pair] = door
    for k in range(rooms_y + 1):
        for i in range(rooms_x):
            pair = frozenset({(i, k - 1), (i, k)})
            door = _wall(out, ys[k], xs[i], xs[i + 1], layout.sx, False, 0 < k < rooms_y and pair in linked, rng,
                         spec)
            if door is not None:
                door_of[pair] = door
    return door_of


# -- the whole building -----------------------------------------------------------------------------------


def _check_scene(rooms_x: int, rooms_y: int, frames: int, door_height: float, wall_height: float) -> None:
    if not (1 <= rooms_x <= 3 and 1 <= rooms_y <= 3):
        raise ValueError(f"rooms_x and rooms_y must be 1..3 (got {rooms_x}, {rooms_y})")
    if frames < 1:
        raise ValueError(f"frames must be >= 1 (got {frames})")
    if not door_height < wall_height:
        raise ValueError(f"door_height ({door_height}) must be < wall_height ({wall_height})")


def _add_pieces(out: _Boxes, pieces: list[Piece]) -> None:
    for k, piece in enumerate(pieces):
        for box, label in zip(piece.boxes, piece.labels, strict=True):
            out.add(box, label, k)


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

    Examples
    --------
    One room 4.5 × 4 m between wall centres (10 cm walls), no doorway, 4 cameras 1.3 m up:

    >>> scene = make_scene(rooms_x=1, rooms_y=1, frames=4)
    >>> scene.rooms.round(3).tolist(), scene.labels[:2], len(scene.doors), scene.positions[:, 2].tolist()
    ([[0.075, 0.075, 4.475, 3.975]], ('floor', 'ceiling'), 0, [1.3, 1.3, 1.3, 1.3])
    """
    _check_scene(rooms_x, rooms_y, frames, door_height, wall_height)
    rng = np.random.default_rng(seed)
    sx, sy = snap(room_size_x), snap(room_size_y)
    dw = snap(door_width)
    if min(sx, sy) < 2.5:
        raise ValueError(f"rooms must be at least 2.5 m across (got {sx} x {sy} m)")
    layout = room_layout(rooms_x, rooms_y, sx, sy)
    h, foot = wall_height, layout.foot
    out = _Boxes()
    out.add((foot[0], foot[1], -SLAB, foot[2], foot[3], 0.0), "floor")
    out.add((foot[0], foot[1], h, foot[2], foot[3], h + SLAB), "ceiling")
    # -- walls, with doorways between the rooms the loop visits in turn
    order, ring = room_order(rooms_x, rooms_y)
    links = list(zip(order, order[1:] + (order[:1] if ring else []), strict=False))
    door_of = _walls(out, layout, links, rng, _WallSpec(h, door_height, dw))
    doors = np.array(list(door_of.values())) if door_of else np.zeros((0, 4))
    # -- the loop: room centres and the doorways between them (0.6 m before and after each doorway)
    dense, positions, rotations, times = camera_loop(layout, order, ring, links, door_of, frames=frames,
                                                     camera_height=camera_height,
                                                     camera_pitch_deg=camera_pitch_deg)
    # -- furniture against the walls, clear of the path and the doorways; then the sockets
    approach = door_approaches(doors)
    pieces = place_furniture(layout.rooms, dense, approach, clearance, rng)
    pieces += place_sockets(layout.rooms, [p.footprint for p in pieces], approach, rng)
    _add_pieces(out, pieces)
    return Scene(np.array(out.boxes), tuple(out.labels), np.array(out.piece, np.int64),
                 tuple(p.kind for p in pieces), np.array([p.room for p in pieces], np.int64), layout.rooms, doors,
                 foot, dense, positions, rotations, times.astype(np.float64), float(h), int(seed))


# -- the scene as a mesh ------------------------------------------------------------------------------------


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """The 8 corners of each box (corner ``k``: x = ``k & 1``, y = ``(k >> 2) & 1``, z = ``(k >> 1) & 1``).

    Parameters
    ----------
    boxes : (B, 6) float
        ``x0 y0 z0 x1 y1 z1``, metres.

    Returns
    -------
    (B, 8, 3) float64

    Examples
    --------
    >>> box_corners(np.array([[0.0, 0, 0, 1, 2, 3]]))[0, [0, 1, 2, 4, 7]].tolist()
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 3.0], [0.0, 2.0, 0.0], [1.0, 2.0, 3.0]]
    """
    boxes = np.asarray(boxes, np.float64)
    k = np.arange(8)
    bits = np.stack([k & 1, (k >> 2) & 1, (k >> 1) & 1], axis=1)  # x, y, z bits of each corner
    lo, hi = boxes[:, None, :3], boxes[:, None, 3:]
    return np.where(bits[None].astype(bool), hi, lo)


def scene_mesh_arrays(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The triangle mesh of solid boxes.

    Parameters
    ----------
    boxes : (B, 6) float
        ``x0 y0 z0 x1 y1 z1``, metres.

    Returns
    -------
    vertices : (8B, 3) float64
        Metres.
    triangles : (12B, 3) int32
        Triangle ``k`` belongs to box ``k // 12``; normals point outwards.

    Examples
    --------
    >>> vertices, triangles = scene_mesh_arrays(np.array([[0.0, 0, 0, 1, 1, 1], [2, 0, 0, 3, 1, 1]]))
    >>> vertices.shape, triangles.shape, int(triangles[12:].min()), int(triangles[12:].max())
    ((16, 3), (24, 3), 8, 15)
    """
    vertices = box_corners(boxes).reshape(-1, 3)
    triangles = (_BOX_TRIANGLES[None] + 8 * np.arange(len(vertices) // 8)[:, None, None]).reshape(-1, 3)
    return vertices, triangles.astype(np.int32)


def scene_mesh(scene: Scene):
    """The scene as an Open3D (legacy) triangle mesh with triangle normals computed.

    Parameters
    ----------
    scene : Scene

    Returns
    -------
    open3d.geometry.TriangleMesh

    Examples
    --------
    Two unit cubes: 24 triangles, 12 m² of surface:

    >>> import dataclasses
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1),
    ...                             boxes=np.array([[0.0, 0, 0, 1, 1, 1], [2, 0, 0, 3, 1, 1]]))
    >>> mesh = scene_mesh(scene)
    >>> len(mesh.triangles), round(mesh.get_surface_area(), 6)
    (24, 12.0)
    """
    import open3d as o3d

    vertices, triangles = scene_mesh_arrays(scene.boxes)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles))
    mesh.compute_triangle_normals()
    return mesh


def raycasting_scene(scene: Scene):
    """An Open3D ``RaycastingScene`` of the scene (one geometry; primitive ``k`` is box ``k // 12``).

    Parameters
    ----------
    scene : Scene

    Returns
    -------
    open3d.t.geometry.RaycastingScene

    Examples
    --------
    >>> import dataclasses
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1),
    ...                             boxes=np.array([[0.0, 0, 0, 1, 1, 1], [2, 0, 0, 3, 1, 1]]))
    >>> t_hit, primitive, _ = cast_rays(raycasting_scene(scene), np.array([[1.5, 0.5, 0.5]]), np.array([[1.0, 0, 0]]))
    >>> round(float(t_hit[0]), 4), int(primitive[0]) // TRIANGLES_PER_BOX
    (0.5, 1)
    """
    import open3d as o3d

    vertices, triangles = scene_mesh_arrays(scene.boxes)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32)))
    return rc


def cast_rays(rc, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast rays into a ``RaycastingScene`` (float32).

    Parameters
    ----------
    rc : open3d.t.geometry.RaycastingScene
    origins, directions : (N, 3) float
        Metres; a unit direction makes the hit distance metres.

    Returns
    -------
    t_hit : (N,) float32
        Ray parameter of the first hit (inf: none).
    primitive_ids : (N,) uint32
        Triangle hit.
    primitive_normals : (N, 3) float32
        Its normal.

    Examples
    --------
    >>> import dataclasses
    >>> scene = dataclasses.replace(make_scene(rooms_x=1, rooms_y=1, frames=1),
    ...                             boxes=np.array([[0.0, 0, 0, 1, 1, 1], [2, 0, 0, 3, 1, 1]]))
    >>> origins = np.array([[-1.0, 0.5, 0.5], [1.5, 0.5, 0.5], [1.5, 0.5, 2.0]])  # before box 0, between, above
    >>> t_hit, primitive, normal = cast_rays(raycasting_scene(scene), origins, np.tile([1.0, 0, 0], (3, 1)))
    >>> [round(float(t), 4) for t in t_hit], (primitive[:2] // TRIANGLES_PER_BOX).tolist(), (normal[0] + 0).tolist()
    ([1.0, 0.5, inf], [0, 1], [-1.0, 0.0, 0.0])
    """
    import open3d as o3d

    rays = np.hstack([origins, directions]).astype(np.float32)
    ans = rc.cast_rays(o3d.core.Tensor(rays))
    return ans["t_hit"].numpy(), ans["primitive_ids"].numpy(), ans["primitive_normals"].numpy()

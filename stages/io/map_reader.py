"""Read a ROS map_server / Nav2 map (a YAML and the image it names) as Nav2 (jazzy and later, or humble) loads it.

The YAML is checked as ``loadMapYaml`` checks it (:func:`~stages.io.map_yaml.read_map_yaml`), the pixels
become occupancy as in ``loadMapFromFile`` (:func:`~stages.io.map_pixels.map_server_occupancy`), both in
``nav2_map_server/src/map_io.cpp``;
:func:`read_map_server` puts them together into a :class:`~stages.model.TernaryGrid`.
:func:`read_map_trajectory` reads the trajectory that ``export.npz`` stores beside a map.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..model import GridGeometry, TernaryGrid
from .images import imread_quiet
from .map_pixels import NAV2_VERSIONS, check_nav2_version, map_server_occupancy, occupancy_classes
from .map_yaml import MAP_MODES, read_map_yaml

__all__ = ["MAP_MODES", "NAV2_VERSIONS", "expand_home", "map_server_occupancy", "map_trajectory_path",
           "read_map_server", "read_map_trajectory"]


def expand_home(path: str | Path) -> Path:
    """Expand a leading ``~/`` with ``$HOME``, as map_io's ``expand_user_home_dir_if_needed`` does.

    Parameters
    ----------
    path : str or Path
        A map YAML path.

    Returns
    -------
    Path
        ``path`` with ``~/`` replaced by ``$HOME/`` (unchanged without the prefix or without ``HOME``).

    Examples
    --------
    >>> import os
    >>> str(expand_home("~/maps/room.yaml")) == os.environ["HOME"] + "/maps/room.yaml", str(expand_home("a/~/b"))
    (True, 'a/~/b')
    """
    text = os.fspath(path)
    home = os.environ.get("HOME", "")
    if len(text) >= 2 and text.startswith("~/") and home:
        return Path(home + text[1:])
    return Path(text)


def _read_values(yaml_path: str | Path, meta: dict, nav2: str) -> np.ndarray:
    """Read the occupancy values of the image a map YAML names (row 0 = top); errors name the file."""
    import cv2  # (lazy: importing stages.io stays light)

    image_path = Path(meta["image"])
    if not image_path.is_file():
        raise InputFileError(yaml_path, f"image {image_path.name!r} not found "
                                        f"(looked for {os.path.abspath(image_path)})")
    image = imread_quiet(image_path, cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InputFileError(image_path, "cannot decode the map image (not a PGM/PNG/... OpenCV reads)")
    try:
        return map_server_occupancy(image, mode=meta["mode"], negate=meta["negate"],
                                    free_thresh=meta["free_thresh"], occupied_thresh=meta["occupied_thresh"],
                                    nav2=nav2)
    except ValueError as exc:
        raise InputFileError(image_path, str(exc)) from None


def read_map_server(yaml_path: str | Path, *, frame_xy: np.ndarray | None = None, nav2: str = "jazzy") -> TernaryGrid:
    r"""Read a map_server YAML + image into a ternary map, as Nav2 loads it.

    The YAML follows ``loadMapYaml`` (:func:`read_map_yaml`; a leading ``~/`` is expanded with
    ``$HOME``), the pixels ``loadMapFromFile`` of the chosen Nav2 version
    (:func:`~stages.io.map_pixels.map_server_occupancy`); rows are flipped so that row 0 is the bottom.
    The cells are classed as Nav2's static costmap layer sees them
    (:func:`~stages.io.map_pixels.occupancy_classes`: unknown, lethal and inscribed → occupied, the
    rest free). ``p_free`` is ``1 - value/100`` where known. A rotated origin keeps the image's size and
    cells, as Nav2 does: the yaw is carried as ``geometry.yaw`` (``eval.compare`` applies it).

    Parameters
    ----------
    yaml_path : str or Path
        The map YAML.
    frame_xy : (F, 2) float, optional
        The sensor trajectory to attach to the map (map units), e.g. :func:`read_map_trajectory`'s.
    nav2 : {"jazzy", "humble"}
        The Nav2 loader to follow: current Nav2 (jazzy and later, the default) or humble's.

    Returns
    -------
    TernaryGrid
        The map; its geometry's resolution is in the YAML's units per cell.

    Raises
    ------
    InputFileError
        Naming the YAML (or the image) and what is wrong: a missing key, a missing or undecodable image.

    Examples
    --------
    >>> import tempfile; folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "m.pgm").write_bytes(b"P5\n3 2\n255\n" + bytes([0, 254, 205, 254, 254, 254]))
    >>> _ = (folder / "m.yaml").write_text("image: m.pgm\nresolution: 0.5\norigin: [-1.0, 2.0, 0.0]\n"
    ...                                    "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    >>> grid = read_map_server(folder / "m.yaml")
    >>> grid.cells.tolist(), (grid.geometry.origin_x, grid.geometry.origin_y, grid.geometry.resolution)  # row 0: bottom
    ([[0, 0, 0], [100, 0, -1]], (-1.0, 2.0, 0.5))
    """
    check_nav2_version(nav2)
    yaml_path = expand_home(yaml_path)
    meta = read_map_yaml(yaml_path)
    values = _read_values(yaml_path, meta, nav2)
    values = np.ascontiguousarray(values[::-1])  # map_io: data[w * (h - y - 1) + x]
    cells = occupancy_classes(values, nav2=nav2)
    p_free = np.where(values >= 0, 1.0 - values.astype(np.float32) / 100.0, np.nan).astype(np.float32)
    ox, oy, yaw = meta["origin"]
    height, width = cells.shape
    geometry = GridGeometry(float(ox), float(oy), float(meta["resolution"]), int(width), int(height),
                            yaw=float(yaw))
    xy = np.zeros((0, 2)) if frame_xy is None else np.asarray(frame_xy, np.float64).reshape(-1, 2)
    return TernaryGrid(geometry, cells, p_free, xy)


def map_trajectory_path(yaml_path: str | Path) -> Path:
    """Name the NPZ that holds a map's trajectory: ``<stem>.npz`` beside the YAML (it may not exist).

    Parameters
    ----------
    yaml_path : str or Path
        The map YAML (or the NPZ itself).

    Returns
    -------
    Path
        ``yaml_path`` with the suffix ``.npz``: ``out/room.yaml`` → ``out/room.npz``.

    Examples
    --------
    >>> str(map_trajectory_path("out/room.yaml"))
    'out/room.npz'
    """
    return Path(yaml_path).with_suffix(".npz")


def read_map_trajectory(yaml_path: str | Path) -> np.ndarray | None:
    """Read the trajectory ``frame_xy`` stored beside a map: ``<stem>.npz`` as ``export.npz`` writes it.

    Parameters
    ----------
    yaml_path : str or Path
        The map YAML (or the NPZ itself); the NPZ read is :func:`map_trajectory_path` of it.

    Returns
    -------
    (F, 2) float64 or None
        The sensor positions in the map plane (map units); None if there is no NPZ or it has no
        ``frame_xy``.

    Raises
    ------
    InputFileError
        Naming the NPZ, if it cannot be read or ``frame_xy`` is not (F, 2).

    Examples
    --------
    >>> import tempfile; folder = Path(tempfile.mkdtemp())
    >>> np.savez(folder / "room.npz", frame_xy=np.array([[0.0, 1.0], [2.0, 3.0]]))
    >>> read_map_trajectory(folder / "room.yaml").tolist(), read_map_trajectory(folder / "none.yaml")
    ([[0.0, 1.0], [2.0, 3.0]], None)
    """
    npz = map_trajectory_path(yaml_path)
    if not npz.is_file():
        return None
    try:
        with np.load(npz, allow_pickle=False) as data:
            if "frame_xy" not in data.files:
                return None
            xy = np.asarray(data["frame_xy"], np.float64)
    except (OSError, ValueError) as exc:
        raise InputFileError(npz, f"cannot read the map's NPZ: {exc}") from None
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise InputFileError(npz, f"'frame_xy' must be (F, 2), got {xy.shape}")
    return xy

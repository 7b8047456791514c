"""``transform.*`` stages: put a cloud into the z-up map frame whose x-y plane is the ground.

Plain functions: :func:`up_axis_basis`, :func:`to_ground_frame`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from pipeline.errors import StageError
from pipeline.registry import StageParams, param, stage

from .types import PointMap

_AXES = {"x": 0, "y": 1, "z": 2}


def up_axis_basis(up: str) -> np.ndarray:
    """Rotation ``A`` (3×3) with ``map = A @ world`` for a world whose up axis is ``up`` (``"-y"``...).

    The map frame is right-handed with z up and, when up is ±y or ±z, **map x = world x**; then
    map y = up × x. For up = ±x, map x = world y.

    >>> up_axis_basis("-y") @ np.array([1.0, 2.0, 3.0])   # ORB-SLAM: map (x, y, z) = (x, z, -y)
    array([ 1.,  3., -2.])
    """
    if len(up) != 2 or up[0] not in "+-" or up[1] not in _AXES:
        raise ValueError(f"up must be one of +x, -x, +y, -y, +z, -z (got {up!r})")
    z_axis = np.zeros(3)
    z_axis[_AXES[up[1]]] = 1.0 if up[0] == "+" else -1.0
    x_axis = np.array([0.0, 1.0, 0.0]) if up[1] == "x" else np.array([1.0, 0.0, 0.0])
    y_axis = np.cross(z_axis, x_axis)
    return np.stack([x_axis, y_axis, z_axis])  # rows: map axes in world coordinates


def to_ground_frame(cloud: PointMap, *, up: str | None = None, scale: float = 1.0) -> PointMap:
    """Rotate ``cloud`` so that ``up`` (default: the cloud's own) becomes +z, then scale it.

    Parameters
    ----------
    up : str, optional
        The world axis pointing up (``"-y"`` for ORB-SLAM).
    scale : float
        Multiplies every coordinate: a monocular map's arbitrary unit → metres, for example.
    """
    if scale <= 0 or not np.isfinite(scale):
        raise ValueError(f"scale must be a positive number (got {scale!r})")
    basis = up_axis_basis(up or cloud.up) * scale
    rot = basis / scale
    return cloud.replace(points=cloud.points @ basis.T, frame_position=cloud.frame_position @ basis.T,
                         frame_rotation=np.einsum("ij,njk->nik", rot, cloud.frame_rotation), up="+z")


class GroundFrameParams(StageParams):
    up: Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"] = param(
        "auto", description="world axis pointing up; 'auto' takes the loader's (ORB-SLAM: -y)")
    scale: float = param(1.0, gt=0, description="factor applied to all coordinates (monocular scale → m)")
    units: Literal["keep", "m", "slam"] = param("keep", description="units after scaling ('keep' = loader's)")


@stage("transform.ground_frame", version=1, params=GroundFrameParams, inputs=("cloud",), outputs=("cloud",),
       description="Rotate a fixed up axis to +z (map x = world x) and scale; the ground is then x-y")
def run_ground_frame(inputs: dict, params: GroundFrameParams) -> dict:
    cloud: PointMap = inputs["cloud"]
    if cloud.up == "+z" and params.up == "auto" and params.scale == 1.0:
        return {"cloud": cloud}
    if not (np.isfinite(cloud.frame_position).all() and np.isfinite(cloud.frame_rotation).all()):
        raise StageError("transform.ground_frame", "cloud has non-finite poses")
    out = to_ground_frame(cloud, up=None if params.up == "auto" else params.up, scale=params.scale)
    if params.units != "keep":
        out = out.replace(units=params.units)
    return {"cloud": out}

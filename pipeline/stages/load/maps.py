"""``load.map`` and ``load.reference_map``: read a stored map_server map (YAML + image) as Nav2 does.

The reader is :func:`stages.io.map_reader.read_map_server` (jazzy or humble: the ``nav2`` param). Both
stages declare the files they read beyond their path params (the image the YAML names, the trajectory
NPZ) so that the cache follows them.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Literal

from pipeline.params import InputPath, StageParams, param
from pipeline.registry import stage
from stages.errors import InputFileError

if TYPE_CHECKING:
    from stages.model import TernaryGrid


class LoadMapParams(StageParams):
    path: InputPath = param(description="map_server YAML (its image is read as Nav2 reads it)")
    trajectory: InputPath | None = param(None, description="NPZ with the map's trajectory 'frame_xy' "
                                                           "(export.npz writes one); default: <stem>.npz if present")
    nav2: Literal["jazzy", "humble"] = param("jazzy", description="the Nav2 loader to follow: jazzy (current Nav2: "
                                                                  "jazzy, kilted, rolling) or humble (docs/nav2.md)")


def map_reads(params: LoadMapParams) -> list[str]:
    """The files a map stage reads besides ``path``, in the order it reads them: the trajectory NPZ (when
    there is one) and the image the YAML names. A file that cannot be read is left out: the stage itself
    then reports what is wrong."""
    from stages.io.map_reader import expand_home, map_trajectory_path  # (here: validating loads no reader)
    from stages.io.map_yaml import read_map_yaml

    files = [str(map_trajectory_path(params.trajectory or params.path))]
    try:
        files.append(read_map_yaml(expand_home(params.path))["image"])
    except (OSError, InputFileError):
        pass
    return [f for f in files if os.path.isfile(f) and os.access(f, os.R_OK)]


def _load_map(params: LoadMapParams) -> tuple[TernaryGrid, dict]:
    from stages.io.map_reader import read_map_server, read_map_trajectory
    from stages.model import OCCUPIED, UNKNOWN

    xy = read_map_trajectory(params.trajectory or params.path)
    grid = read_map_server(params.path, frame_xy=xy, nav2=params.nav2)
    known = grid.cells != UNKNOWN
    if not known.any():
        raise InputFileError(params.path, "the map has no known cells (every cell is unknown)")
    g = grid.geometry
    return grid, {"grid": f"{g.width}x{g.height}", "resolution": g.resolution, "known_cells": int(known.sum()),
                  "occupied_cells": int((grid.cells == OCCUPIED).sum()), "frames": int(len(grid.frame_xy)),
                  "nav2": params.nav2, **({"yaw": g.yaw} if g.yaw else {})}


@stage("load.map", version=2, params=LoadMapParams, outputs=("ternary",), reads=map_reads,
       description="Read a map_server YAML + image (Nav2's map_io rules) as the pipeline's ternary map")
def run_load_map(inputs: dict, params: LoadMapParams) -> dict:
    grid, report = _load_map(params)
    return {"ternary": grid, "report": report}


@stage("load.reference_map", version=2, params=LoadMapParams, outputs=("reference",), reads=map_reads,
       description="Read a map_server YAML + image (Nav2's map_io rules) as the reference eval.compare scores against")
def run_load_reference_map(inputs: dict, params: LoadMapParams) -> dict:
    grid, report = _load_map(params)
    return {"reference": grid, "report": report}

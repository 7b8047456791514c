"""``export.*`` stages: map_server / Nav2 PGM+YAML, a PNG preview, an NPZ of counters and probabilities.

The writers are plain functions of :mod:`stages.io.map_writer` and :mod:`stages.io.png`.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Literal

from pydantic import model_validator

from pipeline.params import OutputPath, StageParams, param
from pipeline.registry import stage

if TYPE_CHECKING:
    from stages.model import CounterGrid, TernaryGrid

# the writers are imported inside the run wrappers: listing or validating stages loads none of them


class MapServerParams(StageParams):
    path: OutputPath = param("map.yaml", description="YAML to write; the image goes beside it (.pgm, or .png "
                                                     "in scale mode). Relative to output_dir; a missing folder "
                                                     "is created")
    mode: Literal["trinary", "scale", "raw"] = param("trinary", description="map_server mode (scale: the inverse "
                                                                            "of Nav2's scaling, every cell keeps its "
                                                                            "class; raw: the values)")
    negate: bool = param(False, description="write inverted greys (map_server negate: 1)")
    occupied_thresh: float = param(0.65, ge=0, le=1, description="occupancy from which Nav2 marks occupied "
                                                                 "(0: Nav2's saver default 0.65)")
    free_thresh: float = param(0.196, ge=0, le=1, description="occupancy up to which Nav2 marks free (0: Nav2's "
                                                              "saver default, 0.196 trinary / 0.25 scale; "
                                                              "trinary needs 0.004..0.196 so that unknown 205 "
                                                              "stays unknown)")

    @model_validator(mode="after")
    def _thresholds(self) -> MapServerParams:
        from stages.io.map_thresholds import check_scale_thresholds, check_trinary_thresholds, saver_thresholds

        free, occupied = saver_thresholds(self.mode, self.free_thresh, self.occupied_thresh)
        if self.mode == "trinary":
            check_trinary_thresholds(free, occupied)
        elif self.mode == "scale":  # the writer's own grey search (NumPy): a pair it refuses is refused here
            from stages.io.map_thresholds import scale_greys

            scale_greys(free, occupied, self.negate)
        else:
            check_scale_thresholds(free, occupied)
        return self


@stage("export.map_server", version=2, params=MapServerParams, inputs=("ternary",), outputs=("files",),
       sink=True, description="ROS map_server / Nav2 PGM + YAML (origin = lower-left pixel, rows flipped)")
def run_map_server(inputs: dict, params: MapServerParams) -> dict:
    from stages.io.map_writer import write_map_server
    from stages.model import FileSet

    ternary: TernaryGrid = inputs["ternary"]
    yaml_path, image_path = write_map_server(ternary, params.path, mode=params.mode, negate=params.negate,
                                             occupied_thresh=params.occupied_thresh,
                                             free_thresh=params.free_thresh,
                                             comment="written by cloudgrid; origin is the lower-left pixel")
    return {"files": FileSet({"yaml": str(yaml_path), "image": str(image_path)})}


class PngParams(StageParams):
    path: OutputPath = param("map.png", description="PNG to write, relative to output_dir")
    upscale: int = param(0, ge=0, le=64, description="pixels per cell (0 = enough for a ~1000 px image)")
    trajectory: bool = param(True, description="draw the sensor trajectory (red) and its start (green)")


@stage("export.png", version=1, params=PngParams, inputs=("ternary",), outputs=("files",), sink=True,
       description="PNG preview of the ternary map with the trajectory drawn on it")
def run_png(inputs: dict, params: PngParams) -> dict:
    from stages.io.png import preview_image, write_png
    from stages.model import FileSet

    ternary: TernaryGrid = inputs["ternary"]
    upscale = params.upscale or max(1, min(16, 1000 // max(ternary.geometry.width, ternary.geometry.height)))
    path = write_png(params.path, preview_image(ternary, upscale=upscale, draw_trajectory=params.trajectory))
    return {"files": FileSet({"png": str(path)})}


class NpzParams(StageParams):
    path: OutputPath = param("map.npz", description="NPZ to write, relative to output_dir")


@stage("export.npz", version=1, params=NpzParams, inputs=("ternary",), optional_inputs=("counters",),
       outputs=("files",), sink=True,
       description="NPZ with visit/occupied counters, p_free, the ternary cells and the grid geometry")
def run_npz(inputs: dict, params: NpzParams) -> dict:
    from stages.io.map_writer import write_map_npz
    from stages.model import FileSet

    ternary: TernaryGrid = inputs["ternary"]
    counters: CounterGrid | None = inputs.get("counters")
    path = write_map_npz(params.path, ternary, counters)
    return {"files": FileSet({"npz": os.fspath(path)})}

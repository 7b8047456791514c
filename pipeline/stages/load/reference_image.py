"""``load.reference_image``: a published map picture (PNG, JPG, PGM; no YAML) as the reference of eval.compare.

The reader is :func:`stages.io.map_image.read_map_image`: each pixel is classified by its grey level. Without
a ``resolution`` the picture's units are pixels, and ``eval.compare`` with ``align: image`` and
``image_scale: search`` finds the scale (reported as ``align_ref_pixel_size``, map units per pixel).
"""

from __future__ import annotations

from pydantic import model_validator

from pipeline.params import InputPath, StageParams, param
from pipeline.registry import stage

#: the defaults of :mod:`stages.io.map_image` (``OCCUPIED_MAX``, ``FREE_MIN``), written here because that
#: module imports NumPy and validating loads none (tests/test_startup_imports.py checks that they agree)
OCCUPIED_MAX, FREE_MIN = 191, 235


class ReferenceImageParams(StageParams):
    path: InputPath = param(description="the map picture (PNG, JPG, PGM, ...; colour is turned grey)")
    occupied_max: int = param(OCCUPIED_MAX, ge=0, le=254, description="grey levels <= this are occupied "
                                                                      "(default fits the Radish thumbnails)")
    free_min: int = param(FREE_MIN, ge=1, le=255, description="grey levels >= this are free; the levels between "
                                                              "are unknown")
    resolution: float | None = param(None, unit="units/px", gt=0,
                                     description="map units per pixel if known (default: unknown, the units are "
                                                 "pixels; compare with align image, image_scale search)")
    origin_x: float = param(0.0, unit="units", description="map x of the picture's lower-left corner")
    origin_y: float = param(0.0, unit="units", description="map y of the picture's lower-left corner")

    @model_validator(mode="after")
    def _check(self) -> ReferenceImageParams:
        if self.occupied_max >= self.free_min:
            raise ValueError(f"'occupied_max' ({self.occupied_max}) must be < 'free_min' ({self.free_min})")
        return self


@stage("load.reference_image", version=1, params=ReferenceImageParams, outputs=("reference",),
       description="Read a published map picture without a YAML (grey levels → free / occupied / unknown, "
                   "scale unknown) as the reference eval.compare scores against")
def run_reference_image(inputs: dict, params: ReferenceImageParams) -> dict:
    from stages.io.map_image import read_map_image
    from stages.model import FREE, OCCUPIED, UNKNOWN

    grid = read_map_image(params.path, occupied_max=params.occupied_max, free_min=params.free_min,
                          resolution=params.resolution, origin=(params.origin_x, params.origin_y))
    cells = grid.cells
    if not (cells != UNKNOWN).any():
        raise ValueError(f"{params.path}: no pixel is free or occupied with occupied_max {params.occupied_max} "
                         f"and free_min {params.free_min}")
    g = grid.geometry
    return {"reference": grid, "report": {"grid": f"{g.width}x{g.height}", "free_cells": int((cells == FREE).sum()),
                                          "occupied_cells": int((cells == OCCUPIED).sum()),
                                          "resolution": "unknown" if params.resolution is None else g.resolution}}

"""Params models: the base every stage's params derive from, the typed param kinds, and the param sets
several stages share (one height band, one grid extent, one RGB-D source).

A params model is frozen, strict about types, and forbids unknown keys. A param that names a file says
so by its type (:data:`InputPath`, :data:`InputLocation`, :data:`OutputPath`): the config resolves it,
checks it exists, and the cache keys it by content.
"""

from __future__ import annotations

import math
import typing
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator

# No NumPy here, nor anything that imports it: ``cloudgrid validate`` checks params without loading it.

#: refuse grids that would not fit in memory: the one bound of every grid stage. The same numbers as
#: ``stages.grid.geometry.MAX_CELLS`` and ``LOGODDS_MAX_CELLS`` (that module imports NumPy);
#: tests/test_startup_imports.py checks they agree
MAX_CELLS = 400_000_000
LOGODDS_MAX_CELLS = 100_000_000


class StageParams(BaseModel):
    """Base of every stage's params: frozen, strict about types, unknown keys are errors."""

    # defer_build: a model builds its validator on first use, so listing the stages builds none
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, validate_default=True, defer_build=True)

    #: old param name → new one: a config that still uses the old name gets an error naming the new one
    renamed_params: ClassVar[dict[str, str]] = {}


class _PathRole:
    def __init__(self, role: str) -> None:
        self.role = role

    def __repr__(self) -> str:
        return f"PathRole({self.role})"


#: A param that names a data file read by the stage: resolved relative to the config file, must exist,
#: and keyed in the cache by the file's content rather than its name.
InputPath = Annotated[str, _PathRole("input")]
#: A param that names a file the stage writes: resolved relative to the run's ``output_dir``.
OutputPath = Annotated[str, _PathRole("output")]
#: A param that names a data file *or folder* (a sequence of images): resolved relative to the config
#: file, must exist; a folder is keyed in the cache by its listing (names and sizes), a file by content.
InputLocation = Annotated[str, _PathRole("input_location")]


def _vector3_from_list(value: Any) -> Any:
    if isinstance(value, list | tuple):  # YAML has no tuples; the items are still checked strictly
        if len(value) != 3:
            raise ValueError(f"must be 3 numbers x, y, z (got {len(value)})")
        return tuple(value)
    return value


#: A 3-vector param (a direction, a gravity vector), written in YAML as a list ``[x, y, z]``.
Vector3 = Annotated[tuple[float, float, float], BeforeValidator(_vector3_from_list)]


def param(default: Any = ..., *, unit: str = "", description: str = "", **constraints: Any) -> Any:
    """A params field with its unit and a one-line description (shown by ``cloudgrid stages``)."""
    extra = {"unit": unit} if unit else None
    return Field(default, description=description, json_schema_extra=extra, **constraints)


def path_role(model: type[BaseModel], name: str) -> str | None:
    """``"input"`` / ``"output"`` / ``"input_location"`` if field ``name`` of ``model`` names a file."""
    info = model.model_fields[name]
    candidates = list(info.metadata)
    # an optional path (InputPath | None) keeps its marker inside the union's arguments
    for arg in typing.get_args(info.annotation):
        if typing.get_origin(arg) is Annotated:
            candidates.extend(arg.__metadata__)
    for meta in candidates:
        if isinstance(meta, _PathRole):
            return meta.role
    return None


def check_vector(name: str, value: tuple[float, float, float] | None) -> None:
    """A direction param must be finite and non-zero."""
    if value is not None:
        if not all(math.isfinite(c) for c in value) or math.hypot(*value) < 1e-9:
            raise ValueError(f"'{name}' must be a finite non-zero vector (got {value})")


# -- shared param sets ---------------------------------------------------------------------------------


class HeightBandParams(StageParams):
    """The robot's height band: below ``min_obstacle_height`` ground (free-floor evidence), from it to
    ``max_obstacle_height`` (inclusive) obstacle, above ignored. Optional here (None: no band); a stage
    that always classifies overrides the defaults."""

    renamed_params: ClassVar[dict[str, str]] = {
        "min_height": "min_obstacle_height", "max_height": "max_obstacle_height",
        "height_ref": "height_reference", "reference": "height_reference"}

    min_obstacle_height: float | None = param(None, unit="m", allow_inf_nan=False,
                                              description="height band: below → ground (free evidence; may be "
                                                          "< 0 relative to the sensor)")
    max_obstacle_height: float | None = param(None, unit="m", allow_inf_nan=False,
                                              description="height band: above → ignored")
    height_reference: Literal["floor", "sensor", "map"] = param(
        "floor", description="band heights above the floor, relative to the sensor, or the map z")
    floor_height: float | None = param(None, unit="m", allow_inf_nan=False,
                                       description="map z of the floor (default: estimated; height_reference "
                                                   "floor only)")

    @property
    def has_band(self) -> bool:
        return self.min_obstacle_height is not None

    @model_validator(mode="after")
    def _check_band(self) -> HeightBandParams:
        lo, hi = self.min_obstacle_height, self.max_obstacle_height
        if (lo is None) != (hi is None):
            raise ValueError("give both 'min_obstacle_height' and 'max_obstacle_height' for the height band, "
                             "or neither")
        if lo is not None and lo >= hi:
            raise ValueError(f"'min_obstacle_height' ({lo}) must be < 'max_obstacle_height' ({hi})")
        if self.floor_height is not None and self.height_reference != "floor":
            raise ValueError(f"'floor_height' is only used with height_reference 'floor' "
                             f"(got {self.height_reference!r})")
        return self


class ExtentParams(StageParams):
    """A grid's cells: its resolution, and its extent (automatic bounds + padding, or fixed)."""

    resolution: float = param(0.1, unit="m/cell", gt=0, description="cell size (map units per cell)")
    extent: Literal["auto", "fixed"] = param(
        "auto", description="'auto': bounds of the sensors and observed points + padding; 'fixed': x/y min/max")
    padding: float = param(1.0, unit="m", ge=0, description="margin around the automatic bounds")
    x_min: float | None = param(None, unit="m", description="fixed extent (map x)")
    x_max: float | None = param(None, unit="m", description="fixed extent")
    y_min: float | None = param(None, unit="m", description="fixed extent (map y)")
    y_max: float | None = param(None, unit="m", description="fixed extent")

    #: the most cells a fixed extent may have (the kernel's memory per cell decides)
    max_cells: ClassVar[int] = MAX_CELLS

    @model_validator(mode="after")
    def _check_extent(self) -> ExtentParams:
        bounds = {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max}
        if self.extent == "fixed":
            missing = [k for k, v in bounds.items() if v is None]
            if missing:
                raise ValueError(f"extent 'fixed' needs {', '.join(missing)}")
            if self.x_min >= self.x_max:
                raise ValueError(f"'x_min' ({self.x_min}) must be < 'x_max' ({self.x_max})")
            if self.y_min >= self.y_max:
                raise ValueError(f"'y_min' ({self.y_min}) must be < 'y_max' ({self.y_max})")
            cells = ((self.x_max - self.x_min) / self.resolution) * ((self.y_max - self.y_min) / self.resolution)
            if cells > self.max_cells:
                raise ValueError(f"'resolution' {self.resolution} gives {cells:.3g} cells "
                                 f"(max {self.max_cells:.3g})")
        else:
            given = [k for k, v in bounds.items() if v is not None]
            if given:
                raise ValueError(f"{', '.join(given)} given but extent is 'auto' (set extent: fixed)")
        return self


Layout = Literal["7scenes", "tum", "generic"]
UpAxis = Literal["auto", "+x", "-x", "+y", "-y", "+z", "-z"]


class RgbdSourceParams(HeightBandParams):
    """An RGB-D sequence on disk: its layout, frames, depth decoding, intrinsics, world up, height band."""

    layout: Layout = param("7scenes", description="7scenes | tum | generic (see docs/sources/rgbd.md)")
    path: InputLocation = param(description="the sequence: 7scenes: the frames folder (or any file in it); "
                                            "tum: the sequence folder or its groundtruth.txt; generic: the "
                                            "trajectory file")
    depth_dir: str = param("depth", description="generic: depth image folder, relative to the trajectory's")
    timestamp_tolerance: float = param(0.02, unit="s", ge=0, description="tum/generic: max |t_depth - t_pose|")
    stride: int = param(1, ge=1, le=100000, description="use every n-th frame")
    depth_scale: float | None = param(None, unit="1/m", gt=0,
                                      description="raw depth units per metre (default: 7scenes 1000, tum 5000, "
                                                  "generic 1000)")
    depth_trunc: float = param(4.0, unit="m", gt=0, description="depths beyond this are dropped (and counted)")
    fx: float | None = param(None, unit="px", gt=0, description="depth camera focal length x (default: the "
                                                                "layout's)")
    fy: float | None = param(None, unit="px", gt=0, description="depth camera focal length y")
    cx: float | None = param(None, unit="px", description="depth camera principal point x")
    cy: float | None = param(None, unit="px", description="depth camera principal point y")
    intrinsics_file: InputPath | None = param(None, description="Open3D camera JSON, 3x3 matrix text or "
                                                                "'fx fy cx cy' (instead of fx..cy)")
    gravity_file: InputPath | None = param(None, description="world gravity vector, pointing down "
                                                             "(7-Scenes gravity-direction.txt): up = -gravity")
    gravity: Vector3 | None = param(None, description="the gravity vector itself")
    up: UpAxis = param("auto", description="world up axis without gravity (auto: 7scenes/generic -y, tum +z)")
    threads: int = param(0, ge=0, le=256, description="frames processed in parallel (0 = all cores)")

    #: params that only layout 'generic' reads
    generic_only: ClassVar[tuple[str, ...]] = ("depth_dir",)

    @model_validator(mode="after")
    def _check_source(self) -> RgbdSourceParams:
        given = [k for k in ("fx", "fy", "cx", "cy") if getattr(self, k) is not None]
        if given and len(given) != 4:
            missing = [k for k in ("fx", "fy", "cx", "cy") if k not in given]
            raise ValueError(f"give all of fx, fy, cx, cy or none (missing {', '.join(missing)})")
        if given and self.intrinsics_file is not None:
            raise ValueError("give the intrinsics as fx, fy, cx, cy or as 'intrinsics_file', not both")
        if self.layout == "generic" and not given and self.intrinsics_file is None:
            raise ValueError("layout 'generic' needs the intrinsics: fx, fy, cx, cy or 'intrinsics_file'")
        if self.gravity is not None and self.gravity_file is not None:
            raise ValueError("give 'gravity' or 'gravity_file', not both")
        check_vector("gravity", self.gravity)
        if (self.gravity is not None or self.gravity_file is not None) and self.up != "auto":
            raise ValueError("'up' comes from the gravity vector when one is given; leave 'up' at auto")
        if self.layout != "generic":
            for name in self.generic_only:
                if name in self.model_fields_set:
                    raise ValueError(f"'{name}' is only used by layout 'generic' (layout is {self.layout!r})")
        return self

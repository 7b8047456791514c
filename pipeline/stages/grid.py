"""``grid.*`` stages: ray-cast observations into counters (``grid.counters``), or map laser scans and 3D
points with the log-odds inverse range sensor model (``grid.logodds``). The algorithms are
:mod:`stages.grid`."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, ClassVar, Literal

from pydantic import model_validator

from pipeline.params import LOGODDS_MAX_CELLS, ExtentParams, HeightBandParams, param
from pipeline.progress import progress_callback
from pipeline.registry import stage

if TYPE_CHECKING:
    import numpy as np

    from stages.model import CounterGrid, GridGeometry, LaserScans, PointMap

# the kernels (numba), and NumPy, are imported inside the run wrappers: listing or validating stages loads
# none of them

# -- band free space (both stages) ---------------------------------------------------------------------


class FreeSpaceParams(HeightBandParams):
    """Where a ray of a 3D source clears: under its whole footprint, or only where it crosses the band."""

    min_obstacle_height: float | None = param(None, unit="m", allow_inf_nan=False,
                                              description="free_space band: bottom of the band a ray must cross to "
                                                          "clear a cell (None with max: the obstacle points' z range)")
    max_obstacle_height: float | None = param(None, unit="m", allow_inf_nan=False,
                                              description="free_space band: top of the band")
    floor_height: float | None = param(None, unit="m", allow_inf_nan=False,
                                       description="free_space band: map z of the floor (default: the median z of "
                                                   "the ground points; height_reference floor only)")
    free_space: Literal["band", "column", "footprint"] = param(
        "footprint", description="band: a ray clears a cell only where its 3D segment passes through the height "
                                 "band there (3D points only); column: the same per height slab, a cell as free "
                                 "as its most occupied slab; footprint: every cell under the ray")
    band_slabs: int = param(10, ge=1, le=64, description="free_space column: slabs of equal height the band is "
                                                        "split into (1: band)")
    ground_end: Literal["visit", "ray"] = param(
        "visit", description="free_space band/column: a ground point's end cell gets a visit (visit), or only "
                             "where its segment crosses the band over it, like its ray's other cells (ray)")
    length_units: Literal["map", "m"] = param(
        "map", description="units of min/max_obstacle_height and floor_height (and grid.counters' free_margin): "
                           "map (the cloud's units) or m (metres, converted with the cloud's metric scale; an "
                           "error when it is unknown)")


def _band(cloud: PointMap, params: FreeSpaceParams) -> tuple[float, float, dict]:
    """Map z of the band for ``free_space: band`` and its report."""
    import numpy as np

    from stages.grid.band import band_limits
    from stages.transform.observation_range import lengths_in_map_units, metres_per_unit

    band = lengths_in_map_units({"min_obstacle_height": params.min_obstacle_height,
                                 "max_obstacle_height": params.max_obstacle_height,
                                 "floor_height": params.floor_height}, units=params.length_units,
                                metres_per_unit=metres_per_unit(cloud),
                                context=": give load.orbslam its 'scale', or align the cloud to metric poses with "
                                        "transform.align_trajectory")
    floor = band["floor_height"]
    if params.height_reference == "map":
        floor = 0.0
    elif params.height_reference == "sensor":
        floor = float(np.mean(cloud.frame_position[:, 2]))
    z_lo, z_hi, report = band_limits(cloud, min_obstacle_height=band["min_obstacle_height"],
                                     max_obstacle_height=band["max_obstacle_height"], floor_height=floor)
    return z_lo, z_hi, {"free_space": params.free_space, **report}


def _slabs(params: FreeSpaceParams) -> int:
    """Slabs of the band: ``band_slabs`` for ``free_space: column``, one for ``band``."""
    return params.band_slabs if params.free_space == "column" else 1


# -- grid.counters -------------------------------------------------------------------------------------


class CountersParams(ExtentParams, FreeSpaceParams):
    resolution: float = param(0.1, unit="units/cell", gt=0,
                              description="cell size (m per cell for metric maps; 1/scale_factor of the source)")
    local_counters: bool = param(True, description="at most one vote per cell per keyframe, occupied wins")
    ground_rays: bool = param(True, description="ground points also clear their ray (False: visit own cell only)")
    threads: int = param(0, ge=0, le=256, description="kernel threads (0 = all cores)")
    # issue 12 item 7: one long sequence across workers
    partitions: int = param(1, ge=1, le=1024, description="split the frames into this many contiguous chunks, "
                                                         "counted on worker processes and summed (same map)")
    partition_executor: Literal["local", "dask"] = param(
        "local", description="partitions > 1: a local process pool, or Dask (the current client, else a "
                             "LocalCluster)")
    column_free: Literal["any", "bottom"] = param(
        "any", description="free_space column: a cell with no obstacle vote in any slab is free when a slab was "
                           "visited (any) or only when its bottom slab was (bottom: a ray reached the band's bottom "
                           "there, not only passed over an island top or a seat)")
    free_margin: float = param(0.0, unit="units", ge=0, allow_inf_nan=False,
                               description="a cell within this distance (cell centres, map units as resolution; m "
                                           "with length_units m) of a cell with an obstacle vote, and with none "
                                           "itself, gets no free evidence: its visits are dropped (unknown). "
                                           "A sparse map's keypoints sample a surface cells apart (0: off)")

    @model_validator(mode="after")
    def _check_partitions(self) -> CountersParams:
        if self.partitions > 1 and self.free_space != "footprint":
            raise ValueError("partitions > 1 needs free_space: footprint (the band kernel is not partitioned)")
        if self.column_free != "any" and self.free_space != "column":
            raise ValueError(f"column_free {self.column_free!r} needs free_space: column (got {self.free_space!r})")
        return self


def _check_counters_cloud(cloud: PointMap) -> None:
    import numpy as np

    if cloud.up != "+z":
        raise ValueError(f"cloud is not in the z-up ground frame (up is {cloud.up!r}); "
                         "add a transform.ground_frame stage before it")
    if cloud.n_frames == 0:
        raise ValueError("cloud has no frames (empty trajectory)")
    if cloud.n_observations == 0:
        raise ValueError("cloud has no observations: no frame observes any point (empty cloud?)")
    if not np.isfinite(cloud.frame_position).all():
        bad = int(np.flatnonzero(~np.isfinite(cloud.frame_position).all(axis=1))[0])
        raise ValueError(f"frame {bad} (t={cloud.frame_time[bad]}) has a non-finite position")


@stage("grid.counters", version=2, params=CountersParams, inputs=("cloud",), outputs=("counters",),
       description="Bresenham ray casting of keyframe→point rays into visit/occupied counters")
def run_counters(inputs: dict, params: CountersParams) -> dict:
    from stages.grid.counters import count_observations, counter_geometry
    from stages.grid.geometry import fixed_geometry
    from stages.transform.observation_range import metres_per_unit

    cloud: PointMap = inputs["cloud"]
    _check_counters_cloud(cloud)
    if params.extent == "fixed":
        geometry = fixed_geometry(params.x_min, params.x_max, params.y_min, params.y_max, params.resolution)
    else:
        geometry = counter_geometry(cloud, resolution=params.resolution, padding=params.padding)
        if geometry.width * geometry.height > params.max_cells:
            raise ValueError(f"automatic extent gives {geometry.width}x{geometry.height} cells; "
                             "raise 'resolution' or use a fixed extent")
    geometry = dataclasses.replace(geometry, metres_per_unit=metres_per_unit(cloud))  # the scale travels on
    with progress_callback() as progress:
        if params.free_space != "footprint":
            from stages.grid.slabs import count_observations_column  # column kernels: only this path loads them

            z_lo, z_hi, band_report = _band(cloud, params)
            counters, report = count_observations_column(cloud, geometry, z_lo=z_lo, z_hi=z_hi, n_slabs=_slabs(params),
                                                         require_bottom=params.column_free == "bottom",
                                                         ground_end=params.ground_end == "visit",
                                                         local=params.local_counters, ground_rays=params.ground_rays,
                                                         threads=params.threads or None, progress=progress)
            report = {**band_report, **report}
        elif params.partitions > 1:  # issue 12 item 7
            from stages.grid.partition import count_partitioned, partition_executor

            with partition_executor(params.partition_executor, params.partitions) as executor:
                counters, report = count_partitioned(cloud, geometry, chunks=params.partitions, executor=executor,
                                                     local=params.local_counters, ground_rays=params.ground_rays,
                                                     threads=params.threads or 1, progress=progress)
        else:
            counters, report = count_observations(cloud, geometry, local=params.local_counters,
                                                  ground_rays=params.ground_rays,
                                                  threads=params.threads or None, progress=progress)
    if report["rays"] == 0:
        raise ValueError("no observed point falls inside the grid extent "
                         f"(x[{geometry.origin_x:.3g}, ...], y[{geometry.origin_y:.3g}, ...])")
    if params.free_margin > 0:
        counters, report = _free_margin(cloud, counters, params, report)
    return {"counters": counters, "report": report}


def _free_margin(cloud: PointMap, counters: CounterGrid, params: CountersParams, report: dict
                 ) -> tuple[CounterGrid, dict]:
    """``free_margin``: no free evidence next to obstacle votes (:mod:`stages.grid.free_margin`)."""
    from stages.grid.free_margin import drop_free_near_obstacles
    from stages.transform.observation_range import lengths_in_map_units, metres_per_unit

    margin = lengths_in_map_units({"free_margin": params.free_margin}, units=params.length_units,
                                  metres_per_unit=metres_per_unit(cloud),
                                  context=": give load.orbslam its 'scale', or align the cloud to metric poses "
                                          "with transform.align_trajectory")["free_margin"]
    visit, dropped = drop_free_near_obstacles(counters.visit, counters.occupied,
                                              margin / counters.geometry.resolution)
    return (dataclasses.replace(counters, visit=visit),
            {**report, "free_margin": round(float(margin), 6), "free_margin_cells": dropped})


# -- grid.logodds --------------------------------------------------------------------------------------


class LogOddsParams(ExtentParams, FreeSpaceParams):
    source: Literal["auto", "scans", "cloud"] = param(
        "auto", description="map the laser scans or the 3D points (auto: scans when a stage made them)")
    variant: Literal["ray", "beam"] = param("ray", description="ray: ray casting (fast); beam: the source system's "
                                                               "per-cell cone model (slow reference, scans only)")
    resolution: float = param(0.05, unit="m/cell", gt=0, description="cell size")
    l_occ: float = param(1.0, description="log-odds of the model at a return (the source system: +1)")
    l_free: float = param(-1.0, description="log-odds of the model before a return (the source system: -1)")
    l0: float = param(0.0, description="prior log-odds (0: p = 0.5)")
    alpha: float = param(0.1, unit="m", gt=0, description="obstacle thickness α around a return")
    z_max: float = param(6.0, unit="m", gt=0, description="readings at or beyond are not returns (Kinect system: 6)")
    clear_range: float | None = param(None, unit="m", ge=0,
                                      description="no-returns and readings >= z_max clear this far (default z_max)")
    l_min: float = param(-2.0, description="clamp: lowest log-odds (p_occ 0.12)")
    l_max: float = param(3.5, description="clamp: highest log-odds (p_occ 0.97)")
    column_free: Literal["any", "bottom"] = param(
        "any", description="free_space column (3D points): a cell with no occupied slab is free when its observed "
                           "slabs are (any, OctoMap's projection) or only when its bottom slab is observed too "
                           "(bottom: a ray reached the band's bottom there, not only passed over a seat or a crate)")

    #: 16 bytes per cell of kernel state
    max_cells: ClassVar[int] = LOGODDS_MAX_CELLS

    @model_validator(mode="after")
    def _check_model(self) -> LogOddsParams:
        if not self.l_free < self.l0 < self.l_occ:
            raise ValueError(f"need l_free < l0 < l_occ (got l_free={self.l_free}, l0={self.l0}, l_occ={self.l_occ}): "
                             "a return must raise the occupancy and a pass lower it")
        if not self.l_min < self.l0 < self.l_max:
            raise ValueError(f"need l_min < l0 < l_max (got l_min={self.l_min}, l0={self.l0}, l_max={self.l_max})")
        if self.column_free != "any" and self.free_space != "column":
            raise ValueError(f"column_free {self.column_free!r} needs free_space: column (got {self.free_space!r})")
        return self


def _check_finite_poses(what: str, positions: np.ndarray, rotations: np.ndarray) -> None:
    import numpy as np

    bad = ~(np.isfinite(positions).all(axis=1) & np.isfinite(rotations).all(axis=(1, 2)))
    if bad.any():
        raise ValueError(f"{what} {int(np.flatnonzero(bad)[0])} has a non-finite pose")


def _logodds_source(inputs: dict, params: LogOddsParams) -> tuple[str, LaserScans | PointMap, np.ndarray]:
    """The source to map (``"scans"`` or ``"cloud"``), checked, and its sensors' ground-plane positions."""
    scans: LaserScans | None = inputs.get("scans")
    cloud: PointMap | None = inputs.get("cloud")
    which = params.source
    if which == "auto":
        which = "scans" if scans is not None else "cloud"
    source = scans if which == "scans" else cloud
    if source is None:
        raise ValueError(f"needs a {which!r} input but no earlier stage produces one "
                         "(add load.carmen or transform.depth_to_scan for scans, load.* for a cloud)")
    if which == "scans":
        if source.n_scans == 0:
            raise ValueError("no scans")
        _check_finite_poses("scan", source.sensor_position, source.sensor_rotation)
        return which, source, source.sensor_position[:, :2].copy()
    if source.up != "+z":
        raise ValueError(f"cloud is not in the z-up ground frame (up is {source.up!r}); "
                         "add a transform.ground_frame stage before it")
    if source.n_frames == 0 or source.n_observations == 0:
        raise ValueError("cloud has no frames or no observed points (was load.rgbd's output 'depth'? "
                         "then map its scans)")
    _check_finite_poses("frame", source.frame_position, source.frame_rotation)
    if params.variant == "beam":
        raise ValueError("variant 'beam' needs laser scans (source 'scans'), not 3D points")
    return which, source, source.frame_position[:, :2].copy()


def _logodds_grid(source: LaserScans | PointMap, params: LogOddsParams) -> GridGeometry:
    from stages.grid.geometry import fixed_geometry
    from stages.grid.logodds import logodds_geometry

    if params.extent == "fixed":
        geometry = fixed_geometry(params.x_min, params.x_max, params.y_min, params.y_max, params.resolution)
    else:
        geometry = logodds_geometry(source, resolution=params.resolution, padding=params.padding, z_max=params.z_max)
    if geometry.width * geometry.height > params.max_cells:
        raise ValueError(f"the extent gives {geometry.width}x{geometry.height} cells (max {params.max_cells:.3g}); "
                         "raise 'resolution' or use a fixed extent")
    return geometry


@stage("grid.logodds", version=3, params=LogOddsParams, optional_inputs=("scans", "cloud"),
       needs_one_of=("scans", "cloud"),
       outputs=("probability",),
       description="Log-odds occupancy, inverse range sensor model, of laser scans or 3D points (one update per "
                   "cell per frame, clamped)")
def run_logodds(inputs: dict, params: LogOddsParams) -> dict:
    from stages.grid.logodds import map_logodds, probability_from_logodds
    from stages.grid.slabs import map_logodds_slabs
    from stages.model import ProbabilityGrid
    from stages.transform.observation_range import metres_per_unit

    which, source, frame_xy = _logodds_source(inputs, params)
    geometry = _logodds_grid(source, params)
    geometry = dataclasses.replace(geometry, metres_per_unit=1.0 if which == "scans" else metres_per_unit(source))
    model = {"l_occ": params.l_occ, "l_free": params.l_free, "l0": params.l0, "alpha": params.alpha,
             "z_max": params.z_max, "clear_range": params.clear_range, "l_min": params.l_min, "l_max": params.l_max}
    band_report: dict = {}
    with progress_callback() as progress:
        if params.free_space != "footprint" and which == "cloud":
            z_lo, z_hi, band_report = _band(source, params)
            logodds, observed, report = map_logodds_slabs(source, geometry, z_lo=z_lo, z_hi=z_hi, progress=progress,
                                                          n_slabs=_slabs(params),
                                                          ground_end=params.ground_end == "visit",
                                                          require_bottom=params.column_free == "bottom", **model)
        else:
            logodds, observed, report = map_logodds(source, geometry, variant=params.variant, progress=progress,
                                                    **model)
    if report["known_cells"] == 0:
        raise ValueError("no beam reached the grid (every return beyond z_max, or outside a fixed extent)")
    p_free = probability_from_logodds(logodds, observed)
    return {"probability": ProbabilityGrid(geometry, p_free, frame_xy),
            "report": {"source": which, **band_report, **report}}

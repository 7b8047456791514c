"""``classify.*`` stages: label points as obstacle, ground (free-floor evidence) or ignored. The
algorithms are in :mod:`stages.classify`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pydantic import model_validator

from pipeline.params import HeightBandParams, StageParams, param
from pipeline.progress import progress_callback
from pipeline.registry import stage

if TYPE_CHECKING:
    from stages.model import PointMap

# the library functions (and with them NumPy) are imported inside the run wrappers: listing or validating
# stages loads none of them

#: the units of a stage's lengths (issue 10: a monocular map's metres need its scale)
LENGTH_UNITS_HELP = ("units of {}: map (the cloud's own units: SLAM units for a monocular map) or m (metres, "
                     "converted with the cloud's metric scale; an error when it is unknown)")
_NO_SCALE = (": give load.orbslam its 'scale', or align the cloud to metric poses with "
             "transform.align_trajectory")


def _in_map_units(cloud: PointMap, units: str, **lengths: float | None) -> dict:
    from stages.transform.observation_range import lengths_in_map_units, metres_per_unit

    return lengths_in_map_units(lengths, units=units, metres_per_unit=metres_per_unit(cloud), context=_NO_SCALE)


def _need_ground_frame(cloud: PointMap) -> None:
    if cloud.up != "+z":
        raise ValueError(f"cloud is not in the z-up ground frame (up is {cloud.up!r}); add "
                         "transform.ground_frame or transform.align_floor before it")
    if cloud.n_points == 0:
        raise ValueError("cloud has no points (empty cloud)")


class HeightParams(HeightBandParams):
    height_reference: Literal["floor", "sensor"] = param(
        "floor", description="heights above the floor (z = 0, after transform.align_floor), or relative "
                             "to the observing sensors (the source system's camera-frame test)")
    min_obstacle_height: float = param(0.05, unit="units",
                                       description="below: ground (adds visits only); sensor reference: "
                                                   "negative, e.g. -1.5 m for a camera 1.6 m up")
    max_obstacle_height: float = param(2.0, unit="units",
                                       description="above: ignored (ceilings, overhangs above the robot)")
    floor_height: float | None = param(None, unit="units", allow_inf_nan=False,
                                       description="map z of the floor (default 0: the floor as "
                                                   "transform.align_floor leaves it)")
    length_units: Literal["map", "m"] = param(
        "map", description=LENGTH_UNITS_HELP.format("min/max_obstacle_height and floor_height"))


@stage("classify.height", version=1, params=HeightParams, inputs=("cloud",), outputs=("cloud",),
       description="Height band: below min → ground (visits only), between → obstacle, above max → ignored")
def run_height(inputs: dict, params: HeightParams) -> dict:
    from stages.classify.height import class_counts, height_band_classes, point_heights
    from stages.model import IGNORED

    cloud: PointMap = inputs["cloud"]
    _need_ground_frame(cloud)
    band = _in_map_units(cloud, params.length_units, min_obstacle_height=params.min_obstacle_height,
                         max_obstacle_height=params.max_obstacle_height, floor_height=params.floor_height)
    heights = point_heights(cloud, params.height_reference)
    if band["floor_height"] is not None:
        heights = heights - band["floor_height"]
    classes = height_band_classes(heights, min_obstacle_height=band["min_obstacle_height"],
                                  max_obstacle_height=band["max_obstacle_height"])
    # a point another stage already ignored stays ignored
    classes[cloud.point_class == IGNORED] = IGNORED
    return {"cloud": cloud.replace(point_class=classes), "report": class_counts(classes)}


class SlopeParams(StageParams):
    normal_thresh_deg: float = param(75.0, unit="deg", gt=0, lt=90,
                                     description="horizontal (→ ground) if the normal is within 90° - this of up")
    search: Literal["hybrid", "knn"] = param("hybrid", description="Open3D KD-tree search for the normals")
    radius: float = param(0.25, unit="units", gt=0, description="hybrid search radius")
    max_nn: int = param(20, ge=3, le=1000, description="neighbours (hybrid: at most; knn: exactly)")
    scope: Literal["map", "keyframe"] = param(
        "map", description="normals on the whole map, or within each keyframe's visible points (mean angle)")
    ground_tolerance: float | None = param(None, unit="units", ge=0, allow_inf_nan=False,
                                           description="a horizontal point is ground only this close to the floor "
                                                       "(a table top in the band stays an obstacle; None: any height)")
    floor_height: float = param(0.0, unit="units", allow_inf_nan=False,
                                description="map z of the floor for ground_tolerance (0: as transform.align_floor "
                                            "leaves it)")
    length_units: Literal["map", "m"] = param(
        "map", description=LENGTH_UNITS_HELP.format("radius, ground_tolerance and floor_height"))


@stage("classify.slope", version=2, params=SlopeParams, inputs=("cloud",), outputs=("cloud",),
       description="Open3D normals (KD-tree); obstacle points on horizontal surfaces become ground")
def run_slope(inputs: dict, params: SlopeParams) -> dict:
    from stages.classify.height import class_counts
    from stages.classify.slope import mean_slope_angles, per_frame_slope_angles, slope_angles, slope_classes
    from stages.model import GROUND, OBSTACLE

    cloud: PointMap = inputs["cloud"]
    _need_ground_frame(cloud)
    lengths = _in_map_units(cloud, params.length_units, radius=params.radius,
                            ground_tolerance=params.ground_tolerance, floor_height=params.floor_height)
    radius = lengths["radius"] if params.search == "hybrid" else None
    if params.scope == "map":
        theta = slope_angles(cloud.points, radius=radius, max_nn=params.max_nn)
    else:
        with progress_callback() as progress:
            theta_sum, votes = per_frame_slope_angles(cloud, radius=radius, max_nn=params.max_nn, progress=progress)
        theta = mean_slope_angles(theta_sum, votes)
    classes = slope_classes(theta, cloud.point_class, normal_thresh_deg=params.normal_thresh_deg,
                            heights=cloud.points[:, 2] - lengths["floor_height"],
                            ground_tolerance=lengths["ground_tolerance"])
    report = class_counts(classes)
    report["to_ground"] = int(((classes == GROUND) & (cloud.point_class == OBSTACLE)).sum())
    if params.ground_tolerance is not None:
        kept = slope_classes(theta, cloud.point_class, normal_thresh_deg=params.normal_thresh_deg)
        report["horizontal_kept_obstacle"] = int(((kept == GROUND) & (classes == OBSTACLE)).sum())
    return {"cloud": cloud.replace(point_class=classes), "report": report}


class FloorBandParams(StageParams):
    camera_height: float | None = param(
        None, unit="units", gt=0, allow_inf_nan=False,
        description="the cameras' height above the floor (default: from the data, the most frequent drop of the "
                    "observed points below their cameras); the report prints the value in effect")
    ground_below: float = param(0.5, ge=0, allow_inf_nan=False,
                                description="camera heights above the floor: below → ground (visits only)")
    obstacle_up_to: float = param(2.0, gt=0, allow_inf_nan=False,
                                  description="camera heights above the floor: up to → obstacle, above → ignored")
    lone_radius: float = param(0.5, ge=0, allow_inf_nan=False,
                               description="camera heights: an obstacle point with no other one this close is "
                                           "ignored (a bad monocular triangulation; 0: keep every point)")
    footprint_radius: float = param(0.0, ge=0, allow_inf_nan=False,
                                    description="camera heights: obstacle points this close to a camera's path in "
                                                "the ground plane are ignored (where the vehicle was; 0: off)")
    length_units: Literal["map", "m"] = param("map", description=LENGTH_UNITS_HELP.format("camera_height"))

    @model_validator(mode="after")
    def _band_order(self) -> FloorBandParams:
        if not self.ground_below < self.obstacle_up_to:
            raise ValueError(f"'ground_below' ({self.ground_below}) must be < 'obstacle_up_to' "
                             f"({self.obstacle_up_to})")
        return self


@stage("classify.floor_band", version=1, params=FloorBandParams, inputs=("cloud",), outputs=("cloud",),
       description="Height band in camera heights above the floor found under the cameras (no metric scale "
                   "needed): below → ground, within → obstacle, above → ignored; lone points ignored")
def run_floor_band(inputs: dict, params: FloorBandParams) -> dict:
    from stages.classify.floor_band import camera_height, floor_band_classes, footprint_points, lone_points, point_drops
    from stages.classify.height import class_counts
    from stages.model import IGNORED

    cloud: PointMap = inputs["cloud"]
    _need_ground_frame(cloud)
    drops = point_drops(cloud)
    height, rule, share = _in_map_units(cloud, params.length_units, h=params.camera_height)["h"], "given", None
    if height is None:
        height, share = camera_height(drops)
        rule = "most frequent drop below the cameras"
    classes = floor_band_classes(drops, height, ground_below=params.ground_below,
                                 obstacle_up_to=params.obstacle_up_to)
    classes[cloud.point_class == IGNORED] = IGNORED  # a point another stage already ignored stays ignored
    lone = lone_points(cloud.points, classes, params.lone_radius * height)
    classes[lone] = IGNORED
    footprint = footprint_points(cloud.points, classes, cloud.frame_position, params.footprint_radius * height)
    classes[footprint] = IGNORED
    report = {"camera_height": round(height, 6), "camera_height_rule": rule,
              "floor_share": None if share is None else round(share, 3),
              "ground_below": round(params.ground_below * height, 6),
              "obstacle_up_to": round(params.obstacle_up_to * height, 6), **class_counts(classes),
              "lone": int(lone.sum()), "footprint": int(footprint.sum())}
    return {"cloud": cloud.replace(point_class=classes), "report": report}

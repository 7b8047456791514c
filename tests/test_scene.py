"""load.synthetic: the procedural building, its sensors and its exact ground truth; the embedded demo's scores.

The small fixtures render 160 × 120 depth images (a quarter-size Kinect) to stay fast; the demo fixture
runs the embedded default once, end to end, and several tests read its outputs.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.cli import demo_config
from pipeline.config import load_config
from pipeline.errors import ConfigError
from pipeline.runner import run_pipeline
from stages.model import FREE, OCCUPIED, UNKNOWN, TernaryGrid
from stages.synthetic.building import make_scene, raycasting_scene
from stages.synthetic.generate import generate
from stages.synthetic.layout import LATTICE
from stages.synthetic.sensors import DepthCamera, cast_laser_scans, depth_noise_sigma, render_depth
from stages.synthetic.truth import ground_truth_cells, scene_geometry

SMALL = DepthCamera(160, 120, 131.25, 131.25, 79.5, 59.5)  # the Kinect's field of view at a quarter of its size
SMALL_KW = {"width": 160, "height": 120, "fx": 131.25, "fy": 131.25, "cx": 79.5, "cy": 59.5}


def small(**kw):
    args = {"frames": 12, "keyframes": 6, "camera": SMALL, **kw}
    return generate(**args)


@pytest.fixture(scope="module")
def scene():
    return make_scene()


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The embedded default, run once (no cache shared with the user)."""
    out = tmp_path_factory.mktemp("demo")
    cfg = load_config(demo_config(), output_dir=out / "out", cache_dir=out / "cache")
    return run_pipeline(cfg, echo=None)


def cell_at(grid: TernaryGrid, x: float, y: float) -> int:
    ix, iy = grid.geometry.cell_of(np.array([[x, y]]))[0]
    return int(grid.cells[iy, ix])


def footprint_cells(grid: TernaryGrid, box: np.ndarray, inset: float = 0.0) -> np.ndarray:
    """Values of the cells whose centres lie in the box's footprint shrunk by ``inset`` metres."""
    g = grid.geometry
    xs = g.origin_x + (np.arange(g.width) + 0.5) * g.resolution
    ys = g.origin_y + (np.arange(g.height) + 0.5) * g.resolution
    ix = np.flatnonzero((xs > box[0] + inset) & (xs < box[3] - inset))
    iy = np.flatnonzero((ys > box[1] + inset) & (ys < box[4] - inset))
    return grid.cells[np.ix_(iy, ix)]


# -- the scene ---------------------------------------------------------------------------------------


def test_the_scene_is_deterministic_for_a_seed():
    a, b, c = small(seed=3), small(seed=3), small(seed=4)
    assert np.array_equal(a.scene.boxes, b.scene.boxes)
    assert np.array_equal(a.depth.depth, b.depth.depth)
    assert np.array_equal(a.cloud.points, b.cloud.points) and np.array_equal(a.cloud.obs_point, b.cloud.obs_point)
    assert np.array_equal(a.scans.ranges, b.scans.ranges, equal_nan=True)
    assert np.array_equal(a.truth.cells, b.truth.cells)
    assert a.scene.boxes.shape != c.scene.boxes.shape or not np.allclose(a.scene.boxes, c.scene.boxes)


def test_the_loop_passes_every_doorway_and_keeps_clear_of_the_walls(scene):
    assert len(scene.rooms) == 4 and len(scene.doors) == 4  # a ring of four rooms: four doorways
    for door in scene.doors:  # the path crosses each doorway's opening
        inside = ((scene.path[:, 0] >= door[0]) & (scene.path[:, 0] <= door[2])
                  & (scene.path[:, 1] >= door[1]) & (scene.path[:, 1] <= door[3]))
        assert inside.any(), door
    walls = scene.boxes_of("wall")
    for box in walls:  # nowhere is the camera inside (or within 0.3 m of) a wall
        dx = np.maximum(np.maximum(box[0] - scene.path[:, 0], scene.path[:, 0] - box[3]), 0)
        dy = np.maximum(np.maximum(box[1] - scene.path[:, 1], scene.path[:, 1] - box[4]), 0)
        assert np.hypot(dx, dy).min() > 0.3
    assert np.allclose(scene.positions[:, 2], 1.3)
    forward = scene.rotations[:, :, 2]
    assert np.allclose(np.degrees(np.arcsin(-forward[:, 2])), 12.0)  # looking 12° down
    # looking ahead: the optical axis points along the direction of travel
    step = np.roll(scene.positions[:, :2], -1, axis=0) - scene.positions[:, :2]
    cos = np.einsum("ij,ij->i", step / np.linalg.norm(step, axis=1, keepdims=True),
                    forward[:, :2] / np.linalg.norm(forward[:, :2], axis=1, keepdims=True))
    assert np.median(cos) > 0.95


def test_every_face_lies_off_the_cell_borders_of_the_ground_truth(scene):
    geometry = scene_geometry(scene, resolution=0.05)
    assert abs(geometry.origin_x / geometry.resolution - round(geometry.origin_x / geometry.resolution)) < 1e-9
    assert abs(geometry.origin_y / geometry.resolution - round(geometry.origin_y / geometry.resolution)) < 1e-9
    boxes = scene.boxes[np.array(scene.labels) != "socket"]  # 2 cm plates on the walls
    faces = np.concatenate([boxes[:, [0, 3]].ravel(), boxes[:, [1, 4]].ravel()])
    k = faces / LATTICE
    assert np.allclose(k - np.floor(k), 0.5)  # half a 5 cm cell off every border


# -- the ground truth ------------------------------------------------------------------------------------


def test_the_table_is_free_under_its_top_below_the_band_and_occupied_within(scene):
    geometry = scene_geometry(scene, resolution=0.05)
    below = TernaryGrid(geometry, ground_truth_cells(scene, geometry, min_obstacle_height=0.1,
                                                     max_obstacle_height=0.6), np.zeros(geometry.shape))
    within = TernaryGrid(geometry, ground_truth_cells(scene, geometry, min_obstacle_height=0.1,
                                                      max_obstacle_height=0.8), np.zeros(geometry.shape))
    tables = scene.piece_boxes("table")
    assert tables, "room 0 always has a table"
    labels = np.array(scene.labels)
    for table in tables:
        top = table[table[:, 5] == table[:, 5].max()][0]
        legs = table[table[:, 5] < top[2] + 1e-9]
        assert len(legs) == 4 and math.isclose(top[5], 0.75) and top[2] > 0.6
        centre = ((top[0] + top[3]) / 2, (top[1] + top[4]) / 2)
        assert cell_at(below, *centre) == FREE  # a 0.6 m robot drives under the top
        assert (footprint_cells(below, top, inset=0.15) == FREE).all()
        assert cell_at(within, *centre) == OCCUPIED  # the top is within a 0.8 m band
        assert (footprint_cells(within, top) == OCCUPIED).all()
        for leg in legs:
            for grid in (below, within):
                assert cell_at(grid, (leg[0] + leg[3]) / 2, (leg[1] + leg[4]) / 2) == OCCUPIED
    assert {"table_leg", "table_top"} <= set(labels)


def test_the_shelf_is_occupied_over_its_footprint(scene):
    geometry = scene_geometry(scene, resolution=0.05)
    shelves = scene.piece_boxes("shelf")
    assert shelves, "room 1 always has a shelf"
    for band in ((0.1, 0.6), (0.05, 0.3), (1.0, 1.9)):
        grid = TernaryGrid(geometry, ground_truth_cells(scene, geometry, min_obstacle_height=band[0],
                                                        max_obstacle_height=band[1]), np.zeros(geometry.shape))
        for shelf in shelves:
            outline = np.concatenate([shelf[:, :3].min(axis=0), shelf[:, 3:].max(axis=0)])
            assert (footprint_cells(grid, outline) == OCCUPIED).all(), band  # no robot gets under it


def test_the_ground_truth_is_free_in_the_building_unknown_outside_and_follows_the_band(scene):
    geometry = scene_geometry(scene, resolution=0.05, padding=0.5)
    cells = ground_truth_cells(scene, geometry, min_obstacle_height=0.1, max_obstacle_height=0.6)
    grid = TernaryGrid(geometry, cells, np.zeros(geometry.shape))
    f = scene.footprint
    assert cell_at(grid, f[0] - 0.2, f[1] - 0.2) == UNKNOWN and cell_at(grid, f[2] + 0.2, f[3] + 0.2) == UNKNOWN
    assert set(np.unique(cells[0])) == {UNKNOWN}  # the padding row
    room = scene.rooms[0]
    assert cell_at(grid, (room[0] + room[2]) / 2, (room[1] + room[3]) / 2) in (FREE, OCCUPIED)
    for door in scene.doors:  # a doorway is free at robot heights: the lintel is above the band ...
        assert cell_at(grid, (door[0] + door[2]) / 2, (door[1] + door[3]) / 2) == FREE
    tall = ground_truth_cells(scene, geometry, min_obstacle_height=0.1, max_obstacle_height=2.2)
    for door in scene.doors:  # ... and within a band that reaches it
        ix, iy = geometry.cell_of(np.array([[(door[0] + door[2]) / 2, (door[1] + door[3]) / 2]]))[0]
        assert tall[iy, ix] == OCCUPIED
    with pytest.raises(ValueError, match="must be <"):
        ground_truth_cells(scene, geometry, min_obstacle_height=0.6, max_obstacle_height=0.6)


# -- the sensors ---------------------------------------------------------------------------------------


def test_depth_noise_follows_the_documented_model(scene):
    rc = raycasting_scene(scene)
    one = make_scene(frames=3)
    noisy, _ = render_depth(one, rc, camera=SMALL, noise=1.0, missing_fraction=0.0, seed=5)
    exact, _ = render_depth(one, rc, camera=SMALL, noise=0.0, missing_fraction=0.0, seed=5)
    both = (noisy > 0) & (exact > 0)
    z = exact[both] / 1000.0
    diff = (noisy[both].astype(np.float64) - exact[both]) / 1000.0
    for lo, hi in ((1.0, 2.0), (2.0, 3.0), (3.0, 4.5)):
        sel = (z >= lo) & (z < hi)
        assert sel.sum() > 200
        expected = np.sqrt(np.mean(depth_noise_sigma(z[sel]) ** 2))
        assert abs(diff[sel].std() / expected - 1) < 0.15, (lo, hi)
    assert math.isclose(depth_noise_sigma(np.array(0.4)), 0.0012)


def test_missing_returns_and_no_returns_are_counted():
    out = small(missing_fraction=0.2, make_cloud=False, make_scans=False)
    depth, report = out.depth.depth, out.report
    zeros = int((depth == 0).sum())
    assert zeros == report["no_return"] + report["missing_returns"]
    assert report["valid_depth"] == depth.size - zeros and report["depth_pixels"] == depth.size
    in_range = depth.size - report["no_return"]
    assert 0.19 < report["missing_returns"] / in_range < 0.3  # 20 % random dropout, plus grazing surfaces
    none = small(missing_fraction=0.0, max_incidence_deg=90.0, make_cloud=False, make_scans=False)
    assert none.report["missing_returns"] == 0


def test_the_laser_passes_over_the_crate_and_under_the_table_top(scene):
    scans, report = cast_laser_scans(scene, height=0.3, noise=0.0)
    assert report["scans"] == len(scene.positions) and scans.ranges.shape == (len(scene.positions), 360)
    ends = scans.sensor_position[:, None, :2] + np.where(np.isfinite(scans.ranges), scans.ranges, 0)[..., None] * \
        np.stack([np.cos(scene.heading()[:, None] + scans.angles()[None]),
                  np.sin(scene.heading()[:, None] + scans.angles()[None])], axis=-1)
    ends = ends[np.isfinite(scans.ranges)]

    def hits_in(box, inset=0.01):
        return int(((ends[:, 0] > box[0] + inset) & (ends[:, 0] < box[3] - inset)
                    & (ends[:, 1] > box[1] + inset) & (ends[:, 1] < box[4] - inset)).sum())

    crates = scene.piece_boxes("crate")
    assert crates, "seed 0 has a crate"
    assert all(hits_in(c[0], inset=-0.01) == 0 for c in crates)  # 0.2 m high: the laser at 0.3 m misses it
    leg_hits = []
    for table in scene.piece_boxes("table"):
        top = table[np.argmax(table[:, 5])]
        legs = table[table[:, 5] < top[2] + 1e-9]
        leg_hits.append(sum(hits_in(leg, inset=-0.005) for leg in legs))
        inner = np.array([top[0] + 0.12, top[1] + 0.12, 0, top[3] - 0.12, top[4] - 0.12, 0])
        assert hits_in(inner) == 0  # nothing under the top stops the beam ...
    assert max(leg_hits) > 0  # ... but the legs do
    shelf = scene.piece_boxes("shelf")[0]
    outline = np.concatenate([shelf[:, :3].min(axis=0), shelf[:, 3:].max(axis=0)])
    assert hits_in(outline, inset=-0.01) > 0  # the shelf stops the laser


def test_sparse_points_lie_on_edges_and_are_seen_where_they_are_observed():
    exact = generate(frames=40, keyframes=40, camera=SMALL, feature_noise=0.0, outlier_fraction=0.0,
                     make_depth=False, make_scans=False)
    scene, cloud = exact.scene, exact.cloud
    assert cloud.n_points > 100 and cloud.n_observations >= 2 * cloud.n_points  # min_observations = 2
    # every point is on an edge of a box: on the boundary of two of its three coordinate ranges
    boxes = scene.boxes
    p = cloud.points
    on_lo = np.abs(p[:, None, :] - boxes[None, :, :3]) < 1e-6
    on_hi = np.abs(p[:, None, :] - boxes[None, :, 3:]) < 1e-6
    within = (p[:, None, :] >= boxes[None, :, :3] - 1e-6) & (p[:, None, :] <= boxes[None, :, 3:] + 1e-6)
    on_edge = (within.all(axis=2) & ((on_lo | on_hi).sum(axis=2) >= 2)).any(axis=1)
    assert on_edge.all()
    # an observation is in the keyframe's image and range
    rel = p[cloud.obs_point] - cloud.frame_position[cloud.obs_frame]
    cam = np.einsum("nji,nj->ni", cloud.frame_rotation[cloud.obs_frame], rel)
    u = SMALL.fx * cam[:, 0] / cam[:, 2] + SMALL.cx
    v = SMALL.fy * cam[:, 1] / cam[:, 2] + SMALL.cy
    assert (cam[:, 2] > 0).all() and (u >= 0).all() and (u <= 159).all() and (v >= 0).all() and (v <= 119).all()
    assert (np.linalg.norm(rel, axis=1) <= 6.0).all()
    # with the default noise and outliers
    noisy = generate(frames=40, keyframes=40, camera=SMALL, make_depth=False, make_scans=False)
    assert noisy.report["outliers"] == round(0.02 * (noisy.cloud.n_points - noisy.report["outliers"]))
    true_pts = noisy.cloud.points[: noisy.cloud.n_points - noisy.report["outliers"]]
    d = np.abs(true_pts[:, None, :] - np.concatenate([boxes[:, :3], boxes[:, 3:]])[None])  # to any face plane
    assert np.median(np.sort(d.min(axis=1), axis=1)[:, :2].max(axis=1)) < 0.03  # ≈ 1 cm noise about the edges


def test_bad_params_are_reported_naming_the_param():
    base = {"stages": [{"stage": "load.synthetic", "params": {}}]}

    def problem(params):
        data = {"stages": [{"stage": "load.synthetic", "params": params}]}
        with pytest.raises(ConfigError) as err:
            load_config(data)
        return str(err.value)

    load_config(base)
    assert "'keyframes' (50) must be <= 'frames' (40)" in problem({"frames": 40, "keyframes": 50})
    assert "reference_area 'observed' needs the depth frames" in problem({"make_depth": False})
    assert "'door_height' (2.7) must be < 'wall_height' (2.6)" in problem({"door_height": 2.7})
    assert "param 'rooms_x'" in problem({"rooms_x": 4})
    assert "unknown param 'room_size'" in problem({"room_size": 4.0})


# -- the embedded demo -----------------------------------------------------------------------------------


def test_demo_outputs_match_the_documented_camera(demo):
    depth = demo["scene"]["depth"]
    assert depth.depth.shape == (90, 480, 640) and depth.depth.dtype == np.uint16
    assert (depth.fx, depth.fy, depth.cx, depth.cy, depth.depth_scale) == (525.0, 525.0, 319.5, 239.5, 1000.0)
    valid = depth.depth[depth.depth > 0] / 1000.0
    assert valid.min() >= 0.4 - 5 * depth_noise_sigma(0.4) - 0.001
    assert valid.max() <= 6.0 + 5 * depth_noise_sigma(6.0)
    truth = demo["scene"]["reference"]
    for grid in (demo["sparse.map"]["ternary"], demo["depth.map"]["ternary"]):  # one lattice for all maps
        offset = (np.array([grid.geometry.origin_x, grid.geometry.origin_y])
                  - [truth.geometry.origin_x, truth.geometry.origin_y]) / truth.geometry.resolution
        assert grid.geometry.resolution == truth.geometry.resolution and np.allclose(offset, np.round(offset))
    names = [r.name for r in demo.records]
    assert [n for n in names if n.startswith("score.")] == [
        "score.sparse_vs_truth", "score.depth_vs_truth", "score.sparse_vs_observable", "score.depth_vs_observable",
        "score.sparse_vs_depth"]


def _on_truth_lattice(grid: TernaryGrid, truth: TernaryGrid) -> np.ndarray:
    g, t = grid.geometry, truth.geometry
    dx = round((g.origin_x - t.origin_x) / t.resolution)
    dy = round((g.origin_y - t.origin_y) / t.resolution)
    out = np.full(t.shape, UNKNOWN, np.int8)
    ys, xs = np.mgrid[0:g.height, 0:g.width]
    tx, ty = xs + dx, ys + dy
    ok = (tx >= 0) & (tx < t.width) & (ty >= 0) & (ty < t.height)
    out[ty[ok], tx[ok]] = grid.cells[ys[ok], xs[ok]]
    return out


def test_the_depth_map_is_accurate_and_complete_on_the_observed_area(demo, capsys):
    truth = demo["scene"]["reference"]  # known where the depth camera saw: the observed area
    observed = truth.cells != UNKNOWN
    scores = {}
    for name in ("depth.map", "sparse.map"):
        cells = _on_truth_lattice(demo[name]["ternary"], truth)
        known = (cells != UNKNOWN) & observed
        completeness = known.sum() / observed.sum()
        accuracy = (cells[known] == truth.cells[known]).mean()
        record = next(r for r in demo.records if r.name == f"score.{name.split('.')[0]}_vs_truth")
        assert math.isclose(record.report["completeness"], completeness, abs_tol=1e-3)
        assert math.isclose(record.report["accuracy"], accuracy, abs_tol=1e-3)
        scores[name] = (completeness, accuracy)
    with capsys.disabled():
        print(f"\n  demo: depth map completeness {scores['depth.map'][0]:.3f} accuracy {scores['depth.map'][1]:.3f}; "
              f"sparse map completeness {scores['sparse.map'][0]:.3f} accuracy {scores['sparse.map'][1]:.3f}")
    assert scores["depth.map"][0] >= 0.99 and scores["depth.map"][1] >= 0.99
    assert scores["sparse.map"][1] > 0.9  # the sparse map knows less, and what it knows is mostly free space
    # the sparse map pinned (the demo is deterministic; printed values 0.574 / 0.996, so +-0.0015 holds them
    # with rounding to spare): a change to p_free, the thresholds or the ray casting moves these (issue 16).
    # Issue 10 (band free space, ground_end ray, free_margin 0.20, thresholds 1.0 / 0.99) moved them from
    # 0.861 / 0.969: the sparse map knows less and is right about more (false_free 0.381 -> 0.028)
    assert math.isclose(scores["sparse.map"][0], 0.574, abs_tol=0.0015), scores["sparse.map"]
    assert math.isclose(scores["sparse.map"][1], 0.996, abs_tol=0.0015), scores["sparse.map"]
    # the depth map pinned too (3D points, column free space; printed 0.995 / 0.995)
    assert math.isclose(scores["depth.map"][0], 0.9953, abs_tol=0.0015), scores["depth.map"]
    assert math.isclose(scores["depth.map"][1], 0.9947, abs_tol=0.0015), scores["depth.map"]
    out = demo.config.output_dir
    metrics = json.loads((out / "depth_vs_truth.json").read_text())
    assert math.isclose(metrics["metrics"]["accuracy"], scores["depth.map"][1], abs_tol=1e-3)
    for stem in ("sparse_map", "depth_map"):
        assert (out / f"{stem}.yaml").is_file() and (out / f"{stem}.pgm").is_file() and (out / f"{stem}.png").is_file()


def test_the_depth_map_sees_under_the_table_and_not_into_the_shelf(demo):
    scene = make_scene()  # the demo's scene: seed 0, default sizes
    depth_map = demo["depth.map"]["ternary"]
    seen_under = []
    for table in scene.piece_boxes("table"):
        top = table[np.argmax(table[:, 5])]
        under = footprint_cells(depth_map, top, inset=0.15)
        seen_under.append((under == FREE).mean())
        assert not (under == OCCUPIED).any()
    assert max(seen_under) > 0.5  # the camera looked under a table, and the map cleared the floor there
    for shelf in scene.piece_boxes("shelf"):
        outline = np.concatenate([shelf[:, :3].min(axis=0), shelf[:, 3:].max(axis=0)])
        inside = footprint_cells(depth_map, outline, inset=0.03)
        # the camera sees some way into the open compartments, but the front is an obstacle
        assert (inside == OCCUPIED).sum() >= 5 and (inside == FREE).mean() < 0.25

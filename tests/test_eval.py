"""Map evaluation: metrics on hand-made grids with known answers, the map_server reader against the Nav2
judge, resampling, the three alignments, navigability on hand-made mazes, transform.align_trajectory,
the eval stages in a pipeline and ``cloudgrid compare`` (results and one-line errors)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import load_config
from pipeline.errors import ConfigError, InputFileError, StageError
from pipeline.runner import run, run_pipeline
from stages.eval.align import align_by_image, similarity_from_trajectories
from stages.eval.files import OVERLAY_COLOURS
from stages.eval.metrics import compare_maps, map_metrics
from stages.eval.navigability import inflate_obstacles, navigability, waypoint_indices
from stages.eval.resample import known_bounds, lattice_covering, resample_cells
from stages.io.map_reader import read_map_server
from stages.io.map_writer import write_map_server
from stages.model import FREE, OCCUPIED, UNKNOWN, GridGeometry, PointMap, TernaryGrid
from stages.transform.similarity import align_to_trajectory, read_ground_truth, umeyama

RES = 0.05


def grid(cells: np.ndarray, *, origin=(0.0, 0.0), res: float = RES, frame_xy=None) -> TernaryGrid:
    cells = np.asarray(cells, np.int8)
    p = np.where(cells == UNKNOWN, np.nan, np.where(cells == OCCUPIED, 0.0, 1.0)).astype(np.float32)
    xy = np.zeros((0, 2)) if frame_xy is None else np.asarray(frame_xy, float)
    return TernaryGrid(GridGeometry(origin[0], origin[1], res, cells.shape[1], cells.shape[0]), cells, p, xy)


def room_cells() -> np.ndarray:
    """An asymmetric room: walls, two boxes and a short wall (no rotational symmetry)."""
    c = np.full((140, 200), UNKNOWN, np.int8)
    c[10:130, 10:190] = FREE
    c[10, 10:190] = c[129, 10:190] = OCCUPIED
    c[10:130, 10] = c[10:130, 189] = OCCUPIED
    c[40:60, 40:70] = OCCUPIED
    c[90:100, 120:170] = OCCUPIED
    c[20:50, 150] = OCCUPIED
    return c


def similarity(scale: float, angle_deg: float, tx: float, ty: float) -> np.ndarray:
    a = math.radians(angle_deg)
    return np.array([[scale * math.cos(a), -scale * math.sin(a), tx], [scale * math.sin(a), scale * math.cos(a), ty],
                     [0, 0, 1.0]])


def moved(ref: TernaryGrid, transform: np.ndarray, res: float | None = None) -> TernaryGrid:
    """``ref`` carried by ``transform`` into a new frame, on a lattice covering it."""
    res = res or ref.geometry.resolution * math.sqrt(abs(np.linalg.det(transform[:2, :2])))
    lo, hi = known_bounds(ref.cells, ref.geometry)
    corners = np.array([lo, [hi[0], lo[1]], [lo[0], hi[1]], hi]) @ transform[:2, :2].T + transform[:2, 2]
    target = lattice_covering(corners.min(0) - 0.3, corners.max(0) + 0.3, res)
    cells = resample_cells(ref.cells, ref.geometry, target, transform=transform)
    xy = ref.frame_xy @ transform[:2, :2].T + transform[:2, 2] if len(ref.frame_xy) else None
    return grid(cells, origin=(target.origin_x, target.origin_y), res=res, frame_xy=xy)


# -- metrics on hand-made grids --------------------------------------------------------------------------


def line_map(column: int, shape=(30, 40)) -> np.ndarray:
    c = np.full(shape, FREE, np.int8)
    c[:, column] = OCCUPIED
    return c


def test_identical_maps_score_perfectly() -> None:
    c = room_cells()
    m = map_metrics(c, c, RES)
    for key in ("completeness", "accuracy", "ratio_correct", "precision", "recall", "f1", "iou"):
        assert m[key] == 1.0, key
    assert m["adnn"] == 0.0 and m["true_positive"] == int((c == OCCUPIED).sum())
    assert m["ref_known_cells"] == int((c != UNKNOWN).sum())


def test_all_unknown_map_is_complete_nowhere() -> None:
    ref = line_map(10)
    m = map_metrics(np.full(ref.shape, UNKNOWN, np.int8), ref, RES)
    assert m["completeness"] == 0.0 and m["ratio_correct"] == 0.0 and m["recall"] == 0.0
    assert m["iou"] == 0.0 and m["f1"] == 0.0
    assert math.isnan(m["accuracy"]) and math.isnan(m["precision"]) and math.isnan(m["adnn"])


def test_disjoint_obstacles_share_nothing() -> None:
    ref, mine = line_map(5), line_map(30)
    m = map_metrics(mine, ref, RES)
    assert m["true_positive"] == 0 and m["precision"] == 0.0 and m["recall"] == 0.0 and m["iou"] == 0.0
    assert m["completeness"] == 1.0
    # two columns of 30 cells disagree out of 30 x 40
    assert m["accuracy"] == pytest.approx(1 - 60 / 1200)
    assert m["adnn"] == pytest.approx(25 * RES)


@pytest.mark.parametrize("k", [1, 3, 7])
def test_adnn_of_a_line_shifted_by_k_cells_is_k_cells(k: int) -> None:
    m = map_metrics(line_map(10 + k), line_map(10), RES)
    assert m["adnn_map_to_ref"] == pytest.approx(k * RES, rel=1e-6)
    assert m["adnn_ref_to_map"] == pytest.approx(k * RES, rel=1e-6)
    assert m["adnn"] == pytest.approx(k * RES, rel=1e-6)
    assert m["iou"] == 0.0


def test_partial_map_counts_known_cells_only() -> None:
    ref = line_map(10)
    mine = ref.copy()
    mine[:, 20:] = UNKNOWN  # the map knows the left half
    mine[0, 0] = OCCUPIED  # one wrong cell: an extra obstacle on free ground
    m = map_metrics(mine, ref, RES)
    assert m["completeness"] == pytest.approx(600 / 1200)
    assert m["accuracy"] == pytest.approx(599 / 600)
    assert m["ratio_correct"] == pytest.approx(599 / 1200)
    assert m["ratio_correct"] == pytest.approx(m["completeness"] * m["accuracy"])
    assert (m["true_positive"], m["false_positive"], m["false_negative"]) == (30, 1, 0)
    assert m["precision"] == pytest.approx(30 / 31) and m["iou"] == pytest.approx(30 / 31)


def test_map_obstacles_outside_the_reference_are_not_scored() -> None:
    ref = line_map(10)
    ref[:, 25:] = UNKNOWN
    mine = line_map(10)
    mine[:, 30] = OCCUPIED  # an obstacle where the reference knows nothing
    m = map_metrics(mine, ref, RES)
    assert m["precision"] == 1.0 and m["adnn_map_to_ref"] == 0.0


# -- resampling --------------------------------------------------------------------------------------


def test_downsampling_keeps_a_one_cell_wall_and_upsampling_round_trips() -> None:
    c = np.full((40, 40), FREE, np.int8)
    c[:, 17] = OCCUPIED  # one cell (5 cm) wide, at an odd column
    c[30:, :] = UNKNOWN
    fine = GridGeometry(0.0, 0.0, 0.05, 40, 40)
    coarse = GridGeometry(0.0, 0.0, 0.1, 20, 20)
    down = resample_cells(c, fine, coarse)
    assert (down[:, 8] == OCCUPIED).sum() == 15  # column 17 of 5 cm lies in column 8 of 10 cm
    assert (down == OCCUPIED).sum() == 15 and (down[15:] == UNKNOWN).all()
    up = resample_cells(down, coarse, fine)
    assert np.array_equal(resample_cells(up, fine, coarse), down)
    assert (up[:30, 16:18] == OCCUPIED).all()


def test_resampling_onto_a_shifted_lattice_moves_cells_by_whole_cells() -> None:
    c = room_cells()
    g = GridGeometry(0.0, 0.0, RES, 200, 140)
    shifted = GridGeometry(3 * RES, -2 * RES, RES, 200, 140)
    out = resample_cells(c, g, shifted)
    assert np.array_equal(out[2:, :197], c[:138, 3:])


# -- the map_server reader -----------------------------------------------------------------------------


@pytest.mark.parametrize("mode,negate", [("trinary", False), ("trinary", True), ("scale", False)])
def test_reader_matches_the_nav2_judge_on_our_exports(tmp_path: Path, nav2, mode: str, negate: bool) -> None:
    ref = grid(room_cells(), origin=(-1.25, 2.5))
    yaml_path, _ = write_map_server(ref, tmp_path / "room.yaml", mode=mode, negate=negate)
    loaded = read_map_server(yaml_path)
    judge = nav2.load_map(yaml_path)
    assert np.array_equal(loaded.cells, ref.cells)
    assert np.array_equal(loaded.cells == UNKNOWN, judge.data == -1)
    assert np.array_equal(loaded.cells == OCCUPIED, judge.data == 100)
    g = loaded.geometry
    assert (g.origin_x, g.origin_y, g.resolution, g.width, g.height) == (-1.25, 2.5, RES, 200, 140)


def test_reader_follows_nav2_on_arbitrary_greys_and_thresholds(tmp_path: Path, nav2) -> None:
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (23, 31)).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "g.pgm"), image)
    for i, (free, occ, negate) in enumerate([(0.25, 0.65, 0), (0.1, 0.9, 1), ("0.4", "0.5", "true")]):
        (tmp_path / f"g{i}.yaml").write_text(f"image: g.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n"
                                             f"free_thresh: {free}\noccupied_thresh: {occ}\nnegate: {negate}\n")
        loaded = read_map_server(tmp_path / f"g{i}.yaml")
        judge = nav2.load_map(tmp_path / f"g{i}.yaml")
        expected = np.where(judge.data == -1, UNKNOWN, np.where(judge.data == 100, OCCUPIED, FREE))
        assert np.array_equal(loaded.cells, expected), (free, occ, negate)
        assert (loaded.cells == UNKNOWN).any() and (loaded.cells == OCCUPIED).any()


def test_reader_honours_a_rotated_origin(tmp_path: Path) -> None:
    c = np.full((10, 20), FREE, np.int8)
    c[0, 19] = OCCUPIED  # the lower-right cell: x in [1.9, 2.0) before the rotation
    write_map_server(grid(c, res=0.1), tmp_path / "r.yaml")
    text = (tmp_path / "r.yaml").read_text().replace("origin: [0.0, 0.0, 0.0]",
                                                     "origin: [0.0, 0.0, 1.5707963267948966]")
    (tmp_path / "r.yaml").write_text(text)
    kept = read_map_server(tmp_path / "r.yaml")  # as Nav2: same size and cells, the yaw as metadata (issue 15)
    assert (kept.geometry.width, kept.geometry.height, kept.geometry.yaw) == (20, 10, 1.5707963267948966)
    assert np.array_equal(kept.cells, c)
    from stages.eval.resample import axis_aligned  # what eval.compare applies

    loaded = axis_aligned(kept)
    g = loaded.geometry
    assert (g.width, g.height) == (10, 20)  # a quarter turn about the origin: x ↦ y
    iy, ix = np.nonzero(loaded.cells == OCCUPIED)
    centre = g.cell_centres(np.stack([ix, iy], 1))
    assert np.allclose(centre, [[-0.05, 1.95]], atol=1e-9)


# -- alignment --------------------------------------------------------------------------------------


def test_umeyama_recovers_a_known_3d_similarity() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 3)) * [10, 1, 10]
    axis = np.array([0.2, 1.0, -0.3]) / np.linalg.norm([0.2, 1.0, -0.3])
    angle = math.radians(37)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
    dst = 16.5 * src @ rot.T + [3.0, -2.0, 40.0]
    s, r, t = umeyama(src, dst)
    assert s == pytest.approx(16.5) and np.allclose(r, rot) and np.allclose(t, [3.0, -2.0, 40.0])
    s, r, _ = umeyama(src, dst, with_scale=False)
    assert s == 1.0 and np.allclose(r, rot, atol=1e-6)
    with pytest.raises(ValueError, match="one line"):
        umeyama(np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [1, 2, 3]))


def test_umeyama_needs_only_three_points_in_3d_not_on_one_line() -> None:
    # align_to_trajectory promises 3 matched frames are enough: 3 points not on one line fix R, s and t
    src = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    rot = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # a quarter turn about z
    s, r, t = umeyama(src, 3.0 * src @ rot.T + [1.0, 2.0, 3.0])
    assert s == pytest.approx(3.0) and np.allclose(r, rot) and np.allclose(t, [1, 2, 3])
    with pytest.raises(ValueError, match="at least 3 matched points"):
        umeyama(src[:2], src[:2])


@pytest.mark.parametrize("angle,tx,ty", [(23.0, 1.3, -0.7), (-135.0, -4.0, 2.5)])
def test_image_alignment_recovers_a_rotation_and_translation(angle: float, tx: float, ty: float) -> None:
    # beyond ±90° too: OpenCV's Euclidean ECC alone cannot (it recovers its angle with asin)
    ref = grid(room_cells(), origin=(-1.0, -2.0))
    truth = similarity(1.0, angle, tx, ty)
    transform, report = align_by_image(moved(ref, truth), ref)
    residual = transform @ truth  # map → ref after ref → map: identity
    assert abs(math.degrees(math.atan2(residual[1, 0], residual[0, 0]))) < 1.0
    corners = np.array([[-1.0, -2.0], [9.0, -2.0], [-1.0, 5.0], [9.0, 5.0]])
    err = np.linalg.norm(corners @ residual[:2, :2].T + residual[:2, 2] - corners, axis=1)
    assert err.max() < RES  # within one cell anywhere in the room
    assert report["rotation_deg"] == pytest.approx(-angle, abs=1.0) and report["score"] > 0.9
    comparison = compare_maps(moved(ref, truth), ref, align="image")
    assert comparison.metrics["accuracy"] > 0.99 and comparison.metrics["adnn"] < RES


def test_similarity_alignment_of_a_scaled_map_from_its_trajectory() -> None:
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    xy = np.stack([4 + 3 * np.cos(t), 3.5 + 2 * np.sin(t)], 1)  # a loop inside the room, reference frame
    ref = grid(room_cells(), frame_xy=xy)
    truth = similarity(1 / 16.0, -50.0, 0.2, 0.1)  # a monocular map: 16 m to the unit
    mono = moved(ref, truth)
    transform, report = similarity_from_trajectories(mono.frame_xy, ref.frame_xy)
    assert report["scale"] == pytest.approx(16.0, rel=1e-6) and report["rotation_deg"] == pytest.approx(50.0)
    assert np.allclose(transform @ truth, np.eye(3), atol=1e-6)
    comparison = compare_maps(mono, ref, align="similarity")
    assert comparison.geometry.resolution == pytest.approx(RES)
    assert comparison.metrics["accuracy"] > 0.98 and comparison.metrics["iou"] > 0.8
    with pytest.raises(ValueError, match="frame by frame"):
        compare_maps(grid(mono.cells, frame_xy=mono.frame_xy[:-1]), ref, align="similarity")


def test_maps_of_different_frames_do_not_overlap_with_align_none() -> None:
    ref = grid(room_cells())
    far = grid(room_cells(), origin=(100.0, 0.0))
    with pytest.raises(ValueError, match="not in one frame"):
        compare_maps(far, ref)
    with pytest.raises(ValueError, match="no known cells"):
        compare_maps(grid(np.full((5, 5), UNKNOWN)), ref)


def test_maps_of_different_resolutions_compare_on_the_coarser_lattice() -> None:
    ref = grid(room_cells())
    coarse = TernaryGrid(GridGeometry(0.0, 0.0, 0.1, 100, 70),
                         resample_cells(ref.cells, ref.geometry, GridGeometry(0.0, 0.0, 0.1, 100, 70)),
                         np.zeros((70, 100), np.float32))
    comparison = compare_maps(coarse, ref)
    assert comparison.geometry.resolution == 0.1
    assert comparison.metrics["accuracy"] == 1.0 and comparison.metrics["adnn"] == 0.0


# -- navigability --------------------------------------------------------------------------------------


def maze(gap_cells: int | None) -> tuple[np.ndarray, np.ndarray]:
    """A corridor 40 cells long, 11 wide, with a wall across it at column 20 leaving a gap (None: no wall)."""
    c = np.full((15, 50), OCCUPIED, np.int8)
    c[2:13, 2:48] = FREE
    if gap_cells is not None:
        c[2:13, 20] = OCCUPIED
        if gap_cells:
            lo = 7 - gap_cells // 2
            c[lo:lo + gap_cells, 20] = FREE
    path = np.stack([np.linspace(5, 45, 81) * RES, np.full(81, 7.5 * RES)], 1)
    return c, path


def test_open_corridor_is_fully_traversable() -> None:
    c, path = maze(None)
    result = navigability(c, GridGeometry(0, 0, RES, 50, 15), path, robot_radius=0.1, spacing=0.5)
    assert result.fraction == 1.0 and result.report["blocked_segments"] == 0
    assert result.report["trajectory_length"] == pytest.approx(2.0)
    assert len(result.paths) == result.report["segments"] == 4


def test_blocked_corridor_is_not_traversable_past_the_wall() -> None:
    c, path = maze(0)
    result = navigability(c, GridGeometry(0, 0, RES, 50, 15), path, robot_radius=0.0, spacing=0.5)
    assert 0.0 < result.fraction < 1.0
    assert result.report["blocked_segments"] == 1  # only the segment across the wall


def test_robot_radius_blocks_a_gap_narrower_than_its_diameter() -> None:
    geometry = GridGeometry(0, 0, RES, 50, 15)
    c, path = maze(5)  # a 0.25 m gap
    assert navigability(c, geometry, path, robot_radius=0.12, spacing=0.5).fraction == 1.0
    assert navigability(c, geometry, path, robot_radius=0.125, spacing=0.5).fraction == 1.0  # exactly 2r
    assert navigability(c, geometry, path, robot_radius=0.13, spacing=0.5).fraction < 1.0


def test_inflation_and_unknown_cells() -> None:
    c = np.full((21, 21), FREE, np.int8)
    c[10, 10] = OCCUPIED
    blocked = inflate_obstacles(c, 0.1, 0.2)
    assert blocked[10, 10] and blocked[10, 12] and not blocked[10, 13]  # 0.2 m beyond the cell's face
    c[0, :] = UNKNOWN
    assert inflate_obstacles(c, 0.1, 0.0)[0].all()
    assert not inflate_obstacles(c, 0.1, 0.0, unknown_is_obstacle=False)[0].any()


def test_detour_longer_than_allowed_counts_as_blocked() -> None:
    c, path = maze(None)
    c[2:12, 20] = OCCUPIED  # a wall with a gap at the far side only: a detour of ~10 cells each way
    g = GridGeometry(0, 0, RES, 50, 15)
    assert navigability(c, g, path, robot_radius=0.0, spacing=0.5, max_detour=3.0).fraction == 1.0
    assert navigability(c, g, path, robot_radius=0.0, spacing=0.5, max_detour=1.05).fraction < 1.0


def test_waypoints_by_spacing() -> None:
    xy = np.stack([np.arange(11.0), np.zeros(11)], 1)
    assert waypoint_indices(xy, 3.0).tolist() == [0, 3, 6, 9, 10]


# -- transform.align_trajectory --------------------------------------------------------------------------


def synthetic_cloud(n: int = 30) -> PointMap:
    rng = np.random.default_rng(1)
    t = np.arange(n) * 0.1
    pos = np.stack([np.cos(t), 0.02 * rng.normal(size=n), np.sin(t) * 2], 1)
    rot = np.repeat(np.eye(3)[None], n, axis=0)
    pts = rng.normal(size=(100, 3))
    return PointMap(t, pos, rot, pts, np.zeros(100, np.uint8), np.zeros(0, np.int32), np.zeros(0, np.int32),
                    up="-y", units="slam")


def test_align_to_trajectory_recovers_scale_and_maps_the_points() -> None:
    cloud = synthetic_cloud()
    rot = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    gt_pos = 18.0 * cloud.frame_position @ rot.T + [5.0, 1.0, -3.0]
    gt_times = cloud.frame_time + 0.003  # clocks that differ by 3 ms
    aligned, report = align_to_trajectory(cloud, gt_times, gt_pos, tolerance=0.01)
    assert report["scale"] == pytest.approx(18.0) and report["matched"] == 30 and report["ate_rmse"] < 1e-9
    assert report["rotation_deg"] == pytest.approx(90.0)
    assert np.allclose(aligned.points, 18.0 * cloud.points @ rot.T + [5.0, 1.0, -3.0])
    assert np.allclose(aligned.frame_rotation[0], rot)
    with pytest.raises(ValueError, match="match a ground-truth timestamp"):
        align_to_trajectory(cloud, gt_times + 5.0, gt_pos, tolerance=0.01)


def test_align_trajectory_stage_reads_tum_and_timestamped_kitti(tmp_path: Path) -> None:
    cloud = synthetic_cloud()
    gt = 10.0 * cloud.frame_position + [1.0, 0.0, 2.0]
    tum = tmp_path / "gt.txt"
    tum.write_text("".join(f"{t:.6f} {x} {y} {z} 0 0 0 1\n" for t, (x, y, z) in zip(cloud.frame_time, gt, strict=True)))
    kitti13 = tmp_path / "gt13.txt"
    kitti13.write_text("".join(f"{t:.6f} 1 0 0 {x} 0 1 0 {y} 0 0 1 {z}\n"
                               for t, (x, y, z) in zip(cloud.frame_time, gt, strict=True)))
    for path in (tum, kitti13):
        times, positions = read_ground_truth(str(path))
        assert np.allclose(positions, gt) and np.allclose(times, cloud.frame_time)
    from pipeline.stages.transform import AlignTrajectoryParams, run_align_trajectory

    out = run_align_trajectory({"cloud": cloud}, AlignTrajectoryParams(trajectory=str(kitti13)))
    assert out["report"]["scale"] == pytest.approx(10.0) and out["cloud"].units == "m"
    assert out["cloud"].up == "-y"
    (tmp_path / "bad.txt").write_text("1 2 3 4 5\n")
    with pytest.raises(InputFileError, match="bad.txt:1: cannot tell the trajectory format"):
        read_ground_truth(str(tmp_path / "bad.txt"))


# -- stages in a pipeline, and the CLI ---------------------------------------------------------------------


def room_pipeline(out: Path, extra: list[dict]) -> dict:
    return {"output_dir": str(out), "stages": [
        {"stage": "load.synthetic_room", "params": {"keyframes": 24, "points": 3000}},
        {"stage": "transform.ground_frame"},
        {"stage": "grid.counters", "params": {"resolution": 0.1}},
        {"stage": "post.probability"},
        {"stage": "post.threshold"},
        {"stage": "export.map_server", "params": {"path": "room.yaml"}},
        {"stage": "export.npz", "params": {"path": "room.npz"}},
        *extra]}


def test_eval_stages_run_in_a_pipeline_and_report(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run(room_pipeline(out, [{"stage": "eval.navigability", "params": {"robot_radius": 0.2, "spacing": 0.5}}]),
        cache_dir=tmp_path / "cache")
    assert (out / "navigability.png").is_file()
    nav = json.loads((out / "navigability.json").read_text())
    assert nav["traversable_fraction"] > 0.9 and nav["segments"] == len(nav["segments_traversable"])
    # compare a rerun against the stored map: load.reference_map feeds eval.compare's reference (a copy: a run
    # may not overwrite a file it reads, and this run exports room.yaml again)
    ref = tmp_path / "ref"
    ref.mkdir()
    for name in ("room.yaml", "room.pgm"):
        shutil.copy(out / name, ref / name)
    lines: list[str] = []
    result = run(room_pipeline(out, [
        {"stage": "load.reference_map", "params": {"path": str(ref / "room.yaml")}},
        {"stage": "eval.compare", "params": {"metrics": "self.json", "overlay": "self.png"}}]),
        cache_dir=tmp_path / "cache", echo=lines.append)
    record = result.records[-1]
    assert record.report["iou"] == 1.0 and record.report["accuracy"] == 1.0
    assert any("eval.compare" in line and "completeness=1" in line for line in lines)
    assert json.loads((out / "self.json").read_text())["metrics"]["adnn"] == 0.0
    # any stage's ternary may serve as the reference: here the extra obstacles of a boundary pass are scored
    result = run(room_pipeline(out, [
        {"stage": "post.boundary", "params": {"method": "canny", "low": 50.0}},
        {"stage": "eval.compare", "inputs": {"reference": "post.threshold"}, "params": {"metrics": "b.json"}}]),
        cache_dir=tmp_path / "cache", echo=None)
    m = json.loads((out / "b.json").read_text())["metrics"]
    before, after = result["post.threshold"]["ternary"].cells, result["post.boundary"]["ternary"].cells
    on_free = int(((after == OCCUPIED) & (before == FREE)).sum())  # edges on unknown cells are not scored
    assert on_free > 0 and m["false_positive"] == on_free and m["recall"] == 1.0


def test_load_map_stage_is_keyed_by_the_image_too(tmp_path: Path) -> None:
    write_map_server(grid(room_cells()), tmp_path / "m.yaml")
    cfg = {"output_dir": str(tmp_path / "o"),
           "stages": [{"stage": "load.map", "params": {"path": str(tmp_path / "m.yaml")}}]}
    first = run(cfg, cache_dir=tmp_path / "cache")
    c = room_cells()
    c[70, 100] = OCCUPIED
    write_map_server(grid(c), tmp_path / "m.yaml")  # same YAML text, another image
    second = run(cfg, cache_dir=tmp_path / "cache")
    assert second.records[0].status == "computed"
    assert second["load.map"]["ternary"].cells[70, 100] == OCCUPIED != first["load.map"]["ternary"].cells[70, 100]


def test_compare_stage_errors_name_the_stage_and_param(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_map_server(grid(room_cells(), origin=(500.0, 0.0)), tmp_path / "far.yaml")
    far = {"stage": "load.reference_map", "params": {"path": str(tmp_path / "far.yaml")}}
    cfg = load_config(room_pipeline(out, [far, {"stage": "eval.compare"}]), cache_dir=tmp_path / "cache")
    with pytest.raises(StageError, match=r"stage 'eval.compare': param 'align' \(none\): the maps do not overlap"):
        run_pipeline(cfg, echo=None)
    assert not (out / "compare.json").exists() and not (out / "compare.png").exists()
    cfg = load_config(room_pipeline(out, [far, {"stage": "eval.compare", "params": {"align": "similarity"}}]),
                      cache_dir=tmp_path / "cache")
    with pytest.raises(StageError, match=r"param 'align' \(similarity\): .*the reference carries none"):
        run_pipeline(cfg, echo=None)


@pytest.mark.parametrize("params,fragment", [
    ({"align": "icp"}, "param 'align'"),
    ({"resolution": 0}, "param 'resolution'"),
    ({"alignment": "image"}, "did you mean 'align'"),
])
def test_bad_compare_params_are_config_errors(tmp_path: Path, params: dict, fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment):
        load_config(room_pipeline(tmp_path, [{"stage": "load.reference_map", "params": {"path": __file__}},
                                             {"stage": "eval.compare", "params": params}]))


@pytest.mark.parametrize("params,fragment", [
    ({"robot_radius": -0.1}, "param 'robot_radius'"),
    ({"spacing": 0}, "param 'spacing'"),
    ({"max_detour": 0.5}, "param 'max_detour'"),
    ({"unknown_is_obstacle": "yes"}, "param 'unknown_is_obstacle'"),
    ({"robot_radus": 0.3}, "did you mean 'robot_radius'"),
])
def test_bad_navigability_params_are_config_errors(tmp_path: Path, params: dict, fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment):
        load_config(room_pipeline(tmp_path, [{"stage": "eval.navigability", "params": params}]))


def test_compare_needs_a_reference(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="needs a 'reference' input"):
        load_config(room_pipeline(tmp_path, [{"stage": "eval.compare"}]))


def write_pair(tmp_path: Path) -> tuple[Path, Path]:
    ref = grid(room_cells(), origin=(-1.0, -2.0))
    mine_cells = room_cells()
    mine_cells[40:60, 40:70] = FREE  # the map misses a box
    mine_cells[70:75, 100:105] = OCCUPIED  # and has a spurious obstacle
    mine_cells[100:128, 11:60] = UNKNOWN  # and never saw a corner
    ref_yaml, _ = write_map_server(ref, tmp_path / "ref.yaml")
    map_yaml, _ = write_map_server(grid(mine_cells, origin=(-1.0, -2.0)), tmp_path / "map.yaml")
    return map_yaml, ref_yaml


def test_compare_cli_writes_json_and_a_four_colour_overlay(tmp_path: Path, capsys) -> None:
    map_yaml, ref_yaml = write_pair(tmp_path)
    assert main(["compare", str(map_yaml), str(ref_yaml), "-o", str(tmp_path / "res")]) == 0
    printed = capsys.readouterr().out
    assert "completeness=" in printed and "adnn=" in printed
    record = json.loads((tmp_path / "res" / "map_vs_ref.json").read_text())
    m = record["metrics"]
    assert (m["false_positive"], m["false_negative"]) == (25, 20 * 30)  # the spurious square, the missed box
    assert m["completeness"] == pytest.approx(1 - 28 * 49 / m["ref_known_cells"])
    assert 0 < m["completeness"] < 1 and 0 < m["precision"] < 1 and m["adnn"] > 0
    assert record["alignment"]["method"] == "none" and record["map"] == str(map_yaml)
    overlay = cv2.imread(str(tmp_path / "res" / "map_vs_ref.png"))
    colours = {tuple(int(v) for v in px) for px in overlay.reshape(-1, 3)}
    for name in ("agree_free", "agree_occupied", "missed", "extra", "unknown"):
        assert OVERLAY_COLOURS[name] in colours, name


def test_compare_cli_image_alignment(tmp_path: Path, capsys) -> None:
    ref = grid(room_cells(), origin=(-1.0, -2.0))
    write_map_server(ref, tmp_path / "ref.yaml")
    write_map_server(moved(ref, similarity(1.0, -12.0, 0.4, 0.9)), tmp_path / "turned.yaml")
    assert main(["compare", str(tmp_path / "turned.yaml"), str(tmp_path / "ref.yaml"), "--align", "image",
                 "-o", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "turned_vs_ref.json").read_text())
    assert record["alignment"]["rotation_deg"] == pytest.approx(12.0, abs=1.0)
    assert record["metrics"]["accuracy"] > 0.99


def cli_error(capsys, *argv: str) -> str:
    code = main(["compare", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1, err
    return err[0]


def test_compare_cli_errors_are_one_line_naming_the_file(tmp_path: Path, capsys) -> None:
    map_yaml, ref_yaml = write_pair(tmp_path)
    write_map_server(grid(room_cells(), origin=(300.0, 40.0)), tmp_path / "elsewhere.yaml")
    line = cli_error(capsys, str(tmp_path / "elsewhere.yaml"), str(ref_yaml), "-o", str(tmp_path / "e"))
    assert "elsewhere.yaml" in line and "not in one frame" in line and "--align none" in line
    assert not (tmp_path / "e").exists()  # no partial output

    write_map_server(grid(np.full((10, 10), UNKNOWN)), tmp_path / "empty.yaml")
    line = cli_error(capsys, str(tmp_path / "empty.yaml"), str(ref_yaml))
    assert line.startswith(f"cloudgrid: error: {tmp_path / 'empty.yaml'}:") and "no known cells" in line

    (tmp_path / "ref.pgm").unlink()
    line = cli_error(capsys, str(map_yaml), str(ref_yaml))
    assert f"{ref_yaml}:" in line and "image 'ref.pgm' not found" in line

    line = cli_error(capsys, str(map_yaml), str(tmp_path / "nothing.yaml"))
    assert "nothing.yaml: map YAML not found" in line

    (tmp_path / "bad.yaml").write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0]\n"
                                       "free_thresh: 0.196\noccupied_thresh: 0.65\nnegate: 0\n")
    line = cli_error(capsys, str(map_yaml), str(tmp_path / "bad.yaml"))
    assert "bad.yaml:3:" in line and "'origin' must be exactly 3 numbers" in line

    line = cli_error(capsys, str(map_yaml), str(map_yaml), "--align", "similarity")
    assert "map.yaml" in line and "needs the map's trajectory" in line

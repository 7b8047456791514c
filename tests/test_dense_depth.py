"""The dense depth map (issue 10): depth frames → block-median points → column log-odds, free only over seen floor.

``stages.transform.depth.block_median`` / ``depth_to_points(pixel_reduce="median")``,
``stages.transform.depth_cloud.depth_frames_to_cloud`` (stage ``transform.depth_to_cloud``) and
``column_free: bottom`` of ``grid.logodds`` (``stages.grid.slabs.column_logodds(require_bottom=True)``).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.registry import get_stage, load_builtin_stages
from stages.grid.slabs import map_logodds_slabs
from stages.model import GROUND, IGNORED, OBSTACLE, DepthFrames, GridGeometry, PointMap
from stages.transform.depth import block_median, depth_to_points
from stages.transform.depth_cloud import depth_frames_to_cloud

DOWN = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])  # camera z (optical axis) along map -z


def test_block_median_picks_one_of_the_blocks_depths_never_a_value_between_two_surfaces() -> None:
    edge = np.array([[1000, 1000, 3000, 3000]] * 4, np.uint16)  # a block across a depth edge: 8 near, 8 far
    assert block_median(edge, 4).tolist() == [[1000]]  # the lower median: the near surface, not 2000
    holes = np.array([[0, 0], [0, 1500]], np.uint16)
    assert block_median(holes, 2).tolist() == [[1500]]  # invalid (0) pixels do not vote
    assert block_median(np.zeros((2, 2), np.uint16), 2).tolist() == [[0]]
    noisy = np.array([[990, 1010, 1000], [1003, 2500, 997], [0, 0, 0]], np.uint16)
    assert block_median(noisy, 3).tolist() == [[1000]] and block_median(noisy, 2).shape == (2, 2)  # partial blocks


def test_median_points_lie_at_the_block_centres() -> None:
    depth = np.full((4, 6), 2000, np.uint16)
    camera = {"fx": 2.0, "fy": 2.0, "cx": 0.0, "cy": 0.0, "depth_scale": 1000.0, "depth_trunc": 5.0, "pixel_stride": 2}
    sampled, _, _ = depth_to_points(depth, **camera)
    median, _, _ = depth_to_points(depth, **camera, pixel_reduce="median")
    assert len(sampled) == len(median) == 6
    # the pixel (u, v) = (2 i + 0.5, 2 j + 0.5) at 2 m is ((u - cx) z / fx, (v - cy) z / fy): x in 0.5, 2.5, 4.5
    assert sorted(set(np.round(median[:, 0], 6))) == [0.5, 2.5, 4.5]
    assert sorted(set(np.round(sampled[:, 0], 6))) == [0.0, 2.0, 4.0]
    with pytest.raises(ValueError, match="pixel_reduce"):
        depth_to_points(depth, **camera, pixel_reduce="mean")


def _frames(images: np.ndarray, heights) -> DepthFrames:
    n = len(images)
    positions = np.array([[0.0, 0.0, h] for h in heights])
    return DepthFrames(np.arange(n, dtype=float), positions, np.repeat(DOWN[None], n, 0), images, 1000.0, 10.0,
                       10.0, 1.5, 1.5)


def test_depth_frames_to_cloud_classifies_by_the_band_one_cloud_frame_per_depth_frame() -> None:
    img = np.full((4, 4), 1000, np.uint16)  # a camera looking straight down at 1 m: the floor (z 0)
    img2 = np.full((4, 4), 700, np.uint16)  # from 1.2 m at 0.7 m: a box top at z 0.5
    img2[0, 0] = 0
    cloud, report = depth_frames_to_cloud(_frames(np.stack([img, img2]), [1.0, 1.2]), pixel_stride=1,
                                          min_obstacle_height=0.1, max_obstacle_height=0.6, height_reference="map")
    assert (cloud.n_frames, cloud.n_points, report["invalid_depth"]) == (2, 31, 1)
    assert np.bincount(cloud.obs_frame).tolist() == [16, 15] and cloud.up == "+z"
    assert (cloud.point_class[cloud.obs_frame == 0] == GROUND).all()
    assert (cloud.point_class[cloud.obs_frame == 1] == OBSTACLE).all()
    assert np.allclose(cloud.points[cloud.obs_frame == 1, 2], 0.5)
    high, _ = depth_frames_to_cloud(_frames(np.stack([img2]), [1.2]), pixel_stride=1, min_obstacle_height=0.1,
                                    max_obstacle_height=0.4, height_reference="map")
    assert (high.point_class == IGNORED).all()  # above the band


def test_the_stage_lifts_the_demo_like_frames_and_refuses_empty_ones() -> None:
    load_builtin_stages()
    spec = get_stage("transform.depth_to_cloud")
    frames = _frames(np.stack([np.full((8, 8), 1000, np.uint16)]), [1.0])
    out = spec.run({"depth": frames}, spec.params(pixel_stride=2, pixel_reduce="median", min_obstacle_height=0.1,
                                                  max_obstacle_height=0.6, height_reference="map"))
    assert out["cloud"].n_points == 16 and out["report"]["ground"] == 16
    empty = _frames(np.zeros((1, 8, 8), np.uint16), [1.0])
    with pytest.raises(ValueError, match="no valid depth in 1 frames"):
        spec.run({"depth": empty}, spec.params())


def _seat_cloud() -> PointMap:
    """A camera at 1.3 m looking along +x at a seat top (z 0.45 m, x 2.0 … 3.0 m) and the floor before it.

    Each frame sees the floor at x 1.5 m and the seat's far end (x 2.9 m); its rays to the far end pass
    over the seat's near part inside the band (z 0.6 … 0.45 m from x ≈ 2.39 m on), never low enough to
    see the band's bottom there.
    """
    n = 3
    points = np.array([[1.5, 0.02, 0.0], [2.9, 0.02, 0.45]])
    return PointMap(np.arange(n, dtype=float), np.repeat([[0.0, 0.02, 1.3]], n, 0), np.repeat(np.eye(3)[None], n, 0),
                    points, np.array([GROUND, OBSTACLE], np.uint8), np.repeat(np.arange(n, dtype=np.int32), 2),
                    np.tile(np.arange(2, dtype=np.int32), n), up="+z", units="m")


def test_a_seat_passed_over_in_the_band_is_not_free_with_column_free_bottom() -> None:
    geometry = GridGeometry(-0.5, -0.5, 0.05, 80, 20)
    model = {"z_lo": 0.1, "z_hi": 0.6, "n_slabs": 10, "l_occ": 0.85, "l_free": -0.2, "alpha": 0.05}
    any_lo, any_seen, _ = map_logodds_slabs(_seat_cloud(), geometry, **model)
    bottom_lo, bottom_seen, _ = map_logodds_slabs(_seat_cloud(), geometry, **model, require_bottom=True)
    row = geometry.cell_of(np.array([[0.0, 0.02]]))[0, 1]

    def col(x):
        return geometry.cell_of(np.array([[x, 0.02]]))[0, 0]
    seat = [col(x) for x in (2.5, 2.6, 2.7, 2.8)]
    assert all(any_seen[row, c] and any_lo[row, c] < 0 for c in seat)  # OctoMap's rule: free over the seat
    assert not any(bottom_seen[row, c] for c in seat)  # bottom: unknown, nothing showed the band's bottom there
    floor, end = col(1.5), col(2.9)
    assert bottom_seen[row, floor] and bottom_lo[row, floor] < 0 and any_lo[row, floor] == bottom_lo[row, floor]
    assert bottom_seen[row, end] and bottom_lo[row, end] > 0  # the seat's far end, hit: occupied either way
    assert np.array_equal(any_lo, bottom_lo) and (bottom_seen <= any_seen).all()  # only knowledge is withdrawn


def test_column_free_bottom_needs_column_free_space() -> None:
    load_builtin_stages()
    params = get_stage("grid.logodds").params
    assert params(free_space="column", column_free="bottom").column_free == "bottom"
    with pytest.raises(ValidationError, match="column_free 'bottom' needs free_space: column"):
        params(free_space="band", column_free="bottom")


def test_the_slab_kernel_state_is_the_same_whatever_the_order_of_a_frames_beams_and_the_threads() -> None:
    """Many beams of a frame end in one cell (block-median points of neighbouring pixels): the kernel collects
    a frame's hits and passes as slab bit masks per cell (their union) before updating each (slab, cell) once.
    With each frame's beams shuffled, and with the frames collected in 1, 2 or 3 threads, the state is the same
    to the bit."""
    from stages.grid._slab_logodds_kernels import slab_logodds_kernel
    from stages.grid.band import _beams_by_frame, _cloud_beams_3d

    rng = np.random.default_rng(3)
    n_frames, per_frame = 6, 500
    sensors = np.column_stack([rng.uniform(1.0, 3.0, (n_frames, 2)), rng.choice([1.3, 0.45, 0.0], n_frames)])
    points = np.column_stack([rng.uniform(0.0, 4.0, (n_frames * per_frame, 2)).round(1)  # few end cells
                              + rng.normal(0.0, 0.02, (n_frames * per_frame, 2)),
                              rng.choice([0.0, 0.15, 0.3, 0.5, 0.9], n_frames * per_frame)])
    points[::7, :2] = sensors[np.arange(0, n_frames * per_frame, 7) // per_frame, :2]  # beams down the sensor's cell
    points[1::50] = points[::50]  # identical end points
    frame = np.repeat(np.arange(n_frames, dtype=np.int32), per_frame)
    cls = np.where(points[:, 2] < 0.1, GROUND, OBSTACLE).astype(np.uint8)
    geometry = GridGeometry(0.0, 0.0, 0.1, 40, 40)

    def run(cloud):
        indptr, *arrays = _beams_by_frame(cloud, geometry, _cloud_beams_3d(cloud, z_max=6.0, clear_range=6.0))
        logodds, stamp = np.zeros(40 * 40 * 5), np.full(40 * 40 * 5, -1, np.int32)
        counts = slab_logodds_kernel(arrays[0], arrays[1], indptr, *arrays[2:], logodds, stamp, 40, 40, 0.85, -0.4,
                                     0.5, -2.0, 3.5, 0.1, 0.6, 5, True)
        return logodds, stamp, counts

    order = np.lexsort((rng.random(len(points)), frame))  # each frame's points shuffled
    poses = (np.zeros(n_frames), sensors, np.repeat(np.eye(3)[None], n_frames, 0))
    clouds = [PointMap(*poses, pts, c, frame, np.arange(len(points), dtype=np.int32))
              for pts, c in ((points, cls), (points[order], cls[order]))]
    grouped, shuffled = run(clouds[0]), run(clouds[1])
    assert grouped[2][0] > 0 and grouped[2][1] > 0 and (grouped[1] >= 0).sum() > 500
    assert np.array_equal(grouped[0], shuffled[0]) and np.array_equal(grouped[1], shuffled[1])
    assert tuple(grouped[2]) == tuple(shuffled[2])
    # the threaded driver (frames collected ahead in threads, applied in frame order) makes the same state
    for threads in (1, 2, 3):
        lo, seen, report = map_logodds_slabs(clouds[0], geometry, z_lo=0.1, z_hi=0.6, n_slabs=5, l_occ=0.85,
                                             l_free=-0.4, alpha=0.1, per_slab=True, threads=threads)
        assert np.array_equal(lo, np.moveaxis(grouped[0].reshape(40, 40, 5), 2, 0))
        assert np.array_equal(seen, np.moveaxis(grouped[1].reshape(40, 40, 5) >= 0, 2, 0))
        assert (report["occupied_updates"], report["free_updates"]) == tuple(grouped[2])


def test_the_cloud_beams_are_the_numpy_beams_to_the_bit_sorted_stably_by_frame() -> None:
    """``_cloud_beams_3d`` (one compiled pass) against its NumPy formulation: observations in a shuffled order,
    ignored points, beams at and beyond ``z_max`` (shortened to ``clear_range``, or skipped without it)."""
    from stages.grid.band import _beams_by_frame, _cloud_beams_3d

    rng = np.random.default_rng(5)
    n_frames, n_points = 4, 3000
    sensors = rng.uniform(-1.0, 1.0, (n_frames, 3))
    points = rng.uniform(-5.0, 5.0, (n_points, 3))
    cls = rng.choice(np.array([GROUND, OBSTACLE, IGNORED], np.uint8), n_points)
    obs_point = rng.integers(0, n_points, 5000).astype(np.int32)
    obs_frame = rng.integers(0, n_frames, 5000).astype(np.int32)  # not sorted by frame
    cloud = PointMap(np.zeros(n_frames), sensors, np.repeat(np.eye(3)[None], n_frames, 0), points, cls, obs_frame,
                     obs_point)
    for z_max, clear in ((4.0, 4.0), (4.0, 0.0), (3.0, 1.5)):
        use = cls[obs_point] != IGNORED
        delta = points[obs_point[use]] - sensors[obs_frame[use]]
        dist = np.linalg.norm(delta, axis=1)
        far = dist >= z_max
        keep = ~far | (clear > 0)
        scale = np.where(far, np.minimum(dist, clear) / np.maximum(dist, 1e-300), 1.0)
        end = (sensors[obs_frame[use]] + delta * scale[:, None])[keep]
        kind = np.where(far | (cls[obs_point[use]] == GROUND), 1, 0)[keep]
        order = np.argsort(obs_frame[use][keep], kind="stable")
        beams = _cloud_beams_3d(cloud, z_max=z_max, clear_range=clear)
        assert np.array_equal(beams["end"], end[order]) and np.array_equal(beams["kind"], kind[order])
        assert beams["indptr"].tolist() == [0, *np.cumsum(np.bincount(obs_frame[use][keep], minlength=4)).tolist()]
        assert beams["counts"] == {"hits": int((kind == 0).sum()), "clears": int((kind == 1).sum()),
                                   "ground": int((cls[obs_point[use]][keep] == GROUND).sum()),
                                   "skipped": int((~use).sum() + (~keep).sum())}
        assert 0 < beams["counts"]["clears"] and (clear > 0 or (~keep).any())
        for geometry in (GridGeometry(-5.0, -5.0, 0.1, 100, 100), GridGeometry(-4.987, 0.013, 0.07, 90, 90)):
            cells, cont = _beams_by_frame(cloud, geometry, beams)[3:5]  # on and off the lattice of whole cells
            assert np.array_equal(cells, geometry.cell_of(beams["end"][:, :2]))
            assert np.array_equal(cont[:, 0], (beams["end"][:, 0] - geometry.origin_x) / geometry.resolution)

"""The incremental mapper equals the batch map for the same input, through growth and rebuilds."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.online import IncrementalMapper, replay
from pipeline.stages.load.synthetic import SyntheticRoomParams, run_synthetic_room
from stages.grid import auto_geometry, count_observations, fixed_geometry
from stages.model import GROUND, IGNORED
from stages.transform.frames import to_ground_frame


@pytest.fixture(scope="module")
def room():
    cloud = run_synthetic_room({}, SyntheticRoomParams(keyframes=30, points=2500, seed=2))["cloud"]
    cloud = to_ground_frame(cloud)
    # some ground and ignored points, so that every ray kind is replayed
    cls = cloud.point_class.copy()
    cls[::7] = GROUND
    cls[::11] = IGNORED
    return cloud.replace(point_class=cls)


def _batch(cloud, resolution=0.1, padding=0.5, local=True, ground_rays=True, geometry=None):
    if geometry is None:
        used = np.unique(cloud.obs_point[cloud.point_class[cloud.obs_point] != IGNORED])
        xy = np.vstack([cloud.frame_position[:, :2], cloud.points[used, :2]])
        geometry = auto_geometry(xy, resolution, padding)
    counters, _ = count_observations(cloud, geometry, local=local, ground_rays=ground_rays, threads=2)
    return counters


@pytest.mark.parametrize("local", [True, False])
@pytest.mark.parametrize("ground_rays", [True, False])
def test_incremental_equals_batch_on_a_growing_grid(room, local, ground_rays):
    mapper = IncrementalMapper(resolution=0.1, padding=0.5, local=local, ground_rays=ground_rays)
    updates = list(replay(room, mapper))
    assert len(updates) == room.n_frames and updates[0].grew
    online = mapper.counters()
    batch = _batch(room, local=local, ground_rays=ground_rays)
    assert online.geometry == batch.geometry
    assert np.array_equal(online.visit, batch.visit) and np.array_equal(online.occupied, batch.occupied)


def test_incremental_equals_batch_on_a_fixed_extent_with_periodic_rebuilds(room):
    geometry = fixed_geometry(1.0, 9.0, 0.5, 5.0, 0.05)  # cuts part of the room: points outside are skipped
    mapper = IncrementalMapper(resolution=0.05, geometry=geometry, rebuild_every=7)
    updates = list(replay(room, mapper))
    assert sum(u.rebuilt for u in updates) == room.n_frames // 7 == mapper.rebuilds
    batch = _batch(room, geometry=geometry)
    online = mapper.counters()
    assert np.array_equal(online.visit, batch.visit) and np.array_equal(online.occupied, batch.occupied)


def test_pose_change_rebuilds_to_the_batch_map_of_the_new_poses(room):
    rng = np.random.default_rng(0)
    # integrate with drifted poses (the points move rigidly with their keyframe), then "close the loop"
    drift = np.cumsum(rng.normal(0, 0.02, (room.n_frames, 3)), axis=0) * [1, 1, 0]
    mapper = IncrementalMapper(resolution=0.1, padding=0.5, pose_tolerance=0.05)
    indptr = room.frame_indptr()
    for f in range(room.n_frames):
        idx = room.obs_point[indptr[f]:indptr[f + 1]]
        mapper.integrate(room.frame_time[f], room.frame_position[f] + drift[f], room.frame_rotation[f],
                         room.points[idx] + drift[f], room.point_class[idx])
    drifted = mapper.counters()
    assert not np.array_equal(drifted.visit, _batch(room).visit)
    # a tiny change is below the tolerance: no rebuild
    assert not mapper.update_poses(room.frame_time, room.frame_position + drift + 0.001, room.frame_rotation)
    assert mapper.update_poses(room.frame_time, room.frame_position, room.frame_rotation)
    batch = _batch(room)
    online = mapper.counters()
    assert online.geometry == batch.geometry
    assert np.array_equal(online.visit, batch.visit) and np.array_equal(online.occupied, batch.occupied)


def test_non_finite_keyframe_is_refused():
    mapper = IncrementalMapper(resolution=0.1)
    with pytest.raises(ValueError, match="non-finite"):
        mapper.integrate(0.0, [np.nan, 0, 0], np.eye(3), np.zeros((1, 3)))


ROOM_CONFIG = """\
output_dir: out
stages:
  - stage: load.synthetic_room
    params: {keyframes: 50, points: 1500}
  - stage: transform.ground_frame
  - stage: grid.counters
    params: {resolution: 0.05, padding: 0.5}
  - stage: post.probability
  - stage: post.threshold
  - stage: export.map_server
  - stage: export.png
"""


def test_cli_online_writes_snapshots_and_latencies(tmp_path, capsys):
    config = tmp_path / "room.yaml"
    config.write_text(ROOM_CONFIG)
    out = tmp_path / "online"
    code = main(["online", str(config), "-o", str(out), "--cache-dir", str(tmp_path / "cache"),
                 "--snapshot-every", "20", "--rebuild-every", "25"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "REBUILD at keyframe 25" in printed and "REBUILD at keyframe 50" in printed
    assert "latency median" in printed and "a full rebuild takes" in printed
    snapshots = sorted(p.name for p in (out / "online").glob("snapshot_*.yaml"))
    assert snapshots == ["snapshot_000020.yaml", "snapshot_000040.yaml", "snapshot_000050.yaml"]
    lines = (out / "online" / "latency.csv").read_text().splitlines()
    assert lines[0] == "index,time,seconds,rebuilt,grew" and len(lines) == 51
    assert (out / "map.yaml").is_file() and (out / "map.png").is_file()
    # the final online map is the batch map of the same config
    batch = tmp_path / "batch"
    assert main(["run", str(config), "-o", str(batch), "--cache-dir", str(tmp_path / "cache")]) == 0
    assert (out / "map.pgm").read_bytes() == (batch / "map.pgm").read_bytes()


def test_online_refuses_band_free_space_before_running_anything(tmp_path, capsys):
    # the incremental mapper casts footprint rays: a band config would silently give another map
    config = tmp_path / "room.yaml"
    config.write_text(ROOM_CONFIG.replace("padding: 0.5}", "padding: 0.5, free_space: band}"))
    assert "free_space: band" in config.read_text()
    out = tmp_path / "online"
    code = main(["online", str(config), "-o", str(out), "--cache-dir", str(tmp_path / "cache")])
    err = capsys.readouterr().err
    assert code != 0 and "free_space 'band' is not supported online" in err
    assert "--set grid.counters.free_space=footprint" in err
    assert not out.exists()  # refused before any stage ran


def test_online_applies_free_margin_as_the_batch_run_does(tmp_path):
    config = tmp_path / "room.yaml"
    config.write_text(ROOM_CONFIG.replace("padding: 0.5}", "padding: 0.5, free_margin: 0.3}"))
    assert "free_margin: 0.3" in config.read_text()
    batch, online = tmp_path / "batch", tmp_path / "online"
    cache = str(tmp_path / "cache")
    assert main(["run", str(config), "-o", str(batch), "--cache-dir", cache]) == 0
    assert main(["online", str(config), "-o", str(online), "--cache-dir", cache, "--snapshot-every", "0"]) == 0
    pgms = sorted(p.name for p in batch.glob("*.pgm"))
    assert pgms and pgms == sorted(p.name for p in online.glob("*.pgm"))
    for name in pgms:
        assert (batch / name).read_bytes() == (online / name).read_bytes()

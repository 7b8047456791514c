"""Issue 12 item 7: one long sequence across workers. The counter map cast in K chunks of frames on a process
pool or a Dask cluster and summed equals the single-process map cell for cell."""

from __future__ import annotations

import dataclasses
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from stages.grid import count_observations, counter_geometry, logodds_geometry, map_logodds
from stages.grid.partition import count_partitioned, frame_chunks, frame_slice, map_logodds_tiled
from stages.model import GROUND, IGNORED, OBSTACLE, PointMap
from stages.synthetic import generate
from stages.synthetic.room import make_room_dump


@pytest.fixture(scope="module")
def demo_cloud() -> PointMap:
    cloud = generate(seed=3, rooms_x=2, rooms_y=1, frames=40, keyframes=30, make_depth=False,
                     make_scans=False).cloud
    assert cloud.up == "+z" and cloud.n_frames == 30
    # classes as a classify stage would give them, so that ground rays and ignored points are exercised too
    z = cloud.points[:, 2]
    cls = np.where(z < 0.1, GROUND, np.where(z > 1.5, IGNORED, OBSTACLE)).astype(np.uint8)
    assert (cls == GROUND).sum() > 20 and (cls == IGNORED).sum() > 20 and (cls == OBSTACLE).sum() > 100
    return dataclasses.replace(cloud, point_class=cls)


@pytest.fixture(scope="module")
def room_cloud() -> PointMap:
    dump = make_room_dump(seed=2, n_keyframes=24, n_points=1500)
    # ORB world (x right, y down, z forward) -> z-up map frame (x, z, -y); every point an obstacle
    flip = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    return PointMap(frame_time=dump.times, frame_position=dump.positions @ flip.T,
                    frame_rotation=flip @ dump.rotations, points=dump.points @ flip.T,
                    point_class=np.full(len(dump.points), OBSTACLE, np.uint8), obs_frame=dump.obs_frame,
                    obs_point=dump.obs_point)


@pytest.fixture(scope="module")
def pool():
    # forkserver: numba's OpenMP threads make a plain fork of this process unsafe
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("forkserver")) as executor:
        yield executor


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        yield client


def _serial(cloud: PointMap, local: bool):
    geometry = counter_geometry(cloud, resolution=0.1, padding=0.5)
    counters, report = count_observations(cloud, geometry, local=local)
    assert counters.visit.sum() > 1000 and counters.occupied.sum() > 100  # not trivially empty
    return geometry, counters, report


def _check_equal(cloud: PointMap, local: bool, chunks: int, executor) -> None:
    geometry, serial, serial_report = _serial(cloud, local)
    parted, report = count_partitioned(cloud, geometry, chunks=chunks, executor=executor, local=local)
    assert report["partitions"] == chunks
    assert report["rays"] == serial_report["rays"] and report["grid"] == serial_report["grid"]
    np.testing.assert_array_equal(parted.visit, serial.visit)
    np.testing.assert_array_equal(parted.occupied, serial.occupied)
    np.testing.assert_array_equal(parted.frame_xy, serial.frame_xy)


@pytest.mark.parametrize("scene", ["demo_cloud", "room_cloud"])
@pytest.mark.parametrize("local", [True, False])
@pytest.mark.parametrize("chunks", [2, 3])
def test_process_pool_equals_serial(request, pool, scene, local, chunks) -> None:
    _check_equal(request.getfixturevalue(scene), local, chunks, pool)


@pytest.mark.parametrize("scene", ["demo_cloud", "room_cloud"])
@pytest.mark.parametrize("local", [True, False])
@pytest.mark.parametrize("chunks", [2, 3])
def test_dask_equals_serial(request, dask_client, scene, local, chunks) -> None:
    _check_equal(request.getfixturevalue(scene), local, chunks, dask_client)


def test_default_pool_equals_serial(demo_cloud) -> None:
    _check_equal(demo_cloud, True, 2, None)


def test_local_counters_differ_from_global(demo_cloud, pool) -> None:
    # the local/global cases above test different maps
    geometry = counter_geometry(demo_cloud, resolution=0.1, padding=0.5)
    local, _ = count_partitioned(demo_cloud, geometry, chunks=2, executor=pool, local=True)
    global_, _ = count_partitioned(demo_cloud, geometry, chunks=2, executor=pool, local=False)
    assert (global_.visit > local.visit).any()


def test_chunks_cover_the_frames_in_order(demo_cloud) -> None:
    bounds = frame_chunks(demo_cloud, 3)
    assert bounds[0] == 0 and bounds[-1] == demo_cloud.n_frames and len(bounds) == 4
    assert (np.diff(bounds) > 0).all()
    parts = [frame_slice(demo_cloud, a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    assert sum(p.n_observations for p in parts) == demo_cloud.n_observations
    np.testing.assert_array_equal(np.concatenate([p.points[p.obs_point] for p in parts]),
                                  demo_cloud.points[demo_cloud.obs_point])
    assert len(frame_chunks(demo_cloud, 10 * demo_cloud.n_frames)) - 1 <= demo_cloud.n_frames
    with pytest.raises(ValueError, match="chunks must be at least 1"):
        frame_chunks(demo_cloud, 0)


# -- the grid.counters params --------------------------------------------------------------------------

CONFIG = """\
output_dir: out
stages:
  - stage: load.synthetic_room
    params: {keyframes: 12, points: 800}
  - stage: transform.ground_frame
  - stage: grid.counters
    params:
      resolution: 0.1
"""


@pytest.mark.parametrize(("extra", "fragments"), [
    ("partitions: 0", ["param 'partitions'", "greater than or equal to 1"]),
    ("partitions: two", ["param 'partitions'"]),
    ("partition_executor: ray", ["param 'partition_executor'", "'local' or 'dask'"]),
    ("partitions: 2\n      free_space: band", ["partitions > 1 needs free_space: footprint"]),
])
def test_bad_partition_params_are_reported(tmp_path, extra: str, fragments: list[str]) -> None:
    from pipeline.config import load_config
    from pipeline.errors import ConfigError

    path = tmp_path / "config.yaml"
    path.write_text(CONFIG + "      " + extra + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert f"{path}:" in message and "'grid.counters'" in message, message
    assert all(f in message for f in fragments), message


def test_pipeline_partitions_give_the_same_counters(tmp_path) -> None:
    import pipeline

    maps = {}
    for partitions, executor in [(1, "local"), (2, "local"), (3, "dask")]:
        path = tmp_path / f"p{partitions}.yaml"
        path.write_text(CONFIG + f"      partitions: {partitions}\n      partition_executor: {executor}\n")
        result = pipeline.run(path, cache_dir=tmp_path / "cache")
        record = next(r for r in result.records if r.name == "grid.counters")
        assert record.report.get("partitions", 1) == partitions
        maps[partitions] = result["grid.counters"]["counters"]
    assert maps[1].occupied.sum() > 100
    for k in (2, 3):
        np.testing.assert_array_equal(maps[k].visit, maps[1].visit)
        np.testing.assert_array_equal(maps[k].occupied, maps[1].occupied)


# -- the tiled log-odds map ----------------------------------------------------------------------------

CARMEN = Path("/work/shared/data/carmen/intel-corrected.log.gz")


@pytest.fixture(scope="module")
def demo_scans():
    scans = generate(seed=3, rooms_x=2, rooms_y=1, frames=40, make_depth=False, make_cloud=False,
                     laser_beams=180).scans
    return scans


def _check_tiled(source, geometry, executor, tiles: int, **model) -> None:
    serial, seen, report = map_logodds(source, geometry, threads=1, **model)
    assert seen.sum() > 1000 and (serial >= model.get("l_max", 3.5)).any()  # clamping happens
    tiled, tiled_seen, tiled_report = map_logodds_tiled(source, geometry, tiles=tiles, executor=executor, **model)
    assert tiled_report["tiles"] == tiles
    assert tiled_report["occupied_updates"] == report["occupied_updates"]
    assert tiled_report["free_updates"] == report["free_updates"]
    np.testing.assert_array_equal(tiled_seen, seen)
    np.testing.assert_array_equal(tiled, serial)


@pytest.mark.parametrize("tiles", [2, 3])
def test_tiled_logodds_equals_serial_on_demo_scans(demo_scans, pool, tiles) -> None:
    geometry = logodds_geometry(demo_scans, resolution=0.05, padding=0.5, z_max=6.0)
    _check_tiled(demo_scans, geometry, pool, tiles, z_max=6.0, alpha=0.1)


def test_tiled_logodds_equals_serial_on_the_demo_cloud_with_dask(demo_cloud, dask_client) -> None:
    geometry = logodds_geometry(demo_cloud, resolution=0.05, padding=0.5, z_max=5.0)
    _check_tiled(demo_cloud, geometry, dask_client, 3, z_max=5.0, alpha=0.1, l_max=2.0)


@pytest.mark.skipif(not CARMEN.exists(), reason="no /work/shared/data (CARMEN logs)")
def test_tiled_logodds_equals_serial_on_a_carmen_log(pool) -> None:
    from stages.io.carmen import read_carmen

    scans, _ = read_carmen(CARMEN, stride=4)
    geometry = logodds_geometry(scans, resolution=0.1, padding=0.5, z_max=40.0)
    _check_tiled(scans, geometry, pool, 2, z_max=40.0, alpha=0.1)


def test_tiles_must_be_positive(demo_scans) -> None:
    geometry = logodds_geometry(demo_scans, resolution=0.05, padding=0.5, z_max=6.0)
    with pytest.raises(ValueError, match="tiles must be at least 1"):
        map_logodds_tiled(demo_scans, geometry, tiles=0)


def _partitioned_in_a_task(cloud: PointMap, geometry) -> np.ndarray:
    from stages.grid.partition import partition_executor

    with partition_executor("dask", 2) as executor:
        counters, _ = count_partitioned(cloud, geometry, chunks=2, executor=executor)
    return counters.visit


def test_dask_partitions_inside_a_dask_task_do_not_deadlock(demo_cloud) -> None:
    # a batch run on a one-thread worker submits its chunks to the same cluster: the task must secede
    distributed = pytest.importorskip("distributed")
    geometry, serial, _ = _serial(demo_cloud, True)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cluster, distributed.Client(cluster) as client:
        visit = client.submit(_partitioned_in_a_task, demo_cloud, geometry, pure=False).result(timeout=120)
    np.testing.assert_array_equal(visit, serial.visit)

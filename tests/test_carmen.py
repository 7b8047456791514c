"""The CARMEN log reader: FLASER / RLASER and ROBOTLASER1 records, gzip and bzip2, and its error lines."""

from __future__ import annotations

import bz2
import gzip
import math
from pathlib import Path

import numpy as np
import pytest

import pipeline
from pipeline.errors import InputFileError
from stages.io.carmen import beam_grid, carmen_angle_increment, read_carmen
from stages.model import FREE, OCCUPIED
from stages.transform.scan import scan_endpoints

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

# -- FLASER / RLASER ---------------------------------------------------------------------------------

LOG = """\
# CARMEN Logfile
# message formats defined: PARAM SYNC ODOM FLASER RLASER
PARAM robot_front_laser_max 80.99 nohost 0
ODOM 0.0 0.0 0.0 0 0 0 10.0 pippo 10.0
FLASER 5 1.0 2.0 81.91 3.0 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5
NEFF 30.0 10.6 pippo 10.6
FLASER 5 4.0 4.0 4.0 4.0 4.0 2.0 1.0 -1.0 2.0 1.0 -1.0 11.0 pippo 11.0
"""


def test_carmen_scans_poses_and_max_range(tmp_path):
    path = tmp_path / "tiny.log"
    path.write_text(LOG)
    scans, report = read_carmen(path, max_range=80.0)
    assert scans.n_scans == 2 and scans.n_beams == 5
    assert scans.angle_min == -math.pi / 2 and scans.angle_increment == pytest.approx(math.pi / 4)  # -90° … +90°
    assert scans.ranges[0].tolist()[:2] == [1.0, 2.0] and np.isposinf(scans.ranges[0, 2])
    assert np.allclose(scans.sensor_position, [[1.5, -2.0, 0.0], [2.0, 1.0, 0.0]])
    assert scans.scan_time.tolist() == [10.5, 11.0]
    assert report["no_return"] == 1 and report["returns"] == 9
    # beam 4 of scan 1 points at +90° from the heading -1 rad
    end = scan_endpoints(scans)[1, 4]
    assert np.allclose(end[:2], [2.0 + 4.0 * math.cos(-1 + math.pi / 2), 1.0 + 4.0 * math.sin(-1 + math.pi / 2)])
    # the same log gzipped and bzipped, with the max-range code found automatically (98 % of the largest reading)
    gz, bz = tmp_path / "tiny.log.gz", tmp_path / "tiny.clf.bz2"
    gz.write_bytes(gzip.compress(LOG.encode()))
    bz.write_bytes(bz2.compress(LOG.encode()))
    for packed in (gz, bz):
        auto, auto_report = read_carmen(packed)
        assert np.array_equal(auto.ranges, scans.ranges, equal_nan=True)
        assert auto_report["max_range"] == pytest.approx(0.98 * 81.91, abs=1e-3)
    # bzip2 data is recognised by its magic, whatever the name
    (tmp_path / "renamed.log").write_bytes(bz.read_bytes())
    assert np.array_equal(read_carmen(tmp_path / "renamed.log")[0].ranges, auto.ranges, equal_nan=True)


def test_carmen_beam_spacing_follows_the_beam_count():
    assert carmen_angle_increment(180) == carmen_angle_increment(181) == pytest.approx(math.radians(1))
    assert carmen_angle_increment(360) == carmen_angle_increment(361) == pytest.approx(math.radians(0.5))
    assert carmen_angle_increment(91) == pytest.approx(math.radians(2))


@pytest.mark.parametrize("line,message", [
    ("FLASER 5 1.0 2.0 3.0 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5", "FLASER 5 needs 5 ranges"),
    ("FLASER 5 1.0 2.0 x3 3.0 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5", "not a number: 'x3'"),
    ("FLASER 5 1.0 2.0 3.0 3.0 0.5 1.5 -2.0 0.25 1.5", "found 9 numbers after the count"),
    ("FLASER 5 1.0 2.0 3.0 3.0 0.5 1.5 nan 0.25 1.5 -2.0 0.25 10.5 pippo 10.5", "pose x y theta is not finite"),
    ("FLASER 5 1.0 2.0 3.0 3.0 -0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5", "negative range"),
    ("FLASER 2.5 1.0 2.0 3.0 3.0 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5", "beam count must be a positive"),
    ("FLASER 6 1.0 2.0 3.0 3.0 0.5 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5", "has 6 beams here but 5"),
    ("FLASER 5 1.0 2.0 3.0 3.0 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 1e5e 10.5 pippo 10.5", "not a number: '1e5e'"),
    # issue 14: a huge count is named as it is written, not as an overflowed integer
    ("FLASER 1e300 1.0 2.0 3.0 3.0 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5",
     "beam count 1e+300 is more than the 13 numbers after it"),
    ("FLASER inf 1.0 2.0 3.0 3.0 0.5 1.5 -2.0 0.25 1.5 -2.0 0.25 10.5 pippo 10.5", "beam count must be a positive"),
])
def test_malformed_carmen_lines_give_file_and_line(tmp_path, line, message):
    path = tmp_path / "bad.log"
    lines = LOG.splitlines()
    lines.insert(5, line)  # becomes line 6, after a good FLASER line 5
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError) as err:
        read_carmen(path)
    text = str(err.value)
    assert text.startswith(f"{path}:6: "), text
    assert message in text and "\n" not in text and "-9223372036854775808" not in text


def test_carmen_without_laser_lines_names_the_file(tmp_path):
    path = tmp_path / "odom.log"
    path.write_text("ODOM 0 0 0 0 0 0 1.0 host 1.0\n")
    with pytest.raises(InputFileError, match=rf"^{path}: no FLASER lines"):
        read_carmen(path)
    with pytest.raises(InputFileError, match=rf"^{path}: no RLASER lines"):
        read_carmen(path, laser="RLASER")
    with pytest.raises(ValueError, match="laser must be one of 'FLASER', 'RLASER', 'ROBOTLASER1'"):
        read_carmen(path, laser="LASER3")


def test_corrupt_bzip2_names_the_file(tmp_path):
    path = tmp_path / "cut.clf.bz2"
    path.write_bytes(bz2.compress(LOG.encode())[:40])
    with pytest.raises(InputFileError, match=rf"^{path}: corrupt bzip2 data"):
        read_carmen(path)


# -- ROBOTLASER1 ------------------------------------------------------------------------------------


def robotlaser(start: float, ranges: list[float], laser_pose: tuple, robot_pose: tuple, stamp: float, *,
               res: float = math.pi / 4, fov: float = math.pi, max_range: float = 8.0, remissions: tuple = (),
               kind: str = "ROBOTLASER1") -> str:
    """One ROBOTLASER record as CARMEN writes it (6 decimals), with a host name."""
    head = f"{kind} 0 {start:.6f} {fov:.6f} {res:.6f} {max_range:.6f} 0.010000 0"
    readings = " ".join(f"{r:.3f}" for r in ranges)
    rem = " ".join(f"{r:.3f}" for r in remissions)
    pose = " ".join(f"{v:.6f}" for v in (*laser_pose, *robot_pose))
    tail = "0.000000 0.000000 0.000000 0.000000 0.000000"
    return f"{head} {len(ranges)} {readings} {len(remissions)} {rem} {pose} {tail} {stamp:.6f} zoidberg2 {stamp:.3f}"


# two records of an interlaced laser with 45° beams: the second starts 22.5° later and has one beam fewer
RECORDS = [
    robotlaser(-math.pi / 2, [1.0, 2.0, 8.5, 3.0, 4.0], (1.2, 0.0, 0.0), (1.0, 0.0, 0.0), 100.0, remissions=(0.5,)),
    robotlaser(-math.pi / 2 + math.pi / 8, [5.0, 0.0, 6.0, 7.0], (2.0, 1.2, math.pi / 2), (2.0, 1.0, math.pi / 2),
               100.5),
]
ROBOT_LOG = "# CARMEN Logfile\nODOM 0 0 0 0 0 0 1.0 zoidberg2 1.0\n" + "\n".join(RECORDS) + "\n"


def test_robotlaser_records_share_one_fan_at_the_laser_pose(tmp_path):
    path = tmp_path / "clinic.clf"
    path.write_text(ROBOT_LOG)
    scans, report = read_carmen(path, laser="ROBOTLASER1")
    # the fan: from the first start angle, in steps of half the record's resolution (22.5°), 9 beams
    assert scans.angle_min == pytest.approx(-math.pi / 2, abs=1e-6)
    assert scans.angle_increment == pytest.approx(math.pi / 8, abs=1e-6) and scans.n_beams == 9
    nan = float("nan")
    inf = float("inf")
    # record 1 fills the even beams; 8.5 >= its maximum_range 8.0 is a no return; record 2 the odd beams,
    # its 0.0 reading is invalid
    expected = [[1.0, nan, 2.0, nan, inf, nan, 3.0, nan, 4.0],
                [nan, 5.0, nan, nan, nan, 6.0, nan, 7.0, nan]]
    assert np.array_equal(scans.ranges, np.array(expected, np.float32), equal_nan=True)
    assert scans.range_max == 8.0
    # the sensor pose is the laser's pose, not the robot's; time is the record's timestamp
    assert np.allclose(scans.sensor_position, [[1.2, 0.0, 0.0], [2.0, 1.2, 0.0]])
    assert scans.scan_time.tolist() == [100.0, 100.5]
    # record 2, beam 7 (-90° + 7 · 22.5° = +67.5° from the laser facing +90°): 7 m at 157.5° from +x
    end = scan_endpoints(scans)[1, 7]
    assert np.allclose(end[:2], [2.0 + 7 * math.cos(math.radians(157.5)), 1.2 + 7 * math.sin(math.radians(157.5))],
                       atol=1e-5)
    assert report == {"scans": 2, "beams": 9, "returns": 7, "no_return": 1, "invalid": 1, "max_range": 8.0,
                      "readings": 5, "interlace": 2, "laser_offset": [0.2, 0.0, 0.0]}
    # an explicit max_range wins over the records'; stride keeps every n-th record
    _, capped = read_carmen(path, laser="ROBOTLASER1", max_range=5.0)
    assert capped["no_return"] == 4 and capped["max_range"] == 5.0
    one, _ = read_carmen(path, laser="ROBOTLASER1", stride=2)
    assert one.n_scans == 1 and one.n_beams == 5 and one.angle_increment == pytest.approx(math.pi / 4)
    # ROBOTLASER2 is the same record for the second laser; a log without it says what it has
    with pytest.raises(InputFileError, match="no ROBOTLASER2 lines; it has ROBOTLASER1 lines: choose laser "
                                             "'ROBOTLASER1'"):
        read_carmen(path, laser="ROBOTLASER2")
    with pytest.raises(InputFileError, match="no FLASER lines; it has ROBOTLASER1 lines"):
        read_carmen(path)


def test_beam_grid_finds_the_interlace():
    angle_min, k, offsets = beam_grid(np.radians([-90.0, -89.75, -89.25, -89.5]), math.radians(1.0))
    assert (k, offsets.tolist()) == (4, [0, 1, 3, 2]) and angle_min == pytest.approx(-math.pi / 2)
    assert beam_grid(np.array([0.1, 0.1]), 0.01)[1:2] == (1,)
    # the records' 6 decimals are within the tolerance
    assert beam_grid(np.array([-1.570796, -1.566433, -1.557706, -1.562070]), 0.017453)[1] == 4
    with pytest.raises(ValueError, match="do not lie on a common beam fan"):
        beam_grid(np.array([0.0, 0.0123]), 0.1)


def _record(**changes) -> str:
    args = {"start": -math.pi / 2, "ranges": [1.0, 2.0, 3.0], "laser_pose": (0, 0, 0), "robot_pose": (0, 0, 0),
            "stamp": 1.0}
    args.update(changes)
    return robotlaser(**args)


GOOD = _record()


@pytest.mark.parametrize("line,message", [
    (GOOD.replace(" 3 1.000", " 1e300 1.000"), "num_readings 1e+300 is more than the"),
    (GOOD.replace(" 3 1.000", " 2.5 1.000"), "num_readings must be a positive integer (got 2.5)"),
    (GOOD.replace(" 3.000 0 ", " 3.000 -1 "), "num_remissions must be a non-negative integer (got -1.0)"),
    (GOOD.replace(" 3.000 0 ", " 3.000 40 "), "num_remissions 40 is more than the 13 numbers after it"),
    (GOOD.replace(" 3.000 0 ", " 3.000 1 "), "with 3 readings and 1 remissions needs 24 numbers"),
    (GOOD.replace(" zoidberg2", ""), "with 3 readings and 0 remissions needs 23 numbers and an optional timestamp"),
    (GOOD.replace(" 2.000 ", " -2.000 "), "negative range"),
    (GOOD.replace(" 2.000 ", " nan "), None),  # a NaN reading is an invalid beam, not an error
    (GOOD.replace("0.785398 8.000000", "0.000000 8.000000"), "angular_resolution must be > 0"),
    (GOOD.replace("3.141593 0.785398", "1.000000 0.785398"), "the readings span more than the field of view"),
    (GOOD.replace("-1.570796", "nan"), "start_angle, field_of_view and angular_resolution must be finite"),
    (GOOD.replace("-1.570796", "9.000000"), "start_angle must lie in"),
    (GOOD.replace("0.785398 8.000000", "0.700000 8.000000"), "angular_resolution 0.7 here but 0.785398 on earlier"),
    (_record(laser_pose=(float("inf"), 0, 0)), "laser or robot pose x y theta is not finite"),
    (_record(start=-math.pi / 2 + 0.0123), "start_angle -1.5585 is not the first line's -1.5708 plus a multiple"),
    ("ROBOTLASER1 0 -1.5 3.1 0.7 8 0.01 0 3 1 2", "needs at least 20 numbers"),
    (GOOD.replace(" 1.000 ", " x1 "), "not a number: 'x1'"),
])
def test_malformed_robotlaser_lines_give_file_and_line(tmp_path, line, message):
    path = tmp_path / "bad.clf"
    path.write_text(f"{GOOD}\n{line}\n")
    if message is None:
        scans, report = read_carmen(path, laser="ROBOTLASER1")
        assert report["invalid"] == 1 and np.isnan(scans.ranges[1, 1])
        return
    with pytest.raises(InputFileError) as err:
        read_carmen(path, laser="ROBOTLASER1")
    text = str(err.value)
    assert text.startswith(f"{path}:2: ") and message in text and "\n" not in text, text


def test_robotlaser_mutations_give_scans_or_a_file_line_error(tmp_path):
    """Random token edits of a record: either valid scans or InputFileError, never another exception."""
    rng = np.random.default_rng(7)
    tokens = GOOD.split()
    replacements = ["0", "-1", "1e300", "nan", "inf", "3", "x", "2.5", "-0.0", ""]
    outcomes = {"scans": 0, "error": 0}
    for case in range(200):
        edited = list(tokens)
        for _ in range(int(rng.integers(1, 3))):
            edited[int(rng.integers(1, len(edited)))] = replacements[int(rng.integers(len(replacements)))]
        path = tmp_path / f"m{case}.clf"
        path.write_text(f"{GOOD}\n{' '.join(edited)}\n")
        try:
            scans, _ = read_carmen(path, laser="ROBOTLASER1")
        except InputFileError as exc:
            assert str(exc).startswith(f"{path}"), str(exc)
            outcomes["error"] += 1
            continue
        assert np.isfinite(scans.sensor_position).all() and scans.ranges.shape[0] == 2
        finite = scans.ranges[np.isfinite(scans.ranges)]
        assert (finite > 0).all() and (finite.astype(np.float64) <= scans.range_max).all()
        outcomes["scans"] += 1
    assert outcomes["scans"] > 10 and outcomes["error"] > 100, outcomes


def test_robotlaser_log_maps_through_the_pipeline(tmp_path):
    """load.carmen with laser ROBOTLASER1 → grid.logodds: a wall 3 m ahead of a laser 0.2 m ahead of the robot."""
    lines = []
    for i in range(8):  # the robot drives along +x; four interlaced records of 5° beams over ±45°
        x = 0.1 * i
        start = -math.pi / 4 + (i % 4) * math.radians(1.25)
        angles = start + np.arange(18) * math.radians(5.0)
        ranges = (3.0 - x - 0.2) / np.cos(angles)  # the wall x = 3 in front of the laser at x + 0.2
        lines.append(robotlaser(start, ranges.tolist(), (x + 0.2, 0.0, 0.0), (x, 0.0, 0.0), float(i),
                                res=math.radians(5.0), fov=math.radians(90.0), max_range=20.0))
    log = tmp_path / "wall.clf.bz2"
    log.write_bytes(bz2.compress(("\n".join(lines) + "\n").encode()))
    config = {"output_dir": str(tmp_path / "out"), "stages": [
        {"stage": "load.carmen", "params": {"path": str(log), "laser": "ROBOTLASER1"}},
        {"stage": "grid.logodds", "params": {"resolution": 0.1, "extent": "fixed", "x_min": -0.5, "x_max": 3.5,
                                             "y_min": -2.0, "y_max": 2.0}},
        {"stage": "post.threshold"}]}
    result = pipeline.run(config, cache_dir=tmp_path / "cache")
    assert result.records[0].report["interlace"] == 4 and result.records[0].report["scans"] == 8
    ternary = result.last("ternary")
    g = ternary.geometry
    wall_col = int((3.0 - g.origin_x) / g.resolution)  # the cell column holding x = 3.0 .. 3.1
    rows = slice(int((-1.0 - g.origin_y) / g.resolution), int((1.0 - g.origin_y) / g.resolution))
    hit_cols = [wall_col - 1, wall_col]  # the wall line lies on the cell boundary x = 3.0
    assert (ternary.cells[rows, hit_cols] == OCCUPIED).any(axis=1).all()
    assert (ternary.cells[rows, wall_col - 5:wall_col - 2] == FREE).all()  # 2.5 .. 2.8 m: free in front of it


@pytest.mark.realdata
def test_fr_clinic_robotlaser_log_reads_and_maps(shared_data, tmp_path):
    log = shared_data / "carmen_raw" / "fr-clinic_robotlaser.clf.bz2"
    scans, report = read_carmen(log, laser="ROBOTLASER1")
    # 6917 records of an interlaced SICK: 1° beams, start angles -90°, -89.75°, -89.5°, -89.25°
    assert report["scans"] == 6917 and report["readings"] == 181 and report["interlace"] == 4
    assert report["beams"] == 721 and report["max_range"] == 81.9 and report["invalid"] == 0
    assert scans.angle_increment == pytest.approx(math.radians(0.25), abs=1e-6)
    assert report["laser_offset"] == [0.22, 0.0, 0.0]  # the laser sits 22 cm ahead of the robot centre
    # every record fills 180 or 181 of the fan's beams
    assert set(np.isfinite(scans.ranges).sum(axis=1) + np.isposinf(scans.ranges).sum(axis=1)) <= {180, 181}
    # the config maps it (every 5th record here, which still holds all four interlace phases)
    result = pipeline.run(CONFIGS / "carmen_fr_clinic.yaml", overrides=["load.carmen.stride=5"],
                          output_dir=tmp_path / "out", cache_dir=tmp_path / "c")
    assert result.records[0].report["interlace"] == 4
    ternary = result.last("ternary")
    free, occupied = ternary.cells == FREE, ternary.cells == OCCUPIED
    assert free.sum() > 1_000_000 and occupied.sum() > 20_000  # > 10,000 m² of free floor, > 200 m² of walls
    cells = ternary.geometry.cell_of(result.last("probability").frame_xy)  # the laser's path
    assert ternary.geometry.inside(cells).all()
    assert (ternary.cells[cells[:, 1], cells[:, 0]] == FREE).mean() > 0.95  # ... lies on free space
    assert (tmp_path / "out" / "map.yaml").is_file()

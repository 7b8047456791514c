"""Tests for the text readers in ``stages/formats.py``: values, line numbers, and ``path:line:`` errors."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.errors import InputFileError
from stages.io.orbslam import read_orbslam_map_points
from stages.io.text import read_fixed_table, read_ragged_table
from stages.io.trajectory import (
    quaternion_xyzw_to_matrix,
    read_kitti_trajectory,
    read_trajectory,
    read_tum_trajectory,
    sniff_trajectory_format,
)

S = np.sqrt(0.5)  # sin 45° = cos 45°


def write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def raises_at(path: Path, line: int | None, fn, *args, match: str | None = None) -> InputFileError:
    """Call ``fn(*args)``; it must raise InputFileError starting with ``path:line:`` (``path:`` if no line)."""
    with pytest.raises(InputFileError) as info:
        fn(*args)
    exc = info.value
    prefix = f"{path}:{line}: " if line is not None else f"{path}: "
    assert str(exc).startswith(prefix), f"{str(exc)!r} does not start with {prefix!r}"
    assert exc.line == line
    assert exc.path == str(path)
    if match is not None:
        assert match in str(exc)
    return exc


# --------------------------------------------------------------------------------------------------
# read_ragged_table / read_fixed_table


def test_ragged_table_values_counts_and_line_numbers(tmp_path):
    p = write(tmp_path / "t.txt", "# header\n\n1 2 3\n   # indented comment\n4.5\t-5e-1\n\n\n6\n  \n7 8\n")
    values, counts, lines = read_ragged_table(p)
    np.testing.assert_array_equal(values, [1, 2, 3, 4.5, -0.5, 6, 7, 8])
    np.testing.assert_array_equal(counts, [3, 2, 1, 2])
    np.testing.assert_array_equal(lines, [3, 5, 8, 10])
    assert values.dtype == np.float64


def test_ragged_table_crlf_and_no_final_newline(tmp_path):
    p = write(tmp_path / "t.txt", b"# c\r\n1 2\r\n\r\n3 4 5")
    values, counts, lines = read_ragged_table(p)
    np.testing.assert_array_equal(values, [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(counts, [2, 3])
    np.testing.assert_array_equal(lines, [2, 4])


def test_ragged_table_empty_and_comment_only(tmp_path):
    for text in ("", "# nothing\n\n   \n"):
        values, counts, lines = read_ragged_table(write(tmp_path / "e.txt", text))
        assert values.size == counts.size == lines.size == 0


def test_ragged_table_reads_gzip(tmp_path):
    p = write(tmp_path / "t.txt.gz", gzip.compress(b"# c\n1 2\n\n3\n"))
    values, counts, lines = read_ragged_table(p)
    np.testing.assert_array_equal(values, [1, 2, 3])
    np.testing.assert_array_equal(lines, [2, 4])


@pytest.mark.parametrize("text, line, token", [
    ("1 2 3\n# c\n\n4 abc 6\n", 4, "abc"),
    ("1 2 3\n4 5 6 # trailing comment\n", 2, "#"),
    ("0x10 1 2\n", 1, "0x10"),
    ("1 2 3\n\n\n4 5 6,\n", 4, "6,"),
])
def test_ragged_table_non_numeric_token(tmp_path, text, line, token):
    p = write(tmp_path / "t.txt", text)
    raises_at(p, line, read_ragged_table, p, match=repr(token))


def test_missing_file(tmp_path):
    p = tmp_path / "nope.txt"
    raises_at(p, None, read_ragged_table, p, match="not found")
    raises_at(p, None, read_tum_trajectory, p)
    raises_at(p, None, read_orbslam_map_points, p)


def test_fixed_table_values_and_lines(tmp_path):
    p = write(tmp_path / "t.txt", "# a b c\n1 2 3\n\n4 5 6\n# mid\n7 8 9\n")
    rows, lines = read_fixed_table(p, 3, "triple")
    np.testing.assert_array_equal(rows, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    np.testing.assert_array_equal(lines, [2, 4, 6])


def test_fixed_table_accepts_alternative_widths(tmp_path):
    rows, _ = read_fixed_table(write(tmp_path / "a.txt", "1 2 3 4\n5 6 7 8\n"), (3, 4), "x")
    assert rows.shape == (2, 4)
    p = write(tmp_path / "b.txt", "1 2 3\n\n5 6 7 8\n")
    raises_at(p, 3, read_fixed_table, p, (3, 4), "x", match="expected 3 columns")


@pytest.mark.parametrize("text, line", [
    ("1 2 3\n# c\n4 5\n7 8 9\n", 3),  # too few
    ("1 2 3\n4 5 6\n\n7 8 9 10\n", 4),  # too many
    ("# c\n1 2\n4 5 6\n", 2),  # the first data line itself is wrong
])
def test_fixed_table_wrong_column_count(tmp_path, text, line):
    p = write(tmp_path / "t.txt", text)
    raises_at(p, line, read_fixed_table, p, 3, "a triple", match="expected 3 columns for a triple")


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf", "Infinity"])
def test_fixed_table_non_finite(tmp_path, bad):
    p = write(tmp_path / "t.txt", f"1 2 3\n# c\n\n4 {bad} 6\n7 8 9\n")
    raises_at(p, 4, read_fixed_table, p, 3, "x", match="non-finite")


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_fixed_table_empty(tmp_path, text):
    p = write(tmp_path / "t.txt", text)
    raises_at(p, None, read_fixed_table, p, 3, "a triple", match="no a triple rows")


# --------------------------------------------------------------------------------------------------
# quaternions


def test_quaternion_matches_scipy_xyzw():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    expected = Rotation.from_quat(q).as_matrix()  # scipy's order is x, y, z, w
    np.testing.assert_allclose(quaternion_xyzw_to_matrix(q), expected, atol=1e-12)
    # not normalised: normalised first
    np.testing.assert_allclose(quaternion_xyzw_to_matrix(q * 3.7), expected, atol=1e-12)


def test_quaternion_hand_case_90deg_about_z():
    r = quaternion_xyzw_to_matrix(np.array([[0.0, 0.0, S, S]]))[0]
    np.testing.assert_allclose(r, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # x → y
    # w last: (0, 0, 0, 1) is the identity, (1, 0, 0, 0) is 180° about x
    np.testing.assert_allclose(quaternion_xyzw_to_matrix(np.array([[0.0, 0, 0, 1]]))[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(quaternion_xyzw_to_matrix(np.array([[1.0, 0, 0, 0]]))[0],
                               np.diag([1.0, -1, -1]), atol=1e-12)


def test_quaternion_zero_raises():
    with pytest.raises(ValueError):
        quaternion_xyzw_to_matrix(np.zeros((1, 4)))


# --------------------------------------------------------------------------------------------------
# TUM / KITTI trajectories


def test_tum_trajectory_values(tmp_path):
    p = write(tmp_path / "traj.txt",
              "# timestamp tx ty tz qx qy qz qw\n"
              "0.5 1 2 3 0 0 0 1\n"
              "\n"
              f"1.25 -1 0.5 7 0 0 {S} {S}\n")
    t, pos, rot = read_tum_trajectory(p)
    np.testing.assert_array_equal(t, [0.5, 1.25])
    np.testing.assert_array_equal(pos, [[1, 2, 3], [-1, 0.5, 7]])
    np.testing.assert_allclose(rot[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rot[1], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-7)


@pytest.mark.parametrize("bad_line, message", [
    ("2.0 0 0 0 0 0 0.5 0.5", "not unit length"),  # |q| = 0.707
    ("2.0 0 0 0 0 0 0 0", "not unit length"),
    ("2.0 0 0 0 0 0 1.1 0", "not unit length"),
    ("2.0 0 0 nan 0 0 0 1", "non-finite"),
    ("2.0 0 0 0 0 0 0 inf", "non-finite"),
    ("2.0 0 0 0 0 0 1", "expected 8 columns"),
    ("2.0 0 0 0 0 0 0 1 5", "expected 8 columns"),
    ("2.0 0 0 0 0 0 0 one", "not a number"),
])
def test_tum_trajectory_malformed(tmp_path, bad_line, message):
    p = write(tmp_path / "traj.txt", f"# header\n0.0 0 0 0 0 0 0 1\n\n{bad_line}\n3.0 0 0 0 0 0 0 1\n")
    raises_at(p, 4, read_tum_trajectory, p, match=message)


def test_tum_trajectory_empty(tmp_path):
    p = write(tmp_path / "traj.txt", "# nothing here\n")
    raises_at(p, None, read_tum_trajectory, p, match="empty file")


def test_tum_duplicate_timestamp_names_line(tmp_path):
    p = write(tmp_path / "traj.txt", "0.5 0 0 0 0 0 0 1\n# c\n0.5 1 0 0 0 0 0 1\n")
    exc = raises_at(p, 3, read_trajectory, p, "tum", match="duplicate keyframe timestamp 0.5")
    assert "np.float64" not in str(exc)


KITTI_ROWS = "1 0 0 5 0 1 0 6 0 0 1 7\n0 -1 0 1 1 0 0 2 0 0 1 3\n"


def test_kitti_trajectory_values(tmp_path):
    p = write(tmp_path / "00.txt", "# poses\n" + KITTI_ROWS)
    t, pos, rot = read_kitti_trajectory(p)
    np.testing.assert_array_equal(t, [0, 1])
    np.testing.assert_array_equal(pos, [[5, 6, 7], [1, 2, 3]])
    np.testing.assert_array_equal(rot[0], np.eye(3))
    np.testing.assert_array_equal(rot[1], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])  # row-major 3x4


def test_kitti_trajectory_with_times(tmp_path):
    p = write(tmp_path / "00.txt", KITTI_ROWS)
    times = write(tmp_path / "times.txt", "0.000000e+00\n1.036400e-01\n")
    t, _, _ = read_kitti_trajectory(p, times)
    np.testing.assert_array_equal(t, [0.0, 0.10364])


@pytest.mark.parametrize("n_times", [1, 3])
def test_kitti_times_wrong_count(tmp_path, n_times):
    p = write(tmp_path / "00.txt", KITTI_ROWS)
    times = write(tmp_path / "times.txt", "".join(f"{0.1 * i}\n" for i in range(n_times)))
    raises_at(times, None, read_kitti_trajectory, p, times, match=f"has {n_times} timestamps for 2 poses")


@pytest.mark.parametrize("bad_line, message", [
    ("1 0 0 5 0 1 0 6 0 0 1.1 7", "not orthonormal"),
    ("1 0.5 0 5 0 1 0 6 0 0 1 7", "not orthonormal"),
    ("2 0 0 5 0 2 0 6 0 0 2 7", "not orthonormal"),  # scaled rotation
    ("1 0 0 5 0 1 0 6 0 0 1", "expected 12 columns"),
    ("1 0 0 5 0 1 0 nan 0 0 1 7", "non-finite"),
])
def test_kitti_trajectory_malformed(tmp_path, bad_line, message):
    p = write(tmp_path / "00.txt", f"1 0 0 0 0 1 0 0 0 0 1 0\n\n{bad_line}\n")
    raises_at(p, 3, read_kitti_trajectory, p, match=message)


def test_kitti_trajectory_rejects_reflection(tmp_path):
    # orthonormal but det = -1: a mirror, not a rotation; the map would come out mirrored
    p = write(tmp_path / "00.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n-1 0 0 5 0 1 0 6 0 0 1 7\n")
    raises_at(p, 2, read_kitti_trajectory, p)


def test_sniff_and_read_trajectory_auto(tmp_path):
    tum = write(tmp_path / "tum.txt", "# c\n0.0 0 0 0 0 0 0 1\n")
    kitti = write(tmp_path / "kitti.txt", KITTI_ROWS)
    assert sniff_trajectory_format(tum) == "tum"
    assert sniff_trajectory_format(kitti) == "kitti"
    np.testing.assert_array_equal(read_trajectory(kitti)[1], [[5, 6, 7], [1, 2, 3]])
    bad = write(tmp_path / "bad.txt", "\n# c\n1 2 3 4 5 6 7\n")
    raises_at(bad, 3, sniff_trajectory_format, bad, match="7 columns")


# --------------------------------------------------------------------------------------------------
# ORB-SLAM2 map points


def test_orbslam_map_points_values(tmp_path):
    p = write(tmp_path / "pts.txt",
              "# x y z t_1 ... t_k\n"
              "1 2 3 10.5 11.5\n"
              "\n"
              "4 5 6\n"
              "7 8 9 12.25\n")
    points, obs_point, obs_time, lines = read_orbslam_map_points(p)
    np.testing.assert_array_equal(points, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    np.testing.assert_array_equal(obs_point, [0, 0, 2])
    np.testing.assert_array_equal(obs_time, [10.5, 11.5, 12.25])
    np.testing.assert_array_equal(lines, [2, 4, 5])


@pytest.mark.parametrize("bad_line, message", [
    ("4 5", "found 2 numbers"),
    ("4 nan 6 1.0", "non-finite map point position"),
    ("inf 5 6", "non-finite map point position"),
    ("4 5 6 1.0 nan", "non-finite keyframe timestamp"),
    ("4 5 6 1.0 -inf 2.0", "non-finite keyframe timestamp"),
    ("4 5 6 1.0 t2", "not a number"),
])
def test_orbslam_map_points_malformed(tmp_path, bad_line, message):
    p = write(tmp_path / "pts.txt", f"1 2 3 1.0\n# c\n\n{bad_line}\n7 8 9 2.0\n")
    raises_at(p, 4, read_orbslam_map_points, p, match=message)


def test_orbslam_map_points_empty(tmp_path):
    p = write(tmp_path / "pts.txt", "\n# c\n")
    raises_at(p, None, read_orbslam_map_points, p, match="empty file")


def test_kitti_trajectory_with_a_leading_timestamp(tmp_path):
    # 13 columns: t, then the 3x4 matrix (kitti_gt_poses/00.txt is written so)
    path = tmp_path / "gt.txt"
    path.write_text("0.0 1 0 0 1.5 0 1 0 2.5 0 0 1 3.5\n0.1 1 0 0 4.5 0 1 0 5.5 0 0 1 6.5\n")
    times, positions, rotations = read_kitti_trajectory(path)
    assert times.tolist() == [0.0, 0.1]
    assert positions.tolist() == [[1.5, 2.5, 3.5], [4.5, 5.5, 6.5]]
    assert np.allclose(rotations, np.eye(3))
    assert sniff_trajectory_format(path) == "kitti"

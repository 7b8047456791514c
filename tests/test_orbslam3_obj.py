"""The OBJ map point reader's one-pass path (an ORB-SLAM3 dump: only ``v x y z`` lines) agrees with the
general reader, and what it does not take still goes to the general reader's checks."""

from __future__ import annotations

import numpy as np
import pytest

from stages.errors import InputFileError
from stages.io.pointcloud import _plain_vertices, read_obj_vertices


def test_a_plain_dump_is_read_in_one_pass_with_the_same_values(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(0, 10, (500, 3))
    text = "".join(f"v {x:.6g} {y:.9g} {z}\n" for x, y, z in points)
    path = tmp_path / "map.obj"
    path.write_text(text)
    fast = _plain_vertices(text.encode(), path)
    assert fast is not None
    assert np.array_equal(fast, read_obj_vertices(path))
    assert np.array_equal(fast, np.loadtxt(path, usecols=(1, 2, 3)))
    # a comment, a face or a 4th number leave it to the general reader, which gives the same vertices
    for extra in ("# ORB-SLAM3\n", "f 1 2 3\n"):
        assert _plain_vertices((extra + text).encode(), path) is None
        other = tmp_path / "other.obj"
        other.write_text(extra + text)
        assert np.array_equal(read_obj_vertices(other), fast)
    assert _plain_vertices(b"v 1 2 3 1\n", path) is None


@pytest.mark.parametrize("content,line", [(b"v 1 2 3\nv 4 5\n", 2), (b"v 1 2 3\nv 4 5 6", 2),
                                          (b"v 1 2 3\nv 4 nan 6\n", 2)])
def test_what_the_one_pass_refuses_still_gets_the_general_error(tmp_path, content, line):
    path = tmp_path / "map.obj"
    path.write_bytes(content)
    if content.endswith(b"6"):  # a complete last number without its newline is read by the general reader
        assert read_obj_vertices(path).tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
        return
    with pytest.raises(InputFileError, match=f":{line}"):
        read_obj_vertices(path)

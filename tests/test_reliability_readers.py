"""Issue 14: the PCD header is checked before Open3D reads it (a mutated header crashed Open3D), and a map
YAML that is an image or holds a control character gets one line."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.cli import main
from stages.errors import InputFileError
from stages.io.map_yaml import binary_kind, read_map_yaml
from stages.io.pcd import check_pcd
from stages.io.pointcloud import read_point_cloud

POINTS = np.random.default_rng(5).random((6, 3))
HEADER = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
          "COUNT 1 1 1\nWIDTH 6\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA ascii\n")
ROWS = "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in POINTS)


def _pcd(tmp_path, text: str | bytes):
    path = tmp_path / "c.pcd"
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def test_the_pcd_that_crashed_open3d_is_refused_naming_its_count_line(tmp_path):
    # bench/fuzz.py's case 744 of the PCD reader: COUNT 1 nan 1 (Open3D reads counts 1 0 0) and a last row
    # of one number, at which Open3D indexed past the row's tokens and the process died (SIGSEGV)
    path = _pcd(tmp_path, HEADER.replace("COUNT 1 1 1", "COUNT 1 nan 1") + ROWS + "0.5165")
    with pytest.raises(InputFileError) as info:
        read_point_cloud(path)
    assert info.value.line == 6 and info.value.message == "COUNT 'nan' is not an integer"


@pytest.mark.parametrize(("edit", "line", "message"), [
    (("COUNT 1 1 1", "COUNT 1 0 1"), 6, "COUNT 0 is out of range"),
    (("COUNT 1 1 1", "COUNT 1 -1 1"), 6, "COUNT -1 is out of range"),
    (("COUNT 1 1 1", "COUNT 1 1"), 6, "COUNT has 2 values for the 3 FIELDS"),
    (("SIZE 4 4 4", "SIZE 4 3 4"), 4, "SIZE 3 is not 1, 2, 4 or 8"),
    (("TYPE F F F", "TYPE F X F"), 5, "TYPE 'X' is not I, U or F"),
    (("FIELDS x y z", "FIELDS x y w"), 3, "FIELDS has no x, y and z"),
    (("WIDTH 6", "WIDTHS 6"), 7, "unknown PCD header line 'WIDTHS'"),
    (("WIDTH 6", "WIDTH 5"), 10, "WIDTH x HEIGHT = 5 x 1 is not POINTS 6"),
    (("WIDTH 6", "WIDTH 99999999999"), 7, "WIDTH 99999999999 is out of range"),
    (("POINTS 6\n", ""), 10, "the PCD header has no POINTS line"),
    (("HEIGHT 1\n", "HEIGHT 1\nWIDTH 6\n"), 9, "a second WIDTH line (first on line 7)"),
    (("COUNT 1 1 1\n", ""), None, None),  # COUNT is optional
    (("VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6", "POINTS 6\nVIEWPOINT 0 0 0 1 0 0 0"), 10, "VIEWPOINT after POINTS"),
    (("DATA ascii", "DATA asci"), 11, "DATA 'asci' is not ascii, binary or binary_compressed"),
    (("VERSION 0.7", "VERSION 0.7\0"), 2, "a NUL byte or an over-long line in the header"),
])
def test_a_damaged_pcd_header_names_its_line(tmp_path, edit, line, message):
    path = _pcd(tmp_path, HEADER.replace(*edit) + ROWS)
    if message is None:
        assert np.allclose(read_point_cloud(path), POINTS, atol=1e-6)
        return
    with pytest.raises(InputFileError) as info:
        read_point_cloud(path)
    assert info.value.line == line and info.value.message.startswith(message), info.value


@pytest.mark.parametrize(("rows", "line", "message"), [
    (ROWS + "0.1 0.2 0.3\n", 18, "the header declares 6 points, found 7 rows"),  # a doubled line
    (ROWS.rsplit("\n", 2)[0] + "\n", 16, "the header declares 6 points, found 5 rows (truncated?)"),
    (ROWS + "0.5", 18, "the header declares 6 points, found 7 rows"),
    (ROWS.replace("\n", " 1\n", 1), 12, "expected 3 values per point, found 4"),
    (ROWS.replace("\n", " nan\n", 2), 12, "expected 3 values per point, found 4"),
    (ROWS.replace(ROWS.split()[1], "inf", 1), 12, "non-finite point coordinate"),
    (ROWS.replace(ROWS.split()[4], "0x1z", 1), 13, "not a number: '0x1z'"),
])
def test_pcd_ascii_rows_must_match_the_header(tmp_path, rows, line, message):
    with pytest.raises(InputFileError) as info:
        read_point_cloud(_pcd(tmp_path, HEADER + rows))
    assert info.value.line == line and info.value.message.startswith(message), info.value


def _open3d_pcd(tmp_path, **kwargs):
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(POINTS))
    cloud.colors = o3d.utility.Vector3dVector(POINTS[::-1])
    path = tmp_path / "o.pcd"
    o3d.io.write_point_cloud(str(path), cloud, **kwargs)
    return path


@pytest.mark.parametrize("kwargs", [{"write_ascii": True}, {"write_ascii": False},
                                    {"write_ascii": False, "compressed": True}], ids=["ascii", "binary", "compressed"])
def test_pcd_files_open3d_writes_are_read(tmp_path, kwargs):
    path = _open3d_pcd(tmp_path, **kwargs)
    assert check_pcd(path) == 6
    assert np.allclose(read_point_cloud(path), POINTS, atol=1e-6)


def test_binary_pcd_data_must_hold_what_the_header_declares(tmp_path):
    path = _open3d_pcd(tmp_path, write_ascii=False)
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(InputFileError, match=r"o.pcd:11: truncated: the header declares 96 bytes of points but only "
                                             r"91 bytes follow it"):
        read_point_cloud(path)
    path = _open3d_pcd(tmp_path, write_ascii=False, compressed=True)
    data = bytearray(path.read_bytes())
    start = data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    data[start + 4:start + 8] = (1 << 20).to_bytes(4, "little")  # the uncompressed size: not what 6 points need
    path.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=r"decompresses to 1048576 bytes, but the points need 96"):
        read_point_cloud(path)
    data[start + 4:start + 8] = (96).to_bytes(4, "little")
    data[start:start + 4] = (1 << 30).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=r"truncated: the compressed block has 1073741824 bytes"):
        read_point_cloud(path)


# -- map YAML: an image in its place, control characters, non-UTF-8 text -----------------------------------


@pytest.mark.parametrize(("head", "kind"), [
    (b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", "a PNG image"), (b"P5\n20 10\n255\n\xfe\xfe", "a PGM image"),
    (b"\xff\xd8\xff\xe0\0\x10JFIF", "a JPEG image"), (b"PK\x03\x04\x14\0", "a ZIP archive (an .npz?)"),
])
def test_an_image_given_as_the_map_yaml_is_named(tmp_path, head, kind):
    path = tmp_path / "x.png"
    path.write_bytes(head + bytes(range(256)))
    assert binary_kind(head) == kind
    with pytest.raises(InputFileError) as info:
        read_map_yaml(path)
    assert str(info.value).startswith(f"{path}: is {kind}, not a map YAML")
    assert ("use compare --ref-image" in str(info.value)) == ("image" in kind)


def test_text_is_not_taken_for_an_image():
    for text in (b"image: map.pgm\n", b"P1: 2\n", b"PK: 1\n", b"GIF: no\n", b""):
        assert binary_kind(text) is None


def test_compare_on_a_png_for_the_yaml_says_so_in_one_line(tmp_path, capsys):
    png = tmp_path / "x.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(200))
    capsys.readouterr()
    assert main(["compare", str(png), str(png), "-o", str(tmp_path / "cmp")]) == 1
    err = capsys.readouterr().err
    assert err == (f"cloudgrid: error: {png}: is a PNG image, not a map YAML (for a map picture as the reference, "
                   "use compare --ref-image)\n")
    assert "codec" not in err and not (tmp_path / "cmp").exists()


def test_a_nul_byte_in_a_map_yaml_is_one_line_naming_its_line(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_bytes(b"image: m.pgm\nresolution: 0.05\x00\norigin: [0, 0, 0]\n")
    with pytest.raises(InputFileError) as info:
        read_map_yaml(path)
    assert str(info.value) == f"{path}:2: invalid YAML: control character #x0000 (a binary file?)"


def test_a_non_utf8_map_yaml_names_the_byte_and_line(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_bytes(b"image: m.pgm\n# caf\xe9\nresolution: 0.05\n")
    with pytest.raises(InputFileError) as info:
        read_map_yaml(path)
    assert str(info.value) == f"{path}:2: not UTF-8 text (byte 0xe9): is it a map YAML?"


# -- a cut inside the last line of a table without a count ------------------------------------------------


def _cut_cases(tmp_path):
    tum = "".join(f"{1000 + k:.6f} {k:.6f} 0.000000 1.000000 0 0 0.000000 1.000000\n" for k in range(5))
    xyz = "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in POINTS)
    obj = "".join(f"v {x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in POINTS)
    return {"t.txt": tum, "c.xyz": xyz, "c.obj": obj, "c.pcd": HEADER + ROWS}


def _read(path):
    from stages.io.trajectory import read_tum_trajectory

    return read_tum_trajectory(path) if path.suffix == ".txt" else read_point_cloud(path)


@pytest.mark.parametrize("name", ["t.txt", "c.xyz", "c.obj", "c.pcd"])
def test_a_file_cut_inside_its_last_number_is_refused(tmp_path, name):
    text = _cut_cases(tmp_path)[name]
    path = tmp_path / name
    lines = text.count("\n")
    path.write_text(text[:-3])  # "1.000000" -> "1.0000", "0.123456" -> "0.1234"
    with pytest.raises(InputFileError) as info:
        _read(path)
    assert info.value.line == lines and "is it truncated?" in info.value.message, info.value
    path.write_text(text.rstrip("\n"))  # whole, only the final newline missing: read as it is
    path.with_name("whole" + path.suffix).write_text(text)
    assert np.array_equal(np.asarray(_read(path)[0]), np.asarray(_read(path.with_name("whole" + path.suffix))[0]))


def test_a_truncated_map_pgm_gets_one_line_on_the_process_stderr(tmp_path, capfd):
    # OpenCV logs "[ERROR:0@...] imread_ ... Unexpected end of input stream" to file descriptor 2 itself
    (tmp_path / "m.pgm").write_bytes(b"P5\n20 10\n255\n" + bytes(50))  # 50 of 200 pixels
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    config = tmp_path / "c.yaml"
    config.write_text(f"output_dir: {tmp_path / 'out'}\nstages:\n  - stage: load.map\n    params: {{path: "
                      f"{tmp_path / 'm.yaml'}}}\n  - stage: export.map_server\n")
    capfd.readouterr()
    assert main(["run", str(config), "--no-cache"]) == 1
    err = capfd.readouterr().err
    assert err.splitlines() == [f"cloudgrid: error: stage 'load.map': {tmp_path / 'm.pgm'}: cannot decode the map "
                                "image (not a PGM/PNG/... OpenCV reads)"], err


def test_an_obj_cut_after_its_last_v_is_refused(tmp_path):
    path = tmp_path / "c.obj"
    path.write_text("v 0.1 0.2 0.3\nv 0.4 0.5 0.6\nv")
    with pytest.raises(InputFileError, match=r"c.obj:3: the file ends without a newline at a 'v' with no numbers"):
        read_point_cloud(path)
    path.write_text("v 0.1 0.2 0.3\nvn 0 0 1")  # another record, whole
    assert read_point_cloud(path).tolist() == [[0.1, 0.2, 0.3]]


def test_a_ply_open3d_cannot_parse_gets_one_line_on_the_process_stderr(tmp_path, capfd):
    # the header passes the check, RPly refuses it ("RPly: Invalid file format" on file descriptor 2)
    path = tmp_path / "c.ply"
    path.write_bytes(b"ply\nformat binary_little_endian 9.9\nelement vertex 2\nproperty float x\nproperty float y\n"
                     b"property float z\nend_header\n" + bytes(24))
    capfd.readouterr()
    with pytest.raises(InputFileError, match=r"c.ply: truncated or malformed: read 0 of the 2 points"):
        read_point_cloud(path)
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("cut, refused", [
    (b"", False),                       # whole log, final newline
    (b"100.80", True),                  # cut inside the logger timestamp (100.800)
    (b"0.000 0", True),                 # cut inside the pose fields: the fields still count right
    (b"0.000 0\n", False),              # a whole line (its fields still count right): nothing to tell
    (b"100.800", False),                # whole last line, only the newline missing
])
def test_a_carmen_log_cut_inside_its_last_line_is_refused(tmp_path, cut, refused):
    from stages.io.carmen import read_carmen

    line = b"FLASER 3 1.000 2.000 3.000 0.000 0.000 0.000 0.000 0.000 0.000 %d.000 nohost %d.800"
    odom = b"ODOM 1.000 2.000 3.000 0.000 0.000 0.000 100.800 nohost 100.800\n"  # other records in between
    whole = b"".join(line % (t, t) + b"\n" + odom for t in (100, 100, 100))
    path = tmp_path / "run.log"
    if cut == b"":
        path.write_bytes(whole)
    elif cut.startswith(b"0.000 0"):
        path.write_bytes(whole + b"FLASER 3 1.000 2.000 3.000 0.000 0.000 0.000 0.000 " + cut)
    else:
        path.write_bytes(whole + (line % (100, 100)).rsplit(b" ", 1)[0] + b" " + cut)
    if refused:
        with pytest.raises(InputFileError, match=r"run.log:7: the file ends without a newline and its last number "
                                                 r".* is it truncated\?"):
            read_carmen(path)
    else:
        scans, _ = read_carmen(path)
        assert scans.n_scans == (3 if cut == b"" else 4)

"""Nav2's own map_io tests, ported: our reader and writer against the assertions of Nav2's test suite.

Our own port, written from the public test files of ``ros-navigation/navigation2`` (rolling, commit
``a3a97043``): ``nav2_map_server/test/unit/test_map_io.cpp``, ``test/component/test_map_server_node.cpp``,
``test/component/test_map_saver_node.cpp``, ``test/map_saver_cli/test_map_saver_cli.cpp`` and the constants
of ``test/test_constants.cpp``. Nav2's test maps ``testmap.{pgm,png,bmp,yaml}`` are built here from their
description: the PGM, BMP and YAML byte for byte, the PNG as an equivalent 8-bit RGB image. Each assertion
carries a comment ``# Nav2 <file>: <TEST>`` naming the test it comes from; ``adapted:`` marks one that
checks a documented deliberate difference (docs/nav2.md) instead of Nav2's behaviour. Every map is read
with both Nav2 versions the reader supports, and with the independent judge ``tests/nav2_map_io.py``.

Not portable (no counterpart in a library): the lifecycle and topic parts of the node tests
(NoInitialMap's unconfigured state, an unknown map topic) and the CLI's argument parsing and exit codes.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from stages.errors import InputFileError
from stages.io.map_reader import expand_home, read_map_server
from stages.io.map_writer import write_map_server
from stages.io.map_yaml import read_map_yaml
from stages.model import FREE, OCCUPIED, UNKNOWN, GridGeometry, TernaryGrid

# test_constants.cpp: g_valid_image_content, bottom row first (OccupancyGrid order)
CONTENT = np.array([
    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [100, 100, 100, 100, 0, 0, 100, 100, 100, 0],
    [100, 100, 100, 100, 0, 0, 100, 100, 100, 0],
    [100, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [100, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 100, 100, 0, 0],
    [100, 0, 0, 0, 0, 0, 0, 0, 0, 0],
], np.int8)
RES, ORIGIN, FREE_T, OCC_T = 0.1, (2.0, 3.0, 1.0), 0.196, 0.65
TESTMAP_YAML = ('image: "testmap.png"\nresolution: 0.1\norigin: [2.0, 3.0, 1.0]\noccupied_thresh: 0.65\n'
                'free_thresh: 0.196\nnegate: 0\nmode: "trinary"\n')
VERSIONS = ("jazzy", "humble")


def _image_top_first(white: int) -> np.ndarray:
    return np.where(CONTENT[::-1] == 100, 0, white).astype(np.uint8)


def _bmp_bytes(grey: np.ndarray) -> bytes:
    """A 24-bit Windows BMP (BITMAPINFOHEADER, 2835 px/m, rows bottom-up, padded to 4 bytes)."""
    h, w = grey.shape
    stride = (3 * w + 3) // 4 * 4
    rows = b"".join(np.repeat(grey[y], 3).tobytes() + b"\0" * (stride - 3 * w) for y in range(h - 1, -1, -1))
    header = struct.pack("<2sIHHI", b"BM", 54 + len(rows), 0, 0, 54)
    info = struct.pack("<IiiHHIIiiII", 40, w, h, 1, 24, 0, len(rows), 2835, 2835, 0, 0)
    return header + info + rows


@pytest.fixture(scope="module")
def testdir(tmp_path_factory) -> Path:
    """Nav2's test folder: testmap.{pgm,png,bmp,yaml} and invalid_image.yaml."""
    d = tmp_path_factory.mktemp("nav2_test")
    (d / "testmap.pgm").write_bytes(b"P5\n10 10\n255\n" + _image_top_first(254).tobytes())  # 113 bytes
    assert cv2.imwrite(str(d / "testmap.png"), np.dstack([_image_top_first(255)] * 3))
    (d / "testmap.bmp").write_bytes(_bmp_bytes(_image_top_first(255)))  # 374 bytes
    (d / "testmap.yaml").write_text(TESTMAP_YAML)
    (d / "invalid_image.yaml").write_text(TESTMAP_YAML.replace("testmap.png", "invalid.png"))
    return d


def _load_parameters_yaml(folder: Path, image: Path, name: str = "load.yaml") -> Path:
    """fillLoadParameters(image): resolution 0.1, origin [2, 3, 1], 0.196 / 0.65, trinary, negate 0."""
    path = folder / name
    path.write_text(f"image: {image}\nresolution: {RES}\norigin: [2.0, 3.0, 1.0]\nfree_thresh: {FREE_T}\n"
                    f"occupied_thresh: {OCC_T}\nmode: trinary\nnegate: 0\n")
    return path


def verify_map(grid: TernaryGrid) -> int:
    """verifyMapMsg: resolution, width, height and every value; returns the number of assertions (4)."""
    g = grid.geometry
    assert g.resolution == pytest.approx(RES)  # Nav2 verifyMapMsg: ASSERT_FLOAT_EQ(resolution)
    assert g.width == 10  # Nav2 verifyMapMsg: ASSERT_EQ(width)
    assert g.height == 10  # Nav2 verifyMapMsg: ASSERT_EQ(height)
    assert np.array_equal(grid.cells, CONTENT)  # Nav2 verifyMapMsg: ASSERT_EQ(content[i], data[i]) for all i
    return 4


def verify_judge(nav2, yaml_path: Path, version: str) -> None:
    m = nav2.load_map(yaml_path, version)
    assert (m.width, m.height) == (10, 10) and np.array_equal(m.data, CONTENT), version


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("image", ["testmap.pgm", "testmap.png", "testmap.bmp"])
def test_load_save_valid_image(testdir, tmp_path, nav2, image, version):
    """test_map_io.cpp: loadSaveValidPGM, loadSaveValidPNG, loadSaveValidBMP."""
    yaml_path = _load_parameters_yaml(tmp_path, testdir / image)
    grid = read_map_server(yaml_path, nav2=version)  # Nav2 loadSaveValid*: ASSERT_NO_THROW(loadMapFromFile)
    verify_map(grid)  # Nav2 loadSaveValid*: verifyMapMsg(map_msg) after loading the reference map
    assert grid.geometry.yaw == 1.0  # Nav2 loadMapFromFile keeps the origin's yaw as the orientation
    verify_judge(nav2, yaml_path, version)
    saved, _ = write_map_server(grid, tmp_path / "testmap.yaml")  # Nav2 loadSaveValid*: ASSERT_TRUE(saveMapToFile)
    verify_map(read_map_server(saved, nav2=version))  # Nav2 loadSaveValid*: loadMapFromYaml == SUCCESS, verify
    verify_judge(nav2, saved, version)


@pytest.mark.parametrize("version", VERSIONS)
def test_load_save_map_modes(testdir, tmp_path, nav2, version):
    """test_map_io.cpp: loadSaveMapModes (the map loaded from testmap.yaml, saved in scale then raw mode)."""
    grid = read_map_server(testdir / "testmap.yaml", nav2=version)  # Nav2 loadSaveMapModes: SUCCESS
    verify_map(grid)
    for mode in ("scale", "raw"):
        saved, _ = write_map_server(grid, tmp_path / "testmap.yaml", mode=mode, free_thresh=FREE_T,
                                    occupied_thresh=OCC_T)  # Nav2 loadSaveMapModes: ASSERT_TRUE(saveMapToFile)
        verify_map(read_map_server(saved, nav2=version))  # Nav2 loadSaveMapModes: load SUCCESS + verifyMapMsg
        verify_judge(nav2, saved, version)


def test_load_invalid_file(testdir, tmp_path):
    """test_map_io.cpp: loadInvalidFile; test_map_server_node.cpp: LoadMapNull, LoadMapInvalidYaml."""
    yaml_path = _load_parameters_yaml(tmp_path, testdir / "foo")
    with pytest.raises(InputFileError, match="foo"):  # Nav2 loadInvalidFile: ASSERT_ANY_THROW(loadMapFromFile)
        read_map_server(yaml_path)
    with pytest.raises(InputFileError):  # Nav2 loadInvalidFile / LoadMapNull: "" -> MAP_DOES_NOT_EXIST
        read_map_server("")
    with pytest.raises(InputFileError, match="not found"):  # Nav2 loadInvalidFile: foo.yaml -> INVALID_MAP_METADATA
        read_map_server(testdir / "foo.yaml")
    with pytest.raises(InputFileError):  # Nav2 LoadMapInvalidYaml: invalid_file.yaml -> INVALID_MAP_METADATA
        read_map_server(tmp_path / "invalid_file.yaml")


def test_load_map_invalid_image(testdir):
    """test_map_server_node.cpp: LoadMapInvalidImage (invalid_image.yaml names a missing invalid.png)."""
    with pytest.raises(InputFileError, match="invalid.png"):  # Nav2 LoadMapInvalidImage: INVALID_MAP_DATA
        read_map_server(testdir / "invalid_image.yaml")


def test_save_invalid_parameters(testdir, tmp_path):
    """test_map_io.cpp: saveInvalidParameters; test_map_saver_node.cpp: SaveMapInvalidParameters."""
    grid = read_map_server(testdir / "testmap.yaml")  # Nav2 saveInvalidParameters: load SUCCESS
    for free, occ in ((2.0, 2.0), (-2.0, -2.0), (0.7, 0.2)):
        with pytest.raises(ValueError, match="thresh"):  # Nav2 saveInvalidParameters: ASSERT_FALSE(save) x3
            write_map_server(grid, tmp_path / "testmap.yaml", free_thresh=free, occupied_thresh=occ)
    saved, _ = write_map_server(grid, tmp_path / "testmap.yaml", free_thresh=0.0, occupied_thresh=0.0)
    assert saved.is_file()  # Nav2 saveInvalidParameters: 0 / 0 -> the defaults, ASSERT_TRUE(saveMapToFile)
    verify_map(read_map_server(saved))
    # adapted: Nav2 saveInvalidParameters: /invalid_path/... -> ASSERT_FALSE; cloudgrid creates the folder
    saved, _ = write_map_server(grid, tmp_path / "invalid_path" / "testmap.yaml")
    assert saved.is_file()
    with pytest.raises(ValueError, match="mode"):  # adapted: Nav2 SaveMapInvalidParameters: invalid_mode -> trinary
        write_map_server(grid, tmp_path / "testmap.yaml", mode="invalid_mode")


def test_load_valid_yaml(testdir):
    """test_map_io.cpp: loadValidYAML."""
    meta = read_map_yaml(testdir / "testmap.yaml")  # Nav2 loadValidYAML: ASSERT_NO_THROW(loadMapYaml)
    assert meta["image"] == str(testdir / "testmap.png")  # Nav2 loadValidYAML: image_file_name
    assert meta["resolution"] == pytest.approx(RES)  # Nav2 loadValidYAML: resolution
    assert meta["origin"] == ORIGIN  # Nav2 loadValidYAML: origin
    assert meta["free_thresh"] == pytest.approx(FREE_T)  # Nav2 loadValidYAML: free_thresh
    assert meta["occupied_thresh"] == pytest.approx(OCC_T)  # Nav2 loadValidYAML: occupied_thresh
    assert meta["mode"] == "trinary"  # Nav2 loadValidYAML: mode
    assert meta["negate"] is False  # Nav2 loadValidYAML: negate


def test_load_invalid_yaml(testdir):
    """test_map_io.cpp: loadInvalidYAML."""
    with pytest.raises(InputFileError):  # Nav2 loadInvalidYAML: ASSERT_ANY_THROW(loadMapYaml)
        read_map_yaml(testdir / "invalid_file.yaml")


def test_home_user_expander(monkeypatch):
    """test_map_io.cpp: HomeUserExpanderTestSuite (our expand_home reads HOME itself)."""
    monkeypatch.setenv("HOME", "/home/user")
    assert str(expand_home("")) == "."  # Nav2 ...WhenShorterThanTwo: unchanged ("" is the current folder)
    assert str(expand_home("valid_file.yaml")) == "valid_file.yaml"  # Nav2 ...DoesNotStartWithHomeSequence
    assert str(expand_home("~/valid_file.yaml")) == "/home/user/valid_file.yaml"  # Nav2 ...WhenHomeVariableSet
    monkeypatch.setenv("HOME", "")
    assert str(expand_home("~/valid_file.yaml")) == "~/valid_file.yaml"  # Nav2 ...WhenHomeVariableNotFound


def test_home_expansion_reads_the_map(testdir, monkeypatch):
    monkeypatch.setenv("HOME", str(testdir.parent))
    verify_map(read_map_server(f"~/{testdir.name}/testmap.yaml"))  # map_io: loadMapYaml expands ~/ (issue 15)


@pytest.mark.parametrize("version", VERSIONS)
def test_map_server_get_and_load_map(testdir, version):
    """test_map_server_node.cpp: GetMap, LoadMap (yaml_filename ../testmap.yaml, origin yaw 1.0)."""
    verify_map(read_map_server(testdir / "testmap.yaml", nav2=version))  # Nav2 GetMap: verifyMapMsg(resp->map)
    verify_map(read_map_server(testdir / "testmap.yaml", nav2=version))  # Nav2 LoadMap: SUCCESS + verifyMapMsg


def test_map_saver_save_map(testdir, tmp_path, nav2):
    """test_map_saver_node.cpp: SaveMap, SaveMapDefaultParameters."""
    grid = read_map_server(testdir / "testmap.yaml")
    saved, _ = write_map_server(grid, tmp_path / "testmap", free_thresh=FREE_T, occupied_thresh=OCC_T)
    assert saved == tmp_path / "testmap.yaml"  # Nav2 SaveMap: resp->result == true (map_url without suffix)
    verify_map(read_map_server(saved))  # Nav2 SaveMap: loadMapFromYaml == SUCCESS + verifyMapMsg
    saved, _ = write_map_server(grid, tmp_path / "testmap", free_thresh=0.0, occupied_thresh=0.0)
    assert saved.is_file()  # Nav2 SaveMapDefaultParameters: resp->result == true
    verify_map(read_map_server(saved))  # Nav2 SaveMapDefaultParameters: SUCCESS + verifyMapMsg
    verify_judge(nav2, saved, "jazzy")


def test_map_saver_malformed_map(tmp_path):
    """test_map_saver_node.cpp: SaveMalformedMap (here: a map with no cells, which Nav2 cannot load)."""
    empty = TernaryGrid(GridGeometry(0, 0, 0.05, 0, 0), np.zeros((0, 0), np.int8), np.zeros((0, 0), np.float32))
    with pytest.raises(ValueError, match="empty"):  # Nav2 SaveMalformedMap: malformed_map -> result false
        write_map_server(empty, tmp_path / "testmap.yaml")
    ok = TernaryGrid(GridGeometry(0, 0, 0.05, 1, 1), np.zeros((1, 1), np.int8), np.ones((1, 1), np.float32))
    assert write_map_server(ok, tmp_path / "testmap.yaml")[0].is_file()  # Nav2 SaveMalformedMap: map -> true


def _saver_trinary(values: np.ndarray, free: float, occ: float) -> np.ndarray:
    """Nav2's saver in trinary mode: outside 0..100 unknown, <= free% free, >= occupied% occupied, else unknown."""
    cells = np.full(values.shape, UNKNOWN, np.int8)
    inside = (values >= 0) & (values <= 100)
    cells[inside & (values <= round(free * 100))] = FREE
    cells[inside & (values >= round(occ * 100)) & (values > round(free * 100))] = OCCUPIED
    return cells


def test_map_saver_cli(tmp_path, nav2):
    """test_map_saver_cli.cpp: CLITest (a 3 x 3 map with values 0, 101, 100, 50, saved with the CLI's defaults)."""
    values = np.zeros(9, np.int64)
    values[0], values[2], values[1], values[3] = 0, 100, 101, 50
    values = values.reshape(3, 3)
    cells = _saver_trinary(values, 0.25, 0.65)
    grid = TernaryGrid(GridGeometry(0.0, 0.0, 0.05, 3, 3), cells, np.where(cells == FREE, 1.0, 0.0).astype(np.float32))
    assert not (tmp_path / "test_map.yaml").exists()  # Nav2 CLITest: EXPECT_FALSE(exists(file_path + ".yaml"))
    yaml_path, pgm = write_map_server(grid, tmp_path / "test_map", free_thresh=0.0, occupied_thresh=0.0,
                                      pgm_comment="")  # Nav2 CLITest: map_saver_cli -f ... returns 0
    assert pgm.is_file()  # Nav2 CLITest: EXPECT_TRUE(exists(file_path + ".pgm"))
    assert pgm.stat().st_size == 20  # Nav2 CLITest: EXPECT_EQ(file_size(".pgm"), 20)
    assert nav2.load_map(yaml_path).data.ravel().tolist() == [0, -1, 100, -1, 0, 0, 0, 0, 0]
    yaml_path.unlink()
    pgm.unlink()
    with pytest.raises(ValueError):  # Nav2 CLITest: --occ 100 --free 2 --mode trinary -> return code 256
        write_map_server(grid, tmp_path / "test_map", occupied_thresh=100.0, free_thresh=2.0)
    assert not (tmp_path / "test_map.yaml").exists()  # Nav2 CLITest: EXPECT_FALSE(exists(".yaml")) after failure

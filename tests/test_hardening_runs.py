"""Issue 14, runs: the memory guard (under a 4 GB address-space limit), output paths kept inside output_dir,
all-or-nothing runs and disk errors as one line."""

from __future__ import annotations

import errno
import os
import pathlib
import sys
from pathlib import Path

import pytest

from pipeline.cache import Cache
from pipeline.cli import main
from pipeline.config import load_config
from pipeline.errors import CloudgridError, ConfigError, StageError
from pipeline.runner import run

sys.path.insert(0, str(Path(__file__).parent))
from hardening_data import orb_config, write_orb_dump, write_ply


@pytest.fixture()
def dump(tmp_path):
    return write_orb_dump(tmp_path)


def _cli(capsys, *argv) -> tuple[int, str]:
    code = main(list(argv))
    return code, capsys.readouterr().err


# -- 4, memory -------------------------------------------------------------------------------------------

_UNDER_4GB = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
sys.path.insert(0, {tests!r})
from pipeline.cli import main
sys.exit(main({argv!r}))
"""


def _run_limited(argv: list[str], tmp_path: Path):
    import subprocess

    script = _UNDER_4GB.format(tests=str(Path(__file__).parent), argv=argv)
    env = {**os.environ, "CLOUDGRID_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_NUM_THREADS": "2"}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                          cwd=Path(__file__).parents[1], timeout=300)


def test_outlier_point_gets_the_memory_error_under_4gb(tmp_path):
    import yaml

    traj, mp = write_orb_dump(tmp_path, outlier=(1900.0, 0.0, 1900.0))
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(orb_config(traj, mp, tmp_path / "out")))
    proc = _run_limited(["run", str(tmp_path / "c.yaml")], tmp_path)
    assert proc.returncode == 1, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("cloudgrid: error:")]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr
    line = errors[0]
    assert "stage 'grid.counters': a 19060x19060 grid (extent x[-5, 1901]" in line
    assert "1 of 221 points (0.45%) lie outside" in line and "the farthest at (1.9e+03, 1.9e+03)" in line
    assert "filter.crop" in line and "fixed extent" in line and "max_range" in line
    assert not (tmp_path / "out").exists()


def test_huge_ply_header_gets_the_memory_error_under_4gb(tmp_path):
    import yaml

    traj, _ = write_orb_dump(tmp_path)
    ply = write_ply(tmp_path, n=100, binary=False)
    ply.write_bytes(ply.read_bytes().replace(b"element vertex 100", b"element vertex 1000000000"))
    cfg = {"output_dir": str(tmp_path / "out"),
           "stages": [{"stage": "load.orbslam", "params": {"trajectory": str(traj), "cloud": str(ply)}}]}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    proc = _run_limited(["run", str(tmp_path / "c.yaml")], tmp_path)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr and "bad_alloc" not in proc.stderr, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("cloudgrid: error:")]
    assert len(errors) == 1
    assert "a.ply:4: reading the 1000000000 points the header declares needs about 44.7 GB, over the memory " \
           "limit" in errors[0]


def test_max_memory_from_the_config_and_the_cli(tmp_path, dump, capsys):
    traj, mp = dump
    cfg = orb_config(traj, mp, tmp_path / "out", max_memory="100kB")
    with pytest.raises(StageError, match=r"a 100x100 grid .* needs about .* over the memory limit 100 kB"):
        run(cfg, use_cache=False)
    import yaml

    (tmp_path / "c.yaml").write_text(yaml.safe_dump(orb_config(traj, mp, tmp_path / "out")))
    code, err = _cli(capsys, "run", str(tmp_path / "c.yaml"), "--no-cache", "--max-memory", "50kB")
    assert code == 1 and "over the memory limit 50 kB (max_memory)" in err
    code, err = _cli(capsys, "validate", str(tmp_path / "c.yaml"), "--max-memory", "lots")
    assert code == 2 and "--set max_memory=lots: 'max_memory': expected a size such as 4GB" in err


# -- 5, paths --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["../../x.yaml", "/tmp/cloudgrid-outside.yaml"])
def test_outputs_must_stay_inside_output_dir(tmp_path, dump, path):
    traj, mp = dump
    cfg = orb_config(traj, mp, tmp_path / "out")
    cfg["stages"][5]["params"]["path"] = path
    with pytest.raises(ConfigError, match=r"stage 'export.map_server': param 'path': output .* is outside "
                                          r"output_dir .*allow_outside_output: true"):
        load_config(cfg)


def test_allow_outside_output(tmp_path, dump):
    traj, mp = dump
    cfg = orb_config(traj, mp, tmp_path / "out", allow_outside_output=True)
    cfg["stages"][5]["params"]["path"] = str(tmp_path / "elsewhere" / "m.yaml")
    result = run(cfg, use_cache=False)
    assert (tmp_path / "elsewhere" / "m.yaml").is_file() and (tmp_path / "elsewhere" / "m.pgm").is_file()
    assert str(tmp_path / "elsewhere" / "m.yaml") in result.files


def test_an_output_never_overwrites_an_input(tmp_path, dump):
    traj, mp = dump
    before = traj.read_bytes()
    cfg = orb_config(traj, mp, tmp_path, allow_outside_output=True)
    cfg["stages"][7]["params"]["path"] = str(traj)
    with pytest.raises(ConfigError, match=r"export.npz': param 'path': output .*trajectory.txt would overwrite a "
                                          r"file the run reads \(stage 'load.orbslam' param 'trajectory'\)"):
        load_config(cfg)
    assert traj.read_bytes() == before


@pytest.mark.parametrize("name", ["../../x", "a/b", "..", "x..y", ".hidden"])
def test_stage_names_are_identifiers(tmp_path, dump, name):
    traj, mp = dump
    cfg = orb_config(traj, mp, tmp_path / "out")
    cfg["stages"][0]["name"] = name
    with pytest.raises(ConfigError, match="'name' must be identifiers joined by dots"):
        load_config(cfg)
    with pytest.raises(ValueError, match="cannot name a cache folder"):
        Cache(tmp_path / "cache").load(name, "0" * 64)


# -- 6, disk errors and all-or-nothing runs ----------------------------------------------------------------


def test_full_disk_leaves_no_file_and_keeps_earlier_outputs(tmp_path, dump, monkeypatch, capsys):
    import yaml

    traj, mp = dump
    out = tmp_path / "out"
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(orb_config(traj, mp, out)))
    assert main(["run", str(tmp_path / "c.yaml"), "--no-cache"]) == 0
    earlier = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(earlier) == ["map.npz", "map.pgm", "map.png", "map.yaml"]
    real_write = pathlib.Path.write_bytes

    def full(self, data):
        if self.name.startswith(".map.png"):
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real_write(self, data)

    monkeypatch.setattr(pathlib.Path, "write_bytes", full)
    capsys.readouterr()
    code, err = _cli(capsys, "run", str(tmp_path / "c.yaml"), "--no-cache")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"cloudgrid: error: stage 'export.png': {out}/.map.png.")
    assert lines[0].endswith("No space left on device (errno ENOSPC)")
    assert ".cloudgrid-staging" not in lines[0]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == earlier  # no staging folder, nothing new


def test_failed_first_run_leaves_no_output_folder(tmp_path, dump):
    traj, mp = dump
    cfg = orb_config(traj, mp, tmp_path / "new" / "out")
    cfg["stages"].append({"stage": "export.png", "name": "late", "params": {"path": "late.png", "upscale": 64}})
    cfg["stages"].insert(8, {"stage": "post.threshold", "name": "bad", "params": {"free_thresh": 0.1,
                                                                                  "occupied_thresh": 0.2}})
    try:
        run(cfg, use_cache=False)
    except (CloudgridError, ValueError):
        assert not (tmp_path / "new").exists()
    else:  # the config ran: then every output is there
        assert (tmp_path / "new" / "out" / "late.png").is_file()


def test_output_dir_that_is_a_file(tmp_path, dump):
    traj, mp = dump
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match=r"'output_dir' .*/f is a file, not a folder"):
        load_config(orb_config(traj, mp, tmp_path / "f"))
    with pytest.raises(ConfigError, match=r"'output_dir' .*/f/sub is inside .*/f, which is a file"):
        load_config(orb_config(traj, mp, tmp_path / "f" / "sub"))



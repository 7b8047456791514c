"""Issue 14: ``cloudgrid online`` writes each snapshot, and its final outputs, all or nothing."""

from __future__ import annotations

import errno
import pathlib

from pipeline.cli import main

CONFIG = """\
output_dir: out
stages:
  - stage: load.synthetic_room
    params: {keyframes: 30, points: 800}
  - stage: transform.ground_frame
  - stage: grid.counters
    params: {resolution: 0.1, padding: 0.5}
  - stage: post.probability
  - stage: post.threshold
  - stage: export.map_server
  - stage: export.png
"""


def _online(tmp_path, out, capsys):
    capsys.readouterr()
    code = main(["online", str(tmp_path / "room.yaml"), "-o", str(out), "--cache-dir", str(tmp_path / "cache"),
                 "--snapshot-every", "10"])
    return code, capsys.readouterr().err


def _files(folder: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _full_disk(monkeypatch, prefix: str) -> None:
    """Writes of a temporary file whose name starts with ``prefix`` raise ENOSPC."""
    for name in ("write_bytes", "write_text"):
        real = getattr(pathlib.Path, name)

        def full(self, data, *args, _real=real, **kwargs):
            if self.name.startswith(prefix):
                raise OSError(errno.ENOSPC, "No space left on device", str(self))
            return _real(self, data, *args, **kwargs)

        monkeypatch.setattr(pathlib.Path, name, full)


def test_a_full_disk_during_a_snapshot_leaves_the_earlier_snapshots_whole(tmp_path, monkeypatch, capsys):
    (tmp_path / "room.yaml").write_text(CONFIG)
    out = tmp_path / "out"
    assert _online(tmp_path, out, capsys)[0] == 0
    first = _files(out)
    assert {"online/snapshot_000010.yaml", "online/snapshot_000010.pgm", "online/snapshot_000030.pgm"} <= set(first)
    (out / "online" / "snapshot_000020.yaml").unlink()  # a snapshot the second run will fail to write
    (out / "online" / "snapshot_000020.pgm").unlink()
    _full_disk(monkeypatch, ".snapshot_000020.yaml")
    code, err = _online(tmp_path, out, capsys)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith("No space left on device (errno ENOSPC)"), err
    assert ".cloudgrid-staging" not in err
    after = _files(out)
    # neither file of the failed snapshot; the snapshot before it whole; the other files as they were
    assert not any("snapshot_000020" in name for name in after)
    assert after["online/snapshot_000010.pgm"] == first["online/snapshot_000010.pgm"]
    assert after["online/snapshot_000010.yaml"] == first["online/snapshot_000010.yaml"]
    assert {k: v for k, v in after.items() if "snapshot_000020" not in k} == \
        {k: v for k, v in first.items() if "snapshot_000020" not in k}
    assert not list(out.rglob(".cloudgrid-staging*")) and not list(out.rglob("*.tmp"))


def test_a_full_disk_at_the_end_keeps_the_earlier_outputs(tmp_path, monkeypatch, capsys):
    (tmp_path / "room.yaml").write_text(CONFIG.replace("keyframes: 30", "keyframes: 12"))
    out = tmp_path / "out"
    assert _online(tmp_path, out, capsys)[0] == 0
    first = _files(out)
    assert {"map.yaml", "map.pgm", "map.png"} <= set(first)
    (tmp_path / "room.yaml").write_text(CONFIG.replace("keyframes: 30", "keyframes: 14"))  # another map
    _full_disk(monkeypatch, ".map.png")
    code, err = _online(tmp_path, out, capsys)
    after = _files(out)
    # map.yaml and map.pgm of the failed run were staged, never moved in: the first run's set is whole
    for name in ("map.yaml", "map.pgm", "map.png"):
        assert after[name] == first[name], name
    assert code == 1 and len(err.strip().splitlines()) == 1, err
    assert "stage 'export.png'" in err and "errno ENOSPC" in err
    assert not list(out.rglob(".cloudgrid-staging*"))

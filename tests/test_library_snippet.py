"""The README's library snippet: plain function calls map KITTI 00 in a fresh interpreter without the
framework, and write the same PGM, byte for byte, as the pipeline config."""

from __future__ import annotations

import hashlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def readme_snippet() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## The library without the pipeline", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the README has no library snippet"
    return match.group(1)


@pytest.mark.realdata
def test_readme_library_snippet_maps_kitti00_without_pipeline(shared_data, tmp_path):
    seed = shared_data / "orbslam2_seed" / "kitti00"
    if not seed.is_dir():
        pytest.skip(f"{seed} is absent")
    code = readme_snippet().replace('"../shared/data/orbslam2_seed/kitti00/"', repr(str(seed) + "/"))
    assert str(seed) in code, "the snippet no longer names the shared KITTI 00 dump"
    code += ("\nimport sys\n"
             "print('FRAMEWORK', sorted(m for m in sys.modules if m.split('.')[0] in ('pipeline', 'rich')))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert "FRAMEWORK []" in out.stdout
    library_pgm = (tmp_path / "kitti00.pgm").read_bytes()

    from pipeline.runner import run

    result = run(ROOT / "configs" / "kitti00.yaml", output_dir=tmp_path / "pipeline", use_cache=False)
    pipeline_pgm = next(Path(p) for p in result.files if p.endswith(".pgm")).read_bytes()
    assert hashlib.sha256(library_pgm).hexdigest() == hashlib.sha256(pipeline_pgm).hexdigest()

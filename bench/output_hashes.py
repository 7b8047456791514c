"""SHA-256 of every PGM and metrics JSON that each config in ``configs/`` and the demo write.

Run it on two commits and diff the tables: a refactor that keeps behaviour gives identical hashes.

    .venv/bin/python bench/output_hashes.py --out /tmp/hashes.tsv

Configs whose data is missing (``../shared/data`` absent) are listed as ``skipped``.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _is_batch_file(path: Path) -> bool:
    """Batch files (``runs:``, for ``cloudgrid batch``) live in configs/ too; they are not pipelines."""
    return any(line.startswith("runs:") for line in path.read_text().splitlines())


def run_one(args: list[str], out: Path, cache: Path) -> tuple[int, str]:
    cmd = [sys.executable, "-m", "pipeline.cli", *args, "-o", str(out), "--cache-dir", str(cache)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    return proc.returncode, (proc.stderr or proc.stdout).strip().splitlines()[-1:] and \
        (proc.stderr or proc.stdout).strip().splitlines()[-1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="also write the table here (TSV)")
    opts = parser.parse_args()
    configs = [p for p in sorted((ROOT / "configs").glob("*.yaml")) if not _is_batch_file(p)]
    jobs = [("demo", ["run"])] + [(p.stem, ["run", str(p.relative_to(ROOT))]) for p in configs]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in jobs:
            out, cache = Path(tmp) / name, Path(tmp) / f"{name}.cache"
            code, last = run_one(args, out, cache)
            if code != 0:
                rows.append((name, "-", "skipped" if "No such file" in last or "does not exist" in last
                             else f"exit {code}: {last}"))
                continue
            for f in sorted(out.rglob("*")):
                if f.suffix in (".pgm", ".json"):
                    rows.append((name, str(f.relative_to(out)), sha256(f)))
    lines = [f"{a}\t{b}\t{c}" for a, b, c in rows]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if opts.out:
        Path(opts.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

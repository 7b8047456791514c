"""Fuzz every reader through the CLI: N mutated inputs per reader, each run by ``cloudgrid run`` (or
``validate`` for configs) in this process, and a table of the outcomes.

    .venv/bin/python bench/fuzz.py [--cases 1000] [--seed 0] [--markdown]

Each case mutates one valid seed file (the mutations of ``tests/hardening_data.py``: cut, bit flip, inserted
or deleted bytes, a number replaced by nan / inf / 1e308 / garbage, a line doubled or dropped) and runs a
small pipeline on it. Outcomes:

- ``ok``: exit 0 and a complete set of outputs;
- ``error``: non-zero exit, every stderr line a ``cloudgrid: error:`` line, no file left in the output folder;
- ``noise``: an ``error`` whose process stderr (file descriptor 2, where native libraries such as OpenCV
  and Open3D write) also holds other lines (a bug: the error is not one line);
- ``traceback``: an exception escaped the CLI, or stderr holds lines other than ``cloudgrid: error:``
  lines (a bug);
- ``hang``: the case ran over 20 s (a bug);
- ``partial``: a failed run left files in its output folder (a bug);
- ``truncated-ok``: exit 0 on a file cut inside a line (a bug: a cut at a line boundary of a format without
  a count cannot be told from a shorter file, and is counted as ``ok``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import random
import shutil
import signal
import sys
import tempfile
import time
import traceback
import warnings
from collections import Counter
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from hardening_data import (  # noqa: E402
    CONFIG_SEED,
    OPS,
    carmen_text,
    cloud_seeds,
    kitti_text,
    map_seeds,
    mutate,
    orb_texts,
    tum_text,
)

from pipeline.cli import main  # noqa: E402

GRID = [{"stage": "transform.ground_frame"}, {"stage": "grid.counters", "params": {"resolution": 0.2}},
        {"stage": "post.probability", "params": {"visit_thresh": 1}}, {"stage": "post.threshold"},
        {"stage": "export.map_server", "params": {"path": "m.yaml"}}]
LOGODDS = [{"stage": "grid.logodds", "params": {"resolution": 0.2}}, {"stage": "post.threshold"},
           {"stage": "export.map_server", "params": {"path": "m.yaml"}}]


#: the runs' memory limit (``--max-memory``): a mutated coordinate far out makes a grid that is refused
#: quickly under it; under the default limit (half the RAM) such a grid is computed, and takes a minute
MAX_MEMORY = "1GB"


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def _binary_pcd_seeds(work: Path) -> dict[str, bytes]:
    """Binary and binary_compressed PCD seeds with colours (40 points), written by Open3D."""
    import numpy as np
    import open3d as o3d

    rng = np.random.default_rng(4)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rng.random((40, 3))))
    cloud.colors = o3d.utility.Vector3dVector(rng.random((40, 3)))
    seeds = {}
    for kind, compressed in (("bpcd", False), ("cpcd", True)):
        path = work / f"seed_{kind}.pcd"
        o3d.io.write_point_cloud(str(path), cloud, write_ascii=False, compressed=compressed)
        seeds[kind] = path.read_bytes()
    return seeds


def readers(work: Path) -> dict[str, tuple[str, bytes, callable]]:
    """reader → (file name, seed bytes, config builder(path of the mutated file) → config dict or None)."""
    orb_traj, orb_points = orb_texts(work)
    traj = work / "kf.txt"
    traj.write_bytes(orb_traj)
    clouds = cloud_seeds(work)
    myaml, mpgm = map_seeds()
    (work / "seed_map.pgm").write_bytes(mpgm)
    (work / "seed_map.yaml").write_bytes(myaml.replace(b"map.pgm", b"seed_map.pgm"))
    xyz = work / "cloud.xyz"
    xyz.write_bytes(clouds["xyz"])
    times = work / "times.txt"
    times.write_text("".join(f"{0.1 * k:.3f}\n" for k in range(20)))

    def orb(p):
        return [{"stage": "load.orbslam", "params": {"trajectory": str(traj), "map_points": str(p)}}, *GRID]

    def tum(p):
        return [{"stage": "load.orbslam", "params": {"trajectory": str(p), "cloud": str(xyz), "max_range": 10.0,
                                                      "trajectory_format": "tum"}}, *GRID]

    def kitti(p):
        return [{"stage": "load.orbslam", "params": {"trajectory": str(p), "cloud": str(xyz), "max_range": 10.0,
                                                      "trajectory_format": "kitti", "kitti_times": str(times)}},
                *GRID]

    def carmen(laser):
        return lambda p: [{"stage": "load.carmen", "params": {"path": str(p), "laser": laser}}, *LOGODDS]

    def cloud(p):
        return [{"stage": "load.orbslam", "params": {"trajectory": str(traj), "cloud": str(p), "max_range": 10.0}},
                *GRID]

    def map_yaml(p):
        return [{"stage": "load.map", "params": {"path": str(p)}},
                {"stage": "export.map_server", "params": {"path": "m.yaml"}}]

    table = {"ORB dump": ("points.txt", orb_points, orb), "TUM trajectory": ("traj.txt", tum_text(), tum),
             "KITTI trajectory": ("traj.txt", kitti_text(), kitti)}
    for laser in ("FLASER", "RLASER", "ROBOTLASER1"):
        table[f"CARMEN {laser}"] = ("scans.log", carmen_text(laser), carmen(laser))
    clouds.update(_binary_pcd_seeds(work))
    for kind, name in (("ply", "c.ply"), ("bply", "c.ply"), ("pcd", "c.pcd"), ("bpcd", "c.pcd"), ("cpcd", "c.pcd"),
                       ("xyz", "c.xyz"), ("obj", "c.obj")):
        label = {"bply": "PLY binary", "ply": "PLY ASCII", "bpcd": "PCD binary", "cpcd": "PCD compressed"}
        table[label.get(kind, kind.upper())] = (name, clouds[kind], cloud)
    table["map YAML"] = ("map.yaml", myaml.replace(b"map.pgm", str(work / "seed_map.pgm").encode()), map_yaml)
    table["map PGM"] = ("seed_map.pgm", mpgm, lambda p: map_yaml(work / "seed_map.yaml"))
    table["config YAML"] = ("config.yaml", CONFIG_SEED, None)
    return table


def _log(work: Path, name: str, ops: list, text: str) -> None:
    """Append a bad case (its mutations, to replay it with :func:`mutate`, and what happened) to tracebacks.txt."""
    with (work / "tracebacks.txt").open("a") as fh:
        fh.write(f"--- {name} {ops!r}\n{text}\n")


def _ops(rng: random.Random) -> list:
    return [(rng.choice(OPS), rng.randrange(1 << 20), bytes(rng.randrange(256) for _ in range(rng.randint(1, 6))),
             rng.randrange(256)) for _ in range(rng.randint(1, 3))]


def _cut_inside_line(seed: bytes, data: bytes, ops: list) -> bool:
    """A single truncation that cut a line (the kept part does not end at a line boundary: a cut just
    before a newline keeps whole lines, a shorter file)."""
    return len(ops) == 1 and ops[0][0] == "truncate" and len(data) < len(seed) and not data.endswith(b"\n") \
        and seed[len(data):len(data) + 1] != b"\n"


def run_case(work: Path, name: str, seed: bytes, build, rng: random.Random, cache: Path) -> str:
    case = Path(tempfile.mkdtemp(dir=work))
    ops = _ops(rng)
    data = mutate(seed, ops)
    target = work / name if name == "seed_map.pgm" else case / name
    original = target.read_bytes() if target.exists() and name == "seed_map.pgm" else None
    target.write_bytes(data)
    out = case / "out"
    if build is None:
        argv = ["validate", str(target)]
    else:
        cfg_path = case / "c.yaml"
        cfg_path.write_text(yaml.safe_dump({"output_dir": str(out), "max_memory": MAX_MEMORY, "stages": build(target)}))
        argv = ["run", str(cfg_path), "--cache-dir", str(cache)]
    err, outcome = io.StringIO(), None
    native, saved_fd = tempfile.TemporaryFile(), os.dup(2)  # what native libraries write to fd 2
    os.dup2(native.fileno(), 2)
    signal.alarm(20)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            code = main(argv)
    except Hang:
        outcome = "hang"
        _log(work, name, ops, "ran over 20 s")
    except BaseException:
        outcome = "traceback"
        _log(work, name, ops, traceback.format_exc())
    finally:
        signal.alarm(0)
        os.dup2(saved_fd, 2)
        os.close(saved_fd)
        native.seek(0)
        native_text = native.read().decode(errors="replace")
        native.close()
    if original is not None:
        target.write_bytes(original)
    if outcome is None:
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        left = [p for p in out.rglob("*")] if out.exists() else []
        if code == 0:
            outcome = "truncated-ok" if _cut_inside_line(seed, data, ops) and build is not None else "ok"
            if outcome == "truncated-ok":
                _log(work, name, ops, f"exit 0 on a cut inside a line; the file ends {data[-60:]!r}")
        elif left:
            outcome = "partial"
        elif lines and all(ln.startswith("cloudgrid: error:") for ln in lines):
            outcome = "error" if not native_text.strip() else "noise"
            if outcome == "noise":
                _log(work, name, ops, f"exit {code}, native stderr:\n{native_text[:2000]}")
        else:
            outcome = "traceback"
            _log(work, name, ops, f"exit {code}, stderr:\n{err.getvalue()}")
    shutil.rmtree(case, ignore_errors=True)
    return outcome


OUTCOMES = ("ok", "error", "noise", "traceback", "hang", "partial", "truncated-ok")


def main_fuzz() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=1000, help="mutated inputs per reader (default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", help="only these readers (substrings of their names, comma-separated), in "
                                       "this order")
    parser.add_argument("--max-memory", default=MAX_MEMORY, help=f"the runs' max_memory (default {MAX_MEMORY})")
    args = parser.parse_args()
    globals()["MAX_MEMORY"] = args.max_memory
    signal.signal(signal.SIGALRM, _alarm)
    work = Path(tempfile.mkdtemp(prefix="cloudgrid-fuzz-"))
    cache = work / "cache"
    table = readers(work)
    print(f"| reader | cases | {' | '.join(OUTCOMES)} | seconds |")
    print("|---|---:|" + "---:|" * (len(OUTCOMES) + 1))
    total = Counter()
    wanted = [o.strip().lower() for o in args.only.split(",")] if args.only else [""]
    chosen = [r for w in wanted for r in table if w in r.lower()]
    for reader in dict.fromkeys(chosen):
        name, seed, build = table[reader]
        rng = random.Random(f"{args.seed}:{reader}")
        start = time.perf_counter()
        counts = Counter(run_case(work, name, seed, build, rng, cache) for _ in range(args.cases))
        total.update(counts)
        print(f"| {reader} | {args.cases} | " + " | ".join(str(counts[o]) for o in OUTCOMES)
              + f" | {time.perf_counter() - start:.0f} |", flush=True)
    print(f"\ntotal: {dict(total)}; tracebacks (if any) in {work / 'tracebacks.txt'}")
    return 0 if all(total[o] == 0 for o in ("noise", "traceback", "hang", "partial", "truncated-ok")) else 1


if __name__ == "__main__":
    sys.exit(main_fuzz())

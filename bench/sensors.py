"""The new sensors' numbers: the Hilti lidar map (wall time, peak memory) and bag reading speed.

    python bench/sensors.py [--data DIR] [--scans N] [--only hilti|oko|synthetic]

- **hilti**: ``configs/lidar_hilti.yaml`` on the 20 Hilti scans, in a fresh process without the cache:
  the wall time of the whole run (reading the scans to writing the map) and the process's peak
  resident memory, plus each stage's time;
- **oko**: ``load.rosbag`` on the real oko bag (ROS 1): messages read (tf + scans) per second;
- **synthetic**: a ROS 2 bag of ``--scans`` LaserScans (default 2000) with their /tf, written with rosbags'
  own writer (sqlite3 and mcap) from the synthetic scene: messages per second of ``load.rosbag``.

Each measurement runs in its own Python process, so that its peak memory is its own. The numba kernels
are compiled once, on first use, and kept in numba's on-disk cache.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _cpu_seconds() -> float:
    """User + system CPU time of this process so far (all threads), seconds: what a busy machine cannot
    inflate the way it inflates the wall time."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def measure_hilti(data: Path) -> dict:
    """Run the Hilti config (no cache) and return its wall time, peak memory and stage times."""
    from pipeline.runner import run

    start, cpu = time.perf_counter(), _cpu_seconds()
    with tempfile.TemporaryDirectory() as out:
        result = run(ROOT / "configs" / "lidar_hilti.yaml", output_dir=out, use_cache=False, echo=None,
                     overrides=[f"load.scans.path={data / 'lidar' / 'hilti_balm20'}",
                                f"load.scans.poses={data / 'lidar' / 'hilti_balm20' / 'alidarPose.csv'}"])
        seconds = time.perf_counter() - start
    report = result["load.scans"]["report"]
    return {"seconds": round(seconds, 2), "cpu_s": round(_cpu_seconds() - cpu, 2), "peak_mb": round(_peak_mb(), 1),
            "load_avg": round(os.getloadavg()[0], 1), "scans": report["scans"],
            "points_read": report["points_read"], "points": report["points"],
            "stages": {r.name: round(r.seconds, 2) for r in result.records}}


def measure_bag(path: Path, **params) -> dict:
    """``load.rosbag`` on ``path``: messages read per second (the stage's own count and wall time; the
    one-time imports of rosbags and scipy are done before the clock starts)."""
    import rosbags.highlevel  # noqa: F401
    import scipy.spatial.transform  # noqa: F401

    from pipeline.stages.load.rosbag import RosbagParams, run_rosbag

    start = time.perf_counter()
    out = run_rosbag({}, RosbagParams(path=str(path), **params))
    seconds = time.perf_counter() - start
    report = out["report"]
    return {"messages": report["messages"], "scans": report.get("scans"), "seconds": round(seconds, 2),
            "msgs_per_s": round(report["messages"] / seconds), "peak_mb": round(_peak_mb(), 1)}


def _bag_writer():
    """The rosbags writer wrapper of tests/test_rosbag.py (one writer for the tests and the bench)."""
    spec = importlib.util.spec_from_file_location("test_rosbag", ROOT / "tests" / "test_rosbag.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_synthetic_scan_bag(path: Path, fmt: str, n_scans: int) -> Path:
    """A ROS 2 bag of the synthetic scene's laser scans (``n_scans`` along its loop) with /tf and a mount."""
    try:
        from stages.synthetic.generate import generate
    except ImportError:
        from stages.synthetic.generate import generate
    tb = _bag_writer()
    scene = generate(seed=0, frames=n_scans, keyframes=2, make_depth=False, make_cloud=False)
    s = scene.scans
    with tb.BagWriter(path, fmt) as w:
        w.write_tf(tb.T0, [("base_link", "laser", tb.yaw_matrix(0.0, (0.0, 0.0, tb.LASER_HEIGHT)))], static=True)
        heading = scene.scene.heading()
        for k in range(s.n_scans):
            stamp = tb.T0 + 0.1 * k
            x, y = s.sensor_position[k, :2]
            w.write_tf(stamp, [("odom", "base_link", tb.yaw_matrix(heading[k], (x, y, 0.0)))])
            w.write("/scan", "sensor_msgs/msg/LaserScan", stamp,
                    w.laser_scan(stamp, "laser", s.ranges[k], s.angle_min, s.angle_increment, s.range_min,
                                 s.range_max))
    return path


def _child(what: str, data: Path, scans: int) -> dict:
    if what == "hilti":
        return measure_hilti(data)
    if what == "oko":
        bag = data / "rosbags" / "oko_slam" / "real_data_lidarandodom1.bag"
        return measure_bag(bag, topic="/scan", static_transforms=[{"parent": "base_link", "child": "base_scan"}],
                           tf_max_speed=0.5, tf_max_turn_rate=3.0)
    fmt = what.removeprefix("synthetic-")
    with tempfile.TemporaryDirectory() as tmp:
        bag = write_synthetic_scan_bag(Path(tmp) / "scans", f"ros2-{fmt}", scans)
        return measure_bag(bag, topic="/scan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--scans", type=int, default=2000, help="scans in the synthetic ROS 2 bag")
    parser.add_argument("--only", choices=("hilti", "oko", "synthetic"))
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(_child(args.child, args.data, args.scans)))
        return
    jobs = [j for j in ("hilti", "oko", "synthetic-sqlite3", "synthetic-mcap")
            if args.only is None or j.startswith(args.only)]
    if not args.data.is_dir():
        jobs = [j for j in jobs if j.startswith("synthetic")]
        print(f"(no {args.data}: only the synthetic bag)")
    for job in jobs:
        cmd = [sys.executable, __file__, "--child", job, "--data", str(args.data), "--scans", str(args.scans)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        if job == "hilti":
            print(f"hilti 20 scans      {r['seconds']:6.2f} s wall  {r['cpu_s']:6.2f} s CPU  {r['peak_mb']:7.1f} MB "
                  f"peak  (load average {r['load_avg']} on {os.cpu_count()} cores; {r['points_read']} points "
                  f"read, {r['points']} kept; stages: "
                  + ", ".join(f"{k} {v} s" for k, v in r["stages"].items()) + ")")
        else:
            print(f"{job:<19} {r['msgs_per_s']:6d} msgs/s  ({r['messages']} messages, {r['scans']} scans, "
                  f"{r['seconds']} s, {r['peak_mb']} MB peak)")


if __name__ == "__main__":
    main()

"""Small hostile and broken inputs for the hardening tests and the fuzz script: an ORB dump, configs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

BILLION_LAUGHS = """a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
stages: [*f]
"""


def write_orb_dump(folder: Path, *, outlier: tuple[float, float, float] | None = None, n_points: int = 200,
                   seed: int = 0) -> tuple[Path, Path]:
    """A small ORB-SLAM2 dump in ``folder``: a TUM keyframe trajectory (a loop, camera y down) and map
    points observed by the keyframes near them; ``outlier`` adds one far point observed by keyframe 0."""
    rng = np.random.default_rng(seed)
    n_kf = 20
    times = 1000.0 + np.arange(n_kf) * 0.5
    angle = np.linspace(0, 2 * np.pi, n_kf, endpoint=False)
    kf = np.column_stack([2 * np.cos(angle), np.zeros(n_kf), 2 * np.sin(angle)])
    traj = folder / "trajectory.txt"
    traj.write_text("".join(f"{t:.6f} {x:.6f} {y:.6f} {z:.6f} 0 0 0 1\n"
                            for t, (x, y, z) in zip(times, kf, strict=True)))
    pts = np.column_stack([rng.uniform(-4, 4, n_points), rng.uniform(-0.5, 0.3, n_points),
                           rng.uniform(-4, 4, n_points)])
    rows = []
    for p in pts:
        near = np.argsort(np.linalg.norm(kf[:, [0, 2]] - p[[0, 2]], axis=1))[:3]
        rows.append(f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} " + " ".join(f"{times[k]:.6f}" for k in sorted(near)))
    if outlier is not None:
        rows.append(f"{outlier[0]} {outlier[1]} {outlier[2]} {times[0]:.6f}")
    mp = folder / "map_points.txt"
    mp.write_text("\n".join(rows) + "\n")
    return traj, mp


def orb_config(traj: Path, mp: Path, out: Path, *, exports: bool = True, **extra) -> dict:
    """A dict config mapping the dump: load → ground frame → counters → probability → threshold → exports."""
    stages = [
        {"stage": "load.orbslam", "params": {"trajectory": str(traj), "map_points": str(mp)}},
        {"stage": "transform.ground_frame"},
        {"stage": "grid.counters", "params": {"resolution": 0.1, "local_counters": True}},
        {"stage": "post.probability", "params": {"visit_thresh": 1}},
        {"stage": "post.threshold"},
    ]
    if exports:
        stages += [{"stage": "export.map_server", "params": {"path": "map.yaml"}},
                   {"stage": "export.png", "params": {"path": "map.png"}},
                   {"stage": "export.npz", "params": {"path": "map.npz"}}]
    return {"output_dir": str(out), "stages": stages, **extra}


def write_ply(folder: Path, n: int = 3000, binary: bool = True) -> Path:
    """A PLY of ``n`` random points in ``folder``: ``b.ply`` (binary) or ``a.ply`` (ASCII), written by Open3D."""
    import open3d as o3d

    pts = np.random.default_rng(1).random((n, 3))
    path = folder / ("b.ply" if binary else "a.ply")
    o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)),
                             write_ascii=not binary)
    return path


# -- seeds and mutations shared by tests/test_fuzz_readers.py and bench/fuzz.py ----------------------------

#: tokens a mutation puts in place of a number
TOKENS = (b"nan", b"inf", b"-inf", b"1e308", b"-1e308", b"1e400", b"x", b"", b"0", b"-1", b"99999999999",
          b"1e-320", b"0x10", b"1.2.3", b"--", b"\xff\xfe")
#: the kinds of mutation: cut the file, flip a byte, insert or delete bytes, replace a token, drop a line
OPS = ("truncate", "flip", "insert", "delete", "token", "dupline", "dropline")


def mutate(data: bytes, ops: list[tuple[str, int, bytes, int]]) -> bytes:
    """Apply ``ops`` (kind, position, payload, token index) to ``data`` in turn; positions wrap around."""
    buf = bytearray(data)
    for kind, pos, payload, tok in ops:
        n = max(1, len(buf))
        p = pos % n
        if kind == "truncate":
            del buf[p:]
        elif kind == "flip" and buf:
            buf[p] ^= 1 << (tok % 8)
        elif kind == "insert":
            buf[p:p] = payload
        elif kind == "delete":
            del buf[p:p + 1 + tok % 16]
        elif kind == "token":
            words = bytes(buf).split(b" ")
            words[p % len(words)] = TOKENS[tok % len(TOKENS)]
            buf = bytearray(b" ".join(words))
        elif kind in ("dupline", "dropline"):
            lines = bytes(buf).split(b"\n")
            k = p % len(lines)
            lines[k:k + 1] = [lines[k], lines[k]] if kind == "dupline" else []
            buf = bytearray(b"\n".join(lines))
    return bytes(buf)


def tum_text(n: int = 20) -> bytes:
    angle = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return "".join(f"{1000 + 0.5 * k:.6f} {2 * np.cos(a):.6f} 0.000000 {2 * np.sin(a):.6f} 0 0 {np.sin(a / 2):.6f} "
                   f"{np.cos(a / 2):.6f}\n" for k, a in enumerate(angle)).encode()


def kitti_text(n: int = 20) -> bytes:
    rows = []
    for k in range(n):
        c, s = np.cos(0.1 * k), np.sin(0.1 * k)
        rows.append(f"{c:.6f} 0 {s:.6f} {k * 0.5:.6f} 0 1 0 0 {-s:.6f} 0 {c:.6f} {k * 0.1:.6f}")
    return ("\n".join(rows) + "\n").encode()


def carmen_text(laser: str = "FLASER", n_scans: int = 10, n_beams: int = 181) -> bytes:
    rng = np.random.default_rng(3)
    lines = ["# CARMEN log written for the fuzz tests", "PARAM robot_front_laser_max 50.0 nohost 0"]
    for k in range(n_scans):
        r = " ".join(f"{v:.2f}" for v in rng.uniform(0.5, 8.0, n_beams))
        x, y, th = 0.1 * k, 0.05 * k, 0.01 * k
        t = 100.0 + 0.2 * k
        if laser == "ROBOTLASER1":
            lines.append(f"ROBOTLASER1 0 -1.5708 3.14159 {np.pi / (n_beams - 1):.6f} 81.9 0.01 0 {n_beams} {r} 0 "
                         f"{x:.3f} {y:.3f} {th:.3f} {x:.3f} {y:.3f} {th:.3f} 0 0 0.5 0.2 0 {t:.3f} nohost {t:.3f}")
        else:
            lines.append(f"{laser} {n_beams} {r} {x:.3f} {y:.3f} {th:.3f} {x:.3f} {y:.3f} {th:.3f} {t:.3f} nohost "
                         f"{t:.3f}")
    return ("\n".join(lines) + "\n").encode()


def orb_texts(folder: Path) -> tuple[bytes, bytes]:
    """The (trajectory, map points) bytes of :func:`write_orb_dump`."""
    traj, mp = write_orb_dump(folder, n_points=60)
    return traj.read_bytes(), mp.read_bytes()


def cloud_seeds(folder: Path) -> dict[str, bytes]:
    """Valid point cloud files by suffix name: ply (ASCII), bply (binary PLY), pcd, xyz, obj."""
    import open3d as o3d

    pts = np.random.default_rng(2).random((50, 3))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    seeds = {}
    for name, suffix, ascii_ in (("ply", ".ply", True), ("bply", ".ply", False), ("pcd", ".pcd", True),
                                 ("xyz", ".xyz", True)):
        path = folder / f"seed_{name}{suffix}"
        o3d.io.write_point_cloud(str(path), pc, write_ascii=ascii_)
        seeds[name] = path.read_bytes()
    seeds["obj"] = "".join(f"v {x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in pts).encode() + b"f 1 2 3\n"
    return seeds


def map_seeds() -> tuple[bytes, bytes]:
    """A map_server (YAML, PGM) pair: a 20x10 trinary map."""
    cells = np.full((10, 20), 205, np.uint8)
    cells[2:8, 2:18] = 254
    cells[5, 2:18] = 0
    pgm = b"P5\n# fuzz\n20 10\n255\n" + cells.tobytes()
    yaml_text = (b"image: map.pgm\nmode: trinary\nresolution: 0.05\norigin: [-0.5, -0.25, 0.0]\nnegate: 0\n"
                 b"occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return yaml_text, pgm


CONFIG_SEED = b"""description: a fuzzed config
output_dir: out
max_memory: 2GB
stages:
  - stage: load.synthetic_room
  - stage: transform.ground_frame
  - stage: grid.counters
    name: counters
    params: {resolution: 0.1, extent: auto, padding: 1.0}
  - stage: post.probability
    params: {visit_thresh: 1}
  - stage: post.threshold
    params: {free_thresh: 0.55, occupied_thresh: 0.5}
  - stage: export.map_server
    params: {path: room.yaml}
"""

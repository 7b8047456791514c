"""The ``cloudgrid`` command line: run, validate, stages, demo, compare."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from . import __version__
from .errors import CloudgridError, ConfigError, InputFileError

# every other import is made by the command that needs it: ``--help`` and ``stages`` load neither pydantic,
# YAML nor NumPy, ``validate`` no NumPy (tests/test_startup.py checks it)

DEMO_CONFIG = "demo.yaml"


def demo_config() -> dict:
    """The embedded default pipeline (a generated scene; paths relative to the working directory)."""
    from importlib import resources

    import yaml

    return yaml.safe_load(resources.files("pipeline").joinpath(DEMO_CONFIG).read_text())


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE",
                   help="override a param (value parsed as YAML); also output_dir=PATH; repeatable")
    p.add_argument("-o", "--output-dir", help="where results go (default: the config's output_dir)")
    p.add_argument("--cache-dir", help="stage cache (default: $CLOUDGRID_CACHE_DIR or ~/.cache/cloudgrid)")
    p.add_argument("--max-memory", metavar="SIZE", help="refuse a grid needing more (e.g. 4GB; default: the "
                   "config's max_memory, else half the available RAM)")


#: ``cloudgrid --help``'s line for ``batch`` when its parser is not built (the same as batch_cli's)
BATCH_HELP = "run a batch file: many configs, sequences and parameter grids, on local processes or Dask"


def _add_run(sub) -> None:
    p_run = sub.add_parser("run", help=COMMAND_HELP["run"])
    p_run.add_argument("config", nargs="?", help="pipeline YAML (omit for the embedded default)")
    _add_run_options(p_run)
    p_run.add_argument("--force", action="store_true", help="recompute every stage, ignoring the cache")
    p_run.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    p_run.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                       help="progress bars (default: when stderr is a terminal)")


def _add_validate(sub) -> None:
    p_val = sub.add_parser("validate", help=COMMAND_HELP["validate"])
    p_val.add_argument("config")
    _add_run_options(p_val)


def _add_stages(sub) -> None:
    p_stages = sub.add_parser("stages", help=COMMAND_HELP["stages"])
    p_stages.add_argument("name", nargs="?", help="show one stage only")
    p_stages.add_argument("--markdown", action="store_true", help="the whole reference as Markdown "
                          "(docs/stages.md is this output)")


def _add_online(sub) -> None:
    p_online = sub.add_parser("online", help=COMMAND_HELP["online"])
    p_online.add_argument("config", nargs="?", help="pipeline YAML with a grid.counters stage (omit: the demo)")
    _add_run_options(p_online)
    p_online.add_argument("--snapshot-every", type=int, default=100, metavar="K",
                          help="write a map snapshot every K keyframes (default 100; 0 = only at the end)")
    p_online.add_argument("--rebuild-every", type=int, default=0, metavar="N",
                          help="full rebuild every N keyframes, like the source's periodic update (default never)")
    p_online.add_argument("--pose-tolerance", type=float, default=0.05, metavar="UNITS",
                          help="keyframe motion that counts as a pose change (loop closure), map units")


def _add_compare(sub) -> None:
    p_cmp = sub.add_parser("compare", help=COMMAND_HELP["compare"])
    p_cmp.add_argument("map", help="map_server YAML of the map to score")
    p_cmp.add_argument("reference", nargs="?", help="map_server YAML of the reference (ground truth)")
    p_cmp.add_argument("--ref-image", metavar="FILE", help="instead of a reference YAML: a map picture (PNG, JPG, "
                       "PGM) without a YAML, classified by grey level; its resolution is unknown unless "
                       "--ref-resolution, so --align image also finds the scale")
    p_cmp.add_argument("--ref-resolution", type=float, metavar="UNITS", help="--ref-image: map units per pixel, "
                       "if known (origin at the picture's lower-left corner)")
    p_cmp.add_argument("--occupied-max", type=int, default=191, metavar="GREY",
                       help="--ref-image: grey levels <= GREY are occupied (default 191)")
    p_cmp.add_argument("--free-min", type=int, default=235, metavar="GREY",
                       help="--ref-image: grey levels >= GREY are free, the levels between unknown (default 235)")
    p_cmp.add_argument("--align", choices=("none", "similarity", "image"), default="none",
                       help="none: shared frame; similarity: Umeyama on the trajectories in the NPZ beside each "
                            "YAML; image: OpenCV ECC on the occupied cells (default none)")
    p_cmp.add_argument("--resolution", type=float, metavar="UNITS",
                       help="common cell size (default: the coarser of the two)")
    p_cmp.add_argument("--motion", choices=("euclidean", "affine"), default="euclidean",
                       help="ECC motion model for --align image")
    p_cmp.add_argument("--rigid", action="store_true", help="--align similarity without scale")
    p_cmp.add_argument("--nav2", choices=("jazzy", "humble"), default="jazzy",
                       help="read the maps as this Nav2 loads them (default jazzy: current Nav2; docs/nav2.md)")
    p_cmp.add_argument("--tolerance", type=int, default=1, metavar="CELLS",
                       help="slack of the occupied scores *_within, cells (default 1)")
    p_cmp.add_argument("-o", "--output-dir", default=".", help="where MAP_vs_REF.json/.png go (default: .)")


def _add_demo(sub) -> None:
    p_demo = sub.add_parser("demo", help=COMMAND_HELP["demo"])
    _add_run_options(p_demo)
    p_demo.add_argument("--force", action="store_true", help="recompute every stage")


def _add_batch(sub) -> None:
    from .batch_cli import add_parser as add_batch_parser  # (process pools, Dask hooks, reports)

    add_batch_parser(sub)


#: each command's line in ``cloudgrid --help``, in its order
COMMAND_HELP = {
    "run": "run a pipeline config (no config: the embedded demo)",
    "validate": "check a config without reading any data",
    "stages": "list the stages and their params",
    "online": "replay a config's keyframes as a stream into an incremental map",
    "compare": "score a map_server map against a reference map or a published map picture (metrics JSON + "
               "overlay PNG)",
    "demo": "run the embedded default on a generated scene",
    "batch": BATCH_HELP,
}
#: what adds each command's parser (its arguments)
_ADD_COMMAND = {"run": _add_run, "validate": _add_validate, "stages": _add_stages, "online": _add_online,
                "compare": _add_compare, "demo": _add_demo, "batch": _add_batch}


def build_parser(argv: list[str] | None = None, *, every_command: bool = False) -> argparse.ArgumentParser:
    """The command line parser. Only the command that ``argv`` names gets its arguments (``batch``'s
    parser imports the batch machinery); the others are listed with their help line, which is all
    ``cloudgrid --help`` shows of them. ``every_command``: build every command's parser."""
    parser = argparse.ArgumentParser(prog="cloudgrid", description="Point clouds, depth and scans with "
                                     "poses → 2D occupancy grid maps (ROS map_server / Nav2).")
    parser.add_argument("--version", action="version", version=f"cloudgrid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    command = next((a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")), None)
    for name, add_command in _ADD_COMMAND.items():
        if every_command or name == command:
            add_command(sub)
        else:  # listed in the help, its arguments added only when named
            sub.add_parser(name, help=COMMAND_HELP[name], add_help=False)
    return parser


def print_stages(name: str | None = None, *, markdown: bool = False) -> int:
    # from the generated catalogue when it is current and no plug-in is installed (no pydantic, no
    # declarations imported), else built live: the same text either way (pipeline/stage_catalogue.py)
    from .stage_catalogue import reference

    text, error = reference(name, markdown=markdown)
    if text is None:
        print(f"cloudgrid: error: {error}", file=sys.stderr)
        return 2
    print(text, end="")
    return 0


def _validate(args: argparse.Namespace) -> int:
    from .config import load_config

    cfg = load_config(args.config, overrides=args.overrides, output_dir=args.output_dir, cache_dir=args.cache_dir)
    print(f"{args.config}: ok ({len(cfg.stages)} stages: "
          f"{' → '.join(s.name for s in cfg.stages)}; output_dir {cfg.output_dir})")
    return 0


def _online(args: argparse.Namespace) -> int:
    from .config import load_config
    from .online import run_online

    if args.snapshot_every < 0 or args.rebuild_every < 0 or args.pose_tolerance < 0:
        raise ConfigError("--snapshot-every, --rebuild-every and --pose-tolerance must be >= 0")
    cfg = load_config(args.config or demo_config(), overrides=args.overrides, output_dir=args.output_dir,
                      cache_dir=args.cache_dir)
    if args.config is None:
        cfg = _demo_online(cfg, args)
    try:
        run_online(cfg, snapshot_every=args.snapshot_every, rebuild_every=args.rebuild_every,
                   pose_tolerance=args.pose_tolerance)
    except ValueError as exc:
        raise ConfigError(f"{args.config or 'demo'}: {exc}") from None
    return 0


def _demo_online(cfg, args: argparse.Namespace):
    """The demo replayed online: its sparse map's band free space is batch-only, so the demo's grid stage
    casts footprint rays here, said on the terminal (a config of the user's gets an error instead)."""
    from .config import load_config

    grid = next(sc for sc in cfg.stages if sc.spec.name == "grid.counters")
    if grid.params.free_space == "footprint":
        return cfg
    print(f"cloudgrid online: the demo's {grid.name} casts footprint rays online (free_space "
          f"{grid.params.free_space!r} is batch-only); its map differs from `cloudgrid demo`'s")
    return load_config(demo_config(), overrides=[*args.overrides, f"{grid.name}.free_space=footprint"],
                       output_dir=args.output_dir, cache_dir=args.cache_dir)


def _compare(args: argparse.Namespace) -> int:
    from stages.eval import REPORTED_METRICS, compare_map_files

    if args.resolution is not None and not args.resolution > 0:
        raise ConfigError(f"--resolution must be > 0 (got {args.resolution})")
    if (args.reference is None) == (args.ref_image is None):
        raise ConfigError("compare needs a reference: a map_server YAML or --ref-image FILE (one of them)")
    if args.tolerance < 0:
        raise ConfigError(f"--tolerance must be >= 0 (got {args.tolerance})")
    image_scale = "fixed"
    if args.ref_image is not None:
        if args.ref_resolution is not None and not args.ref_resolution > 0:
            raise ConfigError(f"--ref-resolution must be > 0 (got {args.ref_resolution})")
        if not 0 <= args.occupied_max < args.free_min <= 255:
            raise ConfigError(f"--occupied-max and --free-min must satisfy 0 <= occupied-max < free-min <= 255 "
                              f"(got {args.occupied_max}, {args.free_min})")
        if args.align == "similarity":
            raise ConfigError("--align similarity needs the reference's trajectory, and a map picture carries "
                              "none: use --align image")
        if args.ref_resolution is None:
            if args.align != "image":
                raise ConfigError(f"--ref-image without --ref-resolution has no scale: use --align image, which "
                                  f"finds it (got --align {args.align})")
            image_scale = "search"
    picture = None if args.ref_image is None else {"resolution": args.ref_resolution,
                                                    "occupied_max": args.occupied_max, "free_min": args.free_min}
    comparison, metrics_path, overlay_path = compare_map_files(
        args.map, args.reference or args.ref_image, ref_picture=picture, output_dir=args.output_dir, align=args.align,
        resolution=args.resolution, image_motion=args.motion, estimate_scale=not args.rigid,
        nav2=args.nav2, tolerance=args.tolerance, image_scale=image_scale)
    m, a = comparison.metrics, comparison.alignment
    print(f"cloudgrid: {args.map} vs {args.reference or args.ref_image} (align {args.align}, "
          f"{comparison.geometry.resolution:g} per cell)")
    print("  " + " ".join(f"{k}={m[k]:.4g}" for k in REPORTED_METRICS))
    if "ref_pixel_size" in a:
        print(f"  scale found: {a['ref_pixel_size']:.5g} map units (m) per reference pixel "
              f"(rotation {a['rotation_deg']:.2f} deg, ECC score {a['score']:.3f})")
    print(f"  wrote: {metrics_path}, {overlay_path}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from stages.io.files import atomic_write_text

    from .config import load_config
    from .progress import set_progress
    from .runner import metrics_table, run_pipeline

    set_progress(getattr(args, "progress", None))
    config = args.config if args.command == "run" and args.config else demo_config()
    cfg = load_config(config, overrides=args.overrides, output_dir=args.output_dir, cache_dir=args.cache_dir)
    result = run_pipeline(cfg, force=args.force, use_cache=not getattr(args, "no_cache", False))
    table = metrics_table(result)
    if table:  # the scores of every comparison, side by side
        path = atomic_write_text(cfg.output_dir / "metrics.md", table)
        print("\n" + table.rstrip() + f"\n  (also in {path})")
    files = [Path(p) for p in result.files]
    if files:
        print(f"  wrote {len(files)} files in {cfg.output_dir}: " + ", ".join(p.name for p in files))
    return 0


def _batch(args: argparse.Namespace) -> int:
    from .batch_cli import run as run_batch_command

    return run_batch_command(args)


COMMANDS = {"stages": lambda args: print_stages(args.name, markdown=args.markdown), "validate": _validate,
            "online": _online, "compare": _compare, "run": _run, "demo": _run, "batch": _batch}


def main(argv: list[str] | None = None) -> int:
    from .gc_policy import fewer_collections  # (the runner's: a run inside the command nests)

    with fewer_collections():
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    warnings.simplefilter("default")
    if args.command not in COMMANDS:
        parser.error(f"unknown command {args.command!r}")
    if getattr(args, "max_memory", None) is not None:
        args.overrides = [*args.overrides, f"max_memory={args.max_memory}"]
    from .entry_point_scan import pydantic_plugin_search_skipped_when_none

    try:
        with pydantic_plugin_search_skipped_when_none():  # (none installed: pydantic need not look)
            return COMMANDS[args.command](args)
    except (CloudgridError, InputFileError) as exc:
        for line in str(exc).splitlines():
            print(f"cloudgrid: error: {line}", file=sys.stderr)
        return 2 if args.command == "validate" else 1
    except OSError as exc:  # a disk error outside a run's stages (metrics.md, compare's outputs)
        from .staging import describe_os_error

        print(f"cloudgrid: error: {describe_os_error(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("cloudgrid: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

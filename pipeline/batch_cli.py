"""``cloudgrid batch FILE``: run a batch file's runs on local processes or a Dask cluster.

Wired into ``pipeline.cli`` with ``batch_cli.add_parser(sub)`` and ``if args.command == "batch": return
batch_cli.run(args)``. Exit status: 0 when every run succeeded, 1 when a run failed (or was left out by
``--fail-fast``, or an objective could not be evaluated), 2 when the batch file is invalid (nothing ran).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

from .batch import Batch, load_batch
from .batch_exec import EXECUTORS, core_count, run_batch
from .batch_report import metrics_of, previous_times, write_reports
from .batch_tune import metric_value, rank, summary_lines, write_best_configs
from .errors import CloudgridError, ConfigError, InputFileError

#: the metric shown for each eval stage on a finished run's line (the first one it reports)
KEY_METRICS = ("traversable_fraction", "f1", "iou", "accuracy", "ratio_correct")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``batch`` command to ``cloudgrid``'s sub-parsers."""
    p = subparsers.add_parser("batch", help="run a batch file: many configs, sequences and parameter grids, "
                              "on local processes or Dask", description=__doc__.splitlines()[0])
    p.add_argument("batch", help="batch YAML file (see docs/batch.md)")
    p.add_argument("--executor", choices=EXECUTORS, help="local process pool (default) or Dask distributed")
    p.add_argument("--workers", type=int, metavar="N", help=f"worker processes (default: the core count, "
                   f"{core_count()}); with --executor dask and no scheduler, the LocalCluster's workers")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (implies "
                   "--executor dask; default: start a LocalCluster)")
    p.add_argument("--fail-fast", action="store_true", help="stop at the first failing run")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE",
                   help="override a param in every run (after the batch file's own); repeatable")
    p.add_argument("-o", "--output-dir", help="where runs and reports go (default: the batch file's output_dir)")
    p.add_argument("--cache-dir", help="the shared stage cache (default: the batch file's cache_dir, else "
                   "$CLOUDGRID_CACHE_DIR or ~/.cache/cloudgrid)")
    p.add_argument("--only", action="append", default=[], metavar="GLOB", help="run only the runs whose id or "
                   "group matches (fnmatch); repeatable")
    p.add_argument("--force", action="store_true", help="recompute every stage, ignoring the cache")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    p.add_argument("--dry-run", action="store_true", help="validate every run and list them; run nothing")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="a progress bar over the runs (default: on a terminal)")
    p.set_defaults(batch_command=run)
    return p


def _key_metrics(outcome: dict, batch: Batch) -> str:
    metrics = metrics_of(outcome)
    if batch.objectives:
        picked = {}
        for objective in batch.objectives:
            try:
                picked[objective.metric] = metric_value(metrics, objective.metric)
            except ValueError:
                pass
    else:
        stages = {key.rsplit(".", 1)[0] for key in metrics}
        picked = {}
        for stage_name in sorted(stages):
            name = next((m for m in KEY_METRICS if f"{stage_name}.{m}" in metrics), None)
            if name is not None:
                picked[f"{stage_name}.{name}"] = metrics[f"{stage_name}.{name}"]
    return " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in picked.items())


class RunLines:
    """One line per finished run, under a rich progress bar over the runs when on a terminal."""

    def __init__(self, batch: Batch, enabled: bool) -> None:
        self.batch, self.enabled, self.done, self.outcomes = batch, enabled, 0, []
        self.total, self.width = len(batch.runs), max(len(r.id) for r in batch.runs)
        self.progress = self.task = None

    def __enter__(self) -> RunLines:
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(TextColumn("  runs"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                     transient=True)
            self.progress.start()
            self.task = self.progress.add_task("runs", total=self.total)
        return self

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.stop()

    def __call__(self, outcome: dict) -> None:
        self.done += 1
        self.outcomes.append(outcome)
        counter = f"[{self.done:>{len(str(self.total))}}/{self.total}]"
        status = "ok" if outcome["status"] == "ok" else outcome["status"].upper()
        head = f"  {counter} {status:<7} {outcome['seconds']:7.1f} s  {outcome['id']:<{self.width}}"
        if outcome["status"] == "ok":
            computed = sum(1 for s in outcome["stages"] if s["status"] == "computed")
            cached = sum(1 for s in outcome["stages"] if s["status"] == "cached")
            tail = f"  {_key_metrics(outcome, self.batch)}  ({computed} computed, {cached} cached)"
        else:
            tail = f"  {outcome['error']}"
        lines = [(head + tail).rstrip(), *(f"      warning: {w}" for w in outcome.get("warnings", []))]
        print("\n".join(lines), flush=True)  # rich shows printed lines above its bar
        if self.progress is not None:
            self.progress.advance(self.task)


def _progress_enabled(flag: bool | None) -> bool:
    if flag is not None:
        return flag
    from .progress import progress_enabled

    return progress_enabled() and sys.stdout.isatty()


def _print_dry_run(batch: Batch) -> None:
    print(f"{batch.source}: ok ({len(batch.runs)} runs; output_dir {batch.output_dir}; cache {batch.cache_dir})")
    width = max(len(r.id) for r in batch.runs)
    for spec in batch.runs:
        params = " ".join(f"{k}={v}" for k, v in spec.params.items())
        print(f"  {spec.id:<{width}}  {spec.config}  {params}".rstrip())


def _check_args(args: argparse.Namespace) -> str:
    executor = args.executor or ("dask" if args.scheduler else "local")
    if args.scheduler and executor != "dask":
        raise ConfigError("--scheduler sends runs to a Dask cluster: use it with --executor dask")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be at least 1 (got {args.workers})")
    return executor


def _finish(batch: Batch, outcomes: list[dict], summary: dict) -> int:
    """Reports, tuning and the closing lines; the exit status."""
    tuning = None
    if batch.objectives:
        from .batch_report import collect_rows

        tuning = rank(collect_rows(batch, outcomes), batch.objectives)
        write_best_configs(batch, tuning)
    paths = write_reports(batch, outcomes, summary, tuning)
    counts = summary["counts"]
    print(f"batch: {counts['ok']} ok, {counts['failed']} failed"
          + (f", {counts['cancelled']} not run" if counts["cancelled"] else "")
          + f" in {summary['wall_seconds']:.1f} s ({where_run(summary)})")
    for line in summary_lines(tuning) if tuning else ():
        print(f"  {line}")
    for problem in tuning.problems if tuning else ():
        print(f"cloudgrid: error: {problem}", file=sys.stderr)
    print(f"  report: {paths['html']}  (also {paths['csv'].name}, {paths['json'].name})")
    return 0 if counts["ok"] == len(outcomes) and not (tuning and tuning.problems) else 1


def where_run(summary: dict) -> str:
    if summary.get("scheduler"):
        return f"{summary['executor']} at {summary['scheduler']}"
    return f"{summary['executor']}, {summary['workers']} workers"


def _summary(executor: str, args: argparse.Namespace, batch: Batch, outcomes: list[dict], start: float) -> dict:
    workers = args.workers or core_count()
    if args.scheduler is None:
        workers = min(workers, len(batch.runs))
    counts = {s: sum(1 for o in outcomes if o["status"] == s) for s in ("ok", "failed", "cancelled")}
    return {"executor": executor, "scheduler": args.scheduler, "workers": workers if not args.scheduler else None,
            "wall_seconds": round(time.perf_counter() - start, 3), "counts": counts,
            "created": time.strftime("%Y-%m-%d %H:%M:%S")}


def run(args: argparse.Namespace) -> int:
    """Carry out ``cloudgrid batch``; returns the exit status."""
    warnings.simplefilter("default")
    try:
        executor = _check_args(args)
        batch = load_batch(args.batch, overrides=args.overrides, output_dir=args.output_dir,
                           cache_dir=args.cache_dir, only=tuple(args.only))
    except (CloudgridError, InputFileError) as exc:
        for line in str(exc).splitlines():
            print(f"cloudgrid: error: {line}", file=sys.stderr)
        return 2
    if args.dry_run:
        _print_dry_run(batch)
        return 0
    print(f"cloudgrid batch: {batch.source}: {len(batch.runs)} runs → {batch.output_dir}")
    start = time.perf_counter()
    lines = RunLines(batch, _progress_enabled(args.progress))
    try:
        with lines:
            outcomes = run_batch(batch, executor=executor, workers=args.workers, scheduler=args.scheduler,
                                 fail_fast=args.fail_fast, force=args.force, use_cache=not args.no_cache,
                                 previous=previous_times(batch.output_dir), on_done=lines)
    except KeyboardInterrupt:
        done = {o["id"]: o for o in lines.outcomes}
        outcomes = [done.get(s.id) or {"id": s.id, "group": s.group, "status": "cancelled", "seconds": 0.0,
                                       "error": "not run: interrupted"} for s in batch.runs]
        _finish(batch, outcomes, _summary(executor, args, batch, outcomes, start))
        print("cloudgrid: interrupted", file=sys.stderr)
        return 130
    except (CloudgridError, OSError) as exc:  # the executor itself could not start (no Dask, no scheduler)
        print(f"cloudgrid: error: {exc}", file=sys.stderr)
        return 1
    return _finish(batch, outcomes, _summary(executor, args, batch, outcomes, start))


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.batch_cli FILE ...`` until ``cloudgrid batch`` is wired in."""
    parser = argparse.ArgumentParser(prog="cloudgrid")
    add_parser(parser.add_subparsers(dest="command", required=True))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

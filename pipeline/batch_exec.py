"""Executors of a batch: a local process pool, or a Dask distributed cluster.

Each run is one call of :func:`execute_run` in a worker process: it validates the run's config again
(cheap), runs it through :func:`pipeline.runner.run_pipeline` with the shared cache, and returns a plain
dict (the *outcome*: status, time, one-line error, each stage's report, the files written and a
thumbnail). A failing run never stops the others unless ``fail_fast``; a worker process that dies (a
crash, the out-of-memory killer) fails only the run it was running.
"""

from __future__ import annotations

import base64
import concurrent.futures as cf
import json
import multiprocessing
import os
import socket
import time
import traceback
import uuid
import warnings
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from .batch import Batch, RunSpec

EXECUTORS = ("local", "dask")
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "CLOUDGRID_THREADS")
THUMBNAIL_SIZE = 240  # px, the longer side
DIED = "the worker process running it died (a crash, the out-of-memory killer or a signal)"

OnDone = Callable[[dict], None]


def core_count() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def limit_threads(threads: int) -> None:
    """Give this worker ``threads`` threads for numba, OpenMP and BLAS (a pool of N workers on C cores
    gives each C // N, so that they do not fight over the cores)."""
    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)
    import sys

    if "numba" in sys.modules:  # already started: lower its pool for this thread
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def _outcome(spec: RunSpec, status: str, error: str | None = None, **extra: Any) -> dict:
    return {"id": spec.id, "group": spec.group, "status": status, "seconds": 0.0, "error": error,
            "stages": [], "files": [], "warnings": [], "thumbnail": None, "host": None, **extra}


def _plain(value: Any) -> Any:
    """Report values as JSON types (NumPy scalars → Python numbers)."""
    if hasattr(value, "item") and not isinstance(value, list | dict | str):
        try:
            return value.item()
        except (TypeError, ValueError):
            return str(value)
    return value


def thumbnail_png(path: str, size: int = THUMBNAIL_SIZE) -> str | None:
    """A PNG of the image at ``path`` shrunk to ``size`` px on its longer side, base64 (None if unreadable)."""
    import cv2

    image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        return None
    scale = size / max(image.shape[:2])
    if scale < 1:
        shape = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        image = cv2.resize(image, shape, interpolation=cv2.INTER_AREA)
    ok, png = cv2.imencode(".png", image)
    return base64.b64encode(png.tobytes()).decode("ascii") if ok else None


def _thumbnail(spec: RunSpec, result) -> str | None:
    for record in result.records:
        if record.stage != "export.png" or (spec.thumbnail is not None and record.name != spec.thumbnail):
            continue
        fileset = result.outputs[record.name].get("files")
        for path in (fileset.paths.values() if fileset is not None else ()):
            if str(path).endswith(".png"):
                return thumbnail_png(str(path))
    return None


def execute_run(spec: RunSpec, *, force: bool = False, use_cache: bool = True, threads: int | None = None) -> dict:
    """Run one batch run here and return its outcome (never raises for a failing run)."""
    start = time.perf_counter()
    if threads:
        limit_threads(threads)
    from .config import validate_config
    from .errors import CloudgridError, InputFileError
    from .progress import set_progress
    from .runner import run_pipeline

    set_progress(False)
    outcome = _outcome(spec, "failed", host=socket.gethostname(), pid=os.getpid())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            cfg = validate_config(spec.data, source=spec.config, base_dir=spec.base_dir, output_dir=spec.output_dir,
                                  cache_dir=spec.cache_dir)
            result = run_pipeline(cfg, force=force, use_cache=use_cache, echo=None)
        except (CloudgridError, InputFileError) as exc:
            outcome["error"] = one_line(str(exc))
        except Exception as exc:  # a bug, or memory: the run fails, the batch goes on
            outcome["error"] = one_line(f"{type(exc).__name__}: {exc}")
            outcome["traceback"] = traceback.format_exc()
        else:
            outcome["status"] = "ok"
            outcome["stages"] = [{"name": r.name, "stage": r.stage, "status": r.status,
                                  "seconds": round(r.seconds, 3),
                                  "report": {k: _plain(v) for k, v in r.report.items()}} for r in result.records]
            outcome["files"] = [str(p) for p in result.files]
            try:
                outcome["thumbnail"] = _thumbnail(spec, result)
            except Exception as exc:  # a thumbnail is a nicety
                warnings.warn(f"no thumbnail: {exc}", stacklevel=1)
    # ours (a corrupted cache entry, a missing thumbnail), not the libraries' deprecations and NumPy's NaNs
    outcome["warnings"] = sorted({one_line(str(w.message)) for w in caught if issubclass(w.category, UserWarning)})
    outcome["seconds"] = round(time.perf_counter() - start, 3)
    return outcome


def dispatch_order(runs: tuple[RunSpec, ...], previous: dict[str, float]) -> list[RunSpec]:
    """Longest first, by the times of the previous batch in the same folder (new runs first, in batch
    order): the last long run then does not start when the others are done."""
    known = sorted((r for r in runs if r.id in previous), key=lambda r: -previous[r.id])
    return [*(r for r in runs if r.id not in previous), *known]


class _Collector:
    """Outcomes as they arrive; decides when a fail-fast batch stops."""

    def __init__(self, on_done: OnDone | None, fail_fast: bool) -> None:
        self.outcomes: dict[str, dict] = {}
        self.on_done, self.fail_fast, self.stopped = on_done, fail_fast, False

    def add(self, outcome: dict) -> None:
        self.outcomes[outcome["id"]] = outcome
        if self.on_done is not None:
            self.on_done(outcome)
        if self.fail_fast and outcome["status"] == "failed":
            self.stopped = True


def _pool(workers: int) -> cf.ProcessPoolExecutor:
    # spawn: a fresh interpreter per worker (forking a process that runs numba/OpenMP threads can hang)
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def _terminate(pool: cf.ProcessPoolExecutor) -> None:
    for process in list(getattr(pool, "_processes", {}).values()):  # the runs still going: stop them now
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _run_alone(spec: RunSpec, options: dict, threads: int | None) -> dict:
    """A run whose pool broke, again in a process of its own: if that one dies too, it was this run."""
    pool = _pool(1)
    try:
        return pool.submit(execute_run, spec, threads=threads, **options).result()
    except BrokenProcessPool:
        return _outcome(spec, "failed", DIED)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class _Queue:
    """The runs in dispatch order. Of the runs whose first stage is the same (a matrix over one data set),
    one goes first and the others wait for it: they then take that stage, often the longest (loading, a
    generated scene), from the cache instead of computing it at the same time."""

    def __init__(self, order: list[RunSpec], hold: bool) -> None:
        self.ready: list[RunSpec] = []
        self.waiting: dict[str, list[RunSpec]] = {}
        self.leaders: dict[str, str] = {}  # run id → the first-stage signature it leads
        for spec in order:
            first = next((e for e in spec.data.get("stages", []) if isinstance(e, dict)), {})
            signature = json.dumps([spec.base_dir, first], sort_keys=True, default=str) if hold else spec.id
            if signature in self.waiting:
                self.waiting[signature].append(spec)
            else:
                self.waiting[signature], self.leaders[spec.id] = [], signature
                self.ready.append(spec)

    def take(self) -> list[RunSpec]:
        ready, self.ready = self.ready, []
        return ready

    def done(self, run_id: str) -> None:
        signature = self.leaders.pop(run_id, None)
        if signature is not None:
            self.ready.extend(self.waiting.pop(signature, []))

    def __bool__(self) -> bool:
        return bool(self.ready)


class _LocalPool:
    """A process pool that is replaced when a worker dies (a broken pool fails all its pending runs)."""

    def __init__(self, workers: int, threads: int | None, options: dict) -> None:
        self.workers, self.threads, self.options = workers, threads, options
        self.pool = _pool(workers)
        self.futures: dict[cf.Future, tuple[RunSpec, cf.ProcessPoolExecutor]] = {}

    def submit(self, spec: RunSpec) -> None:
        try:
            future = self.pool.submit(execute_run, spec, threads=self.threads, **self.options)
        except BrokenProcessPool:
            self.renew(self.pool)
            future = self.pool.submit(execute_run, spec, threads=self.threads, **self.options)
        self.futures[future] = (spec, self.pool)

    def renew(self, broken: cf.ProcessPoolExecutor) -> None:
        if broken is self.pool:
            self.pool.shutdown(wait=False, cancel_futures=True)
            self.pool = _pool(self.workers)

    def finished(self) -> list[tuple[RunSpec, dict | None]]:
        """Wait for runs to finish: (spec, outcome), outcome None for a run whose worker died."""
        done, _ = cf.wait(self.futures, return_when=cf.FIRST_COMPLETED)
        results = []
        for future in done:
            spec, pool = self.futures.pop(future)
            try:
                results.append((spec, future.result()))
            except BrokenProcessPool:
                self.renew(pool)
                results.append((spec, None))
        return results

    def terminate(self) -> None:
        _terminate(self.pool)


def run_local(order: list[RunSpec], collector: _Collector, *, workers: int, threads: int | None,
              options: dict, hold: bool = True) -> None:
    """The runs on a pool of ``workers`` local processes."""
    queue, pool = _Queue(order, hold), _LocalPool(workers, threads, options)
    suspects: list[RunSpec] = []
    try:
        while queue or pool.futures:
            for spec in queue.take():
                pool.submit(spec)
            for spec, outcome in pool.finished():
                if outcome is None:
                    suspects.append(spec)  # it, or another run of its pool, killed the worker
                else:
                    collector.add(outcome)
                queue.done(spec.id)
            if collector.stopped:
                pool.terminate()
                return
    except BaseException:
        pool.terminate()
        raise
    pool.pool.shutdown(wait=True)
    with cf.ThreadPoolExecutor(max_workers=workers) as threads_pool:
        for outcome in threads_pool.map(lambda s: _run_alone(s, options, threads), suspects):
            if not collector.stopped:
                collector.add(outcome)


def _dask_client(scheduler: str | None, workers: int):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        from .errors import ConfigError

        raise ConfigError("--executor dask needs Dask distributed: pip install 'cloudgrid[dask]'") from None
    if scheduler:
        return Client(scheduler, timeout="30s"), None
    import logging

    import dask

    # Our workers run without Dask's statistical profiler (it samples every thread's stack 100 times a second,
    # holding the GIL) and without its MALLOC_TRIM_THRESHOLD_=65536 (which stops glibc from adapting its mmap
    # threshold: every large NumPy temporary is then a fresh mmap, page faults and all; NumPy-heavy stages
    # ran twice as long).
    settings = {"distributed.worker.profile.enabled": False,
                "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
    with dask.config.set(settings):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_dask(order: list[RunSpec], collector: _Collector, *, scheduler: str | None, workers: int,
             threads: int | None, options: dict, hold: bool = True) -> None:
    """The runs as tasks of a Dask cluster: ``scheduler`` (tcp://HOST:PORT), else a LocalCluster of
    ``workers`` processes."""
    from distributed import as_completed

    environ = dict(os.environ)  # a LocalCluster's nannies set their workers' variables in this process too
    client, cluster = _dask_client(scheduler, workers)
    token, queue = uuid.uuid4().hex[:8], _Queue(order, hold)
    rank = {spec.id: i for i, spec in enumerate(order)}
    futures: dict = {}
    pending = as_completed()

    def submit() -> None:
        for spec in queue.take():
            future = client.submit(execute_run, spec, threads=threads, **options, key=f"cloudgrid-{spec.id}-{token}",
                                   pure=False, priority=-rank[spec.id], retries=0)
            futures[future] = spec
            pending.add(future)

    try:
        submit()
        for future in pending:
            spec = futures.pop(future)
            try:
                outcome = future.result()
            except Exception as exc:  # KilledWorker: the worker died running it (or would not start)
                outcome = _outcome(spec, "failed", one_line(f"{type(exc).__name__}: {exc}"))
            collector.add(outcome)
            if collector.stopped:
                client.cancel(list(futures))
                break
            queue.done(spec.id)
            submit()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
            os.environ.clear()
            os.environ.update(environ)


def run_batch(batch: Batch, *, executor: str = "local", workers: int | None = None, scheduler: str | None = None,
              fail_fast: bool = False, force: bool = False, use_cache: bool = True,
              previous: dict[str, float] | None = None, on_done: OnDone | None = None) -> list[dict]:
    """Run every run of ``batch``; returns the outcomes in batch order (``cancelled`` for runs a fail-fast
    stop left out). ``on_done(outcome)`` is called in this process as each run finishes."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)} (got {executor!r})")
    cores = core_count()
    workers = max(1, workers or cores)
    if scheduler is None:  # no more processes than runs
        workers = min(workers, max(1, len(batch.runs)))
    # a pool we start shares this machine's cores; an existing cluster's workers keep their own settings
    threads = max(1, cores // workers) if scheduler is None else None
    options = {"force": force, "use_cache": use_cache}
    order = dispatch_order(batch.runs, previous or {})
    collector = _Collector(on_done, fail_fast)
    hold = use_cache and not force  # the runs that wait for a first stage take it from the cache
    if executor == "dask":
        run_dask(order, collector, scheduler=scheduler, workers=workers, threads=threads, options=options, hold=hold)
    else:
        run_local(order, collector, workers=workers, threads=threads, options=options, hold=hold)
    return [collector.outcomes.get(spec.id) or _outcome(spec, "cancelled", "not run: --fail-fast stopped the batch")
            for spec in batch.runs]

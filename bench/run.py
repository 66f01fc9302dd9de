"""Run the benchmark: :func:`run_bench` (pure: a :class:`BenchConfig` in, a :class:`BenchReport` out).

The stages: :func:`bench.plan.plan` lists the pairs (recipes, not pixels);
each pair is one task, :func:`bench.evaluate.evaluate_pair`, which runs every
selected method on it; tasks run in-process (``workers == 1`` and no
scheduler), on a local Dask cluster (``workers`` processes with one thread
each, so each worker times one pair at a time), or on an existing Dask
cluster (``scheduler``); the outcomes are gathered, as they arrive, into a
:class:`~bench.results.BenchReport`.
"""

from __future__ import annotations

import hashlib
import importlib.metadata as md
import os
import platform
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2

import ahfd
from ahfd.observe import NULL_OBSERVER, Observer
from infra.cluster import close_client, map_completed, open_client

from .config import BenchConfig
from .evaluate import evaluate_pair
from .methods import METHODS, split_known
from .observe import log_outcome, log_plan, log_skipped
from .plan import PairTask, plan
from .results import BenchReport, Environment, PairOutcome, PairResult, Skipped

__all__ = ["Progress", "run_bench"]

#: ``progress(done, total)``, called after each finished pair (and once with 0 at the start).
Progress = Callable[[int, int], None]
#: What an executor yields: each task with its outcome, or the exception that killed it, in any order.
Results = Iterator[tuple[PairTask, PairOutcome | BaseException]]

#: Packages whose versions the report records.
_VERSIONED = (
    "ahfd",
    "opencv-contrib-python-headless",
    "numpy",
    "scipy",
    "scikit-image",
    "dask",
    "distributed",
)


def _environment() -> Environment:
    versions = []
    for package in _VERSIONED:
        try:
            versions.append((package, md.version(package)))
        except md.PackageNotFoundError:
            continue
    digest = hashlib.sha256()
    for path in sorted(Path(ahfd.__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    nan = float("nan")
    load = os.getloadavg() if hasattr(os, "getloadavg") else (nan, nan, nan)
    return Environment(
        platform.python_version(),
        platform.platform(),
        os.cpu_count() or 1,
        digest.hexdigest()[:12],
        load,
        tuple(versions),
    )


def _unknown_methods(unknown: Sequence[str]) -> list[Skipped]:
    known = ", ".join(METHODS)
    return [Skipped(f"method {name}", None, f"unknown method; known methods: {known}") for name in unknown]


def _execution(config: BenchConfig, client: Any, tasks: int) -> tuple[str, int]:
    """How the tasks run, for people, and how many pairs run at once at most."""
    if not tasks:
        return "nothing to run", 0
    if client is None:
        return "in-process", 1
    if config.scheduler is not None:
        return f"Dask scheduler {config.scheduler}", min(int(sum(client.nthreads().values())), tasks)
    n = min(config.workers, tasks)
    return f"local Dask cluster ({n} processes x 1 thread)", n


def _in_process(tasks: Iterable[PairTask], methods: tuple[str, ...], config: BenchConfig) -> Results:
    before = cv2.getNumThreads()
    try:
        for task in tasks:
            yield task, evaluate_pair(task, methods, config)
    finally:
        cv2.setNumThreads(before)


def _execute(
    tasks: tuple[PairTask, ...], methods: tuple[str, ...], config: BenchConfig, client: Any
) -> Results:
    if client is None:
        return _in_process(tasks, methods, config)
    return map_completed(client, evaluate_pair, tasks, methods=methods, config=config)


@dataclass(frozen=True)
class _Gathered:
    rows: tuple[PairResult, ...]
    skipped: tuple[Skipped, ...]
    cv_threads: int


def _gather(results: Results, total: int, progress: Progress | None, observer: Observer) -> _Gathered:
    """Every outcome as it arrives: logged, counted, its rows and skips kept (a failed task is a skip)."""
    rows: list[PairResult] = []
    skipped: list[Skipped] = []
    threads = -1
    if progress is not None:
        progress(0, total)
    for done, (task, outcome) in enumerate(results, 1):
        if isinstance(outcome, BaseException):
            skipped.append(Skipped(task.name, None, f"task failed: {type(outcome).__name__}: {outcome}"))
        else:
            log_outcome(observer, task, outcome)
            rows.extend(outcome.rows)
            skipped.extend(outcome.skipped)
            threads = outcome.cv_threads if threads == -1 else threads
        if progress is not None:
            progress(done, total)
    return _Gathered(tuple(rows), tuple(skipped), threads)


def _in_plan_order(
    rows: Iterable[PairResult], tasks: Sequence[PairTask], methods: Sequence[str]
) -> tuple[PairResult, ...]:
    order = {(t.protocol, t.name): t.index for t in tasks}
    rank = {m: i for i, m in enumerate(methods)}
    return tuple(sorted(rows, key=lambda r: (order[(r.protocol, r.pair)], rank[r.method])))


def run_bench(
    config: BenchConfig, progress: Progress | None = None, observer: Observer = NULL_OBSERVER
) -> BenchReport:
    """Run the benchmark described by ``config``.

    Parameters
    ----------
    config : BenchConfig
    progress : callable, optional
        ``progress(done, total)`` after each finished pair (and once with 0 at the start).
    observer : Observer, optional
        Receives ``bench/...`` (:mod:`bench.observe`) here, on the client, as results arrive.

    Returns
    -------
    BenchReport
        Bad inputs (unknown methods, missing or unreadable files, singular
        homographies, failing methods) are listed in ``skipped``; the rest
        of the run goes on.
    """
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    environment = _environment()
    methods, unknown = split_known(config.methods)
    tasks, plan_skips = plan(config)
    tasks = tasks if methods else ()
    client, cluster = open_client(config.workers, config.scheduler, len(tasks))
    execution, at_once = _execution(config, client, len(tasks))
    try:
        log_plan(observer, tasks, methods)
        gathered = _gather(_execute(tasks, methods, config, client), len(tasks), progress, observer)
    finally:
        close_client(client, cluster)
    skipped = (*_unknown_methods(unknown), *plan_skips, *gathered.skipped)
    log_skipped(observer, skipped)
    return BenchReport(
        config=config,
        methods=methods,
        rows=_in_plan_order(gathered.rows, tasks, methods),
        skipped=skipped,
        tasks=len(tasks),
        execution=execution,
        at_once=at_once,
        cv_threads=gathered.cv_threads,
        started=started,
        wall_time=time.perf_counter() - t0,
        environment=environment,
    )

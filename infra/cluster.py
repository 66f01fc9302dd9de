"""Batches on Dask: a local cluster or an existing scheduler, and results as they complete.

Used by ``ahfd bench`` and ``ahfd register-batch``; ``distributed`` (extra ``[batch]``) is
imported only when a cluster is asked for.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from .extras import require

__all__ = ["close_client", "map_completed", "open_client"]

T = TypeVar("T")


def open_client(workers: int, scheduler: str | None, tasks: int) -> tuple[Any | None, Any | None]:
    """A Dask client (and the local cluster it owns), or ``(None, None)`` to run in-process.

    Parameters
    ----------
    workers : int
        Local worker processes, one thread each; 1 (without ``scheduler``) means in-process.
    scheduler : str, optional
        Address of an existing scheduler; overrides ``workers``.
    tasks : int
        How many tasks will run: no cluster for none, no more workers than tasks.

    Returns
    -------
    client, cluster
        Close both with :func:`close_client`.
    """
    if tasks == 0 or (scheduler is None and workers <= 1):
        return None, None
    require("batch", f"--scheduler {scheduler}" if scheduler is not None else f"--workers {workers}")
    from distributed import Client, LocalCluster

    if scheduler is not None:
        return Client(scheduler, timeout="30s"), None
    cluster = LocalCluster(
        n_workers=min(workers, tasks),
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    return Client(cluster), cluster


def close_client(client: Any | None, cluster: Any | None) -> None:
    """Close what :func:`open_client` opened, quietly: the tracebacks Dask logs while its workers
    go down after an interruption (a cancelled nanny) are not the user's to read."""
    if client is None and cluster is None:
        return
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL + 1)
    try:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    finally:
        log.setLevel(level)


def map_completed(
    client: Any, fn: Callable[..., Any], items: Sequence[T], **kwargs: Any
) -> Iterator[tuple[T, Any]]:
    """``(item, fn(item, **kwargs))`` in order of completion; the exception instead of the
    result when a task failed (e.g. a worker process died), so that the batch goes on."""
    from distributed import as_completed

    futures = client.map(fn, list(items), pure=False, **kwargs)
    item_of = {f.key: item for f, item in zip(futures, items, strict=True)}
    for future in as_completed(futures):
        try:
            yield item_of[future.key], future.result()
        except Exception as exc:
            yield item_of[future.key], exc

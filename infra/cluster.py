"""Work on Dask: a local cluster or an existing scheduler; batches' results as they complete,
and tiles through an executor that sends their function once.

Used by ``ahfd bench``, ``ahfd register-batch`` and ``ahfd register`` tile by tile;
``distributed`` (extra ``[batch]``) is imported only when a cluster is asked for.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import Any, TypeVar

import cv2

from .extras import require

__all__ = ["TileExecutor", "close_client", "map_completed", "open_client", "tile_executor"]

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
        # A task's failure reaches the batch as its future's exception (map_completed); what the
        # workers log besides (a heartbeat that fails while the scheduler closes, with its
        # traceback: seen in 1 of 7 runs of a 2-worker batch) is not the user's to read.
        silence_logs=logging.CRITICAL,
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


def _call(item: Any, fn: Callable[[Any], Any]) -> Any:
    return fn(item)


class TileExecutor(Executor):
    """A Dask client as a ``concurrent.futures`` executor of tile functions.

    A tile function may be large (a warp holds its transform's inverse grid): :meth:`map` sends
    it to every worker once (``client.scatter``, broadcast) and then only the tiles' windows.
    Workers open the files a function reads again (pyramids pickle as their paths), so a
    cluster's workers must see the same file system.

    Parameters
    ----------
    client : distributed.Client
    """

    def __init__(self, client: Any) -> None:
        self._client = client
        self._sent: dict[int, tuple[Callable[..., Any], Any]] = {}
        workers = client.scheduler_info().get("workers", {})
        self._max_workers = max(1, sum(w.get("nthreads", 1) for w in workers.values()))

    def _remote(self, fn: Callable[..., Any]) -> Any:
        kept = self._sent.get(id(fn))
        if kept is None or kept[0] is not fn:
            kept = (fn, self._client.scatter(fn, broadcast=True, hash=False))
            self._sent[id(fn)] = kept
        return kept[1]

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        """``fn(*args, **kwargs)`` on the cluster, as a ``concurrent.futures.Future``."""
        return self._client.get_executor(pure=False).submit(fn, *args, **kwargs)

    def map(
        self,
        fn: Callable[..., Any],
        *iterables: Iterable[Any],
        timeout: float | None = None,
        chunksize: int = 1,
        buffersize: int | None = None,
    ) -> Iterator[Any]:
        """``fn(item)`` for each item of the one iterable, in order; the first failure raises."""
        if len(iterables) != 1:
            raise TypeError("TileExecutor.map takes one iterable (the tiles' windows)")
        futures = self._client.map(_call, list(iterables[0]), fn=self._remote(fn), pure=False)
        return iter(self._client.gather(futures))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Forget the functions sent (the client is closed by :func:`close_client`)."""
        self._sent.clear()


def tile_executor(client: Any | None) -> Executor:
    """The executor for tiles: ``client``'s (:class:`TileExecutor`), or without a client a pool of
    this process's threads (OpenCV and NumPy release the GIL), as many as OpenCV's (``--threads``)."""
    if client is not None:
        return TileExecutor(client)
    return ThreadPoolExecutor(max(1, cv2.getNumThreads()))

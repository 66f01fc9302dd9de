"""A shared thread pool for the independent parts of one extraction, and for the application's.

Public: stitching and registration map their own independent steps over the same pool
(:func:`pmap`), so that ``--threads`` bounds the whole process.

OpenCV and numpy release the GIL in their kernels, so threads use all cores
as OpenCV's own detectors do. The pool follows ``cv2.getNumThreads()``: with
``cv2.setNumThreads(1)`` everything runs serially. Results do not depend on
the number of threads (each task is a pure function of its inputs).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

import cv2
from threadpoolctl import ThreadpoolController

T = TypeVar("T")
R = TypeVar("R")

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_worker = threading.local()


def threads() -> int:
    """Threads available to one extraction (OpenCV's setting, at least 1)."""
    return max(1, cv2.getNumThreads())


def _executor() -> ThreadPoolExecutor:
    global _pool
    with _lock:
        if _pool is None or _pool._max_workers != threads():
            _pool = ThreadPoolExecutor(
                threads(), "ahfd", initializer=lambda: setattr(_worker, "inside", True)
            )
        return _pool


def _serial() -> bool:
    # Inside a worker, run nested work serially: a task waiting on tasks of a
    # full pool would never finish.
    return threads() == 1 or getattr(_worker, "inside", False)


def submit(fn: Callable[..., R], *args: Any) -> Future[R]:
    """Run ``fn(*args)`` in the pool (or now, when running serially)."""
    if _serial():
        future: Future[R] = Future()
        future.set_result(fn(*args))
        return future
    return _executor().submit(fn, *args)


def pmap(fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
    """``[fn(x) for x in items]``, spread over the pool, in order."""
    items = list(items)
    if len(items) < 2 or _serial():
        return [fn(x) for x in items]
    return list(_executor().map(fn, items))


_scratch = threading.local()


def scratch(name: str, shape: tuple[int, ...], dtype: Any = "float32") -> Any:
    """A per-thread reusable buffer (uninitialised).

    Hot kernels write their large temporaries here instead of allocating new
    arrays: on virtual machines a fresh multi-megabyte array costs more in
    page faults than the arithmetic that fills it (measured: 12 ms against
    3 ms for one Hessian layer of an 800x640 image).
    """
    import numpy as np

    pool = getattr(_scratch, "pool", None)
    if pool is None:
        pool = _scratch.pool = {}
    size = math.prod(shape)  # not np.prod: this runs thousands of times per image
    key = (name, dtype)
    buf = pool.get(key)
    if buf is None or buf.size < size:
        buf = pool[key] = np.empty(max(size, 1), dtype)
    return buf[:size].reshape(shape)


_blas = ThreadpoolController()


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Keep numpy's BLAS on one thread while AHFD runs.

    AHFD's matrix products are small and skinny ((88000 x 22) @ (22 x 4));
    OpenBLAS spreads them over its threads, which then spin and steal the
    cores from the next operations: measured here, a median of 18 ms for a
    product that takes 0.4 ms on one thread. AHFD parallelises over keypoint
    chunks itself. The limit is process-wide while it lasts (threadpoolctl).
    """
    with _blas.limit(limits=1, user_api="blas"):
        yield

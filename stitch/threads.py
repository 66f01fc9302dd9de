"""The stitcher's one concurrency helper: a map on two threads."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = ["map2"]


def map2(fn: Callable[[Any], Any], items: Sequence[Any], parallel: bool = True) -> list[Any]:
    """``[fn(x) for x in items]``, on two threads when ``parallel`` (same results, in order).

    AHFD uses about 1.3 of 2 cores on one image, and matching and RANSAC release the GIL:
    two items at once fill the machine.
    """
    if not parallel or len(items) < 2:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(fn, items))

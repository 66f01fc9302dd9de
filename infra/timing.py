"""Seconds per pipeline stage, for the reports of the stitcher and the registration."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["Timer"]


class Timer:
    """Seconds spent per stage; ``with timer("stage"): ...`` adds to that stage.

    Parameters
    ----------
    progress : callable(str), optional
        Told each stage's name as it starts (a progress bar).
    """

    def __init__(self, progress: Callable[[str], None] | None = None) -> None:
        self.seconds: dict[str, float] = {}
        self._progress = progress
        self._start = time.perf_counter()

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        if self._progress is not None:
            self._progress(stage)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t0

    def total(self) -> dict[str, float]:
        """``{stage: seconds}`` rounded to 0.1 ms, and ``total`` since the timer was made."""
        return {
            **{k: round(v, 4) for k, v in self.seconds.items()},
            "total": round(time.perf_counter() - self._start, 4),
        }

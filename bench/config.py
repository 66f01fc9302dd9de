"""What a benchmark run does: :class:`BenchConfig`, frozen and validated, one home for each default."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ahfd.errors import InvalidParameterError

from .methods import METHODS
from .transforms import TRANSFORMS

__all__ = ["DEFAULT_MANIFEST", "DEFAULT_WORKERS", "PROTOCOLS", "BenchConfig", "split_names"]

#: The project's evaluation manifest (``../shared/data`` beside the project root).
DEFAULT_MANIFEST = Path(__file__).resolve().parents[2] / "shared" / "data" / "homography" / "pairs.json"
#: The two protocols, in report order.
PROTOCOLS = ("synthetic", "real")
#: Default number of local worker processes: one per core, at most 8.
DEFAULT_WORKERS = max(1, min(os.cpu_count() or 1, 8))


def split_names(text: str) -> tuple[str, ...]:
    """``"ahfd, sift,,orb"`` -> ``("ahfd", "sift", "orb")``: a comma-separated option as a tuple."""
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _tuple_of_str(name: str, value: Any) -> tuple[str, ...]:
    value = split_names(value) if isinstance(value, str) else tuple(value)
    if not all(isinstance(v, str) for v in value):
        raise InvalidParameterError(f"BenchConfig.{name} must be strings, got {value!r}")
    return value


@dataclass(frozen=True)
class BenchConfig:
    """What to run. Fields are validated on construction.

    Raises :class:`ahfd.errors.InvalidParameterError` (a ``ValueError``) naming the field.

    Attributes
    ----------
    methods : tuple of str
        Registry names (:data:`bench.methods.METHODS`); a comma-separated
        string is accepted. Unknown names are skipped and reported, not fatal.
    quick : bool
        Smoke run: the first two sources (:data:`bench.transforms.QUICK_BUNDLED`
        by default), every transformation, and the first pair of each
        ``kind`` of the manifest.
    workers : int
        Local worker processes (1 and no scheduler: in-process, no Dask).
    scheduler : str or None
        Address of an existing Dask scheduler; overrides ``workers``.
    images : Path or None
        Folder of source images for the synthetic protocol; None uses the
        bundled ``skimage.data`` photographs (:data:`bench.transforms.BUNDLED`).
    manifest : Path or None
        Manifest of real pairs (format of ``shared/data/homography/pairs.json``);
        None runs no real pairs.
    protocols : tuple of str
        Subset of ``("synthetic", "real")``.
    sources : tuple of str or None
        Only these source names (bundled names or file stems); None: all.
    transforms : tuple of str
        Keys of :data:`bench.transforms.TRANSFORMS`.
    pairs : tuple of str or None
        Only these manifest entry names; None: all.
    seed : int
        Seeds the synthetic noise.
    cv_threads : int or None
        ``cv2.setNumThreads`` inside each worker (AHFD's thread pool follows
        it); None leaves OpenCV's default. 1 (default) times every method on
        one core, so N workers never compete for cores they do not have.
    ratio : float
        Ratio-test threshold.
    ransac_px : float
        RANSAC reprojection threshold in pixels.
    ransac_iters : int
        RANSAC maximum iterations.
    px : float
        Correctness threshold of repeatability and matches (image-2 pixels).
    top : int
        Strongest keypoints per image for the second repeatability figure.
    block_size : int
        Block side of the entropy coverage.
    thresholds : tuple of float
        Corner-error thresholds of the homography accuracy columns.
    """

    methods: tuple[str, ...] = tuple(METHODS)
    quick: bool = False
    workers: int = DEFAULT_WORKERS
    scheduler: str | None = None
    images: Path | None = None
    manifest: Path | None = DEFAULT_MANIFEST
    protocols: tuple[str, ...] = PROTOCOLS
    sources: tuple[str, ...] | None = None
    transforms: tuple[str, ...] = tuple(TRANSFORMS)
    pairs: tuple[str, ...] | None = None
    seed: int = 0
    cv_threads: int | None = 1
    ratio: float = 0.8
    ransac_px: float = 3.0
    ransac_iters: int = 10000
    px: float = 3.0
    top: int = 1000
    block_size: int = 32
    thresholds: tuple[float, ...] = (1.0, 3.0, 5.0)

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        put("methods", _tuple_of_str("methods", self.methods))
        if not self.methods:
            raise InvalidParameterError(f"BenchConfig.methods is empty; choose from {', '.join(METHODS)}")
        for name in ("sources", "pairs"):
            if getattr(self, name) is not None:
                put(name, _tuple_of_str(name, getattr(self, name)))
        put("transforms", _tuple_of_str("transforms", self.transforms))
        unknown = [t for t in self.transforms if t not in TRANSFORMS]
        if unknown:
            raise InvalidParameterError(
                f"BenchConfig.transforms: unknown {unknown}; choose from {', '.join(TRANSFORMS)}"
            )
        put("protocols", _tuple_of_str("protocols", self.protocols))
        bad = [p for p in self.protocols if p not in PROTOCOLS]
        if bad or not self.protocols:
            raise InvalidParameterError(
                f"BenchConfig.protocols={self.protocols!r}: use a non-empty subset of {PROTOCOLS}"
            )
        for name in ("images", "manifest"):
            value = getattr(self, name)
            if value is not None:
                put(name, Path(value))
        self._check_numbers()
        put("thresholds", tuple(float(t) for t in self.thresholds))
        if not self.thresholds or min(self.thresholds) < 0:
            raise InvalidParameterError(f"BenchConfig.thresholds={self.thresholds!r}: use thresholds >= 0 px")

    def _check_numbers(self) -> None:
        for name, ok, expect in (
            ("workers", isinstance(self.workers, int) and self.workers >= 1, "an integer >= 1"),
            ("seed", isinstance(self.seed, int), "an integer"),
            ("cv_threads", self.cv_threads is None or self.cv_threads >= 1, "None or an integer >= 1"),
            ("ratio", 0 < self.ratio <= 1, "0 < ratio <= 1"),
            ("ransac_px", self.ransac_px > 0, "> 0 px"),
            ("ransac_iters", self.ransac_iters >= 1, ">= 1"),
            ("px", self.px > 0, "> 0 px"),
            ("top", self.top >= 1, ">= 1"),
            ("block_size", self.block_size >= 8, ">= 8 px"),
            ("scheduler", self.scheduler is None or bool(self.scheduler.strip()), "None or an address"),
        ):
            if not ok:
                raise InvalidParameterError(
                    f"BenchConfig.{name}={getattr(self, name)!r} is invalid: use {expect}"
                )

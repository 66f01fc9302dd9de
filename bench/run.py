"""Run the benchmark: :func:`run_bench` (pure: a :class:`BenchConfig` in, a :class:`BenchReport` out).

Work is one task per image pair; a task runs every selected method on its
pair, one after the other (the starting method rotates from pair to pair so
that order effects do not favour any method), and returns typed rows. Tasks
run in-process (``workers == 1`` and no scheduler), on a local Dask cluster
(``workers`` processes with one thread each, so each worker times one pair at
a time), or on an existing Dask cluster (``scheduler``). Tasks carry recipes,
not pixels: file paths for real pairs, (source, transformation) for synthetic
ones.

Every method goes through the same matcher (brute-force 2-NN with the
method's own norm, ratio 0.8) and the same RANSAC (``cv2.findHomography``,
3 px, 10000 iterations).
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ahfd.observe import NULL_OBSERVER, Observer
from infra.cluster import close_client, map_completed, open_client

from . import metrics
from .methods import METHODS, create, split_known
from .observe import log_outcome, log_plan, log_skipped
from .transforms import (
    BUNDLED,
    QUICK_BUNDLED,
    TRANSFORMS,
    Source,
    apply,
    folder_sources,
    load_source,
    to_gray_u8,
)

__all__ = [
    "DEFAULT_MANIFEST",
    "PROTOCOLS",
    "BenchConfig",
    "BenchReport",
    "Environment",
    "PairResult",
    "PairTask",
    "Skipped",
    "Timing",
    "evaluate_pair",
    "plan",
    "ratio_match",
    "run_bench",
]

#: The project's evaluation manifest (``../shared/data`` beside the project root).
DEFAULT_MANIFEST = Path(__file__).resolve().parents[2] / "shared" / "data" / "homography" / "pairs.json"
#: The two protocols, in report order.
PROTOCOLS = ("synthetic", "real")
#: Default number of local worker processes: one per core, at most 8.
DEFAULT_WORKERS = max(1, min(os.cpu_count() or 1, 8))

Progress = Callable[[int, int], None]


def _tuple_of_str(name: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        value = tuple(v.strip() for v in value.split(",") if v.strip())
    value = tuple(value)
    if not all(isinstance(v, str) for v in value):
        raise ValueError(f"BenchConfig.{name} must be strings, got {value!r}")
    return value


@dataclass(frozen=True)
class BenchConfig:
    """What to run. Fields are validated on construction (``ValueError`` with the field name).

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
            raise ValueError(f"BenchConfig.methods is empty; choose from {', '.join(METHODS)}")
        for name in ("sources", "pairs"):
            if getattr(self, name) is not None:
                put(name, _tuple_of_str(name, getattr(self, name)))
        put("transforms", _tuple_of_str("transforms", self.transforms))
        unknown = [t for t in self.transforms if t not in TRANSFORMS]
        if unknown:
            raise ValueError(
                f"BenchConfig.transforms: unknown {unknown}; choose from {', '.join(TRANSFORMS)}"
            )
        put("protocols", _tuple_of_str("protocols", self.protocols))
        bad = [p for p in self.protocols if p not in PROTOCOLS]
        if bad or not self.protocols:
            raise ValueError(
                f"BenchConfig.protocols={self.protocols!r}: use a non-empty subset of {PROTOCOLS}"
            )
        for name in ("images", "manifest"):
            value = getattr(self, name)
            if value is not None:
                put(name, Path(value))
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
                raise ValueError(f"BenchConfig.{name}={getattr(self, name)!r} is invalid: use {expect}")
        put("thresholds", tuple(float(t) for t in self.thresholds))
        if not self.thresholds or min(self.thresholds) < 0:
            raise ValueError(f"BenchConfig.thresholds={self.thresholds!r}: use thresholds >= 0 px")


@dataclass(frozen=True)
class PairTask:
    """One image pair, by recipe.

    Attributes
    ----------
    protocol : {"synthetic", "real"}
    index : int
        Position in the plan (orders the results).
    name : str
        ``"<source>/<transform>"`` or the manifest entry name.
    group : str
        Transformation label (synthetic) or manifest ``kind`` (real).
    source : Source or None
        Synthetic: the source image.
    transform : str or None
        Synthetic: key of :data:`bench.transforms.TRANSFORMS`.
    image1, image2 : Path or None
        Real: the two image files.
    homography : tuple of tuples or None
        Real: the ground-truth homography (row-major 3x3).
    """

    protocol: str
    index: int
    name: str
    group: str
    source: Source | None = None
    transform: str | None = None
    image1: Path | None = None
    image2: Path | None = None
    homography: tuple[tuple[float, ...], ...] | None = None


@dataclass(frozen=True)
class Timing:
    """Seconds measured inside the worker: wall clock (``time.perf_counter``) and CPU (``time.process_time``).

    CPU time counts the worker process's threads only, so it is the figure
    that other load on a shared machine disturbs least; with one OpenCV
    thread it is close to the wall time of an idle machine.

    Attributes
    ----------
    detect1, detect2 : float
        Wall time of detect + describe of image 1 and image 2.
    match : float
        Wall time of the 2-NN search and ratio test.
    ransac : float
        Wall time of ``cv2.findHomography`` (not part of :attr:`pair`).
    cpu_detect1, cpu_detect2, cpu_match : float
        CPU time of the same steps.
    """

    detect1: float
    detect2: float
    match: float
    ransac: float
    cpu_detect1: float
    cpu_detect2: float
    cpu_match: float

    @property
    def pair(self) -> float:
        """Wall time of detect + describe both images + match."""
        return self.detect1 + self.detect2 + self.match

    @property
    def cpu_pair(self) -> float:
        """CPU time of detect + describe both images + match."""
        return self.cpu_detect1 + self.cpu_detect2 + self.cpu_match


@dataclass(frozen=True)
class PairResult:
    """One method on one pair.

    Attributes
    ----------
    protocol, pair, group : str
        As in :class:`PairTask`.
    method : str
        Registry name.
    size1, size2 : (int, int)
        (height, width) of the two images.
    descriptor_bytes : int
        Bytes per descriptor (0 when no keypoint was described).
    metrics : bench.metrics.PairMetrics
    timing : Timing
    """

    protocol: str
    pair: str
    group: str
    method: str
    size1: tuple[int, int]
    size2: tuple[int, int]
    descriptor_bytes: int
    metrics: metrics.PairMetrics
    timing: Timing


@dataclass(frozen=True)
class Skipped:
    """Something that was not evaluated, and why.

    Attributes
    ----------
    item : str
        Pair, manifest entry, source, file or method concerned.
    method : str or None
        The method, when only one method failed on ``item``.
    reason : str
    """

    item: str
    method: str | None
    reason: str

    def message(self) -> str:
        """One line for people."""
        return f"{self.item}" + (f" [{self.method}]" if self.method else "") + f": {self.reason}"


@dataclass(frozen=True)
class PairOutcome:
    """What a task returns: its rows, what it skipped, and the OpenCV threads it ran with."""

    rows: tuple[PairResult, ...]
    skipped: tuple[Skipped, ...]
    cv_threads: int


@dataclass(frozen=True)
class Environment:
    """Where the driver ran (workers may differ on a remote cluster).

    Attributes
    ----------
    python, platform : str
    cpu_count : int
    ahfd_source : str
        First 12 hex digits of the SHA-256 of ``ahfd/*.py`` (the detector code that ran,
        as the package version does not change while it is developed).
    load_average : (float, float, float)
        ``os.getloadavg()`` when the run started (other work on the machine
        slows every method's timing).
    versions : tuple of (str, str)
        Package name and version.
    """

    python: str
    platform: str
    cpu_count: int
    ahfd_source: str
    load_average: tuple[float, float, float]
    versions: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class BenchReport:
    """The result of :func:`run_bench`.

    Attributes
    ----------
    config : BenchConfig
    methods : tuple of str
        Methods that ran (known names of ``config.methods``, in order).
    rows : tuple of PairResult
        Sorted by protocol, pair and method.
    skipped : tuple of Skipped
    tasks : int
        Pairs planned.
    execution : str
        ``"in-process"``, ``"local Dask cluster"`` or ``"Dask scheduler <address>"``.
    at_once : int
        Pairs that ran at the same time at most (worker threads).
    cv_threads : int
        ``cv2.getNumThreads()`` inside the workers while timing (-1 if no task ran).
    started : str
        ISO 8601 UTC start time.
    wall_time : float
        Seconds for the whole run, including cluster start-up.
    environment : Environment
    """

    config: BenchConfig
    methods: tuple[str, ...]
    rows: tuple[PairResult, ...]
    skipped: tuple[Skipped, ...]
    tasks: int
    execution: str
    at_once: int
    cv_threads: int
    started: str
    wall_time: float
    environment: Environment = field(repr=False)


# --------------------------------------------------------------------------- planning


def _synthetic_sources(config: BenchConfig) -> tuple[tuple[Source, ...], list[Skipped]]:
    skipped: list[Skipped] = []
    if config.images is None:
        import skimage.data

        names = QUICK_BUNDLED if config.quick else BUNDLED
        if config.sources is not None:
            names = config.sources
        sources = []
        for name in names:
            if name.startswith("_") or not callable(getattr(skimage.data, name, None)):
                skipped.append(Skipped(f"source {name}", None, "skimage.data has no such image"))
            else:
                sources.append(Source(name))
        return tuple(sources), skipped
    if not config.images.is_dir():
        return (), [Skipped(f"images {config.images}", None, "folder not found; synthetic protocol not run")]
    found = folder_sources(config.images)
    if config.sources is not None:
        by_name = {s.name: s for s in found}
        missing = [n for n in config.sources if n not in by_name]
        skipped += [Skipped(f"source {n}", None, f"no image named {n!r} in {config.images}") for n in missing]
        found = tuple(by_name[n] for n in config.sources if n in by_name)
    readable = []
    for source in found:
        if source.path is not None and not cv2.haveImageReader(str(source.path)):
            skipped.append(Skipped(f"source {source.path}", None, "OpenCV cannot read this file as an image"))
        else:
            readable.append(source)
    if not readable:
        skipped.append(
            Skipped(f"images {config.images}", None, "no readable image; synthetic protocol not run")
        )
    return tuple(readable[:2] if config.quick else readable), skipped


def _manifest_entry(raw: Any, position: int, root: Path) -> tuple[dict[str, Any] | None, Skipped | None]:
    """Validate one manifest entry: (entry, None) or (None, why it is skipped)."""
    name = raw.get("name") if isinstance(raw, dict) else None
    label = f"manifest entry {name!r}" if isinstance(name, str) else f"manifest entry #{position}"
    if not isinstance(raw, dict):
        return None, Skipped(label, None, f"expected an object, got {type(raw).__name__}")
    missing = [k for k in ("name", "kind", "image1", "image2", "H_1to2") if k not in raw]
    if missing:
        return None, Skipped(label, None, f"missing key(s) {', '.join(missing)}")
    for key in ("image1", "image2"):
        path = root / str(raw[key])
        if not path.is_file():
            return None, Skipped(label, None, f"{key} file not found: {path}")
        if not cv2.haveImageReader(str(path)):
            return None, Skipped(label, None, f"{key} is not an image OpenCV can read: {path}")
    try:
        hom = np.array(raw["H_1to2"], dtype=np.float64)
    except (TypeError, ValueError):
        return None, Skipped(label, None, "H_1to2 is not a numeric 3x3 matrix")
    if hom.shape != (3, 3) or not np.isfinite(hom).all():
        return None, Skipped(label, None, f"H_1to2 must be a finite 3x3 matrix, got shape {hom.shape}")
    if abs(hom[2, 2]) > 1e-12:
        hom = hom / hom[2, 2]
    if np.linalg.cond(hom) > 1e12:
        return None, Skipped(label, None, "H_1to2 is singular (not invertible); the pair cannot be evaluated")
    return {
        "name": str(raw["name"]),
        "kind": str(raw["kind"]),
        "image1": root / str(raw["image1"]),
        "image2": root / str(raw["image2"]),
        "hom": tuple(tuple(float(v) for v in row) for row in hom),
    }, None


def _real_entries(config: BenchConfig) -> tuple[list[dict[str, Any]], list[Skipped]]:
    manifest = config.manifest
    if manifest is None:
        return [], []
    if not manifest.is_file():
        return [], [Skipped(f"manifest {manifest}", None, "file not found; real protocol not run")]
    try:
        raw = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return [], [
            Skipped(f"manifest {manifest}", None, f"cannot be read as JSON ({exc}); real protocol not run")
        ]
    if not isinstance(raw, list):
        return [], [
            Skipped(f"manifest {manifest}", None, "expected a JSON list of pairs; real protocol not run")
        ]
    entries: list[dict[str, Any]] = []
    skipped: list[Skipped] = []
    seen: set[str] = set()
    for position, item in enumerate(raw):
        entry, skip = _manifest_entry(item, position, manifest.parent)
        if skip is not None:
            skipped.append(skip)
        elif entry is not None and entry["name"] in seen:
            skipped.append(
                Skipped(f"manifest entry {entry['name']!r}", None, "duplicate name; first one kept")
            )
        elif entry is not None:
            seen.add(entry["name"])
            entries.append(entry)
    if config.pairs is not None:
        wanted = set(config.pairs)
        known = {e["name"] for e in entries}
        skipped += [
            Skipped(f"pair {n}", None, "not a (valid) entry of the manifest")
            for n in config.pairs
            if n not in known
        ]
        entries = [e for e in entries if e["name"] in wanted]
    if config.quick:
        first: dict[str, dict[str, Any]] = {}
        for e in entries:
            first.setdefault(e["kind"], e)
        entries = list(first.values())
    return entries, skipped


def plan(config: BenchConfig) -> tuple[tuple[PairTask, ...], tuple[Skipped, ...]]:
    """The pairs to evaluate and what was skipped while finding them (no image is decoded).

    Parameters
    ----------
    config : BenchConfig

    Returns
    -------
    tasks : tuple of PairTask
    skipped : tuple of Skipped
    """
    tasks: list[PairTask] = []
    skipped: list[Skipped] = []
    if "synthetic" in config.protocols:
        sources, skips = _synthetic_sources(config)
        skipped += skips
        for source in sources:
            for key in config.transforms:
                tasks.append(
                    PairTask(
                        "synthetic", len(tasks), f"{source.name}/{key}", TRANSFORMS[key].label, source, key
                    )
                )
    if "real" in config.protocols:
        entries, skips = _real_entries(config)
        skipped += skips
        for e in entries:
            tasks.append(
                PairTask(
                    "real",
                    len(tasks),
                    e["name"],
                    e["kind"],
                    image1=e["image1"],
                    image2=e["image2"],
                    homography=e["hom"],
                )
            )
    return tuple(tasks), tuple(skipped)


# --------------------------------------------------------------------------- evaluation (runs in workers)


def ratio_match(
    d1: np.ndarray | None, d2: np.ndarray | None, norm: int, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """Brute-force 2-NN with ``norm`` and Lowe's ratio test.

    Uses ``cv2.batchDistance``, the kernel of ``cv2.BFMatcher.knnMatch``,
    which returns arrays instead of ``DMatch`` lists.

    Parameters
    ----------
    d1, d2 : (N, D), (M, D) or None
    norm : int
        ``cv2.NORM_L2`` (float) or ``cv2.NORM_HAMMING`` (binary).
    ratio : float
        Keep a match when nearest < ratio * second nearest.

    Returns
    -------
    query, train : (K,) int64
    """
    empty = np.zeros(0, np.int64)
    if d1 is None or d2 is None or len(d1) == 0 or len(d2) < 2:
        return empty, empty
    dtype = cv2.CV_32S if norm in (cv2.NORM_HAMMING, cv2.NORM_HAMMING2) else cv2.CV_32F
    dist, idx = cv2.batchDistance(d1, d2, dtype, normType=norm, K=2)
    dist = dist.astype(np.float64)
    query = np.nonzero(dist[:, 0] < ratio * dist[:, 1])[0]
    return query.astype(np.int64), idx[query, 0].astype(np.int64)


def _keypoint_arrays(keypoints: Any) -> tuple[np.ndarray, np.ndarray]:
    n = len(keypoints)
    if n == 0:
        return np.zeros((0, 2), np.float64), np.zeros(0, np.float64)
    xy = np.asarray(cv2.KeyPoint_convert(list(keypoints)), np.float64).reshape(-1, 2)
    response = np.fromiter((k.response for k in keypoints), np.float64, n)
    return xy, response


_WARM: set[str] = set()


def _warm_up(name: str) -> None:
    """Run a method once per process on a small image, so first-call costs are not timed."""
    if name in _WARM:
        return
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur((rng.random((128, 128)) * 255).astype(np.uint8), (0, 0), 1.5)
    create(name).detectAndCompute(image, None)
    _WARM.add(name)


def _evaluate_method(
    name: str, gray1: np.ndarray, gray2: np.ndarray, hom: np.ndarray, task: PairTask, config: BenchConfig
) -> PairResult:
    _warm_up(name)
    detector = create(name)
    norm = int(detector.defaultNorm())
    c0, t0 = time.process_time(), time.perf_counter()
    k1, d1 = detector.detectAndCompute(gray1, None)
    c1, t1 = time.process_time(), time.perf_counter()
    k2, d2 = detector.detectAndCompute(gray2, None)
    c2, t2 = time.process_time(), time.perf_counter()
    query, train = ratio_match(d1, d2, norm, config.ratio)
    c3, t3 = time.process_time(), time.perf_counter()
    xy1, r1 = _keypoint_arrays(k1)
    xy2, r2 = _keypoint_arrays(k2)
    for kps, desc, which in ((xy1, d1, 1), (xy2, d2, 2)):
        if len(kps) and (desc is None or len(desc) != len(kps)):
            raise RuntimeError(
                f"image {which}: {len(kps)} keypoints but descriptors of shape {np.shape(desc)}"
            )
    h_est, inliers = None, 0
    t4 = time.perf_counter()
    if query.size >= 4:
        h_est, mask = cv2.findHomography(
            xy1[query].astype(np.float32),
            xy2[train].astype(np.float32),
            cv2.RANSAC,
            config.ransac_px,
            maxIters=config.ransac_iters,
        )
        inliers = int(mask.sum()) if h_est is not None and mask is not None else 0
    t5 = time.perf_counter()
    described = d1 if d1 is not None and len(d1) else d2
    descriptor_bytes = (
        int(described.shape[1] * described.itemsize) if described is not None and len(described) else 0
    )
    pm = metrics.pair_metrics(
        xy1,
        xy2,
        r1,
        r2,
        query,
        train,
        hom,
        h_est,
        inliers,
        gray1,
        gray2,
        config.px,
        config.top,
        config.block_size,
    )
    return PairResult(
        protocol=task.protocol,
        pair=task.name,
        group=task.group,
        method=name,
        size1=(int(gray1.shape[0]), int(gray1.shape[1])),
        size2=(int(gray2.shape[0]), int(gray2.shape[1])),
        descriptor_bytes=descriptor_bytes,
        metrics=pm,
        timing=Timing(t1 - t0, t2 - t1, t3 - t2, t5 - t4, c1 - c0, c2 - c1, c3 - c2),
    )


def _load_pair(task: PairTask, config: BenchConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if task.protocol == "synthetic":
        if task.source is None or task.transform is None:
            raise ValueError("synthetic task without source or transform")
        source = load_source(task.source)
        warped, hom = apply(TRANSFORMS[task.transform], source, config.seed, task.source.name)
        return source, warped, hom
    grays = []
    for path in (task.image1, task.image2):
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"OpenCV cannot read {path} as an image")
        grays.append(to_gray_u8(image))
    return grays[0], grays[1], np.array(task.homography, np.float64)


def evaluate_pair(task: PairTask, methods: tuple[str, ...], config: BenchConfig) -> PairOutcome:
    """Every method on one pair; never raises (failures become :class:`Skipped`).

    Sets ``cv2.setNumThreads(config.cv_threads)`` first (unless None); in a
    Dask worker process that setting belongs to the benchmark alone.

    Parameters
    ----------
    task : PairTask
    methods : tuple of str
        Known registry names.
    config : BenchConfig

    Returns
    -------
    PairOutcome
    """
    if config.cv_threads is not None:
        cv2.setNumThreads(config.cv_threads)
    threads = int(cv2.getNumThreads())
    try:
        gray1, gray2, hom = _load_pair(task, config)
    except Exception as exc:  # a bad image must not stop the run
        return PairOutcome((), (Skipped(task.name, None, f"cannot build the pair: {exc}"),), threads)
    rows: list[PairResult] = []
    skipped: list[Skipped] = []
    start = task.index % len(methods) if methods else 0
    for name in methods[start:] + methods[:start]:
        try:
            rows.append(_evaluate_method(name, gray1, gray2, hom, task, config))
        except Exception as exc:  # one failing method must not stop the others
            skipped.append(Skipped(task.name, name, f"{type(exc).__name__}: {exc}"))
    return PairOutcome(tuple(rows), tuple(skipped), threads)


# --------------------------------------------------------------------------- execution


def _in_process(
    tasks: tuple[PairTask, ...], methods: tuple[str, ...], config: BenchConfig
) -> Iterator[tuple[PairTask, PairOutcome | BaseException]]:
    before = cv2.getNumThreads()
    try:
        for task in tasks:
            yield task, evaluate_pair(task, methods, config)
    finally:
        cv2.setNumThreads(before)


def _on_dask(
    tasks: tuple[PairTask, ...], methods: tuple[str, ...], config: BenchConfig, client: Any
) -> Iterator[tuple[PairTask, PairOutcome | BaseException]]:
    return map_completed(client, evaluate_pair, tasks, methods=methods, config=config)


def _environment() -> Environment:
    import importlib.metadata as md

    versions = []
    for package in (
        "ahfd",
        "opencv-contrib-python-headless",
        "numpy",
        "scipy",
        "scikit-image",
        "dask",
        "distributed",
    ):
        try:
            versions.append((package, md.version(package)))
        except md.PackageNotFoundError:
            continue
    import hashlib

    import ahfd

    digest = hashlib.sha256()
    for path in sorted(Path(ahfd.__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return Environment(
        platform.python_version(),
        platform.platform(),
        os.cpu_count() or 1,
        digest.hexdigest()[:12],
        tuple(load),
        tuple(versions),
    )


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
    skipped: list[Skipped] = [
        Skipped(f"method {name}", None, f"unknown method; known methods: {', '.join(METHODS)}")
        for name in unknown
    ]
    tasks, plan_skips = plan(config)
    skipped += plan_skips
    if not methods:
        tasks = ()
    rows: list[PairResult] = []
    threads = -1
    client, cluster = open_client(config.workers, config.scheduler, len(tasks))
    if not tasks:
        execution, at_once = "nothing to run", 0
    elif client is None:
        execution, at_once = "in-process", 1
    elif config.scheduler is not None:
        execution = f"Dask scheduler {config.scheduler}"
        at_once = min(int(sum(client.nthreads().values())), len(tasks))
    else:
        n = min(config.workers, len(tasks))
        execution, at_once = f"local Dask cluster ({n} processes x 1 thread)", n
    try:
        results = (
            _in_process(tasks, methods, config)
            if client is None
            else _on_dask(tasks, methods, config, client)
        )
        if progress is not None:
            progress(0, len(tasks))
        if observer.enabled:
            log_plan(observer, tasks, methods)
        for done, (task, outcome) in enumerate(results, 1):
            if isinstance(outcome, BaseException):
                skipped.append(Skipped(task.name, None, f"task failed: {type(outcome).__name__}: {outcome}"))
            else:
                if observer.enabled:
                    log_outcome(observer, task, outcome)
                rows.extend(outcome.rows)
                skipped.extend(outcome.skipped)
                threads = outcome.cv_threads if threads == -1 else threads
            if progress is not None:
                progress(done, len(tasks))
    finally:
        close_client(client, cluster)
    if observer.enabled:
        log_skipped(observer, skipped)
    order = {(t.protocol, t.name): t.index for t in tasks}
    rank = {m: i for i, m in enumerate(methods)}
    rows.sort(key=lambda r: (order[(r.protocol, r.pair)], rank[r.method]))
    return BenchReport(
        config=config,
        methods=methods,
        rows=tuple(rows),
        skipped=tuple(skipped),
        tasks=len(tasks),
        execution=execution,
        at_once=at_once,
        cv_threads=threads,
        started=started,
        wall_time=time.perf_counter() - t0,
        environment=environment,
    )

"""One pair, every method: :func:`evaluate_pair` (runs in the workers; never raises).

Every method goes through the same matcher (brute-force 2-NN with the
method's own norm, :meth:`Feature2D.defaultNorm`, and Lowe's ratio test) and
the same RANSAC (``cv2.findHomography``), so only the detector and descriptor
differ. The starting method rotates from pair to pair, so that order effects
do not favour any method.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TypeVar

import cv2
import numpy as np

from . import metrics
from .config import BenchConfig
from .methods import create
from .plan import PairTask
from .results import PairOutcome, PairResult, Skipped, Timing
from .transforms import TRANSFORMS, apply, load_source, to_gray_u8

__all__ = ["evaluate_pair", "load_pair", "ratio_match"]

T = TypeVar("T")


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


def _keypoint_arrays(keypoints: Sequence[cv2.KeyPoint]) -> tuple[np.ndarray, np.ndarray]:
    """(xy (N, 2) float64, response (N,) float64) of OpenCV keypoints."""
    n = len(keypoints)
    if n == 0:
        return np.zeros((0, 2), np.float64), np.zeros(0, np.float64)
    xy = np.asarray(cv2.KeyPoint.convert(list(keypoints)), np.float64).reshape(-1, 2)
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


def _descriptor_bytes(d1: np.ndarray | None, d2: np.ndarray | None) -> int:
    described = d1 if d1 is not None and len(d1) else d2
    if described is None or not len(described):
        return 0
    return int(described.shape[1] * described.itemsize)


def _check_described(xy: np.ndarray, desc: np.ndarray | None, which: int) -> None:
    if len(xy) and (desc is None or len(desc) != len(xy)):
        shape = () if desc is None else desc.shape
        raise RuntimeError(f"image {which}: {len(xy)} keypoints but descriptors of shape {shape}")


def _ransac(
    xy1: np.ndarray, xy2: np.ndarray, query: np.ndarray, train: np.ndarray, config: BenchConfig
) -> tuple[np.ndarray | None, int]:
    """``cv2.findHomography`` on the matched points: (H or None, inlier count); None below 4 matches."""
    if query.size < 4:
        return None, 0
    h_est, mask = cv2.findHomography(
        xy1[query].astype(np.float32),
        xy2[train].astype(np.float32),
        cv2.RANSAC,
        config.ransac_px,
        maxIters=config.ransac_iters,
    )
    return h_est, int(mask.sum()) if h_est is not None and mask is not None else 0


def _timed(call: Callable[[], T]) -> tuple[T, float, float]:
    """``call()``, its wall seconds (``time.perf_counter``) and CPU seconds (``time.process_time``)."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = call()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _evaluate_method(
    name: str, gray1: np.ndarray, gray2: np.ndarray, hom: np.ndarray, task: PairTask, config: BenchConfig
) -> PairResult:
    _warm_up(name)
    detector = create(name)
    norm = int(detector.defaultNorm())
    (k1, d1), wall1, cpu1 = _timed(lambda: detector.detectAndCompute(gray1, None))
    (k2, d2), wall2, cpu2 = _timed(lambda: detector.detectAndCompute(gray2, None))
    (query, train), wall_match, cpu_match = _timed(lambda: ratio_match(d1, d2, norm, config.ratio))
    xy1, r1 = _keypoint_arrays(k1)
    xy2, r2 = _keypoint_arrays(k2)
    _check_described(xy1, d1, 1)
    _check_described(xy2, d2, 2)
    (h_est, inliers), wall_ransac, _ = _timed(lambda: _ransac(xy1, xy2, query, train, config))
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
        px=config.px,
        top=config.top,
        block_size=config.block_size,
    )
    return PairResult(
        protocol=task.protocol,
        pair=task.name,
        group=task.group,
        method=name,
        size1=(int(gray1.shape[0]), int(gray1.shape[1])),
        size2=(int(gray2.shape[0]), int(gray2.shape[1])),
        descriptor_bytes=_descriptor_bytes(d1, d2),
        metrics=pm,
        timing=Timing(wall1, wall2, wall_match, wall_ransac, cpu1, cpu2, cpu_match),
    )


def load_pair(task: PairTask, config: BenchConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The two grey uint8 images of ``task`` and its true homography.

    Returns
    -------
    gray1, gray2 : (H, W) uint8
    hom : (3, 3) float64
        Image-1 to image-2 pixels.

    Raises
    ------
    ValueError
        When a file cannot be read as an image.
    """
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
    """Every method on one pair; never raises (failures become :class:`~bench.results.Skipped`).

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
        gray1, gray2, hom = load_pair(task, config)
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

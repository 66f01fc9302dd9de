"""The stitcher as a straight list of stages, each a small function.

:meth:`Stitcher.stitch` reads as the pipeline: load (work and seam images) -> AHFD
features and their entropy coverage -> pairwise matching and robust fits -> match graph
(largest component) -> camera estimation -> bundle adjustment -> wave correction -> warp
-> exposure compensation -> seams -> compositing (warp, gains, multi-band blending, at
the inputs' depth) -> optional crop to the largest interior rectangle. Camera
estimation, adjustment, warping, compensation, seams and blending are OpenCV's
``cv2.detail`` classes, fed with AHFD features (``cv2.detail.ImageFeatures``) and AHFD
matches (``cv2.detail.MatchesInfo``), the same call sequence as OpenCV's ``Stitcher``.

Conventions: (x, y) float32 pixels; pairwise motion ``x_j ~ H x_i``. For the
homography model the points are centred on the image centre before the fit, as
OpenCV's ``BestOf2NearestMatcher`` does, since ``HomographyBasedEstimator``
reads focal lengths from centred homographies.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import ahfd
from ahfd.entropy import entropy_coverage
from ahfd.errors import InvalidImageError
from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.types import Features
from infra.io import read_image
from infra.timing import Timer

from .config import StitchConfig
from .errors import StitchError
from .observe import log_pairs, log_stitch
from .types import Dropped, PairInfo, StitchReport

__all__ = ["Stitcher", "stitch"]

#: Pairwise confidence: inliers / (CONF_BASE + CONF_SHARE * matches) (Brown and Lowe 2007).
CONF_BASE = 8.0
CONF_SHARE = 0.3
#: Two images are duplicates when the fitted motion moves their corners by less than this
#: share of the image diagonal.
DUPLICATE_SHARE = 0.01
#: Fewest putative matches worth a robust fit.
MIN_FIT_MATCHES = 6

ImageInput = np.ndarray | str | Path


# --------------------------------------------------------------------------------------
# Intermediate results.
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scales:
    """Image scales of the stages, relative to full resolution (all from the first image).

    Attributes
    ----------
    work : float
        Features and cameras (``work_megapix``).
    seam : float
        Exposure and seams (``seam_megapix``).
    compose : float
        The composed panorama (``compose_megapix``; 1 for full resolution).
    """

    work: float
    seam: float
    compose: float


@dataclass(frozen=True)
class Loaded:
    """The inputs at the scales the stages need.

    Attributes
    ----------
    names : tuple of str
    sources : tuple of (ndarray or path)
        The inputs as given, read again when composed if not kept.
    sizes : tuple of (int, int)
        Full-resolution (height, width) of each image.
    depth : {numpy.uint8, numpy.uint16}
        Pixel type of the panorama: 16 bit when any input is.
    scales : Scales
    work : tuple of (h, w, 3) uint8
        BGR at the work scale.
    work_masks : tuple of ((h, w) uint8 or None)
        Feature masks at the work scale (255 where features may be found).
    seam : tuple of (h, w, 3) uint8
        BGR at the seam scale.
    full : tuple of (ndarray or None)
        BGR at full resolution and the input's depth; None for an image read again, one
        at a time, when composed (inputs above ``keep_megapix`` in all).
    """

    names: tuple[str, ...]
    sources: tuple[ImageInput, ...]
    sizes: tuple[tuple[int, int], ...]
    depth: type
    scales: Scales
    work: tuple[np.ndarray, ...]
    work_masks: tuple[np.ndarray | None, ...]
    seam: tuple[np.ndarray, ...]
    full: tuple[np.ndarray | None, ...]


@dataclass(frozen=True)
class PairFit:
    """One matched pair: inlier correspondences and the motion ``x_j ~ H x_i``.

    Attributes
    ----------
    i, j : int
        Image indices, ``i < j``.
    hom : (3, 3) float64 or None
        Motion in the matcher's frame (centred for homographies); None without a fit.
    query, train : (K,) int32
        Keypoint indices of the inlier matches in image i and j.
    matches : int
        Putative matches.
    confidence : float
    duplicate : bool
        Whether the two images show the same view.
    """

    i: int
    j: int
    hom: np.ndarray | None
    query: np.ndarray
    train: np.ndarray
    matches: int
    confidence: float
    duplicate: bool = False

    @property
    def inliers(self) -> int:
        return int(self.query.shape[0])


@dataclass(frozen=True)
class Warped:
    """Images projected onto the panorama surface at one scale."""

    corners: list[tuple[int, int]]
    images: list[np.ndarray]
    masks: list[np.ndarray]


# --------------------------------------------------------------------------------------
# Stage 1: load.
# --------------------------------------------------------------------------------------


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """8-bit BGR view of a grey, BGR or BGRA image of depth 8, 16 or float in [0, 1]."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    return to_bgr(image)


def to_bgr(image: np.ndarray) -> np.ndarray:
    """BGR view of a grey, BGR or BGRA image: 8 and 16 bit kept, other depths (float in [0, 1])
    as 8 bit."""
    if image.dtype not in (np.uint8, np.uint16):
        image = np.clip(np.rint(np.asarray(image, np.float64) * 255.0), 0, 255).astype(np.uint8)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(image)


def read_input(source: ImageInput, name: str) -> np.ndarray:
    """One input as BGR at its own depth (8 or 16 bit).

    Raises
    ------
    StitchError
        For an unreadable, empty or undecodable file, or an array that is no image.
    """
    try:
        img = read_image(source) if isinstance(source, (str, Path)) else np.asarray(source)
    except InvalidImageError as exc:
        raise StitchError(f"cannot stitch: {exc}; or leave {name} out") from None
    if img.ndim not in (2, 3) or img.shape[0] < 16 or img.shape[1] < 16:
        raise StitchError(f"{name}: shape {img.shape} is not an image of at least 16 x 16 px; leave it out")
    return to_bgr(img)


def read_mask(source: ImageInput, name: str, size: tuple[int, int]) -> np.ndarray:
    """A feature mask as (h, w) uint8, 255 where non-zero, checked against the image ``size``.

    Raises
    ------
    StitchError
        For an unreadable mask or one whose size is not the image's.
    """
    try:
        mask = read_image(source) if isinstance(source, (str, Path)) else np.asarray(source)
    except InvalidImageError as exc:
        raise StitchError(f"{name}: cannot use its mask: {exc}") from None
    if mask.ndim == 3:  # non-zero where any colour channel is (alpha ignored)
        channels = cv2.split(mask)[:3]
        mask = functools.reduce(cv2.max, channels[1:], channels[0])
    if mask.shape != size:
        raise StitchError(
            f"{name}: mask is {mask.shape[1]} x {mask.shape[0]} px, "
            f"image {size[1]} x {size[0]}; give a mask of the image's size"
        )
    if mask.dtype != np.uint8:
        mask = (mask > 0).view(np.uint8)
    return cv2.threshold(mask, 0, 255, cv2.THRESH_BINARY)[1]


def scales_for(shape: tuple[int, ...], config: StitchConfig) -> Scales:
    """The stages' scales for images like one of ``shape`` (the first input)."""
    return Scales(
        scale_for(shape, config.work_megapix),
        scale_for(shape, config.seam_megapix),
        scale_for(shape, config.compose_megapix),
    )


def load(
    images: Sequence[ImageInput],
    masks: Sequence[ImageInput | None] | None,
    names: Sequence[str] | None,
    config: StitchConfig,
) -> Loaded:
    """Read the inputs (paths or arrays) and make their work and seam images.

    The first image fixes the scales. Full-resolution pixels are kept for compositing
    when ``n`` times the first image's area is at most ``config.keep_megapix`` (arrays
    given by the caller are always kept: they are in memory anyway); otherwise each file
    is read again when it is composed, so that at most two full-resolution inputs are in
    memory at once. Files are decoded two at a time.

    Raises
    ------
    StitchError
        For fewer than two images, an unreadable or empty file, a mask that does not fit.
    """
    images = list(images)
    if names is None:
        names = [
            Path(x).name if isinstance(x, (str, Path)) else f"image{k + 1}" for k, x in enumerate(images)
        ]
    names = tuple(str(n) for n in names)
    if len(images) < 2:
        given = ", ".join(names) or "none"
        raise StitchError(
            f"stitching needs at least two overlapping images (given: {given}); add more images"
        )
    if masks is not None and len(masks) != len(images):
        raise StitchError(f"{len(masks)} masks for {len(images)} images; give one mask per image (or none)")
    mask_list = list(masks) if masks is not None else [None] * len(images)
    first = read_input(images[0], names[0])
    scales = scales_for(first.shape, config)
    keep_files = len(images) * first.shape[0] * first.shape[1] <= config.keep_megapix * 1e6

    def prepare(k: int) -> tuple[Any, ...]:
        full = first if k == 0 else read_input(images[k], names[k])
        work = to_bgr8(resize(full, scales.work))
        seam = (
            resize(work, scales.seam / scales.work)
            if scales.seam <= scales.work
            else to_bgr8(resize(full, scales.seam))
        )
        mask = None
        if mask_list[k] is not None:
            mask = resize(read_mask(mask_list[k], names[k], full.shape[:2]), scales.work, cv2.INTER_NEAREST)
        kept = full if keep_files or not isinstance(images[k], (str, Path)) else None
        return work, seam, mask, kept, (int(full.shape[0]), int(full.shape[1])), full.dtype

    work, seam, work_masks, full, sizes, dtypes = zip(*_map(prepare, range(len(images))), strict=True)
    return Loaded(
        names=names,
        sources=tuple(images),
        sizes=sizes,
        depth=np.uint16 if np.uint16 in dtypes else np.uint8,
        scales=scales,
        work=work,
        work_masks=work_masks,
        seam=seam,
        full=full,
    )


def full_image(loaded: Loaded, k: int) -> np.ndarray:
    """Image ``k`` at full resolution and the panorama's depth (read again if not kept)."""
    img = loaded.full[k]
    if img is None:
        img = read_input(loaded.sources[k], loaded.names[k])
    if img.dtype != loaded.depth:  # an 8-bit image among 16-bit ones
        img = img.astype(np.uint16) * np.uint16(257)
    return img


# --------------------------------------------------------------------------------------
# Stage 2: scales.
# --------------------------------------------------------------------------------------


def scale_for(shape: tuple[int, ...], megapix: float | None) -> float:
    """The scale (at most 1) that brings an image of ``shape`` to ``megapix`` megapixels."""
    if megapix is None:
        return 1.0
    return min(1.0, math.sqrt(megapix * 1e6 / (shape[0] * shape[1])))


def resize(image: np.ndarray, scale: float, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
    """``image`` scaled by ``scale`` (unchanged at 1)."""
    if scale == 1.0:
        return image
    return cv2.resize(image, None, fx=scale, fy=scale, interpolation=interpolation)


# --------------------------------------------------------------------------------------
# Stage 3: features, pairwise matching, match graph.
# --------------------------------------------------------------------------------------


def _map(fn: Callable[[Any], Any], items: Sequence[Any], parallel: bool = True) -> list[Any]:
    """``[fn(x) for x in items]``, on two threads when ``parallel`` (same results, in order).

    AHFD uses about 1.3 of 2 cores on one image; two images at once fill the machine.
    """
    if not parallel or len(items) < 2:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(fn, items))


def find_features(
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None],
    names: Sequence[str],
    config: StitchConfig,
    observer: Observer,
) -> list[Features]:
    """AHFD features of each work image, two at a time (observers take calls from any thread)."""
    return _map(
        lambda job: ahfd.extract(
            job[0], config.features, job[1], observer=observer.scoped(f"detect/{job[2]}")
        ),
        list(zip(images, masks, names, strict=True)),
        parallel=True,
    )


def coverages(
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None],
    features: Sequence[Features],
    config: StitchConfig,
) -> list[float]:
    """Entropy coverage of each work image's AHFD keypoints (:func:`ahfd.entropy.entropy_coverage`).

    The share of the image's block entropy (blocks of the detector's ``block_size``) held by
    blocks with at least one keypoint; pixels outside a feature mask are zeroed first, so
    that blocks where no feature may be found count for (almost) nothing.
    """
    block = config.features.entropy.block_size
    out = []
    for img, mask, f in zip(images, masks, features, strict=True):
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if mask is not None:
            gray = cv2.bitwise_and(gray, mask)
        out.append(entropy_coverage(gray, f.xy, block))
    return out


def candidate_pairs(n: int, range_width: int | None) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j``, to match: all, or neighbours within ``range_width``."""
    return [
        (i, j) for i, j in itertools.combinations(range(n), 2) if range_width is None or j - i <= range_width
    ]


def centred(f: Features) -> np.ndarray:
    """Keypoints relative to the image centre (the matcher's frame for homographies)."""
    h, w = f.image_size
    return f.xy - np.array([w * 0.5, h * 0.5], np.float32)


def fit_pair(i: int, j: int, fi: Features, fj: Features, config: StitchConfig) -> PairFit:
    """Match two images with AHFD and fit the mode's motion robustly."""
    m = ahfd.match(fi, fj, config.matching)
    empty = np.zeros(0, np.int32)
    if len(m) < MIN_FIT_MATCHES:
        return PairFit(i, j, None, empty, empty, len(m), 0.0)
    if config.camera.model == "homography":
        p, q = centred(fi)[m.query], centred(fj)[m.train]
        method = cv2.USAC_MAGSAC if config.estimator == "magsac" else cv2.RANSAC
        hom, mask = cv2.findHomography(
            p, q, method, config.reproj_threshold, maxIters=10000, confidence=0.999
        )
    else:
        p, q = fi.xy[m.query], fj.xy[m.train]
        method = cv2.USAC_MAGSAC if config.estimator == "magsac" else cv2.RANSAC
        affine, mask = cv2.estimateAffinePartial2D(
            p, q, method=cv2.RANSAC, ransacReprojThreshold=config.reproj_threshold, maxIters=10000
        )
        hom = None if affine is None else np.vstack([affine, [0.0, 0.0, 1.0]])
    if hom is None or abs(hom[2, 2]) < 1e-12:
        return PairFit(i, j, None, empty, empty, len(m), 0.0)
    hom = hom / hom[2, 2]
    keep = mask.ravel().astype(bool)
    inliers = int(keep.sum())
    confidence = inliers / (CONF_BASE + CONF_SHARE * len(m))
    return PairFit(
        i,
        j,
        hom,
        m.query[keep],
        m.train[keep],
        len(m),
        confidence,
        is_duplicate(hom, fi, fj, config, confidence),
    )


def is_duplicate(
    hom: np.ndarray, fi: Features, fj: Features, config: StitchConfig, confidence: float
) -> bool:
    """Whether a confident motion hardly moves the image corners (the same view twice)."""
    if fi.image_size != fj.image_size or confidence < config.confidence_threshold:
        return False
    h, w = fi.image_size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    if config.camera.model == "homography":
        corners = corners - np.array([w * 0.5, h * 0.5], np.float32)
    moved = cv2.perspectiveTransform(corners[None], hom)[0]
    return float(np.linalg.norm(moved - corners, axis=1).mean()) < DUPLICATE_SHARE * math.hypot(w, h)


def match_pairs(features: Sequence[Features], config: StitchConfig) -> list[PairFit]:
    """Fit every candidate pair (two at a time: matching and RANSAC release the GIL)."""
    return _map(
        lambda ij: fit_pair(ij[0], ij[1], features[ij[0]], features[ij[1]], config),
        candidate_pairs(len(features), config.range_width),
    )


def largest_component(
    n: int, fits: Sequence[PairFit], names: Sequence[str], config: StitchConfig
) -> tuple[list[int], list[Dropped]]:
    """Images of the largest group joined by confident pairs, and the others with reasons.

    Of two duplicates the later is dropped first.

    Raises
    ------
    StitchError
        When no two images overlap.
    """
    dropped: dict[int, str] = {}
    for f in fits:
        if f.duplicate and f.i not in dropped and f.j not in dropped:
            dropped[f.j] = f"duplicate of {names[f.i]} (the same view); remove one of them"
    parent = list(range(n))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for f in fits:
        if (
            f.confidence >= config.confidence_threshold
            and not f.duplicate
            and not {f.i, f.j} & dropped.keys()
        ):
            parent[root(f.j)] = root(f.i)
    groups: dict[int, list[int]] = {}
    for k in range(n):
        if k not in dropped:
            groups.setdefault(root(k), []).append(k)
    keep = max(groups.values(), key=len)
    if len(keep) < 2:
        best = max(fits, key=lambda f: f.confidence, default=None)
        detail = (
            f"; the best pair, {names[best.i]} and {names[best.j]}, has confidence {best.confidence:.2f} "
            f"< {config.confidence_threshold:g}"
            if best is not None
            else ""
        )
        raise StitchError(
            f"no two of the images {', '.join(names)} overlap enough to stitch{detail}; check they overlap "
            "(by 20% or more), try --mode scans for flat documents, or omit --range-width to match all pairs"
        )
    kept = ", ".join(names[k] for k in keep)
    for k in range(n):
        if k not in keep and k not in dropped:
            dropped[k] = f"no confident overlap with the panorama ({kept}); check it overlaps one of them"
    return keep, [Dropped(names[k], dropped[k]) for k in sorted(dropped)]


# --------------------------------------------------------------------------------------
# Stage 4: cameras.
# --------------------------------------------------------------------------------------


def image_features(features: Sequence[Features]) -> list[cv2.detail.ImageFeatures]:
    """AHFD features as ``cv2.detail.ImageFeatures`` (index, size, keypoints, descriptors)."""
    out = []
    for k, f in enumerate(features):
        x = cv2.detail.ImageFeatures()
        x.img_idx = k
        x.img_size = (f.image_size[1], f.image_size[0])
        x.keypoints = f.keypoints()
        x.descriptors = cv2.UMat(np.ascontiguousarray(f.descriptors))
        out.append(x)
    return out


def _info(
    src: int, dst: int, hom: np.ndarray, q: np.ndarray, t: np.ndarray, confidence: float
) -> cv2.detail.MatchesInfo:
    info = cv2.detail.MatchesInfo()
    info.src_img_idx, info.dst_img_idx = src, dst
    info.H = hom
    info.matches = [cv2.DMatch(a, b, 0.0) for a, b in zip(q.tolist(), t.tolist(), strict=True)]
    info.inliers_mask = np.ones(len(q), np.uint8)
    info.num_inliers = len(q)
    info.confidence = confidence
    return info


def matches_info(
    keep: Sequence[int], fits: Sequence[PairFit], config: StitchConfig
) -> list[cv2.detail.MatchesInfo]:
    """The ``n * n`` list of ``cv2.detail.MatchesInfo`` of the kept images, both directions.

    Entries of unmatched or unconfident pairs stay empty (``src_img_idx == -1``), as
    OpenCV's matchers leave them.
    """
    index = {k: n for n, k in enumerate(keep)}
    n = len(keep)
    infos = [cv2.detail.MatchesInfo() for _ in range(n * n)]
    for f in fits:
        if f.i not in index or f.j not in index or f.hom is None:
            continue
        if f.confidence < config.confidence_threshold:
            continue
        a, b = index[f.i], index[f.j]
        infos[a * n + b] = _info(a, b, f.hom, f.query, f.train, f.confidence)
        infos[b * n + a] = _info(b, a, np.linalg.inv(f.hom), f.train, f.query, f.confidence)
    return infos


def estimate_cameras(
    feats: list[cv2.detail.ImageFeatures],
    infos: list[cv2.detail.MatchesInfo],
    names: Sequence[str],
    config: StitchConfig,
) -> list[cv2.detail.CameraParams]:
    """Initial cameras from the pairwise motions (the mode's estimator)."""
    estimator = getattr(cv2.detail, config.camera.estimator)()
    ok, cameras = estimator.apply(feats, infos, None)
    if not ok:
        raise StitchError(
            f"camera estimation failed for {', '.join(names)}; try the other --mode or another --warper"
        )
    for cam in cameras:
        cam.R = cam.R.astype(np.float32)
    return list(cameras)


def bundle_adjust(
    feats: list[cv2.detail.ImageFeatures],
    infos: list[cv2.detail.MatchesInfo],
    cameras: list[cv2.detail.CameraParams],
    names: Sequence[str],
    config: StitchConfig,
) -> list[cv2.detail.CameraParams]:
    """Refine all cameras jointly (the mode's bundle adjuster)."""
    adjuster = getattr(cv2.detail, config.camera.adjuster)()
    adjuster.setConfThresh(config.confidence_threshold)
    refine = np.zeros((3, 3), np.uint8)
    refine[0, 0] = refine[0, 1] = refine[0, 2] = refine[1, 1] = refine[1, 2] = (
        1  # focal, skew, ppx, aspect, ppy
    )
    adjuster.setRefinementMask(refine)
    ok, adjusted = adjuster.apply(feats, infos, cameras)
    if not ok:
        raise StitchError(
            f"bundle adjustment diverged for {', '.join(names)}; "
            "try the other --mode or a lower --work-megapix"
        )
    for cam in adjusted:
        cam.R = cam.R.astype(np.float32)
    return list(adjusted)


def wave_correct(
    cameras: list[cv2.detail.CameraParams], config: StitchConfig
) -> list[cv2.detail.CameraParams]:
    """Straighten the horizon of a rotating-camera panorama (no-op otherwise)."""
    if not config.camera.wave_correct or config.surface == "affine" or len(cameras) < 2:
        return cameras
    rmats = cv2.detail.waveCorrect([np.copy(c.R) for c in cameras], cv2.detail.WAVE_CORRECT_HORIZ)
    for cam, r in zip(cameras, rmats, strict=True):
        cam.R = np.asarray(r, np.float32)
    return cameras


def reprojection_error(
    cameras: Sequence[cv2.detail.CameraParams],
    features: Sequence[Features],
    keep: Sequence[int],
    fits: Sequence[PairFit],
    config: StitchConfig,
) -> float:
    """RMS distance, in work pixels, between inlier keypoints of image j and their partners
    of image i mapped through the cameras: ``x_j ~ K_j R_j^-1 R_i K_i^-1 x_i`` for a rotating
    camera, ``x_j ~ R_j R_i^-1 x_i`` for affine cameras."""
    index = {k: n for n, k in enumerate(keep)}
    sq: list[np.ndarray] = []
    for f in fits:
        if (
            f.i not in index
            or f.j not in index
            or f.inliers == 0
            or f.confidence < config.confidence_threshold
        ):
            continue
        ci, cj = cameras[index[f.i]], cameras[index[f.j]]
        ri, rj = ci.R.astype(np.float64), cj.R.astype(np.float64)
        if config.camera.model == "affine":  # the affine estimator's R maps the panorama into the image
            hij = rj @ np.linalg.inv(ri)
        else:  # a rotating camera's ray is R K^-1 x
            hij = cj.K() @ np.linalg.inv(rj) @ ri @ np.linalg.inv(ci.K())
        p = features[f.i].xy[f.query].astype(np.float64)
        q = features[f.j].xy[f.train].astype(np.float64)
        mapped = cv2.perspectiveTransform(p[None], hij)[0]
        sq.append(np.sum((mapped - q) ** 2, axis=1))
    if not sq:
        return float("nan")
    return float(np.sqrt(np.concatenate(sq).mean()))


# --------------------------------------------------------------------------------------
# Stage 5: warp, compensate, seams, blend, crop.
# --------------------------------------------------------------------------------------


def scaled_k(cam: cv2.detail.CameraParams, aspect: float) -> np.ndarray:
    """Camera matrix of ``cam`` for images scaled by ``aspect`` relative to the work images."""
    kmat = cam.K().astype(np.float32)
    kmat[0, 0] *= aspect
    kmat[0, 2] *= aspect
    kmat[1, 1] *= aspect
    kmat[1, 2] *= aspect
    return kmat


def warp_scale(cameras: Sequence[cv2.detail.CameraParams]) -> float:
    """Scale of the projection surface: the median focal length (work pixels)."""
    return float(np.median([c.focal for c in cameras]))


def check_canvas(
    cameras: Sequence[cv2.detail.CameraParams],
    sizes: Sequence[tuple[int, int]],
    names: Sequence[str],
    aspect: float,
    config: StitchConfig,
) -> tuple[int, int]:
    """The composed canvas size ``(height, width)``, refused when too large.

    Raises
    ------
    StitchError
        When a side exceeds ``max_canvas_side`` or the area ``max_canvas_megapix``.
    """
    warper = cv2.PyRotationWarper(config.surface, warp_scale(cameras) * aspect)
    rois = [
        warper.warpRoi((w, h), scaled_k(c, aspect), c.R) for c, (h, w) in zip(cameras, sizes, strict=True)
    ]
    x0 = min(r[0] for r in rois)
    y0 = min(r[1] for r in rois)
    x1 = max(r[0] + r[2] for r in rois)
    y1 = max(r[1] + r[3] for r in rois)
    width, height = x1 - x0, y1 - y0
    if max(width, height) > config.max_canvas_side or width * height > config.max_canvas_megapix * 1e6:
        raise StitchError(
            f"the panorama of {', '.join(names)} would be {width} x {height} px (limits: "
            f"{config.max_canvas_side} px a side, {config.max_canvas_megapix:g} megapixels); the "
            f"{config.surface} projection blows up: try --warper cylindrical or spherical, --mode scans "
            "for flat documents, or a smaller --compose-megapix"
        )
    return height, width


#: Projection maps of images of at least this many pixels are computed on a grid
#: :data:`MAP_STEP` times coarser; then an affine projection is warped directly
#: (``cv2.warpAffine``, no maps) and the others' maps are interpolated bilinearly.
COARSE_MAPS_MIN_PIXELS = 1_000_000
MAP_STEP = 4
#: Coarse source pixels added on every side so that the coarse grid covers the full roi.
MAP_PAD = 2


@dataclass(frozen=True)
class CoarseMaps:
    """Projection maps of one image on a grid :data:`MAP_STEP` times coarser.

    Attributes
    ----------
    corner : (x, y) int
        Top-left of the full-resolution warped image on the surface.
    size : (width, height)
        Of the full-resolution warped image.
    xmap, ymap : (h, w) float32
        Full-resolution source coordinates of the coarse grid's pixels.
    to_coarse : (2, 3) float32
        Full-resolution warped pixel -> coarse grid pixel.
    """

    corner: tuple[int, int]
    size: tuple[int, int]
    xmap: np.ndarray
    ymap: np.ndarray
    to_coarse: np.ndarray

    def affine(self) -> np.ndarray | None:
        """The (2, 3) full-resolution warped pixel -> source pixel map when the maps are
        affine (to 0.01 px at the grid's fourth corner), else None."""
        h, w = self.xmap.shape
        coarse = np.float32([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]])
        full = cv2.invertAffineTransform(self.to_coarse)
        dst = coarse @ full[:, :2].T + full[:, 2]
        src = np.float32([[self.xmap[b, a], self.ymap[b, a]] for a, b in coarse.astype(int).tolist()])
        inverse = cv2.getAffineTransform(dst[:3].astype(np.float32), src[:3])
        predicted = inverse[:, :2] @ dst[3] + inverse[:, 2]
        return inverse if np.abs(predicted - src[3]).max() < 0.01 else None

    def full(self) -> tuple[np.ndarray, np.ndarray]:
        """Full-resolution maps, interpolated bilinearly."""
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        return tuple(  # type: ignore[return-value]
            cv2.warpAffine(m, self.to_coarse, self.size, flags=flags, borderMode=cv2.BORDER_REPLICATE)
            for m in (self.xmap, self.ymap)
        )


def coarse_maps(
    warper: cv2.PyRotationWarper,
    coarse: cv2.PyRotationWarper,
    size: tuple[int, int],
    kmat: np.ndarray,
    rot: np.ndarray,
) -> CoarseMaps:
    """``warper``'s maps of an image of ``size`` (w, h), on a grid :data:`MAP_STEP` times
    coarser (``coarse``: the same surface at 1 / MAP_STEP the scale).

    Surface point u of the full maps is u / MAP_STEP of the coarse ones, whose source
    coordinates are 1 / MAP_STEP of the full ones (the camera matrix scaled down and
    shifted by :data:`MAP_PAD`, the source enlarged by it on every side).
    """
    w, h = size
    x, y, width, height = warper.warpRoi(size, kmat, rot)
    small = kmat.astype(np.float32).copy()
    small[:2] /= MAP_STEP
    small[0, 2] += MAP_PAD
    small[1, 2] += MAP_PAD
    grid = (w // MAP_STEP + 2 * MAP_PAD + 1, h // MAP_STEP + 2 * MAP_PAD + 1)
    roi, xs, ys = coarse.buildMaps(grid, small, rot)
    step = 1.0 / MAP_STEP
    to_coarse = np.float32([[step, 0, x * step - roi[0]], [0, step, y * step - roi[1]]])
    scale = np.float32(MAP_STEP)
    return CoarseMaps(
        (int(x), int(y)), (int(width), int(height)), (xs - MAP_PAD) * scale, (ys - MAP_PAD) * scale, to_coarse
    )


def project(
    warper: cv2.PyRotationWarper,
    image: np.ndarray,
    kmat: np.ndarray,
    rot: np.ndarray,
    coarse: cv2.PyRotationWarper | None = None,
) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
    """Warp an image and its full mask with one projection.

    ``PyRotationWarper.warp`` builds the projection maps on every call; here they are
    built once for the image and its mask, and for images of at least
    :data:`COARSE_MAPS_MIN_PIXELS` (given ``coarse``, the surface at 1 / MAP_STEP the
    scale) on a coarse grid (:func:`coarse_maps`): an affine projection is then warped
    with ``cv2.warpAffine`` and no maps, any other with the maps interpolated (within
    0.002 px of the exact ones on the public sets; warped pixels within one level).

    Returns
    -------
    corner : (x, y) int
        Top-left of the warped image on the panorama surface.
    warped : ndarray
        The image, bilinear, reflected at its borders.
    mask : (h, w) uint8
        255 where the warped image has source pixels.
    """
    h, w = image.shape[:2]
    full = np.full((h, w), 255, np.uint8)
    if coarse is not None and h * w >= COARSE_MAPS_MIN_PIXELS:
        maps = coarse_maps(warper, coarse, (w, h), kmat, rot)
        inverse = maps.affine()
        if inverse is not None:
            flags = cv2.WARP_INVERSE_MAP
            warped = cv2.warpAffine(
                image, inverse, maps.size, flags=flags | cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
            )
            mask = cv2.warpAffine(
                full, inverse, maps.size, flags=flags | cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
            )
            return maps.corner, warped, mask
        corner = maps.corner
        xmap, ymap = maps.full()
    else:
        roi, xmap, ymap = warper.buildMaps((w, h), kmat, rot)
        corner = (int(roi[0]), int(roi[1]))
    warped = cv2.remap(image, xmap, ymap, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    mask = cv2.remap(full, xmap, ymap, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    return corner, warped, mask


def warp_images(
    images: Sequence[np.ndarray],
    cameras: Sequence[cv2.detail.CameraParams],
    aspect: float,
    config: StitchConfig,
) -> Warped:
    """Project images (already scaled by ``aspect`` relative to the work images) and their masks."""
    warper = cv2.PyRotationWarper(config.surface, warp_scale(cameras) * aspect)
    corners, warped, masks = [], [], []
    for img, cam in zip(images, cameras, strict=True):
        corner, out, mask = project(warper, img, scaled_k(cam, aspect), cam.R)
        corners.append(corner)
        warped.append(out)
        masks.append(mask)
    return Warped(corners, warped, masks)


def compensator_for(low: Warped, config: StitchConfig) -> cv2.detail.ExposureCompensator:
    """Exposure gains (per block or per image) fitted on the low-resolution warps."""
    comp = cv2.detail.BlocksGainCompensator() if config.exposure_blocks else cv2.detail.GainCompensator()
    comp.feed(low.corners, low.images, [cv2.UMat(m) for m in low.masks])
    return comp


def find_seams(low: Warped, config: StitchConfig) -> list[np.ndarray]:
    """Seam masks at low resolution (graph cut, dynamic programming or Voronoi)."""
    finder = {
        "gc_color": lambda: cv2.detail.GraphCutSeamFinder("COST_COLOR"),
        "dp_color": lambda: cv2.detail.DpSeamFinder("COLOR"),
        # VoronoiSeamFinder() itself crashes in find() (its Python binding, OpenCV 5.1): the
        # factory's object does not.
        "voronoi": lambda: cv2.detail.SeamFinder_createDefault(cv2.detail.SeamFinder_VORONOI_SEAM),
    }[config.seam_finder]()
    images = [im.astype(np.float32) for im in low.images]
    masks = finder.find(images, low.corners, [cv2.UMat(m) for m in low.masks])
    return [m.get() if isinstance(m, cv2.UMat) else np.asarray(m) for m in masks]


def gain_maps(compensator: cv2.detail.ExposureCompensator) -> list[np.ndarray]:
    """The exposure gains of each image: a (by, bx) float32 map of block gains, or (1, 1)."""
    return [np.asarray(g, np.float32).reshape(np.shape(g)[:2]) for g in compensator.getMatGains()]


#: Rows of an image whose gains are stretched and applied at once (bounded temporaries).
GAIN_STRIP = 256


def apply_gains(image: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """``image`` (warped, BGR) times its gain map, ready for the blender.

    The gain map is stretched bilinearly over the image with the geometry of
    ``cv2.resize`` (as ``cv2.detail.BlocksCompensator.apply`` does; the same 8-bit
    result but for one level on about 1e-7 of the pixels, as fast), in strips of
    :data:`GAIN_STRIP` rows so that no full-size float map is made, and at any depth.

    Returns
    -------
    ndarray
        uint8 for 8-bit images; for 16-bit images int16 holding half the value (0..32767,
        the blender's 16-bit signed range, so 15 of the 16 bits are kept).
    """
    h, w = image.shape[:2]
    eight = image.dtype == np.uint8
    out = np.empty(image.shape, np.uint8 if eight else np.int16)
    sy, sx = gains.shape[0] / h, gains.shape[1] / w
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    for top in range(0, h, GAIN_STRIP):
        rows = min(GAIN_STRIP, h - top)
        stretch = np.float64([[sx, 0, 0.5 * sx - 0.5], [0, sy, (top + 0.5) * sy - 0.5]])
        gain = cv2.warpAffine(gains, stretch, (w, rows), flags=flags, borderMode=cv2.BORDER_REPLICATE)
        cv2.multiply(
            image[top : top + rows],
            cv2.merge([gain, gain, gain]),
            dst=out[top : top + rows],
            scale=1.0 if eight else 0.5,
            dtype=cv2.CV_8U if eight else cv2.CV_16S,
        )
    return out


def from_blender(result: np.ndarray, depth: type) -> np.ndarray:
    """The blender's int16 result as the panorama's depth, saturated.

    8 bit: the values are the pixels. 16 bit: the values are halves (see
    :func:`apply_gains`), doubled with the top bit copied into the lowest so that
    0..32767 spans 0..65535.
    """
    out = np.empty(result.shape, depth)  # clipped straight into it: no int16 temporary
    if depth == np.uint8:
        return np.clip(result, 0, 255, out=out, casting="unsafe")
    np.clip(result, 0, 32767, out=out, casting="unsafe")
    return np.bitwise_or(np.left_shift(out, 1), np.right_shift(out, 14), out=out)


class Claims:
    """Canvas pixels already given to an image, to make the blender's masks disjoint.

    The blender sums each image's (pyramid of) pixels times its weight before dividing
    by the summed weights; masks overlapping where the seams were dilated sum to 2 or 3.
    16-bit pixels are fed as int16 halves (:func:`apply_gains`), which leave no room for
    that: with disjoint masks (an overlapping pixel goes to the first image that has it)
    the weights sum to at most 1, and the union, hence the panorama's extent, is unchanged.
    """

    def __init__(self, canvas: tuple[int, int, int, int]) -> None:
        self.origin = (canvas[0], canvas[1])
        self.taken = np.zeros((canvas[3], canvas[2]), np.uint8)

    def claim(self, corner: tuple[int, int], mask: np.ndarray) -> np.ndarray:
        """``mask`` (at ``corner`` on the canvas) without the pixels claimed before; claims the rest."""
        x, y = corner[0] - self.origin[0], corner[1] - self.origin[1]
        taken = self.taken[y : y + mask.shape[0], x : x + mask.shape[1]]
        mine = cv2.bitwise_and(mask, cv2.bitwise_not(taken))
        cv2.bitwise_or(taken, mine, dst=taken)
        return mine


def blender_for(roi: tuple[int, int, int, int], config: StitchConfig) -> cv2.detail.Blender:
    """Multi-band blender with ``blend_strength`` (log2 of the transition width, minus 1,
    bands), or the plain one when the width is under a pixel, prepared for ``roi``."""
    width = math.sqrt(roi[2] * roi[3]) * config.blend_strength / 100.0
    if width < 1:
        blender = cv2.detail.Blender_createDefault(cv2.detail.Blender_NO)
    else:
        blender = cv2.detail.MultiBandBlender()
        blender.setNumBands(max(1, int(math.log2(width)) - 1))
    blender.prepare(roi)
    return blender


def compose(
    loaded: Loaded,
    keep: Sequence[int],
    cameras: Sequence[cv2.detail.CameraParams],
    compose_scale: float,
    gains: Sequence[np.ndarray],
    seams: Sequence[np.ndarray],
    config: StitchConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Warp the full-resolution images, apply gains and seams, and blend multi-band.

    One image at a time: while the blender takes image n, a second thread reads (if it
    was not kept), warps and compensates image n + 1, so at most two warped images are in
    memory besides the blender's canvas.

    Returns
    -------
    panorama : (H, W, 3) uint8 or uint16
        The inputs' depth (16 bit when any input is), black outside the images.
    mask : (H, W) uint8
        255 where the panorama has pixels.
    """
    aspect = compose_scale / loaded.scales.work
    warper = cv2.PyRotationWarper(config.surface, warp_scale(cameras) * aspect)
    coarse = cv2.PyRotationWarper(config.surface, warp_scale(cameras) * aspect / MAP_STEP)
    sizes = [loaded.sizes[k] for k in keep]
    sizes = [(round(h * compose_scale), round(w * compose_scale)) for h, w in sizes]
    kmats = [scaled_k(cam, aspect) for cam in cameras]
    # warpRoi may be a pixel larger than the maps' roi: blend on the union, crop to the maps'.
    bounds = [
        warper.warpRoi((w, h), kmat, cam.R) for (h, w), kmat, cam in zip(sizes, kmats, cameras, strict=True)
    ]
    canvas = cv2.detail.resultRoi(
        corners=[(r[0], r[1]) for r in bounds], sizes=[(r[2], r[3]) for r in bounds]
    )
    blender = blender_for(canvas, config)

    def prepare(n: int) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
        img = resize(full_image(loaded, keep[n]), compose_scale, cv2.INTER_LINEAR_EXACT)
        corner, warped, mask = project(warper, img, kmats[n], cameras[n].R, coarse)
        del img
        warped = apply_gains(warped, gains[n])
        seam = cv2.resize(
            cv2.dilate(seams[n], None), (mask.shape[1], mask.shape[0]), interpolation=cv2.INTER_LINEAR
        )
        return corner, warped, cv2.bitwise_and(seam, mask)

    plain = not isinstance(blender, cv2.detail.MultiBandBlender)  # the plain blender takes int16 only
    claimed = Claims(canvas) if loaded.depth == np.uint16 else None
    corners, shapes = [], []
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(prepare, 0)
        for n in range(len(keep)):
            corner, warped, mask = pending.result()
            if n + 1 < len(keep):
                pending = pool.submit(prepare, n + 1)
            if claimed is not None:
                mask = claimed.claim(corner, mask)
            corners.append(corner)
            shapes.append((warped.shape[1], warped.shape[0]))
            blender.feed(warped.astype(np.int16, copy=False) if plain else warped, mask, corner)
            del warped, mask
    result, result_mask = blender.blend(None, None)  # zero outside the mask
    x, y, w, h = cv2.detail.resultRoi(corners=corners, sizes=shapes)
    inner = np.s_[y - canvas[1] : y - canvas[1] + h, x - canvas[0] : x - canvas[0] + w]
    return from_blender(result[inner], loaded.depth), np.ascontiguousarray(result_mask[inner])


#: Side of the grid the largest interior rectangle is searched on (the mask is reduced to it
#: by blocks of whole pixels, a block valid only when all its pixels are).
CROP_GRID = 400


def _nearest_lower_left(heights: np.ndarray) -> np.ndarray:
    """Per row, the column of the nearest bar to the left lower than each bar (-1 if none).

    Jump pointers, vectorised over rows: one Python step per column (and per jump).
    """
    rows, cols = heights.shape
    left = np.empty((rows, cols), np.int64)
    index = np.arange(rows)
    for c in range(cols):
        j = np.full(rows, c - 1)
        h = heights[:, c]
        while True:
            active = np.flatnonzero(j >= 0)
            active = active[heights[active, j[active]] >= h[active]]
            if active.size == 0:
                break
            j[active] = left[index[active], j[active]]
        left[:, c] = j
    return left


def largest_rectangle(valid: np.ndarray) -> tuple[int, int, int, int]:
    """The largest axis-aligned rectangle ``(x, y, w, h)`` of True cells of a 2-D grid.

    Histogram method: the height of the run of True cells ending at each row, and for
    each cell the widest span of columns at least as high (nearest lower bars on either
    side). Ties go to the topmost, then leftmost rectangle. ``(0, 0, 0, 0)`` when no cell is
    True.
    """
    valid = np.asarray(valid, bool)
    rows, cols = valid.shape
    heights = np.zeros((rows, cols), np.int64)
    run = np.zeros(cols, np.int64)
    for r in range(rows):
        run = np.where(valid[r], run + 1, 0)
        heights[r] = run
    left = _nearest_lower_left(heights)
    right = cols - 1 - _nearest_lower_left(heights[:, ::-1])[:, ::-1]
    area = heights * (right - left - 1)
    best = int(np.argmax(area))
    r, c = divmod(best, cols)
    if area[r, c] == 0:
        return 0, 0, 0, 0
    h = int(heights[r, c])
    return int(left[r, c]) + 1, r - h + 1, int(right[r, c] - left[r, c] - 1), h


def crop_rectangle(mask: np.ndarray) -> tuple[int, int, int, int]:
    """The largest axis-aligned rectangle ``(x, y, w, h)`` inside the non-zero part of ``mask``.

    Found by :func:`largest_rectangle` on the mask reduced by whole blocks to at most
    :data:`CROP_GRID` cells a side (a cell is valid when its whole block is, so the
    rectangle is inside the mask), then grown side by side at full resolution while the
    next row or column is all inside.
    """
    h, w = mask.shape[:2]
    valid = mask > 0
    block = max(1, math.ceil(max(h, w) / CROP_GRID))
    gh, gw = h // block, w // block
    if block > 1 and gh > 0 and gw > 0:
        grid = valid[: gh * block, : gw * block].reshape(gh, block, gw, block).all(axis=(1, 3))
    else:
        block, grid = 1, valid
    gx, gy, cw, ch = largest_rectangle(grid)
    if cw == 0:
        return 0, 0, w, h
    x0, y0, x1, y1 = gx * block, gy * block, (gx + cw) * block, (gy + ch) * block
    grown = True
    while grown:  # at most ~block steps a side
        grown = False
        if y0 > 0 and valid[y0 - 1, x0:x1].all():
            y0, grown = y0 - 1, True
        if y1 < h and valid[y1, x0:x1].all():
            y1, grown = y1 + 1, True
        if x0 > 0 and valid[y0:y1, x0 - 1].all():
            x0, grown = x0 - 1, True
        if x1 < w and valid[y0:y1, x1].all():
            x1, grown = x1 + 1, True
    return x0, y0, x1 - x0, y1 - y0


# --------------------------------------------------------------------------------------
# The stitcher.
# --------------------------------------------------------------------------------------


class Stitcher:
    """Stitch overlapping photos (panorama mode) or scans (scans mode) into one image.

    Parameters
    ----------
    config : StitchConfig, optional
    """

    def __init__(self, config: StitchConfig | None = None) -> None:
        self.config = config or StitchConfig()

    def stitch(
        self,
        images: Sequence[ImageInput],
        masks: Sequence[ImageInput | None] | None = None,
        *,
        names: Sequence[str] | None = None,
        observer: Observer = NULL_OBSERVER,
        progress: Callable[[str], None] | None = None,
    ) -> tuple[np.ndarray, StitchReport]:
        """Stitch ``images`` (paths or arrays, in order) into one panorama.

        Parameters
        ----------
        images : sequence of ndarray or path
            At least two overlapping images: grey, BGR or BGRA, 8 or 16 bit. Files of a set
            above ``config.keep_megapix`` are read again when composed.
        masks : sequence of (ndarray or path or None), optional
            Per image, non-zero where features may be found (the maximum of the colour
            channels for a colour mask), of the image's size.
        names : sequence of str, optional
            Names for messages and the report (file names by default).
        observer : Observer, optional
            Receives ``detect/<name>`` per image and ``stitch/...`` (:mod:`stitch.observe`).
        progress : callable, optional
            Called with each stage's name as it starts.

        Returns
        -------
        panorama : (H, W, 3) uint8 or uint16
            BGR, black outside the images; 16 bit when any input is.
        report : StitchReport

        Raises
        ------
        StitchError
            Naming the images, for inputs that cannot be stitched.
        """
        config = self.config
        timer = Timer(progress)
        with timer("load"):
            loaded = load(images, masks, names, config)
        names = loaded.names
        work_scale, seam_scale, compose_scale = (
            loaded.scales.work,
            loaded.scales.seam,
            loaded.scales.compose,
        )
        with timer("features"):
            features = find_features(loaded.work, loaded.work_masks, names, config, observer)
            coverage = coverages(loaded.work, loaded.work_masks, features, config)
        with timer("match"):
            fits = match_pairs(features, config)
        if observer.enabled:
            log_pairs(observer, names, fits)
        with timer("graph"):
            keep, dropped = largest_component(len(names), fits, names, config)
            kept = [names[k] for k in keep]
            feats = image_features([features[k] for k in keep])
            infos = matches_info(keep, fits, config)
        with timer("estimate"):
            cameras = estimate_cameras(feats, infos, kept, config)
        with timer("adjust"):
            cameras = bundle_adjust(feats, infos, cameras, kept, config)
        with timer("wave_correct"):
            cameras = wave_correct(cameras, config)
            error = reprojection_error(cameras, features, keep, fits, config) / work_scale
        with timer("warp"):
            sizes = [loaded.sizes[k] for k in keep]
            check_canvas(
                cameras,
                [(round(h * compose_scale), round(w * compose_scale)) for h, w in sizes],
                kept,
                compose_scale / work_scale,
                config,
            )
            low = warp_images([loaded.seam[k] for k in keep], cameras, seam_scale / work_scale, config)
        with timer("compensate"):
            compensator = compensator_for(low, config)
        with timer("seams"):
            seams = find_seams(low, config)
        with timer("blend"):
            panorama, mask = compose(
                loaded, keep, cameras, compose_scale, gain_maps(compensator), seams, config
            )
        if config.crop:
            with timer("crop"):
                x, y, w, h = crop_rectangle(mask)
                panorama = np.ascontiguousarray(panorama[y : y + h, x : x + w])
        report = StitchReport(
            status="ok" if not dropped else "partial",
            mode=config.mode,
            warper=config.surface,
            images_used=tuple(kept),
            images_dropped=tuple(dropped),
            pairs=tuple(
                PairInfo((names[f.i], names[f.j]), f.matches, f.inliers, round(f.confidence, 4)) for f in fits
            ),
            reprojection_error_px=round(error, 4),
            entropy_coverage={n: round(c, 4) for n, c in zip(names, coverage, strict=True)},
            size=(int(panorama.shape[0]), int(panorama.shape[1])),
            timings_s=timer.total(),
        )
        if observer.enabled:
            crop = (x, y) if config.crop else (0, 0)
            log_stitch(observer, report, panorama, cameras, sizes, (work_scale, compose_scale), crop, config)
        return panorama, report


def stitch(
    images: Sequence[ImageInput], config: StitchConfig | None = None, **kwargs: object
) -> tuple[np.ndarray, StitchReport]:
    """Shorthand for ``Stitcher(config).stitch(images, **kwargs)``."""
    return Stitcher(config).stitch(images, **kwargs)  # type: ignore[arg-type]

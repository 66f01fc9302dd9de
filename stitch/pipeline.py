"""The stitcher as a straight list of stages, each a small function.

:meth:`Stitcher.stitch` reads as the pipeline: load -> work scale -> AHFD features ->
pairwise matching and robust fits -> match graph (largest component) -> camera
estimation -> bundle adjustment -> wave correction -> warp -> exposure compensation
-> seams -> multi-band blending -> optional crop. Camera estimation, adjustment,
warping, compensation, seams and blending are OpenCV's ``cv2.detail`` classes, fed
with AHFD features (``cv2.detail.ImageFeatures``) and AHFD matches
(``cv2.detail.MatchesInfo``), the same call sequence as OpenCV's ``Stitcher``.

Conventions: (x, y) float32 pixels; pairwise motion ``x_j ~ H x_i``. For the
homography model the points are centred on the image centre before the fit, as
OpenCV's ``BestOf2NearestMatcher`` does, since ``HomographyBasedEstimator``
reads focal lengths from centred homographies.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import ahfd
from ahfd.errors import InvalidImageError
from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.types import Features

from .config import StitchConfig
from .errors import StitchError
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
class Loaded:
    """The input images, as 8-bit BGR, with names and optional feature masks."""

    names: tuple[str, ...]
    images: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray | None, ...]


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


class Timer:
    """Seconds spent per stage."""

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
        return {
            **{k: round(v, 4) for k, v in self.seconds.items()},
            "total": round(time.perf_counter() - self._start, 4),
        }


# --------------------------------------------------------------------------------------
# Stage 1: load.
# --------------------------------------------------------------------------------------


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """8-bit BGR view of a grey, BGR or BGRA image of depth 8, 16 or float in [0, 1]."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        image = np.clip(np.rint(np.asarray(image, np.float64) * 255.0), 0, 255).astype(np.uint8)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(image)


def load(
    images: Sequence[ImageInput], masks: Sequence[ImageInput | None] | None, names: Sequence[str] | None
) -> Loaded:
    """Read paths (or take arrays) and check there are at least two usable images.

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
    pixels: list[np.ndarray] = []
    for name, x in zip(names, images, strict=True):
        try:
            img = ahfd.read_image(x) if isinstance(x, (str, Path)) else np.asarray(x)
        except InvalidImageError as exc:
            raise StitchError(f"cannot stitch: {exc}; or leave {name} out") from None
        if img.ndim not in (2, 3) or img.shape[0] < 16 or img.shape[1] < 16:
            raise StitchError(
                f"{name}: shape {img.shape} is not an image of at least 16 x 16 px; leave it out"
            )
        pixels.append(to_bgr8(img))
    mask_list: list[np.ndarray | None] = []
    for name, img, m in zip(names, pixels, masks or [None] * len(pixels), strict=True):
        if m is None:
            mask_list.append(None)
            continue
        mask = ahfd.read_image(m) if isinstance(m, (str, Path)) else np.asarray(m)
        mask = mask if mask.ndim == 2 else mask[..., 0]
        if mask.shape != img.shape[:2]:
            raise StitchError(
                f"{name}: mask is {mask.shape[1]} x {mask.shape[0]} px, "
                f"image {img.shape[1]} x {img.shape[0]}; give a mask of the image's size"
            )
        mask_list.append(np.where(mask > 0, 255, 0).astype(np.uint8))
    return Loaded(names, tuple(pixels), tuple(mask_list))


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


def work_images(loaded: Loaded, scale: float) -> tuple[list[np.ndarray], list[np.ndarray | None]]:
    """Images and masks at the registration resolution."""
    imgs = [resize(im, scale) for im in loaded.images]
    masks = [None if m is None else resize(m, scale, cv2.INTER_NEAREST) for m in loaded.masks]
    return imgs, masks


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
    """AHFD features of each work image (two at a time unless a recording is open)."""
    return _map(
        lambda job: ahfd.extract(
            job[0], config.features, job[1], observer=observer.scoped(f"detect/{job[2]}")
        ),
        list(zip(images, masks, names, strict=True)),
        parallel=not observer.enabled,
    )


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


def project(
    warper: cv2.PyRotationWarper, image: np.ndarray, kmat: np.ndarray, rot: np.ndarray
) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
    """Warp an image and its full mask with one set of maps.

    ``PyRotationWarper.warp`` builds the projection maps on every call; building
    them once for the image and its mask halves the warping time (same pixels).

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
    roi, xmap, ymap = warper.buildMaps((w, h), kmat, rot)
    warped = cv2.remap(image, xmap, ymap, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    mask = cv2.remap(
        np.full((h, w), 255, np.uint8), xmap, ymap, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
    )
    return (int(roi[0]), int(roi[1])), warped, mask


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
        "voronoi": cv2.detail.VoronoiSeamFinder,
    }[config.seam_finder]()
    images = [im.astype(np.float32) for im in low.images]
    masks = finder.find(images, low.corners, [cv2.UMat(m) for m in low.masks])
    return [m.get() if isinstance(m, cv2.UMat) else np.asarray(m) for m in masks]


def compose(
    loaded: Loaded,
    keep: Sequence[int],
    cameras: Sequence[cv2.detail.CameraParams],
    work_scale: float,
    compose_scale: float,
    compensator: cv2.detail.ExposureCompensator,
    seams: Sequence[np.ndarray],
    config: StitchConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Warp the full-resolution images, apply gains and seams, and blend multi-band.

    Returns
    -------
    panorama : (H, W, 3) uint8
    mask : (H, W) uint8
        255 where the panorama has pixels.
    """
    aspect = compose_scale / work_scale
    warper = cv2.PyRotationWarper(config.surface, warp_scale(cameras) * aspect)
    corners, sizes, feeds = [], [], []
    for n, (k, cam) in enumerate(zip(keep, cameras, strict=True)):
        img = resize(loaded.images[k], compose_scale, cv2.INTER_LINEAR_EXACT)
        corner, warped, mask = project(warper, img, scaled_k(cam, aspect), cam.R)
        warped = compensator.apply(n, corner, warped, mask)
        warped = warped.get() if isinstance(warped, cv2.UMat) else warped
        seam = cv2.resize(
            cv2.dilate(seams[n], None), (mask.shape[1], mask.shape[0]), interpolation=cv2.INTER_LINEAR
        )
        mask = cv2.bitwise_and(seam, mask)
        corners.append(corner)
        sizes.append((warped.shape[1], warped.shape[0]))
        feeds.append((warped, mask))
    roi = cv2.detail.resultRoi(corners=corners, sizes=sizes)
    width = math.sqrt(roi[2] * roi[3]) * config.blend_strength / 100.0
    if width < 1:
        blender = cv2.detail.Blender_createDefault(cv2.detail.Blender_NO)
        feed_type = np.int16  # the plain blender takes int16 only
    else:
        blender = cv2.detail.MultiBandBlender()
        blender.setNumBands(max(1, int(math.log2(width)) - 1))
        feed_type = np.uint8  # converted inside, same result as int16 without the copy
    blender.prepare(roi)
    for (warped, mask), corner in zip(feeds, corners, strict=True):
        blender.feed(warped.astype(feed_type, copy=False), mask, corner)
    result, result_mask = blender.blend(None, None)
    panorama = cv2.add(result, 0, dtype=cv2.CV_8U)  # saturating int16 -> uint8, like np.clip
    panorama[result_mask == 0] = 0
    return panorama, result_mask


def crop_rectangle(mask: np.ndarray) -> tuple[int, int, int, int]:
    """A large axis-aligned rectangle ``(x, y, w, h)`` inside the non-zero part of ``mask``.

    Greedy: repeatedly removes the border row or column with the largest share of empty
    pixels, on a copy of the mask at most 800 px a side.
    """
    scale = min(1.0, 800.0 / max(mask.shape))
    small = (
        cv2.resize(mask, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) >= 255
        if scale < 1
        else mask > 0
    )
    ys, xs = np.nonzero(small)
    if ys.size == 0:
        return 0, 0, mask.shape[1], mask.shape[0]
    t, b, left, r = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
    while b - t > 1 and r - left > 1:
        box = ~small[t:b, left:r]
        empty = [box[0].mean(), box[-1].mean(), box[:, 0].mean(), box[:, -1].mean()]
        side = int(np.argmax(empty))
        if empty[side] == 0:
            break
        if side == 0:
            t += 1
        elif side == 1:
            b -= 1
        elif side == 2:
            left += 1
        else:
            r -= 1
    inv = 1.0 / scale
    x0, y0 = math.ceil(left * inv), math.ceil(t * inv)
    x1, y1 = min(mask.shape[1], math.floor(r * inv)), min(mask.shape[0], math.floor(b * inv))
    return x0, y0, max(1, x1 - x0), max(1, y1 - y0)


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
            At least two overlapping images: grey, BGR or BGRA, 8 or 16 bit.
        masks : sequence of (ndarray or path or None), optional
            Per image, non-zero where features may be found.
        names : sequence of str, optional
            Names for messages and the report (file names by default).
        observer : Observer, optional
            Receives ``detect/<name>`` per image and ``stitch/panorama``.
        progress : callable, optional
            Called with each stage's name as it starts.

        Returns
        -------
        panorama : (H, W, 3) uint8
            BGR, black outside the images.
        report : StitchReport

        Raises
        ------
        StitchError
            Naming the images, for inputs that cannot be stitched.
        """
        config = self.config
        timer = Timer(progress)
        with timer("load"):
            loaded = load(images, masks, names)
        names = loaded.names
        with timer("resize"):
            work_scale = scale_for(loaded.images[0].shape, config.work_megapix)
            seam_scale = scale_for(loaded.images[0].shape, config.seam_megapix)
            compose_scale = scale_for(loaded.images[0].shape, config.compose_megapix)
            work, work_masks = work_images(loaded, work_scale)
        with timer("features"):
            features = find_features(work, work_masks, names, config, observer)
        with timer("match"):
            fits = match_pairs(features, config)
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
            sizes = [loaded.images[k].shape[:2] for k in keep]
            check_canvas(
                cameras,
                [(round(h * compose_scale), round(w * compose_scale)) for h, w in sizes],
                kept,
                compose_scale / work_scale,
                config,
            )
            low = warp_images(
                [resize(loaded.images[k], seam_scale) for k in keep], cameras, seam_scale / work_scale, config
            )
        with timer("compensate"):
            compensator = compensator_for(low, config)
        with timer("seams"):
            seams = find_seams(low, config)
        with timer("blend"):
            panorama, mask = compose(
                loaded, keep, cameras, work_scale, compose_scale, compensator, seams, config
            )
        if config.crop:
            with timer("crop"):
                x, y, w, h = crop_rectangle(mask)
                panorama = np.ascontiguousarray(panorama[y : y + h, x : x + w])
        if observer.enabled:
            observer.image("stitch/panorama", panorama)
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
            size=(int(panorama.shape[0]), int(panorama.shape[1])),
            timings_s=timer.total(),
        )
        return panorama, report


def stitch(
    images: Sequence[ImageInput], config: StitchConfig | None = None, **kwargs: object
) -> tuple[np.ndarray, StitchReport]:
    """Shorthand for ``Stitcher(config).stitch(images, **kwargs)``."""
    return Stitcher(config).stitch(images, **kwargs)  # type: ignore[arg-type]

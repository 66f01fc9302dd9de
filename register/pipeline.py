"""Registration of a moving image onto a fixed one: :func:`register`, one stage per function.

Stages: prepare (grey levels at matching resolution, content masks) -> features
(AHFD on each representation, ratio-test matches) -> hypotheses (a robust fit per
representation, phase correlation, mask moments) -> guided refinement of each
hypothesis (matches searched near where it puts them, pooled over representations)
-> choice of the hypothesis that the most independent matches agree with -> model
choice (GRIC) -> optional ECC refinement -> evaluation (NCC and MI before and after,
status). ``docs/register.md`` gives the reasons and the measured numbers.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

import ahfd
from ahfd.image import validate_mask
from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.parallel import pmap
from ahfd.types import Features, Matches
from infra.timing import Timer

from .config import RegisterConfig
from .errors import RegisterError
from .intensity import refine_mi
from .local import (
    LocalFit,
    best_smoothing,
    consistent,
    cross_validate,
    grid_step,
    local_wins,
    remap_maps,
    warp_from,
)
from .metrics import overlap, resize_matrix, transform_points, tre_mapped
from .models import fit_lsq, fit_robust, residuals, select_model, select_model_gric
from .represent import BY_MODALITY, REPRESENTATIONS, content_mask, luminance
from .types import Overlap, Registration

__all__ = ["register"]

#: A mutual-information result must raise MI by this factor over the identity.
MI_GAIN = 1.1
#: Below this mutual information (nats) the overlap carries no shared structure.
MI_FLOOR = 0.02
#: Share of the feature result's overlap that a mutual-information result must keep to replace it.
MI_KEEP_OVERLAP = 0.9
#: Most starting points of the mutual-information search.
MI_STARTS = 6
#: Hypotheses whose inliers reach this many, from the grey levels alone, end an ``auto`` search early.
_STRONG_SAME = 3


@dataclass(frozen=True)
class Prepared:
    """One image at matching resolution.

    Attributes
    ----------
    gray : (h, w) uint8
    mask : (h, w) uint8
        Content (255) where the image may be matched: the user's mask and the automatic one.
    scale : float
        Matching resolution over full resolution.
    size : (int, int)
        Full-resolution (height, width).
    """

    gray: np.ndarray
    mask: np.ndarray
    scale: float
    size: tuple[int, int]


@dataclass(eq=False)
class View:
    """Features of both images in one representation and their ratio-test matches."""

    name: str
    fixed: Features
    moving: Features
    matches: Matches

    @functools.cached_property
    def fixed_tree(self) -> cKDTree:
        """Search tree of the fixed keypoints, built once for every guided round."""
        return cKDTree(self.fixed.xy)

    def putative(self) -> tuple[np.ndarray, np.ndarray]:
        """(src moving, dst fixed) points of the ratio-test matches."""
        return self.moving.xy[self.matches.query], self.fixed.xy[self.matches.train]


@dataclass(frozen=True, eq=False)
class Candidate:
    """A refined hypothesis: its transform, its correspondences and how much agrees with it."""

    name: str
    matrix: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    inliers: np.ndarray
    agreeing: int

    @property
    def score(self) -> tuple[int, int]:
        return self.agreeing, int(np.count_nonzero(self.inliers))


def prepare(image: np.ndarray, mask: np.ndarray | None, config: RegisterConfig, name: str) -> Prepared:
    """Grey levels (luminance or ``config.channel``) at matching resolution and the content mask."""
    if config.channel is not None and image.ndim == 3 and config.channel >= image.shape[2]:
        raise RegisterError(
            f"{name}: channel={config.channel} but the image has {image.shape[2]} channels; "
            f"choose 0-{image.shape[2] - 1} or leave the channel unset for luminance"
        )
    gray = luminance(image, config.channel, name)
    size = gray.shape[:2]
    user = validate_mask(mask, size, f"{name} mask")
    if user is not None and not np.any(user):
        raise RegisterError(
            f"{name} mask covers nothing; give a mask that is non-zero where the image may be matched"
        )
    scale = min(1.0, math.sqrt(config.match_megapix * 1e6 / (size[0] * size[1])))
    if scale < 1.0:
        gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    auto = content_mask(gray)
    if user is not None:
        user = cv2.resize(user.astype(np.uint8), gray.shape[::-1], interpolation=cv2.INTER_NEAREST)
        auto = np.where(user > 0, auto, 0).astype(np.uint8)
    return Prepared(gray, auto, scale, size)


def find_views(fixed: Prepared, moving: Prepared, names: Sequence[str], config: RegisterConfig) -> list[View]:
    """AHFD features and ratio-test matches in each named representation (:data:`REPRESENTATIONS`)."""
    views = []
    for name in names:
        a, b = REPRESENTATIONS[name](fixed.gray, moving.gray, fixed.mask, moving.mask)
        ff = ahfd.extract(a, config.features, fixed.mask)
        fm = ahfd.extract(b, config.features, moving.mask)
        views.append(View(name, ff, fm, ahfd.match(fm, ff, config.match)))
    return views


def phase_hypothesis(view_fixed: np.ndarray, view_moving: np.ndarray) -> np.ndarray:
    """A translation from phase correlation of two images (padded to a common size)."""
    h, w = max(view_fixed.shape[0], view_moving.shape[0]), max(view_fixed.shape[1], view_moving.shape[1])
    a = np.zeros((h, w), np.float32)
    b = np.zeros((h, w), np.float32)
    a[: view_fixed.shape[0], : view_fixed.shape[1]] = cv2.GaussianBlur(
        view_fixed.astype(np.float32), (0, 0), 2.0
    )
    b[: view_moving.shape[0], : view_moving.shape[1]] = cv2.GaussianBlur(
        view_moving.astype(np.float32), (0, 0), 2.0
    )
    (dx, dy), _ = cv2.phaseCorrelate(b, a, cv2.createHanningWindow((w, h), cv2.CV_32F))
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def moment_hypotheses(fixed_mask: np.ndarray, moving_mask: np.ndarray) -> list[np.ndarray]:
    """Similarity transforms that align the content masks' centroids, principal axes and areas.

    Empty when either mask covers the whole image (no shape to align). The principal
    axis has a 180 degree ambiguity, so two transforms are returned.
    """
    if fixed_mask.all() or moving_mask.all():
        return []
    mf, mm = cv2.moments(fixed_mask, True), cv2.moments(moving_mask, True)
    if mf["m00"] < 10 or mm["m00"] < 10:
        return []

    def axis(m: dict[str, float]) -> float:
        return 0.5 * math.atan2(2 * m["mu11"], m["mu20"] - m["mu02"])

    cf = np.array([mf["m10"] / mf["m00"], mf["m01"] / mf["m00"]])
    cm = np.array([mm["m10"] / mm["m00"], mm["m01"] / mm["m00"]])
    s = math.sqrt(mf["m00"] / mm["m00"])
    out = []
    for flip in (0.0, math.pi):
        t = axis(mf) - axis(mm) + flip
        r = s * np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        m = np.eye(3)
        m[:2, :2] = r
        m[:2, 2] = cf - r @ cm
        out.append(m)
    return out


def hypotheses(
    views: Sequence[View], fixed: Prepared, moving: Prepared, config: RegisterConfig
) -> list[tuple[str, np.ndarray]]:
    """Initial transforms (moving -> fixed, matching resolution), named by where they came from."""
    out: list[tuple[str, np.ndarray]] = []
    for v in views:
        src, dst = v.putative()
        for model in ("homography", "affine"):
            m, inl = fit_robust(src, dst, model, 2 * config.ransac_threshold)
            if m is not None and np.count_nonzero(inl) >= 4:
                out.append((v.name, m))
    ridge = [v for v in views if v.name == "ridge"]
    if ridge:
        a, b = REPRESENTATIONS["ridge"](fixed.gray, moving.gray, fixed.mask, moving.mask)
        out.append(("phase", phase_hypothesis(a, b)))
    out += [("moments", m) for m in moment_hypotheses(fixed.mask, moving.mask)]
    tol = 0.5 * config.guided_radii[0] if config.guided_radii else config.ransac_threshold
    return distinct(out, moving.gray.shape, tol)


#: Nearest fixed keypoints considered per moving keypoint in guided matching.
GUIDED_CANDIDATES = 32


def _descriptor_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.dtype == np.uint8:
        return np.unpackbits(a ^ b, axis=1).sum(1).astype(np.float32)
    diff = a - b
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


def _best_per(key: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rows with the smallest last column for each value of ``key`` (columns re-ordered alike)."""
    order = np.lexsort((columns[-1], key))
    key = key[order]
    first = np.r_[True, key[1:] != key[:-1]]
    return tuple(c[order][first] for c in columns)


def guided_pairs(view: View, matrix: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Mutually best descriptor matches among keypoints that ``matrix`` brings within ``radius``.

    Returns
    -------
    src, dst : (K, 2) float32
        Moving and fixed points (see :func:`pairs_near`).
    """
    q = transform_points(matrix, view.moving.xy)
    return pairs_near(view.moving, view.fixed, view.fixed_tree, q, radius)


def pairs_near(
    moving: Features, fixed: Features, fixed_tree: cKDTree, predicted: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mutually best descriptor matches among fixed keypoints within ``radius`` of where each
    moving keypoint is predicted to land.

    Each moving keypoint is compared with its :data:`GUIDED_CANDIDATES` nearest fixed
    keypoints inside ``radius`` of ``predicted`` (its position in the fixed image).

    Returns
    -------
    src, dst : (K, 2) float32
        Moving and fixed points; the worst quarter by descriptor distance is dropped.
    """
    fm, ff = moving, fixed
    empty = np.zeros((0, 2), np.float32)
    if len(fm) == 0 or len(ff) == 0 or not np.all(np.isfinite(predicted)):
        return empty, empty
    # Enough slots for four times the mean number of keypoints within the radius.
    h, w = ff.image_size
    expected = 4.0 * len(ff) * math.pi * radius**2 / max(1, h * w)
    k = int(min(GUIDED_CANDIDATES, len(ff), max(8, math.ceil(expected))))
    _, idx = fixed_tree.query(predicted, k=k, distance_upper_bound=radius)
    idx = idx.reshape(len(fm), k)
    im, slot = np.nonzero(idx < len(ff))
    if im.size == 0:
        return empty, empty
    i_f = idx[im, slot]
    dist = _descriptor_distance(fm.descriptors[im], ff.descriptors[i_f])
    # Best per moving keypoint, then best per fixed keypoint: a one-to-one set.
    im, i_f, dist = _best_per(im, im, i_f, dist)
    i_f, im, dist = _best_per(i_f, i_f, im, dist)
    if len(dist) > 20:
        keep = dist < np.percentile(dist, 75)
        im, i_f = im[keep], i_f[keep]
    return fm.xy[im], ff.xy[i_f]


def distinct(
    hyps: Sequence[tuple[str, np.ndarray]], shape: tuple[int, int], tol: float
) -> list[tuple[str, np.ndarray]]:
    """Hypotheses without near-copies: a later one whose image corners all land within ``tol``
    px of an earlier one's is dropped (guided refinement would only repeat the work)."""
    h, w = shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    kept: list[tuple[str, np.ndarray, np.ndarray]] = []
    for name, m in hyps:
        c = transform_points(m, corners)
        if not np.all(np.isfinite(c)):
            continue
        if all(np.max(np.linalg.norm(c - other, axis=1)) > tol for _, _, other in kept):
            kept.append((name, m, c))
    return [(n, m) for n, m, _ in kept]


def agreeing(views: Sequence[View], matrix: np.ndarray, radius: float) -> int:
    """How many ratio-test matches (every representation) ``matrix`` maps within ``radius``."""
    return int(sum(np.count_nonzero(residuals(matrix, *v.putative()) <= radius) for v in views))


def refine(
    views: Sequence[View], name: str, matrix: np.ndarray, model: str, config: RegisterConfig
) -> Candidate | None:
    """Guided matching rounds around ``matrix`` (widest radius first), pooled over ``views``."""
    src = dst = np.zeros((0, 2), np.float32)
    inliers = np.zeros(0, bool)
    cv2.setRNGSeed(config.seed)  # OpenCV's RNG is per thread: seed it where the fits run
    for radius in config.guided_radii:
        pairs = [guided_pairs(v, matrix, radius) for v in views]
        src = np.concatenate([p[0] for p in pairs])
        dst = np.concatenate([p[1] for p in pairs])
        th = min(config.ransac_threshold, radius / 2)
        m, inliers = fit_robust(src, dst, model, th)
        if m is None or np.count_nonzero(inliers) < 4:
            return None
        matrix = m
    if not config.guided_radii:
        src, dst = (np.concatenate(c) for c in zip(*(v.putative() for v in views), strict=True))
        inliers = residuals(matrix, src, dst) <= config.ransac_threshold
    return Candidate(name, matrix, src, dst, inliers, agreeing(views, matrix, 2 * config.ransac_threshold))


def choose(candidates: Sequence[Candidate | None]) -> tuple[Candidate | None, Candidate | None]:
    """The candidate most ratio-test matches agree with (ties: most inliers), and the runner-up."""
    ranked = sorted((c for c in candidates if c is not None), key=lambda c: c.score, reverse=True)
    return (ranked[0] if ranked else None), (ranked[1] if len(ranked) > 1 else None)


#: Representations that keep the image's sharpness (the ridge map is smoothed).
SHARP = ("gray", "inverted")


def prefer_sharp(
    best: Candidate, views: Sequence[View], model: str, config: RegisterConfig
) -> tuple[Candidate, list[View]]:
    """The winner refitted on one sharp representation alone, when it supports it on its own.

    The ridge map finds multi-modal transforms but localises less well (it is smoothed),
    and pooled correspondences are as good as their worst view. When ``confident_inliers``
    of a sharp view's own ratio-test matches (grey levels, or the inverted moving image)
    agree with the winning transform, and guided matching on it gives as many inliers,
    the final fit (and ECC, for grey levels) use that view only.

    Returns
    -------
    best : Candidate
    views : list of View
        The views the final fit may use.
    """
    radius = config.guided_radii[-1] if config.guided_radii else 2 * config.ransac_threshold
    reach = 2 * config.ransac_threshold
    support = {v.name: agreeing([v], best.matrix, reach) for v in views if v.name in SHARP}
    for name in sorted(support, key=support.get, reverse=True):
        if support[name] < config.confident_inliers:
            break
        view = next(v for v in views if v.name == name)
        sharp = refine([view], name, best.matrix, model, config.replace(guided_radii=(radius,)))
        if sharp is not None and np.count_nonzero(sharp.inliers) >= config.confident_inliers:
            return sharp, [view]
    return best, list(views)


def fit_model(
    best: Candidate, views: Sequence[View], config: RegisterConfig
) -> tuple[str, np.ndarray, Candidate]:
    """The final model (``config.model`` or the GRIC choice) fitted to the winner's inliers.

    For ``auto``, a last guided round with the most general model (homography) collects
    the correspondences, inliers and outliers alike, and GRIC (:func:`select_model_gric`)
    chooses among all models on them, so the choice is not biased by the affine working
    model's inliers. BIC on the winner's inliers is the fallback when that round fails.
    """
    src, dst = best.src[best.inliers], best.dst[best.inliers]
    if config.model != "auto":
        m = fit_lsq(src, dst, config.model)
        return config.model, (best.matrix if m is None else m), best
    radius = config.guided_radii[-1] if config.guided_radii else 2 * config.ransac_threshold
    general = refine(views, best.name, best.matrix, "homography", config.replace(guided_radii=(radius,)))
    pool = best if general is None else general
    model, m, inliers = select_model_gric(pool.src, pool.dst, config.ransac_threshold)
    if np.count_nonzero(inliers) < 4:
        model, m = select_model(best.src[best.inliers], best.dst[best.inliers])
        return model, m, best
    return model, m, Candidate(best.name, m, pool.src, pool.dst, inliers, best.agreeing)


#: ECC's motion per model; none for similarity (ECC's affine would add a shear the model forbids).
_ECC_MOTION = {
    "translation": cv2.MOTION_TRANSLATION,
    "rigid": cv2.MOTION_EUCLIDEAN,
    "affine": cv2.MOTION_AFFINE,
    "homography": cv2.MOTION_HOMOGRAPHY,
}


def refine_ecc(fixed: Prepared, moving: np.ndarray, matrix: np.ndarray, model: str) -> np.ndarray | None:
    """ECC (Evangelidis & Psarakis 2008) started from ``matrix``; None if it fails.

    ``moving`` is the moving image in the representation that won (grey levels, or
    inverted: ECC maximises a positive correlation). ECC maps template (fixed)
    coordinates to input (moving) coordinates, the inverse of ``matrix``.
    """
    warp = np.linalg.inv(matrix)
    warp = warp / warp[2, 2]
    motion = _ECC_MOTION[model]
    init = warp.astype(np.float32) if motion == cv2.MOTION_HOMOGRAPHY else warp[:2].astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-5)
    try:
        _, out = cv2.findTransformECC(
            fixed.gray.astype(np.float32),
            moving.astype(np.float32),
            init,
            motion,
            criteria,
            fixed.mask,
            5,
        )
    except cv2.error:
        return None
    w = out.astype(np.float64) if motion == cv2.MOTION_HOMOGRAPHY else np.vstack([out, [0.0, 0.0, 1.0]])
    m = np.linalg.inv(w)
    return m / m[2, 2] if np.all(np.isfinite(m)) else None


def plausible(matrix: np.ndarray, moving_shape: tuple[int, int]) -> bool:
    """Whether the transform keeps the moving image a sensible quadrilateral (no fold, scale 1/8 to 8)."""
    if not np.all(np.isfinite(matrix)):
        return False
    h, w = moving_shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    if np.any((corners @ matrix[2, :2] + matrix[2, 2]) <= 0):
        return False
    q = transform_points(matrix, corners).astype(np.float32)
    if not cv2.isContourConvex(q):
        return False
    ratio = abs(cv2.contourArea(q)) / float((w - 1) * (h - 1))
    return 1 / 64 <= ratio <= 64


def evaluate(
    fixed: Prepared,
    moving: Prepared,
    best: Candidate | None,
    runner_up: Candidate | None,
    matrix: np.ndarray,
    after: Overlap,
    before: Overlap,
    config: RegisterConfig,
) -> tuple[str, tuple[str, ...]]:
    """Status and reasons from the evidence (thresholds in :class:`RegisterConfig`)."""
    if best is None:
        return "failed", ("no hypothesis survived guided matching: the images share too little content",)
    if best.name.startswith("mi:"):
        return _evaluate_mi(moving, best, matrix, after, before)
    n = int(np.count_nonzero(best.inliers))
    if n < config.min_inliers:
        return "failed", (f"{n} inliers, fewer than min_inliers={config.min_inliers}",)
    if not plausible(matrix, moving.gray.shape):
        return "failed", ("the transform folds or scales the moving image beyond 1/8-8x",)
    if after.fraction < 0.02:
        return "failed", (f"the images overlap on {after.fraction:.1%} of the fixed image only",)
    reasons = []
    if n < config.confident_inliers:
        reasons.append(f"{n} inliers, fewer than confident_inliers={config.confident_inliers}")
    if best.agreeing < config.min_inliers:
        reasons.append(f"only {best.agreeing} ratio-test matches agree with the transform")
    if runner_up is not None and runner_up.score[0] >= 0.8 * best.score[0] and best.score[0] > 0:
        shift = np.median(residuals(runner_up.matrix, best.src[best.inliers], best.dst[best.inliers]))
        if shift > 4 * config.ransac_threshold:
            reasons.append(
                f"a different transform ({runner_up.name}) is almost as well supported "
                f"({runner_up.score[0]} vs {best.score[0]} agreeing matches)"
            )
    if after.ncc < before.ncc - 0.05 and after.mi < before.mi:
        reasons.append(
            f"the overlap is less similar after than before (NCC {before.ncc:.3f} -> {after.ncc:.3f})"
        )
    return ("low_confidence" if reasons else "ok"), tuple(reasons)


def _evaluate_mi(
    moving: Prepared, best: Candidate, matrix: np.ndarray, after: Overlap, before: Overlap
) -> tuple[str, tuple[str, ...]]:
    """Status of a transform found by mutual information alone: never ``ok`` (no feature evidence)."""
    if not plausible(matrix, moving.gray.shape):
        return "failed", ("the transform folds or scales the moving image beyond 1/8-8x",)
    if after.fraction < 0.02 or after.mi <= max(before.mi * MI_GAIN, MI_FLOOR):
        return "failed", (
            f"no feature evidence, and mutual information does not rise enough "
            f"({before.mi:.3f} -> {after.mi:.3f}, overlap {after.fraction:.0%})",
        )
    return "low_confidence", (
        f"no feature evidence ({best.agreeing} ratio-test matches agree): the transform rests on "
        f"mutual information alone ({before.mi:.3f} -> {after.mi:.3f})",
    )


def _check_pair(fixed: object, moving: object) -> None:
    for name, im in (("fixed", fixed), ("moving", moving)):
        if not isinstance(im, np.ndarray):
            raise RegisterError(
                f"{name}: expected a numpy array, got {type(im).__name__}; load it with infra.io.read_image"
            )
    if fixed.ndim != moving.ndim and not (
        min(fixed.ndim, moving.ndim) == 2 and max(fixed.ndim, moving.ndim) == 3
    ):
        raise RegisterError(
            f"fixed has {fixed.ndim} dimensions and moving {moving.ndim}; both must be 2-D images "
            "(H, W) or (H, W, C): volumes are not supported"
        )


def refine_local(
    fixed: Prepared,
    moving: Prepared,
    representation: str,
    matrix: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    config: RegisterConfig,
) -> LocalFit:
    """A thin-plate spline on top of ``matrix`` when cross-validation on the inliers asks for one.

    1. Gate (``local="auto"``): K-fold cross-validation of the inliers' residuals under
       ``matrix``; the spline is used only when its held-out median beats the global
       model's by both margins of :class:`~register.config.LocalConfig` (planar scenes keep
       the global model).
    2. Dense re-matching: the inliers cover the scene's texture, not all of it, and a spline
       is wrong far from its data; AHFD is run again on ``representation`` with a larger
       keypoint budget and matched around the current mapping (guided rounds of decreasing
       radius), each round keeping the matches that agree with their neighbours
       (:func:`register.local.consistent`) and refitting the spline.
    3. The final smoothing is chosen by cross-validation on the dense matches.

    Parameters
    ----------
    fixed, moving : Prepared
    representation : str
        Name in :data:`register.represent.REPRESENTATIONS` to re-detect on.
    matrix : (3, 3)
        The global model, moving -> fixed, full resolution.
    src, dst : (N, 2)
        Inlier correspondences (moving, fixed), full resolution.

    Returns
    -------
    LocalFit
    """
    opts = config.local_options
    if len(src) < 5 * opts.folds:
        return LocalFit(None, f"{len(src)} inliers, fewer than {5 * opts.folds} to cross-validate a spline")
    scale = math.hypot(*fixed.size) / 100.0
    cell = 100.0 / opts.cells
    q = transform_points(matrix, src)
    global_px, local_px = cross_validate(q, dst - q, opts.smoothings, opts.folds, scale, cell, config.seed)
    guide = best_smoothing(local_px)
    best_px = local_px[guide]
    if config.local == "auto" and not local_wins(global_px, local_px, opts.gate_relative, opts.gate_absolute):
        reason = (
            f"the global model explains the inliers (held-out {global_px:.2f} px, spline {best_px:.2f} px)"
        )
        return LocalFit(None, reason, global_px, best_px)
    a, b = REPRESENTATIONS[representation](fixed.gray, moving.gray, fixed.mask, moving.mask)
    entropy = dataclasses.replace(
        config.features.entropy,
        keypoints_per_block=opts.keypoints_per_block,
        max_keypoints=opts.max_keypoints,
    )
    dense = dataclasses.replace(config.features, entropy=entropy)
    ff, fm = ahfd.extract(a, dense, fixed.mask), ahfd.extract(b, dense, moving.mask)
    tree = cKDTree(ff.xy) if len(ff) else None
    to_fixed, to_moving = (
        np.linalg.inv(resize_matrix(fixed.scale)),
        np.linalg.inv(resize_matrix(moving.scale)),
    )
    keypoints = transform_points(to_moving, fm.xy)
    mapping: Callable[[np.ndarray], np.ndarray] = functools.partial(transform_points, matrix)
    d_src = d_dst = np.zeros((0, 2))
    for radius in opts.radii if tree is not None else ():
        predicted = transform_points(resize_matrix(fixed.scale), mapping(keypoints))
        s_m, s_f = pairs_near(fm, ff, tree, predicted, radius)
        s_m, s_f = transform_points(to_moving, s_m), transform_points(to_fixed, s_f)
        if len(s_m) < 5 * opts.folds:
            break
        keep = consistent(s_m, s_f - mapping(s_m), opts.neighbours, opts.tolerance / fixed.scale)
        d_src, d_dst = s_m[keep], s_f[keep]
        q = transform_points(matrix, d_src)
        mapping = warp_from(matrix, q, d_dst - q, guide, scale, cell)
    if len(d_src) < 5 * opts.folds:
        return LocalFit(None, f"{len(d_src)} dense matches, too few for a spline", global_px, best_px)
    q = transform_points(matrix, d_src)
    _, dense_px = cross_validate(q, d_dst - q, opts.smoothings, opts.folds, scale, cell, config.seed)
    smoothing = best_smoothing(dense_px)
    warp = warp_from(matrix, q, d_dst - q, smoothing, scale, cell)
    reason = (
        f"held-out residual of the inliers {global_px:.2f} -> {best_px:.2f} px with a spline; "
        f"fitted to {len(d_src)} dense matches"
    )
    return LocalFit(warp, reason, global_px, best_px, len(d_src))


def register(
    fixed: np.ndarray,
    moving: np.ndarray,
    config: RegisterConfig | None = None,
    *,
    fixed_mask: np.ndarray | None = None,
    moving_mask: np.ndarray | None = None,
    points: tuple[np.ndarray, np.ndarray] | None = None,
    observer: Observer = NULL_OBSERVER,
) -> Registration:
    """Align ``moving`` onto ``fixed``.

    Parameters
    ----------
    fixed, moving : ndarray
        Grey, BGR or BGRA; uint8, uint16, float32 or float64; sizes may differ.
    config : RegisterConfig, optional
    fixed_mask, moving_mask : (H, W) array, optional
        Non-zero where the image may be matched.
    points : ((N, 2), (N, 2)), optional
        Corresponding (fixed, moving) points, full-resolution pixels: the result
        then carries their target registration error.
    observer : Observer, optional
        Shown the inputs, the inliers and the warped result (``docs/rerun.md``).

    Returns
    -------
    Registration
        ``matrix`` maps moving to fixed pixels. A ``failed`` status carries the
        identity and the reasons; ``low_confidence`` a transform with its doubts.

    Raises
    ------
    RegisterError, ahfd.InvalidImageError
        For inputs that are not images, masks that cover nothing, a bad channel.
    """
    config = config or RegisterConfig()
    _check_pair(fixed, moving)
    if points is not None:
        points = _check_points(points)
    timer = Timer()
    cv2.setRNGSeed(config.seed)
    with timer("prepare"):
        pf = prepare(fixed, fixed_mask, config, "fixed")
        pm = prepare(moving, moving_mask, config, "moving")
    names = BY_MODALITY[config.modality]
    # ``auto`` refines with the affine model; fit_model then chooses the final one (GRIC).
    working = "affine" if config.model == "auto" else config.model
    with timer("features"):
        views = find_views(pf, pm, names[:1] if config.modality == "auto" else names, config)
    best, runner_up, hyps = search(views, pf, pm, working, config, timer)
    if config.modality == "auto" and not _strong(best, config):
        # The grey levels alone are weak: add the multi-modal representations.
        with timer("features"):
            views += find_views(pf, pm, names[1:], config)
        best, runner_up, hyps = search(views, pf, pm, working, config, timer)
    model, matrix = (config.model if config.model != "auto" else "affine"), np.eye(3)
    if config.modality != "same" and (best is None or best.agreeing < config.min_inliers):
        # Thin feature evidence (stain change, sensors without shared texture): mutual information.
        with timer("intensity"):
            by_mi, mi_runner_up = search_mi(views, pf, pm, hyps, config)
        if best is None or mi_wins(by_mi, best, pf, pm, config):
            best, runner_up = by_mi, mi_runner_up
            model, matrix = "affine", best.matrix
    if best is not None and not best.name.startswith("mi:"):
        with timer("model"):
            best, used = prefer_sharp(best, views, working, config)
            model, matrix, best = fit_model(best, used, config)
    modality = config.modality
    if modality == "auto":
        modality = "same" if best is None or best.name == "gray" else "multi"
    with timer("evaluate"):
        before = overlap(pf.gray, pm.gray, pf.mask, pm.mask, _to_match(np.eye(3), pf, pm))
        after = overlap(pf.gray, pm.gray, pf.mask, pm.mask, matrix)
    if best is not None and model in _ECC_MOTION and _wants_ecc(config, best.name):
        with timer("intensity"):
            # Inverted contrast: ECC on the inverted moving image, judged by |NCC|.
            sign = -1.0 if best.name == "inverted" else 1.0
            m = refine_ecc(pf, 255 - pm.gray if sign < 0 else pm.gray, matrix, model)
            if m is not None:
                inl_src, inl_dst = best.src[best.inliers], best.dst[best.inliers]
                moved = np.median(
                    np.abs(residuals(m, inl_src, inl_dst) - residuals(matrix, inl_src, inl_dst))
                )
                trial = overlap(pf.gray, pm.gray, pf.mask, pm.mask, m)
                if sign * trial.ncc > sign * after.ncc + 1e-3 and moved < 2 * config.ransac_threshold:
                    matrix, after = m, trial
    status, reasons = evaluate(pf, pm, best, runner_up, matrix, after, before, config)
    full = np.linalg.inv(resize_matrix(pf.scale)) @ matrix @ resize_matrix(pm.scale)
    full = full / full[2, 2]
    if status == "failed":
        full = np.eye(3)
    # A failed result carries no correspondences: nothing supports a transform.
    src, dst = (
        (np.zeros((0, 2), np.float32),) * 2
        if best is None or status == "failed"
        else (best.src[best.inliers], best.dst[best.inliers])
    )
    src_full = transform_points(np.linalg.inv(resize_matrix(pm.scale)), src).astype(np.float32)
    dst_full = transform_points(np.linalg.inv(resize_matrix(pf.scale)), dst).astype(np.float32)
    rmse = (
        float(np.sqrt(np.mean(residuals(full, src_full, dst_full) ** 2)))
        if len(src) and status != "failed"
        else float("nan")
    )
    local = None
    # auto: only when the model is chosen too (a model asked for is what the user wants); on: always.
    wants_local = config.local == "on" or (config.local == "auto" and config.model == "auto")
    if status != "failed" and best is not None and not best.name.startswith("mi:") and wants_local:
        with timer("local"):
            representation = best.name if best.name in REPRESENTATIONS else "ridge"
            local = refine_local(pf, pm, representation, full, src_full, dst_full, config)
        if local.warp is not None:  # the similarity after, through the full mapping
            grid_px = grid_step(pf.gray.shape)
            grid = local.warp.inverse_grid(
                pf.gray.shape, grid_px, np.linalg.inv(resize_matrix(pf.scale)), resize_matrix(pm.scale)
            )
            maps = remap_maps(grid, grid_px, (0, pf.gray.shape[0]), (0, pf.gray.shape[1]))
            after = overlap(pf.gray, pm.gray, pf.mask, pm.mask, maps)
    result = Registration(
        matrix=full,
        model=model if status != "failed" else "none",
        status=status,
        reasons=reasons,
        modality=modality,
        hypothesis=best.name if best is not None else "none",
        fixed_size=pf.size,
        moving_size=pm.size,
        scale=pf.scale,
        matches=int(sum(len(v.matches.query) for v in views)),
        inliers=len(src),
        inlier_rmse=rmse,
        before=before,
        after=after if status != "failed" else before,
        fixed_xy=dst_full,
        moving_xy=src_full,
        timings_s=timer.total(),
        local=local,
    )
    if points is not None:
        result = dataclasses.replace(result, tre=tre_mapped(result.map_points(points[1]), points[0], pf.size))
    if observer.enabled:
        from .observe import log_registration

        log_registration(observer, fixed, moving, result)
    return result


def search(
    views: Sequence[View], pf: Prepared, pm: Prepared, working: str, config: RegisterConfig, timer: Timer
) -> tuple[Candidate | None, Candidate | None, list[tuple[str, np.ndarray]]]:
    """Hypotheses from ``views``, each refined by guided matching; the best two and the hypotheses."""
    with timer("hypotheses"):
        hyps = hypotheses(views, pf, pm, config)
    with timer("refine"):
        # Hypotheses are independent: refine them on the shared pool (OpenCV and numpy release the GIL).
        best, runner_up = choose(pmap(lambda h: refine(views, h[0], h[1], working, config), hyps))
    return best, runner_up, hyps


def search_mi(
    views: Sequence[View],
    pf: Prepared,
    pm: Prepared,
    hyps: Sequence[tuple[str, np.ndarray]],
    config: RegisterConfig,
) -> tuple[Candidate, Candidate | None]:
    """Mutual-information refinement (:func:`register.intensity.refine_mi`) from each hypothesis
    and the identity, feature-free ones first; the one with the highest MI wins."""
    order = sorted([*hyps, ("identity", np.eye(3))], key=lambda h: h[0] in ("gray", "ridge", "inverted"))
    starts = distinct(order, pm.gray.shape, 0.5 * config.guided_radii[0] if config.guided_radii else 10.0)
    empty, none = np.zeros((0, 2), np.float32), np.zeros(0, bool)
    found = []
    for name, m in starts[:MI_STARTS]:
        matrix, mi = refine_mi(pf.gray, pm.gray, pf.mask, pm.mask, m)
        found.append(
            (
                mi,
                Candidate(
                    f"mi:{name}",
                    matrix,
                    empty,
                    empty,
                    none,
                    agreeing(views, matrix, 2 * config.ransac_threshold),
                ),
            )
        )
    found.sort(key=lambda c: c[0], reverse=True)
    return found[0][1], (found[1][1] if len(found) > 1 else None)


def mi_wins(
    by_mi: Candidate, by_features: Candidate, pf: Prepared, pm: Prepared, config: RegisterConfig
) -> bool:
    """Whether the mutual-information result replaces a thinly supported feature result.

    Not when both put the moving image in the same place (features localise better),
    nor unless it raises the overlap's MI by :data:`MI_GAIN` over the feature result's
    while keeping :data:`MI_KEEP_OVERLAP` of its overlap.
    """
    h, w = pm.gray.shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    apart = np.max(
        np.linalg.norm(
            transform_points(by_mi.matrix, corners) - transform_points(by_features.matrix, corners), axis=1
        )
    )
    if apart <= (config.guided_radii[0] if config.guided_radii else 4 * config.ransac_threshold):
        return False
    features = overlap(pf.gray, pm.gray, pf.mask, pm.mask, by_features.matrix)
    mi = overlap(pf.gray, pm.gray, pf.mask, pm.mask, by_mi.matrix)
    # MI grows as the overlap shrinks (fewer, less varied samples; Studholme et al. 1999):
    # a candidate that gives up overlap to gain MI is not trusted.
    return mi.mi > MI_GAIN * features.mi and mi.fraction >= MI_KEEP_OVERLAP * features.fraction


def _strong(best: Candidate | None, config: RegisterConfig) -> bool:
    return best is not None and best.agreeing >= _STRONG_SAME * config.confident_inliers


def _wants_ecc(config: RegisterConfig, hypothesis: str) -> bool:
    """ECC needs intensities that correlate: the grey levels, or the inverted moving image."""
    return config.refine == "ecc" or (config.refine == "auto" and hypothesis in SHARP)


def _to_match(matrix: np.ndarray, pf: Prepared, pm: Prepared) -> np.ndarray:
    """A full-resolution transform at matching resolution."""
    return resize_matrix(pf.scale) @ matrix @ np.linalg.inv(resize_matrix(pm.scale))


def _check_points(points: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    pf, pm = (np.asarray(p, np.float64) for p in points)
    if pf.ndim != 2 or pm.ndim != 2 or pf.shape[1] != 2 or pm.shape[1] != 2:
        raise RegisterError(f"points must be two (N, 2) arrays of x, y; got shapes {pf.shape} and {pm.shape}")
    if len(pf) != len(pm):
        raise RegisterError(
            f"{len(pf)} fixed points but {len(pm)} moving points; row i of both files must be the same point"
        )
    if not (np.all(np.isfinite(pf)) and np.all(np.isfinite(pm))):
        raise RegisterError("points contain non-finite values (NaN or inf); remove or fix those rows")
    return pf, pm

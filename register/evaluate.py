"""Evaluation of a registration: the overlap's similarity before and after, the inliers at full
resolution, and the status with its reasons (thresholds in :class:`RegisterConfig`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .config import RegisterConfig
from .geometry import corners, resize_matrix, transform_points
from .intensity import MI_GAIN
from .local import LocalFit
from .metrics import overlap
from .models import residuals
from .prepare import Prepared, to_full, to_match
from .search import Candidate, Method, Origin
from .types import Overlap
from .warp import grid_step, remap_maps

__all__ = [
    "LEFTOVER_SHARE",
    "MIN_COVERAGE",
    "MI_FLOOR",
    "NCC_MARGIN",
    "RIVAL_SHARE",
    "Inliers",
    "Verdict",
    "aligns_better",
    "coverage",
    "evaluate",
    "full_resolution",
    "more_alike",
    "overlaps",
    "plausible",
    "rivals",
    "similarity",
]

#: Below this mutual information (nats) the overlap carries no shared structure.
MI_FLOOR = 0.02
#: Least overlap (share of the fixed image's content) of a transform that is not ``failed``.
MIN_FRACTION = 0.02
#: Least share of the overlap that the inliers' convex hull covers in an ``ok`` result: outside the
#: hull the transform is extrapolated, and an error in its linear part grows with the distance.
MIN_COVERAGE = 0.25
#: Least share of the winner's agreeing matches that makes another candidate a rival
#: (:func:`rivals`): the runner-up must be almost as well supported (which of the two is right
#: is then in doubt); a fit to the matches that the winner leaves (:mod:`register.surfaces`)
#: needs half (a surface of the scene that the transform does not follow, whichever is right).
RIVAL_SHARE, LEFTOVER_SHARE = 0.8, 0.5
#: How much higher (NCC) one alignment's overlap must be than another's to count as more alike
#: (with a higher MI too): the transform against the identity, another candidate against it.
NCC_MARGIN = 0.05


@dataclass(frozen=True, eq=False)
class Inliers:
    """The result's transform and correspondences at full resolution.

    Attributes
    ----------
    matrix : (3, 3) float64
        Moving -> fixed, ``[2, 2] == 1``; the identity when the status is ``failed``.
    moving_xy, fixed_xy : (K, 2) float32
        The inlier correspondences (none when failed).
    rmse : float
        RMS residual of the inliers under ``matrix`` (NaN when there are none).
    """

    matrix: np.ndarray
    moving_xy: np.ndarray
    fixed_xy: np.ndarray
    rmse: float


@dataclass(frozen=True)
class Verdict:
    """The status of a result and why (:func:`evaluate`).

    Attributes
    ----------
    status : str
        ``ok``, ``low_confidence`` or ``failed``.
    reasons : tuple of str
        The doubts (``low_confidence``) or the cause (``failed``); empty when ``ok``.
    rivals : tuple of Candidate
        The other candidates behind the rival doubt (:func:`rivals`), the best supported first;
        empty when there is none.
    """

    status: str
    reasons: tuple[str, ...]
    rivals: tuple[Candidate, ...] = ()

    @property
    def only_rivals(self) -> bool:
        """Whether the rivals are the result's only doubt."""
        return bool(self.rivals) and len(self.reasons) == 1


def similarity(
    fixed: Prepared, moving: Prepared, mapping: np.ndarray | tuple[np.ndarray, np.ndarray]
) -> Overlap:
    """NCC and MI of the overlap (:func:`register.metrics.overlap`) at matching resolution."""
    return overlap(fixed.gray, moving.gray, fixed.mask, moving.mask, mapping)


def overlaps(fixed: Prepared, moving: Prepared, matrix: np.ndarray) -> tuple[Overlap, Overlap]:
    """The similarity before (the identity at full resolution) and after ``matrix`` (matching resolution)."""
    return similarity(fixed, moving, to_match(np.eye(3), fixed, moving)), similarity(fixed, moving, matrix)


def after_local(fixed: Prepared, moving: Prepared, local: LocalFit | None, after: Overlap) -> Overlap:
    """The similarity through the local model when there is one (``after`` otherwise)."""
    if local is None or local.warp is None:
        return after
    step = grid_step(fixed.gray.shape)
    grid = local.warp.inverse_grid(
        fixed.gray.shape, step, np.linalg.inv(resize_matrix(fixed.scale)), resize_matrix(moving.scale)
    )
    maps = remap_maps(grid, step, (0, fixed.gray.shape[0]), (0, fixed.gray.shape[1]))
    return similarity(fixed, moving, maps)


def full_resolution(
    fixed: Prepared, moving: Prepared, best: Candidate | None, matrix: np.ndarray, status: str
) -> Inliers:
    """``matrix`` and ``best``'s inliers at full resolution; a failed result carries none (nothing
    supports a transform) and the identity."""
    failed = status == "failed"
    full = np.eye(3) if failed else to_full(matrix, fixed, moving)
    empty = np.zeros((0, 2), np.float32)
    src, dst = (empty, empty) if best is None or failed else (best.src[best.inliers], best.dst[best.inliers])
    src_full = transform_points(np.linalg.inv(resize_matrix(moving.scale)), src).astype(np.float32)
    dst_full = transform_points(np.linalg.inv(resize_matrix(fixed.scale)), dst).astype(np.float32)
    rmse = (
        float(np.sqrt(np.mean(residuals(full, src_full, dst_full) ** 2)))
        if len(src) and not failed
        else float("nan")
    )
    return Inliers(full, src_full, dst_full, rmse)


def plausible(matrix: np.ndarray, moving_shape: tuple[int, int]) -> bool:
    """Whether the transform keeps the moving image a sensible quadrilateral (no fold, scale 1/8 to 8)."""
    if not np.all(np.isfinite(matrix)):
        return False
    h, w = moving_shape
    box = corners(moving_shape)
    if np.any((box @ matrix[2, :2] + matrix[2, 2]) <= 0):
        return False
    q = transform_points(matrix, box).astype(np.float32)
    if not cv2.isContourConvex(q):
        return False
    ratio = abs(cv2.contourArea(q)) / float((w - 1) * (h - 1))
    return 1 / 64 <= ratio <= 64


def coverage(fixed: Prepared, best: Candidate, after: Overlap) -> float:
    """Share of the overlap (``after.fraction`` of the fixed content) within the convex hull of
    ``best``'s inliers (fixed points, matching resolution), in [0, 1]; 0 with fewer than 3."""
    pts = best.dst[best.inliers]
    area = after.fraction * float(np.count_nonzero(fixed.mask))
    if len(pts) < 3 or area <= 0:
        return 0.0
    hull = float(cv2.contourArea(cv2.convexHull(np.ascontiguousarray(pts, np.float32))))
    return min(1.0, hull / area)


def evaluate(
    fixed: Prepared,
    moving: Prepared,
    best: Candidate | None,
    others: Sequence[Candidate | None],
    matrix: np.ndarray,
    after: Overlap,
    before: Overlap,
    config: RegisterConfig,
    upright: bool = False,
    doubts: tuple[str, ...] = (),
) -> Verdict:
    """Status and reasons from the evidence (thresholds in :class:`RegisterConfig`).

    ``others``: the other candidates (the runner-up, the leftovers' fits); rivals among them
    (:func:`rivals`) raise a doubt. ``upright``: the evidence includes upright descriptors (the
    search's fallback when the rotation-invariant ones found none); such a transform is at best
    ``low_confidence``. ``doubts``: what the model's choice found against the model
    (``register.refine.Estimate``);
    any makes the transform at best ``low_confidence``.
    """
    if best is None:
        return Verdict(
            "failed", ("no hypothesis survived guided matching: the images share too little content",)
        )
    if best.method is Method.MUTUAL_INFORMATION:
        return _evaluate_mi(moving, best, matrix, after, before)
    n = int(np.count_nonzero(best.inliers))
    if n < config.min_inliers:
        return Verdict("failed", (f"{n} inliers, fewer than min_inliers={config.min_inliers}",))
    if not plausible(matrix, moving.gray.shape):
        return Verdict("failed", ("the transform folds or scales the moving image beyond 1/8-8x",))
    if after.fraction < MIN_FRACTION:
        return Verdict("failed", (f"the images overlap on {after.fraction:.1%} of the fixed image only",))
    found = rivals(best, others, config)
    alike = more_alike(fixed, moving, best, others, after, config)
    reasons = _doubts(best, (found, alike), n, after, before, config) + tuple(doubts)
    if upright:
        reasons += (
            "the evidence comes from upright descriptors, tried because the rotation-invariant ones "
            "found too few agreeing matches: it assumes that the images share their orientation",
        )
    cover = coverage(fixed, best, after)
    if cover < MIN_COVERAGE:
        reasons += (
            f"the inliers cover {cover:.0%} of the overlap (fewer than {MIN_COVERAGE:.0%}): "
            "the transform is extrapolated over the rest",
        )
    return Verdict("low_confidence" if reasons else "ok", reasons, found)


def _doubts(
    best: Candidate,
    others: tuple[Sequence[Candidate], tuple[Candidate, Overlap] | None],
    n: int,
    after: Overlap,
    before: Overlap,
    config: RegisterConfig,
) -> tuple[str, ...]:
    """Why a transform with enough inliers is only ``low_confidence`` (empty: ``ok``); ``others``
    are its rivals (:func:`rivals`) and the candidate that aligns the images better
    (:func:`more_alike`), with its overlap."""
    found, alike = others
    reasons = []
    if n < config.confident_inliers:
        reasons.append(f"{n} inliers, fewer than confident_inliers={config.confident_inliers}")
    if best.agreeing < config.min_inliers:
        reasons.append(f"only {best.agreeing} ratio-test matches agree with the transform")
    if found:
        first, more = found[0], (f"; {len(found) - 1} more" if len(found) > 1 else "")
        support = f"{first.score[0]} vs {best.score[0]} agreeing matches{more}"
        if first.start.origin is Origin.LEFTOVERS:
            reasons.append(
                f"the matches this transform leaves fit another one ({first.name}, {support}): "
                "a second surface of the scene that it does not follow"
            )
        else:
            reasons.append(f"a different transform ({first.name}) is almost as well supported ({support})")
    if alike is not None:
        other, overlap_ = alike
        reasons.append(
            f"another transform ({other.name}, {other.score[0]} vs {best.score[0]} agreeing matches) makes "
            f"the overlap more alike (|NCC| {abs(after.ncc):.3f} -> {abs(overlap_.ncc):.3f}): the images may "
            "repeat a pattern, and this transform align the wrong repeat"
        )
    if before.ncc > after.ncc + NCC_MARGIN and before.mi > after.mi:
        reasons.append(
            f"the overlap is less similar after than before (NCC {before.ncc:.3f} -> {after.ncc:.3f})"
        )
    return tuple(reasons)


def rivals(
    best: Candidate, others: Sequence[Candidate | None], config: RegisterConfig
) -> tuple[Candidate, ...]:
    """Those of ``others`` that are different transforms with a rival's support, the best
    supported first: :data:`RIVAL_SHARE` of ``best``'s agreeing matches
    (:data:`LEFTOVER_SHARE` for a fit to the matches it leaves), and moving ``best``'s inliers
    by a median of more than 4 ``ransac_threshold``. None for a ``best`` without inliers (found
    by mutual information): an empty tuple."""
    if best.score[0] <= 0 or not best.inliers.any():
        return ()
    found = []
    for other in sorted((o for o in others if o is not None), key=lambda o: o.score, reverse=True):
        share = LEFTOVER_SHARE if other.start.origin is Origin.LEFTOVERS else RIVAL_SHARE
        if other.score[0] >= share * best.score[0] and _elsewhere(other, best, config):
            found.append(other)
    return tuple(found)


def _elsewhere(other: Candidate, best: Candidate, config: RegisterConfig) -> bool:
    """Whether ``other`` is a different transform: it moves ``best``'s inliers by a median of more
    than 4 ``ransac_threshold``."""
    shift = np.median(residuals(other.matrix, best.src[best.inliers], best.dst[best.inliers]))
    return bool(shift > 4 * config.ransac_threshold)


def aligns_better(a: Overlap, b: Overlap) -> bool:
    """Whether overlap ``a`` (of one transform of a pair) aligns the images better than ``b`` (of
    another): ``|NCC|`` higher by :data:`NCC_MARGIN` (an inverted pair correlates negatively under
    either), MI higher, and an overlap of at least ``MIN_FRACTION`` of the fixed image (a sliver
    correlates by chance)."""
    return a.fraction >= MIN_FRACTION and abs(a.ncc) > abs(b.ncc) + NCC_MARGIN and a.mi > b.mi


def more_alike(
    fixed: Prepared,
    moving: Prepared,
    best: Candidate,
    others: Sequence[Candidate | None],
    after: Overlap,
    config: RegisterConfig,
) -> tuple[Candidate, Overlap] | None:
    """The one of ``others`` (whatever its support) that puts the moving image elsewhere and makes
    the overlap more alike than ``best`` does (``after``; :func:`aligns_better`), and its overlap:
    the most alike (highest ``|NCC|``) of them; None when there is none (and for a ``best`` without
    inliers).

    The images of a repeated pattern with one landmark (tiles, a grid, a fabric) give many matches
    at a transform off by one repeat, where every repeat but the landmark aligns, and few at the
    true one (the landmark's); the matches that transform leaves fit the true one, which aligns
    the landmark too.
    """
    if not best.inliers.any():
        return None
    found = []
    for other in others:
        if other is None or not _elsewhere(other, best, config):
            continue
        overlap_ = similarity(fixed, moving, other.matrix)
        if aligns_better(overlap_, after):
            found.append((other, overlap_))
    return max(found, key=lambda f: abs(f[1].ncc), default=None)


def _evaluate_mi(
    moving: Prepared, best: Candidate, matrix: np.ndarray, after: Overlap, before: Overlap
) -> Verdict:
    """Status of a transform found by mutual information alone: never ``ok`` (no feature evidence)."""
    if not plausible(matrix, moving.gray.shape):
        return Verdict("failed", ("the transform folds or scales the moving image beyond 1/8-8x",))
    if after.fraction < MIN_FRACTION or after.mi <= max(before.mi * MI_GAIN, MI_FLOOR):
        return Verdict(
            "failed",
            (
                f"no feature evidence, and mutual information does not rise enough "
                f"({before.mi:.3f} -> {after.mi:.3f}, overlap {after.fraction:.0%})",
            ),
        )
    return Verdict(
        "low_confidence",
        (
            f"no feature evidence ({best.agreeing} ratio-test matches agree): the transform rests on "
            f"mutual information alone ({before.mi:.3f} -> {after.mi:.3f})",
        ),
    )

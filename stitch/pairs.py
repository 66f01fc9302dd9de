"""Stage 2, pairs: AHFD features, pairwise matching and robust fits, the match graph.

Each work image gets AHFD features (and their entropy coverage); each candidate pair is
matched with :func:`ahfd.match` and its motion ``x_j ~ H x_i`` fitted robustly: a
homography (rotating camera; points centred on the image centre first, as OpenCV's
``BestOf2NearestMatcher`` does, since ``HomographyBasedEstimator`` reads focal lengths
from centred homographies) or a partial affine transform (scans). The match graph keeps
the largest group of images joined by confident pairs.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

import ahfd
from ahfd.config import AHFDConfig, MatchConfig
from ahfd.entropy import entropy_coverage
from ahfd.observe import Observer
from ahfd.types import Features, Matches

from .errors import StitchError
from .threads import map2
from .types import Dropped, PairFit

__all__ = [
    "ESTIMATORS",
    "Fitting",
    "candidate_pairs",
    "coverages",
    "duplicates",
    "find_features",
    "fit_matches",
    "fit_pair",
    "groups",
    "largest_component",
    "match_pairs",
]

#: Robust estimators of the pairwise homography: name -> ``cv2.findHomography`` method.
#: (The partial affine fit of scans always uses RANSAC.)
ESTIMATORS: dict[str, int] = {
    "magsac": cv2.USAC_MAGSAC,
    "ransac": cv2.RANSAC,
}
#: Pairwise confidence: inliers / (CONF_BASE + CONF_SHARE * matches) (Brown and Lowe 2007).
CONF_BASE = 8.0
CONF_SHARE = 0.3
#: Two images are duplicates when the fitted motion moves their corners by less than this
#: share of the image diagonal.
DUPLICATE_SHARE = 0.01
#: Fewest putative matches worth a robust fit.
MIN_FIT_MATCHES = 6


@dataclass(frozen=True)
class Fitting:
    """How pairs are matched and fitted (the stitcher's configuration, as this stage reads it).

    Attributes
    ----------
    matching : MatchConfig
        AHFD matcher configuration.
    model : {"homography", "affine"}
        Pairwise motion (the mode's).
    estimator : str
        Key of :data:`ESTIMATORS`.
    reproj_threshold : float
        Inlier threshold, in work pixels.
    confidence_threshold : float
        Pairs below it do not join images (nor count as duplicates).
    """

    matching: MatchConfig
    model: str
    estimator: str
    reproj_threshold: float
    confidence_threshold: float


def find_features(
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None],
    names: Sequence[str],
    config: AHFDConfig,
    observer: Observer,
) -> list[Features]:
    """AHFD features of each work image, two at a time (observers take calls from any thread)."""
    return map2(
        lambda job: ahfd.extract(job[0], config, job[1], observer=observer.scoped(f"detect/{job[2]}")),
        list(zip(images, masks, names, strict=True)),
    )


def coverages(
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None],
    features: Sequence[Features],
    block: int,
) -> list[float]:
    """Entropy coverage of each work image's AHFD keypoints (:func:`ahfd.entropy.entropy_coverage`).

    The share of the image's block entropy (blocks of ``block`` px, the detector's) held by
    blocks with at least one keypoint; pixels outside a feature mask are zeroed first, so
    that blocks where no feature may be found count for (almost) nothing.
    """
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


def _motion(p: np.ndarray, q: np.ndarray, fitting: Fitting) -> tuple[np.ndarray | None, np.ndarray]:
    """The robust fit ``q ~ H p`` (3 x 3, or None) and its inlier mask."""
    if fitting.model == "homography":
        return cv2.findHomography(
            p, q, ESTIMATORS[fitting.estimator], fitting.reproj_threshold, maxIters=10000, confidence=0.999
        )
    affine, mask = cv2.estimateAffinePartial2D(
        p, q, method=cv2.RANSAC, ransacReprojThreshold=fitting.reproj_threshold, maxIters=10000
    )
    return (None if affine is None else np.vstack([affine, [0.0, 0.0, 1.0]])), mask


def fit_pair(i: int, j: int, fi: Features, fj: Features, fitting: Fitting) -> PairFit:
    """Match two images with AHFD and fit the mode's motion robustly."""
    return fit_matches(i, j, fi, fj, ahfd.match(fi, fj, fitting.matching), fitting)


def fit_matches(i: int, j: int, fi: Features, fj: Features, m: Matches, fitting: Fitting) -> PairFit:
    """Fit the mode's motion robustly to the matches ``m`` from ``fi`` (query) to ``fj`` (train)."""
    empty = np.zeros(0, np.int32)
    if len(m) < MIN_FIT_MATCHES:
        return PairFit(i, j, None, empty, empty, len(m), 0.0)
    if fitting.model == "homography":
        hom, mask = _motion(centred(fi)[m.query], centred(fj)[m.train], fitting)
    else:
        hom, mask = _motion(fi.xy[m.query], fj.xy[m.train], fitting)
    if hom is None or abs(hom[2, 2]) < 1e-12:
        return PairFit(i, j, None, empty, empty, len(m), 0.0)
    hom = hom / hom[2, 2]
    keep = mask.ravel().astype(bool)
    inliers = int(keep.sum())
    confidence = inliers / (CONF_BASE + CONF_SHARE * len(m))
    duplicate = is_duplicate(hom, fi, fj, fitting, confidence)
    return PairFit(i, j, hom, m.query[keep], m.train[keep], len(m), confidence, duplicate)


def is_duplicate(hom: np.ndarray, fi: Features, fj: Features, fitting: Fitting, confidence: float) -> bool:
    """Whether a confident motion hardly moves the image corners (the same view twice)."""
    if fi.image_size != fj.image_size or confidence < fitting.confidence_threshold:
        return False
    h, w = fi.image_size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    if fitting.model == "homography":
        corners = corners - np.array([w * 0.5, h * 0.5], np.float32)
    moved = cv2.perspectiveTransform(corners[None], hom)[0]
    return float(np.linalg.norm(moved - corners, axis=1).mean()) < DUPLICATE_SHARE * math.hypot(w, h)


def match_pairs(features: Sequence[Features], fitting: Fitting, range_width: int | None) -> list[PairFit]:
    """Fit every candidate pair (two at a time: matching and RANSAC release the GIL)."""
    return map2(
        lambda ij: fit_pair(ij[0], ij[1], features[ij[0]], features[ij[1]], fitting),
        candidate_pairs(len(features), range_width),
    )


def groups(
    n: int, fits: Sequence[PairFit], threshold: float, dropped: frozenset[int] = frozenset()
) -> list[list[int]]:
    """Images not ``dropped`` grouped by the confident, non-duplicate pairs joining them
    (union-find), each group in image order, groups in the order of their first image."""
    parent = list(range(n))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for f in fits:
        if f.confidence >= threshold and not f.duplicate and not {f.i, f.j} & dropped:
            parent[root(f.j)] = root(f.i)
    groups: dict[int, list[int]] = {}
    for k in range(n):
        if k not in dropped:
            groups.setdefault(root(k), []).append(k)
    return list(groups.values())


def _no_overlap(
    names: Sequence[str],
    fits: Sequence[PairFit],
    confidence_threshold: float,
    mode: str = "panorama",
    range_width: int | None = None,
) -> str:
    """Why no two images can be stitched: copies of one view, or the best pair's confidence; the
    remedies offered are those not already given (``--mode scans``, every pair matched)."""
    copies = [f for f in fits if f.duplicate and f.confidence >= confidence_threshold]
    if copies:  # every confident pair was a copy: that is all that overlaps
        same = "; ".join(f"{names[f.j]} is the same view as {names[f.i]}" for f in copies)
        return f"nothing to stitch: {same}; give overlapping views of different parts, not copies"
    best = max(fits, key=lambda f: f.confidence, default=None)
    detail = (
        f"; the best pair, {names[best.i]} and {names[best.j]}, has confidence {best.confidence:.2f} "
        f"< {confidence_threshold:g}"
        if best is not None
        else ""
    )
    remedies = ["check they overlap (by 20% or more)"]
    if mode != "scans":
        remedies.append("try --mode scans for flat documents")
    if range_width is not None:
        remedies.append("omit --range-width to match all pairs")
    remedy = remedies[0] if len(remedies) == 1 else f"{', '.join(remedies[:-1])}, or {remedies[-1]}"
    return f"no two of the images {', '.join(names)} overlap enough to stitch{detail}; {remedy}"


def duplicates(fits: Sequence[PairFit]) -> dict[int, int]:
    """Images that repeat an earlier image's view: {later: earlier}; of two duplicates the later
    goes, and an image already going repeats nothing."""
    out: dict[int, int] = {}
    for f in fits:
        if f.duplicate and f.i not in out and f.j not in out:
            out[f.j] = f.i
    return out


def largest_component(
    n: int,
    fits: Sequence[PairFit],
    names: Sequence[str],
    confidence_threshold: float,
    mode: str = "panorama",
    range_width: int | None = None,
    labels: Sequence[str] | None = None,
) -> tuple[list[int], list[Dropped]]:
    """Images of the largest group joined by confident pairs, and the others with reasons.

    Of two duplicates the later is dropped first. ``mode`` and ``range_width`` (the stitch's
    settings) keep the error from suggesting what was already given; ``labels`` name the images
    in it (``names``, which the reasons use, by default).

    Raises
    ------
    StitchError
        When no two images overlap.
    """
    dropped = {
        later: f"duplicate of {names[first]} (the same view); remove one of them"
        for later, first in duplicates(fits).items()
    }
    keep = max(groups(n, fits, confidence_threshold, frozenset(dropped)), key=len)
    if len(keep) < 2:
        raise StitchError(_no_overlap(labels or names, fits, confidence_threshold, mode, range_width))
    kept = ", ".join(names[k] for k in keep)
    for k in range(n):
        if k not in keep and k not in dropped:
            dropped[k] = f"no confident overlap with the panorama ({kept}); check it overlaps one of them"
    return keep, [Dropped(names[k], dropped[k]) for k in sorted(dropped)]

"""Every benchmark metric, once: pure, numpy-vectorised functions (definitions in ``docs/metrics.md``).

Conventions: points are (N, 2) arrays of (x, y) pixels, OpenCV convention;
``H`` maps image-1 pixels to image-2 pixels; shapes are (height, width);
distances are measured in image 2. Nothing here loops over keypoints in
Python: neighbour search uses ``scipy.spatial.cKDTree`` and one-to-one
counting uses ``scipy.sparse.csgraph.maximum_bipartite_matching``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching
from scipy.spatial import cKDTree

from ahfd.entropy import entropy_coverage

__all__ = [
    "PairMetrics",
    "Repeatability",
    "common_area",
    "corner_error",
    "correct_matches",
    "entropy_coverage",
    "f_measure",
    "inside",
    "one_to_one",
    "pair_metrics",
    "project",
    "repeatability",
    "share_within",
    "strongest",
]


def project(xy: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """Points mapped by a homography.

    Parameters
    ----------
    xy : (N, 2) array
    homography : (3, 3) array

    Returns
    -------
    (N, 2) float64
        Points with a non-positive homogeneous coordinate (behind the camera)
        come back as ``inf``.
    """
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    p = xy @ np.asarray(homography, np.float64)[:, :2].T + np.asarray(homography, np.float64)[:, 2]
    w = p[:, 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = p[:, :2] / w
    return np.where(w > 0, out, np.inf)


def inside(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(N,) bool: the point lies in the image, ``0 <= x <= w - 1`` and ``0 <= y <= h - 1``."""
    h, w = shape
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)


def common_area(
    xy1: np.ndarray, xy2: np.ndarray, homography: np.ndarray, shape1: tuple[int, int], shape2: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Which keypoints lie in the area both images show.

    Returns
    -------
    in1 : (N1,) bool
        Keypoint of image 1 whose projection ``H x`` falls inside image 2.
    in2 : (N2,) bool
        Keypoint of image 2 whose back-projection ``H^-1 x`` falls inside image 1.
    """
    return inside(project(xy1, homography), shape2), inside(project(xy2, np.linalg.inv(homography)), shape1)


def one_to_one(p1: np.ndarray, xy2: np.ndarray, px: float) -> tuple[np.ndarray, np.ndarray]:
    """Largest one-to-one pairing of points closer than ``px``.

    Parameters
    ----------
    p1 : (N1, 2)
        Points of image 1 already projected into image 2.
    xy2 : (N2, 2)
    px : float

    Returns
    -------
    i1, i2 : (K,) int64
        Paired indices; every index appears at most once, and K is the
        maximum possible (a maximum bipartite matching of the graph of pairs
        within ``px``).
    """
    p1 = np.asarray(p1, np.float64).reshape(-1, 2)
    xy2 = np.asarray(xy2, np.float64).reshape(-1, 2)
    empty = np.zeros(0, np.int64)
    finite = np.isfinite(p1).all(axis=1)
    if not finite.any() or xy2.shape[0] == 0:
        return empty, empty
    rows = np.nonzero(finite)[0]
    # "ndarray" output keeps pairs at distance 0, which sparse formats would drop.
    pairs = cKDTree(p1[rows]).sparse_distance_matrix(cKDTree(xy2), px, output_type="ndarray")
    if pairs.size == 0:
        return empty, empty
    adjacency = csr_matrix(
        (np.ones(pairs.size, np.int8), (pairs["i"], pairs["j"])), shape=(rows.size, xy2.shape[0])
    )
    match = maximum_bipartite_matching(adjacency, perm_type="column")
    paired = np.nonzero(match >= 0)[0]
    return rows[paired].astype(np.int64), match[paired].astype(np.int64)


def strongest(response: np.ndarray, candidates: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` highest responses among ``candidates`` (bool mask), strongest first.

    Ties keep the detector's order (stable sort).
    """
    idx = np.nonzero(candidates)[0]
    order = np.argsort(-np.asarray(response, np.float64)[idx], kind="stable")
    return idx[order[:k]]


@dataclass(frozen=True)
class Repeatability:
    """One-to-one repeatability of two keypoint sets.

    Attributes
    ----------
    value : float
        ``pairs / min(n1, n2)`` in [0, 1]; 0 when either count is 0.
    n1, n2 : int
        Keypoints of each image in the common area (after the top-k cut).
    pairs : int
        Size of the one-to-one pairing within ``px``.
    i1, i2 : (pairs,) int64
        The paired keypoint indices (into the full keypoint arrays).
    """

    value: float
    n1: int
    n2: int
    pairs: int
    i1: np.ndarray
    i2: np.ndarray


def repeatability(
    xy1: np.ndarray,
    xy2: np.ndarray,
    homography: np.ndarray,
    shape1: tuple[int, int],
    shape2: tuple[int, int],
    px: float = 3.0,
    top: int | None = None,
    response1: np.ndarray | None = None,
    response2: np.ndarray | None = None,
) -> Repeatability:
    """Share of common-area keypoints found again within ``px`` pixels, counted one-to-one.

    Parameters
    ----------
    xy1, xy2 : (N1, 2), (N2, 2)
    homography : (3, 3)
        Ground truth from image 1 to image 2.
    shape1, shape2 : (int, int)
    px : float
        Distance threshold in image-2 pixels.
    top : int, optional
        Keep only the ``top`` strongest common-area keypoints of each image
        (by ``response1`` / ``response2``, required then).
    response1, response2 : (N1,), (N2,), optional

    Returns
    -------
    Repeatability
    """
    xy1 = np.asarray(xy1, np.float64).reshape(-1, 2)
    xy2 = np.asarray(xy2, np.float64).reshape(-1, 2)
    in1, in2 = common_area(xy1, xy2, homography, shape1, shape2)
    if top is None:
        s1, s2 = np.nonzero(in1)[0], np.nonzero(in2)[0]
    else:
        if response1 is None or response2 is None:
            raise ValueError("repeatability(top=k) needs response1 and response2")
        s1, s2 = strongest(response1, in1, top), strongest(response2, in2, top)
    j1, j2 = one_to_one(project(xy1[s1], homography), xy2[s2], px)
    pairs = int(j1.size)
    denominator = min(s1.size, s2.size)
    value = pairs / denominator if denominator else 0.0
    return Repeatability(float(value), int(s1.size), int(s2.size), pairs, s1[j1], s2[j2])


def correct_matches(
    xy1: np.ndarray,
    xy2: np.ndarray,
    query: np.ndarray,
    train: np.ndarray,
    homography: np.ndarray,
    px: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Which matches agree with the ground truth.

    Parameters
    ----------
    xy1, xy2 : (N1, 2), (N2, 2)
    query, train : (M,) int
        Match ``k`` pairs ``xy1[query[k]]`` with ``xy2[train[k]]``.
    homography : (3, 3)
    px : float

    Returns
    -------
    correct : (M,) bool
        ``||H x1 - x2|| <= px``.
    error : (M,) float64
        ``||H x1 - x2||`` in image-2 pixels (``inf`` behind the camera).
    """
    xy1 = np.asarray(xy1, np.float64).reshape(-1, 2)
    xy2 = np.asarray(xy2, np.float64).reshape(-1, 2)
    with np.errstate(invalid="ignore"):
        error = np.linalg.norm(project(xy1[query], homography) - xy2[train], axis=1)
    error = np.where(np.isfinite(error), error, np.inf)
    return error <= px, error


def f_measure(precision: float, recall: float) -> float:
    """F1 = 2PR / (P + R); 0 when P + R = 0."""
    total = precision + recall
    return float(2.0 * precision * recall / total) if total > 0 else 0.0


def corner_error(h_est: np.ndarray | None, h_true: np.ndarray, shape: tuple[int, int]) -> float:
    """Mean distance between the 4 image-1 corners mapped by ``h_est`` and by ``h_true``.

    Corners are (0, 0), (w-1, 0), (w-1, h-1), (0, h-1) of image 1
    (``shape``); ``inf`` when no homography was estimated.
    """
    if h_est is None:
        return float("inf")
    h, w = shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(project(corners, h_est) - project(corners, h_true), axis=1)
    mean = float(d.mean())
    return mean if np.isfinite(mean) else float("inf")


def share_within(errors: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Share of ``errors`` at most each threshold: (T,) float64 (0 for no errors)."""
    errors = np.sort(np.asarray(errors, np.float64).ravel())
    thresholds = np.asarray(thresholds, np.float64)
    if errors.size == 0:
        return np.zeros(thresholds.shape)
    return np.searchsorted(errors, thresholds, side="right") / errors.size


@dataclass(frozen=True)
class PairMetrics:
    """Quality metrics of one method on one pair (definitions in ``docs/metrics.md``).

    Attributes
    ----------
    keypoints1, keypoints2 : int
    matches : int
        Ratio-test matches.
    correct : int
        Matches within ``px`` of the ground truth.
    correspondences : int
        Ground-truth correspondences: one-to-one repeatable pairs (all keypoints).
    recalled : int
        Correct matches that are one-to-one and lie in the common area
        (at most ``correspondences``).
    repeatability, repeatability_top : float
        All keypoints / the ``top`` strongest of each image.
    accuracy, false_match_rate, recall, fmk : float
    entropy_coverage : float
        Mean of the two images' entropy coverage.
    localisation_error : float
        Mean error of the correct matches (px); NaN without correct matches.
    inliers : int
        RANSAC inliers.
    corner_error : float
        Corner error of the RANSAC homography (px); ``inf`` when none.
    """

    keypoints1: int
    keypoints2: int
    matches: int
    correct: int
    correspondences: int
    recalled: int
    repeatability: float
    repeatability_top: float
    accuracy: float
    false_match_rate: float
    recall: float
    fmk: float
    entropy_coverage: float
    localisation_error: float
    inliers: int
    corner_error: float


def pair_metrics(
    xy1: np.ndarray,
    xy2: np.ndarray,
    response1: np.ndarray,
    response2: np.ndarray,
    query: np.ndarray,
    train: np.ndarray,
    h_true: np.ndarray,
    h_est: np.ndarray | None,
    inliers: int,
    gray1: np.ndarray,
    gray2: np.ndarray,
    px: float = 3.0,
    top: int = 1000,
    block_size: int = 32,
) -> PairMetrics:
    """All metrics of one method on one pair.

    Parameters
    ----------
    xy1, xy2 : (N1, 2), (N2, 2)
        Keypoints (those that got a descriptor).
    response1, response2 : (N1,), (N2,)
        Detector responses, for the ``top`` strongest.
    query, train : (M,) int
        Ratio-test matches.
    h_true : (3, 3)
    h_est : (3, 3) or None
        RANSAC estimate.
    inliers : int
    gray1, gray2 : uint8 images
        For the shapes and the entropy coverage.
    px : float
    top : int
    block_size : int

    Returns
    -------
    PairMetrics
    """
    shape1, shape2 = gray1.shape[:2], gray2.shape[:2]
    rep = repeatability(xy1, xy2, h_true, shape1, shape2, px)
    rep_top = repeatability(xy1, xy2, h_true, shape1, shape2, px, top, response1, response2)
    correct, error = correct_matches(xy1, xy2, query, train, h_true, px)
    n_matches, n_correct = int(query.size), int(np.count_nonzero(correct))
    in1, in2 = common_area(xy1, xy2, h_true, shape1, shape2)
    usable = correct & in1[query] & in2[train]
    recalled = int(np.unique(train[usable]).size)  # queries are distinct: distinct trains make it 1:1
    accuracy = n_correct / n_matches if n_matches else 0.0
    recall = recalled / rep.pairs if rep.pairs else 0.0
    return PairMetrics(
        keypoints1=len(xy1),
        keypoints2=len(xy2),
        matches=n_matches,
        correct=n_correct,
        correspondences=rep.pairs,
        recalled=recalled,
        repeatability=rep.value,
        repeatability_top=rep_top.value,
        accuracy=float(accuracy),
        false_match_rate=float((n_matches - n_correct) / n_matches) if n_matches else 0.0,
        recall=float(recall),
        fmk=f_measure(accuracy, recall),
        entropy_coverage=0.5
        * (entropy_coverage(gray1, xy1, block_size) + entropy_coverage(gray2, xy2, block_size)),
        localisation_error=float(error[correct].mean()) if n_correct else float("nan"),
        inliers=int(inliers),
        corner_error=corner_error(h_est, h_true, shape1),
    )

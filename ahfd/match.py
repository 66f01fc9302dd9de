"""Paper 3.6: nearest-neighbour ratio matching with an adaptive threshold; and the primitives of
guided matching (descriptors compared only with keypoints near a predicted position)."""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from ._kernels.compiled import kernel
from .config import MatchConfig
from .errors import InvalidParameterError
from .parallel import pmap, scratch, threads
from .types import Features, Matches

__all__ = ["adaptive_ratio", "best_of", "knn2", "match", "match_descriptors", "near", "row_distances"]


#: Query rows screened at once (a (rows, train) float32 block: 8 MB for 2048 train rows); the
#: blocks are spread over the pool.
_SCREEN_ROWS = 1024
#: Bound on |screened - exact| squared distance, relative to ``|q|^2 + max |t|^2``: a
#: 64-term float32 dot product errs by at most ``64 u |q| |t|`` (u = 2^-24), and the exact
#: sum by as much again; 1e-4 is several times the sum of those bounds.
_SCREEN_SLACK = 1e-4
#: Squared norms beyond which the product could overflow float32: no screen.
_SCREEN_LARGEST = 1e30
#: Candidate pairs whose distances :func:`best_of` computes at once (2048 x 64 float32: 512 kB).
_BLOCK = 2048


def knn2(query: np.ndarray, train: np.ndarray, norm: int) -> tuple[np.ndarray, np.ndarray]:
    """Two nearest neighbours of every query descriptor (brute force).

    Float descriptors (L2) are screened by one matrix product (:func:`_screen`), and the exact
    distances computed only for the few train rows that can be among the two nearest
    (:func:`ahfd._kernels.match.screened_two_nearest`, summed in a fixed order whatever the CPU).
    Binary descriptors, and float ones whose norms are not finite or too large for the screen's
    bound, go to OpenCV's brute force. Ties go to the lower train index (OpenCV's order).

    Parameters
    ----------
    query : (N, D) float32 or uint8
    train : (M, D), same dtype
    norm : int
        ``cv2.NORM_L2`` or ``cv2.NORM_HAMMING``.

    Returns
    -------
    dist : (N, 2) float32
    idx : (N, 2) int32
        Second column is -1 when ``train`` has a single row.
    """
    n = query.shape[0]
    if n == 0 or train.shape[0] == 0:
        return np.zeros((n, 2), np.float32), np.full((n, 2), -1, np.int32)
    k = min(2, train.shape[0])
    floats = query.dtype == np.float32 and train.dtype == np.float32
    if norm == cv2.NORM_L2 and k == 2 and floats:
        screened = _screened(np.ascontiguousarray(query), np.ascontiguousarray(train))
        if screened is not None:
            return screened
    dtype = cv2.CV_32S if norm == cv2.NORM_HAMMING else cv2.CV_32F
    dist, idx = cv2.batchDistance(query, train, dtype, normType=norm, K=k)
    dist = dist.astype(np.float32)
    if k == 1:
        dist = np.concatenate([dist, np.full((n, 1), np.inf, np.float32)], 1)
        idx = np.concatenate([idx, np.full((n, 1), -1, np.int32)], 1)
    return dist, idx.astype(np.int32)


def _screened(query: np.ndarray, train: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`knn2` of float descriptors through the screen, block by block over the pool; None
    when the screen has no bound (:func:`_screen`)."""
    screen = _screen(query, train)
    if screen is None:
        return None
    rows = max(1, min(_SCREEN_ROWS, -(-len(query) // (2 * threads()))))
    two_nearest = kernel("screened_two_nearest")

    def block(start: int) -> tuple[np.ndarray, np.ndarray]:
        part = slice(start, start + rows)
        values, limit = screen(part)
        return two_nearest(query[part], train, values, limit)

    parts = pmap(block, range(0, len(query), rows))
    return np.concatenate([d for d, _ in parts]), np.concatenate([i for _, i in parts]).astype(np.int32)


def _screen(query: np.ndarray, train: np.ndarray) -> Callable[[slice], tuple[np.ndarray, np.ndarray]] | None:
    """The screen of :func:`knn2`: for a slice of query rows, the screen values (rows, M) float32
    (in a per-thread buffer) and each row's limit (rows,) float32.

    The values are ``|t|^2 - 2 q.t`` (the squared distance less the row's constant ``|q|^2``), by
    one float32 matrix product of ``[q, 1]`` and ``[-2 t, |t|^2]``; a row's limit is its second
    smallest value plus twice the error bound (:data:`_SCREEN_SLACK`). Every train row that is
    among the two nearest in exact arithmetic, ties included, is within the limit. None when a
    norm is not finite, or too large for float32 sums (no bound holds).
    """
    tq = np.einsum("ij,ij->i", query, query)
    tt = np.einsum("ij,ij->i", train, train)
    if not (np.all(np.isfinite(tq)) and np.all(np.isfinite(tt))) or tq.max() + tt.max() > _SCREEN_LARGEST:
        return None
    slack = (2.0 * _SCREEN_SLACK * (tq + tt.max())).astype(np.float32)
    q1 = np.c_[query, np.ones(len(query), np.float32)]
    t1 = np.ascontiguousarray(np.c_[-2.0 * train, tt].T)

    def values(part: slice) -> tuple[np.ndarray, np.ndarray]:
        q = q1[part]
        a = scratch("match.screen", (len(q), t1.shape[1]))
        np.matmul(q, t1, out=a)
        # The second smallest per row: the smallest, hidden, then the smallest of the rest.
        r, first = np.arange(len(a)), np.argmin(a, axis=1)
        low = a[r, first]
        a[r, first] = np.inf
        second = a.min(axis=1)
        a[r, first] = low
        return a, second + slack[part]

    return values


def row_distances(a: np.ndarray, b: np.ndarray, norm: int) -> np.ndarray:
    """Distance of each row of ``a`` to the same row of ``b``, in a features' ``norm``.

    Parameters
    ----------
    a, b : (N, D)
        float32 for ``cv2.NORM_L2`` and ``cv2.NORM_L1``, uint8 for ``cv2.NORM_HAMMING``.
    norm : int

    Returns
    -------
    (N,) float32

    Raises
    ------
    InvalidParameterError
        For another norm.
    """
    if norm == cv2.NORM_HAMMING:
        return np.unpackbits(a ^ b, axis=1).sum(1).astype(np.float32)
    diff = a - b
    if norm == cv2.NORM_L2:
        return np.sqrt(np.einsum("ij,ij->i", diff, diff))
    if norm == cv2.NORM_L1:
        return np.abs(diff).sum(1, dtype=np.float32)
    raise InvalidParameterError(
        f"norm={norm} is not supported here; use cv2.NORM_L2, cv2.NORM_L1 or cv2.NORM_HAMMING"
    )


def near(xy: np.ndarray, queries: np.ndarray, radius: float, k: int) -> np.ndarray:
    """The ``k`` points of ``xy`` nearest to each query, strictly within ``radius`` (guided matching).

    Parameters
    ----------
    xy : (M, 2) float
        Keypoint positions.
    queries : (N, 2) float
        Where each query keypoint is predicted to lie; finite.
    radius : float
        Positive.
    k : int
        Positive.

    Returns
    -------
    (N, k) int64
        Rows of ``xy``, nearest first (ties: the lower row), padded with -1.

    Raises
    ------
    InvalidParameterError
        For a radius or ``k`` that is not positive, or a query that is not finite.
    """
    queries = np.ascontiguousarray(queries, np.float64).reshape(-1, 2)
    if not (math.isfinite(radius) and radius > 0) or k < 1:
        raise InvalidParameterError(f"near: radius={radius}, k={k}; give a positive radius and k >= 1")
    if not np.all(np.isfinite(queries)):
        raise InvalidParameterError("near: a query position is not finite; drop it before the search")
    xy = np.ascontiguousarray(xy, np.float64).reshape(-1, 2)
    return kernel("near_candidates")(xy, queries, float(radius), int(k))


def best_of(
    query: np.ndarray, train: np.ndarray, candidates: np.ndarray, norm: int
) -> tuple[np.ndarray, np.ndarray]:
    """For each query descriptor, the candidate train descriptor at the smallest distance.

    Parameters
    ----------
    query : (N, D) float32 or uint8
    train : (M, D), same dtype
    candidates : (N, K) int
        Rows of ``train`` per query row, -1 after the last (:func:`near`).
    norm : int
        ``cv2.NORM_L2``, ``cv2.NORM_L1`` or ``cv2.NORM_HAMMING``.

    Returns
    -------
    best : (N,) int64
        Row of ``train``; -1 where a query row has no candidate. Ties: the earlier candidate.
    distance : (N,) float32
        Its distance (inf where there is none).
    """
    candidates = np.ascontiguousarray(candidates, np.int64)
    if norm == cv2.NORM_L2 and query.dtype == np.float32 and train.dtype == np.float32:
        return kernel("best_candidate")(np.ascontiguousarray(query), np.ascontiguousarray(train), candidates)
    found = candidates >= 0
    rows, slots = np.nonzero(found)
    table = np.full(candidates.shape, np.inf, np.float32)
    for s in range(0, len(rows), _BLOCK):  # gathered blocks stay in cache
        r, c = rows[s : s + _BLOCK], slots[s : s + _BLOCK]
        table[r, c] = row_distances(query[r], train[candidates[r, c]], norm)
    slot = np.argmin(table, axis=1)
    best = np.where(found.any(axis=1), np.take_along_axis(candidates, slot[:, None], 1)[:, 0], -1)
    return best.astype(np.int64), np.take_along_axis(table, slot[:, None], 1)[:, 0]


def adaptive_ratio(ratios: np.ndarray, config: MatchConfig) -> float:
    """tau for this pair (paper 3.7).

    ``config.ratio`` when at least ``min_matches`` ratios pass it; otherwise
    the ``min_matches``-th smallest ratio, so that the most distinctive
    candidates still reach the estimator, capped at ``max_ratio`` beyond which
    ratio-test matches are mostly wrong (Lowe 2004, Fig. 11).
    """
    tau = config.ratio
    if not config.adaptive_ratio or ratios.size == 0:
        return float(tau)
    if np.count_nonzero(ratios < tau) >= config.min_matches:
        return float(tau)
    k = min(config.min_matches, ratios.size) - 1
    wanted = float(np.partition(ratios, k)[k]) + 1e-6 if k >= 0 else tau
    return float(min(max(tau, wanted), config.max_ratio))


def match_descriptors(
    d1: np.ndarray, d2: np.ndarray, norm: int, config: MatchConfig | None = None
) -> Matches:
    """Ratio-test matches from descriptors of image 1 to image 2.

    Parameters
    ----------
    d1 : (N, D), d2 : (M, D)
        float32 for ``NORM_L2``, uint8 for ``NORM_HAMMING``.
    norm : int
    config : MatchConfig, optional

    Returns
    -------
    Matches
    """
    config = config or MatchConfig()
    if d1.ndim != 2 or d2.ndim != 2 or (d1.size and d2.size and d1.shape[1] != d2.shape[1]):
        raise InvalidParameterError(
            f"descriptors of shapes {d1.shape} and {d2.shape} cannot be matched; "
            "both must be (N, D) with the same D (extract both with the same descriptor option)"
        )
    if norm == cv2.NORM_HAMMING:
        if d1.dtype != np.uint8 or d2.dtype != np.uint8:
            raise InvalidParameterError(
                f"Hamming matching needs uint8 descriptors, got {d1.dtype} and {d2.dtype}; "
                "use norm=cv2.NORM_L2 for float descriptors"
            )
    elif d1.dtype.kind != "f" or d2.dtype.kind != "f":
        raise InvalidParameterError(
            f"L2 matching needs float descriptors, got {d1.dtype} and {d2.dtype}; "
            "use norm=cv2.NORM_HAMMING for binary descriptors"
        )
    else:
        d1, d2 = np.ascontiguousarray(d1, np.float32), np.ascontiguousarray(d2, np.float32)
    dist, idx = knn2(d1, d2, norm)
    valid = idx[:, 1] >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dist[:, 1] > 0, dist[:, 0] / dist[:, 1], np.where(dist[:, 0] > 0, np.inf, 1.0))
    ratio = ratio.astype(np.float32)
    tau = adaptive_ratio(ratio[valid], config)
    keep = valid & (ratio < tau)
    if config.mutual and keep.any():
        _, back = knn2(d2, d1, norm)
        q = np.arange(d1.shape[0])
        keep &= back[np.clip(idx[:, 0], 0, None), 0] == q
    q = np.nonzero(keep)[0].astype(np.int32)
    return Matches(q, idx[q, 0].astype(np.int32), dist[q, 0], ratio[q], tau, int(np.count_nonzero(valid)))


def match(f1: Features, f2: Features, config: MatchConfig | None = None) -> Matches:
    """Match two :class:`Features` with the norm they carry (:attr:`Features.norm`).

    Raises
    ------
    InvalidParameterError
        When the two feature sets use different descriptors.
    """
    if f1.norm != f2.norm:
        raise InvalidParameterError(
            f"the two feature sets use different norms ({f1.norm} and {f2.norm}: different descriptors); "
            "extract both with the same descriptor option"
        )
    return match_descriptors(f1.descriptors, f2.descriptors, f1.norm, config)

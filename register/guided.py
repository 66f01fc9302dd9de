"""Guided matching: descriptor matches searched only near where a transform puts each keypoint.

Used by the search (to refine every hypothesis) and by the local refinement (dense
re-matching around the global model).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ahfd.match import row_distances
from ahfd.types import Features

from .geometry import transform_points
from .prepare import View

__all__ = ["GUIDED_CANDIDATES", "guided_pairs", "pairs_near"]

#: Nearest fixed keypoints considered per moving keypoint in guided matching.
GUIDED_CANDIDATES = 32
#: Candidate pairs whose descriptor distances are computed at once (2048 x 64 float32: 512 kB).
_BLOCK = 2048


def _best_per(key: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rows with the smallest last column for each value of ``key`` (columns re-ordered alike)."""
    order = np.lexsort((columns[-1], key))
    key = key[order]
    first = np.r_[True, key[1:] != key[:-1]]
    return tuple(c[order][first] for c in columns)


def _distances(moving: Features, fixed: Features, im: np.ndarray, i_f: np.ndarray) -> np.ndarray:
    """Descriptor distances of the pairs ``(im, i_f)``, a block of rows at a time: the gathered
    descriptors stay in cache (each row's distance is computed as by one call)."""
    out = np.empty(len(im), np.float32)
    for s in range(0, len(im), _BLOCK):
        block = slice(s, s + _BLOCK)
        out[block] = row_distances(moving.descriptors[im[block]], fixed.descriptors[i_f[block]], moving.norm)
    return out


def _best_per_row(
    idx: np.ndarray, found: np.ndarray, rows: np.ndarray, slots: np.ndarray, dist: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The slot of smallest ``dist`` in each row of ``idx`` that has one: (row, idx there, dist).

    ``rows, slots = np.nonzero(found)`` and ``dist`` holds one value per found slot. As
    :func:`_best_per` on the rows (ties: the first slot), without sorting all candidates.
    """
    table = np.full(idx.shape, np.inf, dist.dtype)
    table[rows, slots] = dist
    best = np.argmin(table, axis=1)
    keep = np.flatnonzero(found.any(axis=1))
    best = best[keep]
    return keep, idx[keep, best], table[keep, best]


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
    found = idx < len(ff)
    im, slot = np.nonzero(found)
    if im.size == 0:
        return empty, empty
    dist = _distances(fm, ff, im, idx[im, slot])
    # Best per moving keypoint, then best per fixed keypoint: a one-to-one set.
    im, i_f, dist = _best_per_row(idx, found, im, slot, dist)
    i_f, im, dist = _best_per(i_f, i_f, im, dist)
    if len(dist) > 20:
        keep = dist < np.percentile(dist, 75)
        im, i_f = im[keep], i_f[keep]
    return fm.xy[im], ff.xy[i_f]

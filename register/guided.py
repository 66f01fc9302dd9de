"""Guided matching: descriptor matches searched only near where a transform puts each keypoint.

Used by the search (to refine every hypothesis) and by the local refinement (dense
re-matching around the global model).
"""

from __future__ import annotations

import math

import numpy as np

from ahfd.match import best_of, near
from ahfd.types import Features

from .geometry import transform_points
from .prepare import View

__all__ = ["GUIDED_CANDIDATES", "guided_pairs", "pairs_near"]

#: Nearest fixed keypoints considered per moving keypoint in guided matching.
GUIDED_CANDIDATES = 32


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
    return pairs_near(view.moving, view.fixed, q, radius)


def pairs_near(
    moving: Features, fixed: Features, predicted: np.ndarray, radius: float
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
    i_f, dist = best_of(fm.descriptors, ff.descriptors, near(ff.xy, predicted, radius, k), fm.norm)
    im = np.flatnonzero(i_f >= 0)
    if im.size == 0:
        return empty, empty
    # Best per moving keypoint (above), then best per fixed keypoint: a one-to-one set.
    i_f, im, dist = _best_per(i_f[im], i_f[im], im, dist[im])
    if len(dist) > 20:
        keep = dist < np.percentile(dist, 75)
        im, i_f = im[keep], i_f[keep]
    return fm.xy[im], ff.xy[i_f]

"""Compiled kernels of matching: the two nearest descriptors among screened candidates (see
:func:`ahfd.match.knn2`); and of guided matching, the keypoints near a predicted position and the
best descriptor among them (see :func:`ahfd.match.near` and :func:`ahfd.match.best_of`).

Every L2 distance here is summed in float32 in one fixed order that the CPU can run eight
elements at a time (:func:`_l2_squared`), so the distances do not depend on the CPU's SIMD width.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit

#: Partial sums of a descriptor distance (:func:`_l2_squared`).
_LANES = 8
#: Screen values tested at once in :func:`screened_two_nearest`.
_RUN = 32


@njit(inline="always")
def _l2_squared(a, b, sums):
    """Squared L2 distance of two float32 rows: element t into partial sum t % 8, the eight sums
    pairwise (a length that is not a multiple of 8 adds its last elements to the first sum)."""
    d = a.shape[0]
    whole = d - d % _LANES
    sums[:] = 0.0
    for t0 in range(0, whole, _LANES):
        for lane in range(_LANES):
            e = a[t0 + lane] - b[t0 + lane]
            sums[lane] += e * e
    for t in range(whole, d):
        e = a[t] - b[t]
        sums[0] += e * e
    return ((sums[0] + sums[1]) + (sums[2] + sums[3])) + ((sums[4] + sums[5]) + (sums[6] + sums[7]))


@njit(nogil=True, cache=True)
def screened_two_nearest(query, train, values, limit):
    """The two nearest train rows of each query row among those whose screen value is within
    its limit (:func:`ahfd.match.knn2`, which makes the screen).

    Parameters
    ----------
    query : (N, D) float32
    train : (M, D) float32
    values : (N, M) float32
        Screen values: the squared distance less a per-row constant, approximately.
    limit : (N,) float32
        Train row j is a candidate of query row i when ``values[i, j] <= limit[i]``.

    Returns
    -------
    dist : (N, 2) float32
        L2 distances (:func:`_l2_squared`), nearest first; inf where there is no such row.
    idx : (N, 2) int64
        Train rows, -1 where there is none. Exact ties: the lower train row first.
    """
    n, m = values.shape
    dist = np.full((n, 2), np.inf, np.float32)
    idx = np.full((n, 2), -1, np.int64)
    sums = np.zeros(_LANES, np.float32)
    for i in range(n):
        a = query[i]
        row = values[i]
        cap = limit[i]
        d1, d2 = np.float32(np.inf), np.float32(np.inf)
        j1, j2 = -1, -1
        for j0 in range(0, m, _RUN):
            j9 = min(j0 + _RUN, m)
            # Few rows are candidates: a run of values is looked into only when one is within
            # the limit (a branch-free test the CPU runs many values at a time).
            within = 0
            for j in range(j0, j9):
                within += row[j] <= cap
            if within == 0:
                continue
            for j in range(j0, j9):
                if row[j] > cap:
                    continue
                total = _l2_squared(a, train[j], sums)
                if total < d1:
                    d2, j2 = d1, j1
                    d1, j1 = total, j
                elif total < d2:
                    d2, j2 = total, j
        if j1 >= 0:
            dist[i, 0], idx[i, 0] = np.sqrt(d1), j1
        if j2 >= 0:
            dist[i, 1], idx[i, 1] = np.sqrt(d2), j2
    return dist, idx


@njit(nogil=True, cache=True)
def near_candidates(xy, queries, radius, k):
    """The ``k`` points of ``xy`` nearest to each query, strictly within ``radius``
    (:func:`ahfd.match.near`, which checks the arguments): (N, k) int64, -1 padded.

    Notes
    -----
    The points are binned on a grid of cells at least ``radius`` wide (wider when the
    points are sparse, so that the grid has no more cells than points), and each
    query looks through the cells its disc overlaps.
    """
    n, m = queries.shape[0], xy.shape[0]
    out = np.full((n, k), -1, np.int64)
    if n == 0 or m == 0:
        return out
    x0, y0 = np.min(xy[:, 0]), np.min(xy[:, 1])
    sx, sy = np.max(xy[:, 0]) - x0, np.max(xy[:, 1]) - y0
    cell = max(radius, math.sqrt((sx + 1.0) * (sy + 1.0) / m))
    nx, ny = int(sx / cell) + 1, int(sy / cell) + 1
    reach = math.ceil(radius / cell)
    # Counting sort of the points by cell, row by row (stable: each cell lists its points by
    # index), with their coordinates copied in that order so that a row of cells is one run.
    of = np.empty(m, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for p in range(m):
        c = int((xy[p, 1] - y0) / cell) * nx + int((xy[p, 0] - x0) / cell)
        of[p] = c
        start[c + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(m, np.int64)
    px, py = np.empty(m, np.float64), np.empty(m, np.float64)
    for p in range(m):
        f = fill[of[p]]
        order[f], px[f], py[f] = p, xy[p, 0], xy[p, 1]
        fill[of[p]] += 1
    r2 = radius * radius
    d2 = np.empty(k, np.float64)
    kept = np.empty(k, np.int64)
    for i in range(n):
        qx, qy = queries[i, 0], queries[i, 1]
        if not (x0 - radius < qx < x0 + sx + radius and y0 - radius < qy < y0 + sy + radius):
            continue
        cx, cy = math.floor((qx - x0) / cell), math.floor((qy - y0) / cell)
        count = 0
        for gy in range(max(cy - reach, 0), min(cy + reach, ny - 1) + 1):
            row = gy * nx
            for s in range(start[row + max(cx - reach, 0)], start[row + min(cx + reach, nx - 1) + 1]):
                d = (px[s] - qx) ** 2 + (py[s] - qy) ** 2
                if d >= r2 or (count == k and d >= d2[k - 1]):
                    continue
                # Insert after every kept point nearer (or, at an equal distance, of a lower
                # index: the cells are not visited in index order).
                p = order[s]
                j = min(count, k - 1)
                while j > 0 and (d2[j - 1] > d or (d2[j - 1] == d and kept[j - 1] > p)):
                    d2[j], kept[j] = d2[j - 1], kept[j - 1]
                    j -= 1
                d2[j], kept[j] = d, p
                count = min(count + 1, k)
        out[i, :count] = kept[:count]
    return out


@njit(nogil=True, cache=True)
def best_candidate(query, train, candidates):
    """The candidate of smallest L2 descriptor distance for each query row.

    Parameters
    ----------
    query : (N, D) float32
    train : (M, D) float32
    candidates : (N, K) int64
        Rows of ``train`` per query row, -1 after the last (:func:`near_candidates`).

    Returns
    -------
    best : (N,) int64
        Row of ``train``, -1 where a query has no candidate (ties: the earlier candidate).
    distance : (N,) float32
        Its distance, inf where there is none.

    Notes
    -----
    The squared distance is :func:`_l2_squared`'s.
    """
    n, k = candidates.shape
    best = np.full(n, -1, np.int64)
    distance = np.full(n, np.inf, np.float32)
    sums = np.zeros(_LANES, np.float32)
    for i in range(n):
        least = np.float32(np.inf)
        a = query[i]
        for s in range(k):
            j = candidates[i, s]
            if j < 0:
                break
            total = _l2_squared(a, train[j], sums)
            if total < least:
                least = total
                best[i] = j
        if best[i] >= 0:
            distance[i] = np.sqrt(least)
    return best, distance

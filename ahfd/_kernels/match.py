"""Compiled kernels of guided matching: the keypoints near a predicted position, and the best
descriptor among them (see :func:`ahfd.match.near` and :func:`ahfd.match.best_of`)."""

from __future__ import annotations

import math

import numpy as np

from .jit import njit

#: Partial sums of a descriptor distance in :func:`best_candidate`.
_LANES = 8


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
    The squared distance is summed in float32 in a fixed order that the CPU can run
    eight elements at a time: element t into partial sum t % 8, and the eight sums
    pairwise (a length that is not a multiple of 8 adds its last elements to the
    first sum).
    """
    n, k = candidates.shape
    d = query.shape[1]
    whole = d - d % _LANES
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
            b = train[j]
            sums[:] = 0.0
            for t0 in range(0, whole, _LANES):
                for lane in range(_LANES):
                    e = a[t0 + lane] - b[t0 + lane]
                    sums[lane] += e * e
            for t in range(whole, d):
                e = a[t] - b[t]
                sums[0] += e * e
            total = ((sums[0] + sums[1]) + (sums[2] + sums[3])) + ((sums[4] + sums[5]) + (sums[6] + sums[7]))
            if total < least:
                least = total
                best[i] = j
        if best[i] >= 0:
            distance[i] = np.sqrt(least)
    return best, distance

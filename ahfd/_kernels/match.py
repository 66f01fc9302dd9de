"""Compiled kernels of guided matching: the keypoints near a predicted position, and the best
descriptor among them (see :func:`ahfd.match.near` and :func:`ahfd.match.best_of`)."""

from __future__ import annotations

import math

import numpy as np

from .jit import njit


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
    # Counting sort of the points by cell (stable: each cell lists its points by index).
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
    for p in range(m):
        order[fill[of[p]]] = p
        fill[of[p]] += 1
    r2 = radius * radius
    d2 = np.empty(k, np.float64)
    for i in range(n):
        qx, qy = queries[i, 0], queries[i, 1]
        if not (x0 - radius < qx < x0 + sx + radius and y0 - radius < qy < y0 + sy + radius):
            continue
        cx, cy = math.floor((qx - x0) / cell), math.floor((qy - y0) / cell)
        count = 0
        for gy in range(max(cy - reach, 0), min(cy + reach, ny - 1) + 1):
            for gx in range(max(cx - reach, 0), min(cx + reach, nx - 1) + 1):
                c = gy * nx + gx
                for s in range(start[c], start[c + 1]):
                    p = order[s]
                    d = (xy[p, 0] - qx) ** 2 + (xy[p, 1] - qy) ** 2
                    if d >= r2 or (count == k and d >= d2[k - 1]):
                        continue
                    # Insert after every kept point at most as far (or, at an equal distance,
                    # of a lower index, as the cells are not visited in index order).
                    j = min(count, k - 1)
                    while j > 0 and (d2[j - 1] > d or (d2[j - 1] == d and out[i, j - 1] > p)):
                        d2[j] = d2[j - 1]
                        out[i, j] = out[i, j - 1]
                        j -= 1
                    d2[j] = d
                    out[i, j] = p
                    count = min(count + 1, k)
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
    The squared distance is summed in float32 in a fixed order
    (:func:`_squared_distance`); a candidate is left as soon as a partial sum reaches
    the best one's, which changes no result as the partial sums only grow.
    """
    n, k = candidates.shape
    best = np.full(n, -1, np.int64)
    distance = np.full(n, np.inf, np.float32)
    for i in range(n):
        least = np.float32(np.inf)
        for s in range(k):
            j = candidates[i, s]
            if j < 0:
                break
            acc = _squared_distance(query[i], train[j], least)
            if acc < least:
                least = acc
                best[i] = j
        if best[i] >= 0:
            distance[i] = np.sqrt(least)
    return best, distance


@njit(inline="always")
def _squared_distance(a, b, least):
    """Squared L2 distance of rows ``a`` and ``b`` in float32, or a partial sum of at least
    ``least``. Element t is added to partial sum t % 8, and the eight are summed pairwise: a
    fixed order, which the CPU can run eight at a time."""
    d = a.shape[0]
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = np.float32(0.0)
    total = np.float32(0.0)
    t = 0
    while t < d:
        if t + 8 <= d:
            e0, e1, e2, e3 = a[t] - b[t], a[t + 1] - b[t + 1], a[t + 2] - b[t + 2], a[t + 3] - b[t + 3]
            e4, e5, e6, e7 = (
                a[t + 4] - b[t + 4],
                a[t + 5] - b[t + 5],
                a[t + 6] - b[t + 6],
                a[t + 7] - b[t + 7],
            )
            s0 += e0 * e0
            s1 += e1 * e1
            s2 += e2 * e2
            s3 += e3 * e3
            s4 += e4 * e4
            s5 += e5 * e5
            s6 += e6 * e6
            s7 += e7 * e7
            t += 8
        else:  # a length that is not a multiple of 8: the rest one by one into the first sum
            e0 = a[t] - b[t]
            s0 += e0 * e0
            t += 1
        if t % 16 == 0 or t == d:
            total = ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))
            if total >= least:
                break
    return total

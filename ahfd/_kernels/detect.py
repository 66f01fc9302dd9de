"""Compiled kernel of the duplicate merge (paper 3.4, D_t): the losing keypoints of duplicate pairs."""

from __future__ import annotations

import math

import numpy as np

from .jit import njit


@njit(nogil=True, cache=True)
def duplicate_losers(xy, scale, strength, radius, scale_ratio, band, reach):
    """Keypoints that lose a duplicate pair (see :func:`ahfd.detect.dedupe`).

    Parameters
    ----------
    xy : (N, 2) float32
    scale, strength : (N,) float32
    radius, scale_ratio : float
    band : (N,) int64
        Octave band of each scale, floor(log2 s).
    reach : int
        Bands a pair of similar scales can span.

    Returns
    -------
    (N,) bool
        True where a keypoint has a duplicate that is stronger (ties: the earlier index).

    Notes
    -----
    A pair is looked for in the band b of its smaller scale, on a grid of cells
    at least ``radius * 2**(b + 1)`` wide (the largest distance of a pair there): in the
    3 x 3 cells around each keypoint of band b, among keypoints of bands b to
    b + reach. The test itself is in float32, as the array version's was.
    """
    n = xy.shape[0]
    dropped = np.zeros(n, np.bool_)
    if n < 2:
        return dropped
    r32, q32 = np.float32(radius), np.float32(scale_ratio)
    members = np.empty(n, np.int64)
    cells = np.empty(n, np.int64)
    by_cell = np.empty(n, np.int64)
    # Grid coordinates from the smallest x and y, so any finite coordinates work.
    x_min, y_min = np.float64(np.min(xy[:, 0])), np.float64(np.min(xy[:, 1]))
    x_span, y_span = np.max(xy[:, 0]) - x_min, np.max(xy[:, 1]) - y_min
    for b in np.unique(band):
        # Cells at least 8 px wide keep the grid small for the smallest scales, and at
        # most about 4 cells per keypoint keep it small for keypoints spread far apart
        # (a cell may be wider than the largest pair distance, never narrower).
        cell = max(radius * 2.0 ** (b + 1), 8.0, math.sqrt((x_span + 1.0) * (y_span + 1.0) / (4.0 * n)))
        k = 0
        for p in range(n):
            if b <= band[p] <= b + reach:
                members[k] = p
                k += 1
        if k < 2:
            continue
        # A counting sort of the members by cell; one margin cell on every side.
        nx = np.int64(np.floor(x_span / cell)) + 3
        ny = np.int64(np.floor(y_span / cell)) + 3
        start = np.zeros(nx * ny + 1, np.int64)
        for t in range(k):
            p = members[t]
            row = np.int64(np.floor((xy[p, 1] - y_min) / cell))
            col = np.int64(np.floor((xy[p, 0] - x_min) / cell))
            cells[t] = (row + 1) * nx + col + 1
            start[cells[t] + 1] += 1
        for c in range(nx * ny):
            start[c + 1] += start[c]
        fill = start.copy()
        for t in range(k):
            by_cell[fill[cells[t]]] = members[t]
            fill[cells[t]] += 1
        for t in range(k):
            p = members[t]
            if band[p] != b:
                continue
            for dy in range(-1, 2):
                first = cells[t] + dy * nx - 1  # three cells of a grid row: one run of by_cell
                for u in range(start[first], start[first + 3]):
                    q = by_cell[u]
                    if q == p or (band[q] == b and q < p):  # a pair of band b: visited from both
                        continue
                    small = min(scale[p], scale[q])
                    if not max(scale[p], scale[q]) < q32 * small:
                        continue
                    ex = xy[p, 0] - xy[q, 0]
                    ey = xy[p, 1] - xy[q, 1]
                    limit = r32 * small
                    if not ex * ex + ey * ey < limit * limit:
                        continue
                    q_wins = strength[q] > strength[p] or (strength[q] == strength[p] and q < p)
                    dropped[p if q_wins else q] = True
    return dropped

"""Stage 9, crop (optional): the largest axis-aligned rectangle of panorama pixels.

The mask is reduced by whole blocks to at most :data:`CROP_GRID` cells a side (a cell is
valid only if its whole block is), the maximal rectangle found there by the histogram method
(:func:`largest_rectangle`), then each side grown at full resolution while the next row or
column is entirely inside.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["CROP_GRID", "crop", "crop_rectangle", "largest_rectangle"]

#: Side of the grid the largest interior rectangle is searched on (the mask is reduced to it
#: by blocks of whole pixels, a block valid only when all its pixels are).
CROP_GRID = 400


def _nearest_lower_left(heights: np.ndarray) -> np.ndarray:
    """Per row, the column of the nearest bar to the left lower than each bar (-1 if none).

    Jump pointers, vectorised over rows: one Python step per column (and per jump).
    """
    rows, cols = heights.shape
    left = np.empty((rows, cols), np.int64)
    index = np.arange(rows)
    for c in range(cols):
        j = np.full(rows, c - 1)
        h = heights[:, c]
        while True:
            active = np.flatnonzero(j >= 0)
            active = active[heights[active, j[active]] >= h[active]]
            if active.size == 0:
                break
            j[active] = left[index[active], j[active]]
        left[:, c] = j
    return left


def largest_rectangle(valid: np.ndarray) -> tuple[int, int, int, int]:
    """The largest axis-aligned rectangle ``(x, y, w, h)`` of True cells of a 2-D grid.

    Histogram method: the height of the run of True cells ending at each row, and for
    each cell the widest span of columns at least as high (nearest lower bars on either
    side). Ties go to the topmost, then leftmost rectangle. ``(0, 0, 0, 0)`` when no cell is
    True.
    """
    valid = np.asarray(valid, bool)
    rows, cols = valid.shape
    heights = np.zeros((rows, cols), np.int64)
    run = np.zeros(cols, np.int64)
    for r in range(rows):
        run = np.where(valid[r], run + 1, 0)
        heights[r] = run
    left = _nearest_lower_left(heights)
    right = cols - 1 - _nearest_lower_left(heights[:, ::-1])[:, ::-1]
    area = heights * (right - left - 1)
    best = int(np.argmax(area))
    r, c = divmod(best, cols)
    if area[r, c] == 0:
        return 0, 0, 0, 0
    h = int(heights[r, c])
    return int(left[r, c]) + 1, r - h + 1, int(right[r, c] - left[r, c] - 1), h


def crop_rectangle(mask: np.ndarray) -> tuple[int, int, int, int]:
    """The largest axis-aligned rectangle ``(x, y, w, h)`` inside the non-zero part of ``mask``.

    Found by :func:`largest_rectangle` on the mask reduced by whole blocks to at most
    :data:`CROP_GRID` cells a side (a cell is valid when its whole block is, so the
    rectangle is inside the mask), then grown side by side at full resolution while the
    next row or column is all inside.
    """
    h, w = mask.shape[:2]
    valid = np.asarray(mask > 0)
    block = max(1, math.ceil(max(h, w) / CROP_GRID))
    gh, gw = h // block, w // block
    if block > 1 and gh > 0 and gw > 0:
        grid = np.asarray(valid[: gh * block, : gw * block].reshape(gh, block, gw, block).all(axis=(1, 3)))
    else:
        block, grid = 1, valid
    gx, gy, cw, ch = largest_rectangle(grid)
    if cw == 0:
        return 0, 0, w, h
    x0, y0, x1, y1 = gx * block, gy * block, (gx + cw) * block, (gy + ch) * block
    grown = True
    while grown:  # at most ~block steps a side
        grown = False
        if y0 > 0 and valid[y0 - 1, x0:x1].all():
            y0, grown = y0 - 1, True
        if y1 < h and valid[y1, x0:x1].all():
            y1, grown = y1 + 1, True
        if x0 > 0 and valid[y0:y1, x0 - 1].all():
            x0, grown = x0 - 1, True
        if x1 < w and valid[y0:y1, x1].all():
            x1, grown = x1 + 1, True
    return x0, y0, x1 - x0, y1 - y0


def crop(panorama: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
    """``panorama`` cropped to :func:`crop_rectangle` of its ``mask``, and the crop's top-left
    (x, y) on the uncropped panorama."""
    x, y, w, h = crop_rectangle(mask)
    return np.ascontiguousarray(panorama[y : y + h, x : x + w]), (x, y)

"""Compiled kernel of paper 3.5: orientation and descriptor, keypoint by keypoint.

As array operations this was a chain of large temporaries (side-by-side
patches, derivative images, histogram bins) that left the cache and, on
several threads, queued for the GIL between numpy calls. Here each keypoint is
finished while its patch is in cache, without the GIL. The arithmetic follows
the code it replaced operation for operation in float32 (``cv2.remap``'s
bilinear sampling, ``cv2.Sobel``, ``cv2.phase``'s polynomial arctangent, the
float64 histogram), ``tests/ahfd/test_kernels.py``.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit

# float32 constants: a Python float in numba arithmetic would widen float32 to float64.
_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_DEG = np.float32(np.pi / 180.0)

# cv2.phase's arctangent (OpenCV's atan_f32): a 7th-order polynomial in degrees, about 0.01 deg.
_ATAN_P1 = np.float32(0.9997878412794807 * 180.0 / np.pi)
_ATAN_P3 = np.float32(-0.3258083974640975 * 180.0 / np.pi)
_ATAN_P5 = np.float32(0.1555786518463281 * 180.0 / np.pi)
_ATAN_P7 = np.float32(-0.04432655554792128 * 180.0 / np.pi)
_ATAN_EPS = np.float32(np.finfo(np.float64).eps)

#: Orientation histogram: 36 bins of 10 degrees, windows of pi / 3.
ORI_BINS = 36
ORI_WINDOW = 6


@njit(inline="always")
def _phase_degrees(y, x):
    # Branch-free (selects), so that a loop over samples vectorises.
    ax, ay = abs(x), abs(y)
    c = min(ax, ay) / (max(ax, ay) + _ATAN_EPS)
    c2 = c * c
    a = (((_ATAN_P7 * c2 + _ATAN_P5) * c2 + _ATAN_P3) * c2 + _ATAN_P1) * c
    a = a if ax >= ay else np.float32(90.0) - a
    a = np.float32(180.0) - a if x < _F0 else a
    return np.float32(360.0) - a if y < _F0 else a


@njit(inline="always")
def _pixel(flat, h, w, y, x):
    if y < 0 or x < 0 or y >= h or x >= w:
        return _F0
    return flat[y * w + x]


@njit(inline="always")
def _bilinear(p00, p01, p10, p11, ax, ay):
    return (p00 * (_F1 - ax) + p01 * ax) * (_F1 - ay) + (p10 * (_F1 - ax) + p11 * ax) * ay


@njit(inline="always")
def _sample_grid(img, x, y, s, cos_a, sin_a, rx, ry, grid, out, wx, wy, idx):
    """Bilinear samples at ``(x, y) + s R(angle) (grid[j], grid[i])`` into ``out[i, j]``.

    ``(x, y)`` are full-resolution pixels and ``rx, ry`` the level's size over the
    full size; outside the level the intensity is 0 (``cv2.remap`` with
    ``BORDER_CONSTANT``). ``wx, wy`` (float32) and ``idx`` (int32), at least as
    long as ``grid``, are scratch rows.
    """
    h, w = img.shape
    flat = img.ravel()
    x0 = (x + _HALF) * rx - _HALF
    y0 = (y + _HALF) * ry - _HALF
    c = cos_a * s
    si = sin_a * s
    ux = c * rx
    uy = si * ry
    m = grid.size
    one, uw = np.uintp(1), np.uintp(w)
    uw1 = uw + one
    iw = np.int32(w)
    for i in range(m):
        bx = x0 - grid[i] * (si * rx)
        by = y0 + grid[i] * (c * ry)
        # A row is a straight segment: when both ends have their 2x2 pixels inside,
        # every sample between does and the border checks can go.
        xa, xb = bx + ux * grid[0], bx + ux * grid[m - 1]
        ya, yb = by + uy * grid[0], by + uy * grid[m - 1]
        inside = min(xa, xb) >= 0 and min(ya, yb) >= 0 and max(xa, xb) < w - 1 and max(ya, yb) < h - 1
        o = out[i]
        if inside:
            # Positions, weights and offsets first (vectorises), then the four reads each.
            for j in range(m):
                px = bx + ux * grid[j]
                py = by + uy * grid[j]
                fx = np.floor(px)
                fy = np.floor(py)
                wx[j] = px - fx
                wy[j] = py - fy
                idx[j] = np.int32(fy) * iw + np.int32(fx)
            for j in range(m):
                k = np.uintp(idx[j])
                ax, ay = wx[j], wy[j]
                o[j] = _bilinear(flat[k], flat[k + one], flat[k + uw], flat[k + uw1], ax, ay)
        else:
            for j in range(m):
                px = bx + ux * grid[j]
                py = by + uy * grid[j]
                fx = np.floor(px)
                fy = np.floor(py)
                ax = px - fx
                ay = py - fy
                ix, iy = int(fx), int(fy)
                p00, p01 = _pixel(flat, h, w, iy, ix), _pixel(flat, h, w, iy, ix + 1)
                p10, p11 = _pixel(flat, h, w, iy + 1, ix), _pixel(flat, h, w, iy + 1, ix + 1)
                o[j] = _bilinear(p00, p01, p10, p11, ax, ay)


@njit(inline="always")
def _sobel(p, m, dx, dy):
    """3x3 Sobel responses of the top-left m x m of ``p`` (interior only)."""
    for i in range(1, m - 1):
        for j in range(1, m - 1):
            dx[i, j] = (
                (p[i - 1, j + 1] - p[i - 1, j - 1])
                + _F2 * (p[i, j + 1] - p[i, j - 1])
                + (p[i + 1, j + 1] - p[i + 1, j - 1])
            )
            dy[i, j] = (
                (p[i + 1, j - 1] - p[i - 1, j - 1])
                + _F2 * (p[i + 1, j] - p[i - 1, j])
                + (p[i + 1, j + 1] - p[i - 1, j + 1])
            )


@njit(nogil=True, cache=True)
def describe_keypoints(
    levels,
    rx,
    ry,
    xy,
    scale,
    level,
    angle,
    orient,
    ori_grid,
    ori_segments,
    ori_weight,
    grid,
    weights,
    spans,
    region_weight,
    out,
):
    """Orientation (when ``orient``) and, when ``out`` has rows, the descriptor of each keypoint.

    Parameters
    ----------
    levels : tuple of (h_k, w_k) float32
        The intensity pyramid; ``rx[k], ry[k]`` are level k's width and height
        over level 0's.
    xy : (N, 2) float32
    scale : (N,) float32
    level : (N,) int64
        Pyramid level each keypoint samples.
    angle : (N,) float32
        Degrees; written when ``orient``, read otherwise.
    ori_grid : (mo,) float32
        Orientation sample positions along each axis, in units of s.
    ori_segments : (R, 4) int64
        The disc's responses in that grid, row by row: (row, first column, end
        column, index of the first in ``ori_weight``); ``ori_weight`` (K,)
        float32 holds their Gaussian weights in that order.
    grid : (md,) float32
        Descriptor sample positions (one of border each side).
    weights : (4, md) float32
        Each subregion's weight along one axis; ``spans`` (4, 2) int64 the range
        where it is non-zero.
    region_weight : (4, 4) float32
    out : (N, 64) or (0, 64) float32
        Unit-length descriptors (zero where all responses are zero).
    """
    n = xy.shape[0]
    mo, md = ori_grid.size, grid.size
    side = max(mo, md)
    patch = np.empty((side, side), np.float32)
    swx = np.empty(side, np.float32)
    swy = np.empty(side, np.float32)
    sidx = np.empty(side, np.int32)
    dx = np.zeros((side, side), np.float32)
    dy = np.zeros((side, side), np.float32)
    rows = np.empty((4, 4, md - 2), np.float32)
    # Cumulative histograms: a leading zero, 36 bins, then the first window again (wrap-around).
    cum_x = np.empty(1 + ORI_BINS + ORI_WINDOW, np.float64)
    cum_y = np.empty(1 + ORI_BINS + ORI_WINDOW, np.float64)
    describe = out.shape[0] > 0
    gxs = np.empty(ori_weight.size, np.float32)
    gys = np.empty(ori_weight.size, np.float32)
    bins = np.empty(ori_weight.size, np.int64)
    for q in range(n):
        img = levels[level[q]]
        x, y, s = xy[q, 0], xy[q, 1], scale[q]
        kx, ky = rx[level[q]], ry[level[q]]
        if orient:
            _sample_grid(img, x, y, s, _F1, _F0, kx, ky, ori_grid, patch, swx, swy, sidx)
            _sobel(patch, mo, dx, dy)
            cum_x[:] = 0.0
            cum_y[:] = 0.0
            for r in range(ori_segments.shape[0]):
                i, j0, j1, t0 = ori_segments[r, 0], ori_segments[r, 1], ori_segments[r, 2], ori_segments[r, 3]
                rdx, rdy, ww = dx[i, j0:j1], dy[i, j0:j1], ori_weight[t0 : t0 + j1 - j0]
                ox, oy = gxs[t0 : t0 + j1 - j0], gys[t0 : t0 + j1 - j0]
                for u in range(j1 - j0):
                    ox[u] = rdx[u] * ww[u]
                    oy[u] = rdy[u] * ww[u]
            for t in range(gxs.size):
                bins[t] = np.int64(np.rint(_phase_degrees(gys[t], gxs[t]) * np.float32(ORI_BINS / 360.0)))
            for t in range(gxs.size):
                b = bins[t] if bins[t] != ORI_BINS else 0  # nearest bin centre: 355-360 degrees is bin 0
                cum_x[1 + b] += gxs[t]
                cum_y[1 + b] += gys[t]
            for b in range(ORI_WINDOW):
                cum_x[1 + ORI_BINS + b] = cum_x[1 + b]
                cum_y[1 + ORI_BINS + b] = cum_y[1 + b]
            for b in range(1, cum_x.size):
                cum_x[b] += cum_x[b - 1]
                cum_y[b] += cum_y[b - 1]
            best, bx, by = -1.0, 0.0, 0.0
            for w in range(ORI_BINS):  # the first longest window
                wx = cum_x[w + ORI_WINDOW] - cum_x[w]
                wy = cum_y[w + ORI_WINDOW] - cum_y[w]
                strength = wx * wx + wy * wy
                if strength > best:
                    best, bx, by = strength, wx, wy
            a = np.float32(math.degrees(math.atan2(by, bx)) % 360.0)
            angle[q] = _F0 if a >= np.float32(360.0) else a  # float32 rounding of 359.99999...
        if not describe:
            continue
        theta = angle[q] * _DEG
        cos_a, sin_a = np.float32(math.cos(theta)), np.float32(math.sin(theta))
        _sample_grid(img, x, y, s, cos_a, sin_a, kx, ky, grid, patch, swx, swy, sidx)
        _sobel(patch, md, dx, dy)
        # rows[a, f, j] = sum_i weights[a, i] f[i, j] for f in dx, dy, |dx|, |dy|: sums along
        # the columns j, so that the inner loop is an independent update per j (vectorised).
        rows[:] = 0.0
        for a_ in range(4):
            for i in range(spans[a_, 0], spans[a_, 1]):
                wa = weights[a_, i]
                rx_, ry_ = dx[i, 1 : md - 1], dy[i, 1 : md - 1]
                o0, o1, o2, o3 = rows[a_, 0], rows[a_, 1], rows[a_, 2], rows[a_, 3]
                for j in range(md - 2):
                    o0[j] += wa * rx_[j]
                    o1[j] += wa * ry_[j]
                    o2[j] += wa * abs(rx_[j])
                    o3[j] += wa * abs(ry_[j])
        norm2 = _F0
        for a_ in range(4):
            for b in range(4):
                for f in range(4):
                    acc = _F0
                    for j in range(spans[b, 0], spans[b, 1]):
                        acc += weights[b, j] * rows[a_, f, j - 1]
                    v = acc * region_weight[a_, b]
                    out[q, 16 * a_ + 4 * b + f] = v
                    norm2 += v * v
        norm = np.float32(math.sqrt(norm2))
        for t in range(64):
            out[q, t] = out[q, t] / norm if norm > _F0 else _F0

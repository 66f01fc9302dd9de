"""Compiled (numba) kernels for AHFD's per-keypoint and per-pixel work.

- :func:`describe_keypoints`: orientation and descriptor, keypoint by keypoint;
- :func:`integral_u32` and :func:`hessian_layer`: the box-filter Hessian;
- :func:`layer_extrema`: 3x3x3 maxima and their quadratic fit;
- :func:`duplicate_losers`: the duplicate pairs (D_t);
- :func:`harris_response`: the corner branch's Harris response.

As array operations these were chains of large temporaries (side-by-side
patches, full-size derivative images, histogram bins) that leave the cache
and, on several threads, queue for the GIL between numpy calls. Here each
keypoint or row is finished while its data is in registers or cache, and the
kernels release the GIL (``nogil``), so the pool's threads run them side by
side. Inner loops read through views that start at their offsets (numba checks
negative indices, which keeps a loop scalar), so that they vectorise.

The arithmetic follows the code these kernels replaced, operation for
operation in float32 (``cv2.remap``'s bilinear sampling, ``cv2.Sobel``,
``cv2.phase``'s polynomial arctangent, ``cv2.cornerHarris``, the float64
histogram and quadratic fit), so the features are those of the array code to
float rounding (``tests/ahfd/test_kernels.py``). Compiled code is cached
beside this file (``cache=True``): the first run after an install compiles it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# float32 constants: a Python float in numba arithmetic would widen float32 to float64.
_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_QUARTER = np.float32(0.25)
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


@njit(nogil=True, cache=True)
def layer_extrema(below, layer, above, threshold, border, step, factor, size, next_size):
    """3x3x3 maxima of ``layer`` above ``threshold``, moved to their quadratic vertex.

    Parameters
    ----------
    below, layer, above : (h, w) float32
        Three neighbouring determinant layers.
    threshold : float32
        A pixel qualifies when its value is >= this (the caller passes the float32
        just above the user's threshold) and >= all 26 neighbours.
    border : int
        Pixels from each edge that are skipped (>= 1).
    step, factor : int, float
        Grid (i, j) maps to full-resolution x = (j * step + 0.5) * factor - 0.5.
    size, next_size : float
        Filter sides of ``layer`` and ``above``.

    Returns
    -------
    x, y, scale, response : (N,) float32
        In row-major order of the maxima; a maximum whose vertex lies more than
        one sample away, or whose fit is singular, is dropped (Bay et al.).
    """
    h, w = layer.shape
    cap = 1024
    ys = np.empty(cap, np.int64)
    xs = np.empty(cap, np.int64)
    k = 0
    inner = w - 2 * border
    flag = np.empty(max(inner, 0), np.bool_)
    for y in range(border, h - border):
        r0, r1, r2 = layer[y - 1], layer[y], layer[y + 1]
        # The layer's own 3x3 test, branch-free over the row (most pixels fail it), on views
        # that start at each neighbour's column so that the loop index starts at 0 (vectorised) ...
        c = r1[border:]
        ul, um, ur = r0[border - 1 :], r0[border:], r0[border + 1 :]
        ml, mr = r1[border - 1 :], r1[border + 1 :]
        dl, dm, dr = r2[border - 1 :], r2[border:], r2[border + 1 :]
        for t in range(inner):
            v = c[t]
            flag[t] = (
                (v >= threshold)
                & (v >= ul[t])
                & (v >= um[t])
                & (v >= ur[t])
                & (v >= ml[t])
                & (v >= mr[t])
                & (v >= dl[t])
                & (v >= dm[t])
                & (v >= dr[t])
            )
        # ... then the layers below and above for the few that pass.
        for x in range(border, w - border):
            if not flag[x - border]:
                continue
            v = r1[x]
            ok = True
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    if v < below[y + dy, x + dx] or v < above[y + dy, x + dx]:
                        ok = False
            if not ok:
                continue
            if k == cap:
                cap *= 2
                ys = np.concatenate((ys, np.empty(cap - k, np.int64)))
                xs = np.concatenate((xs, np.empty(cap - k, np.int64)))
            ys[k] = y
            xs[k] = x
            k += 1
    out_x = np.empty(k, np.float32)
    out_y = np.empty(k, np.float32)
    out_scale = np.empty(k, np.float32)
    out_response = np.empty(k, np.float32)
    n = 0
    for t in range(k):
        y, x = ys[t], xs[t]
        c, lo, hi = layer, below, above
        v = c[y, x]
        # Derivatives in float32 as the samples are; the 3x3 solve (Cramer's rule) in float64.
        gx = (c[y, x + 1] - c[y, x - 1]) * _HALF
        gy = (c[y + 1, x] - c[y - 1, x]) * _HALF
        gs = (hi[y, x] - lo[y, x]) * _HALF
        hxx = np.float64(c[y, x + 1] + c[y, x - 1] - _F2 * v)
        hyy = np.float64(c[y + 1, x] + c[y - 1, x] - _F2 * v)
        hss = np.float64(hi[y, x] + lo[y, x] - _F2 * v)
        hxy = np.float64((c[y + 1, x + 1] - c[y + 1, x - 1] - c[y - 1, x + 1] + c[y - 1, x - 1]) * _QUARTER)
        hxs = np.float64((hi[y, x + 1] - hi[y, x - 1] - lo[y, x + 1] + lo[y, x - 1]) * _QUARTER)
        hys = np.float64((hi[y + 1, x] - hi[y - 1, x] - lo[y + 1, x] + lo[y - 1, x]) * _QUARTER)
        c00 = hyy * hss - hys * hys
        c01 = hxs * hys - hxy * hss
        c02 = hxy * hys - hxs * hyy
        det = hxx * c00 + hxy * c01 + hxs * c02
        if not abs(det) > 1e-30:
            continue
        inv = -1.0 / det
        c11 = hxx * hss - hxs * hxs
        c12 = hxy * hxs - hxx * hys
        c22 = hxx * hyy - hxy * hxy
        g0, g1, g2 = np.float64(gx), np.float64(gy), np.float64(gs)
        o0 = (c00 * g0 + c01 * g1 + c02 * g2) * inv
        o1 = (c01 * g0 + c11 * g1 + c12 * g2) * inv
        o2 = (c02 * g0 + c12 * g1 + c22 * g2) * inv
        if abs(o0) > 1.0 or abs(o1) > 1.0 or abs(o2) > 1.0:
            continue
        out_x[n] = np.float32(((x + o0) * step + 0.5) * factor - 0.5)
        out_y[n] = np.float32(((y + o1) * step + 0.5) * factor - 0.5)
        out_scale[n] = np.float32(1.2 / 9.0 * (size + o2 * (next_size - size)) * factor)
        out_response[n] = np.float32(v + 0.5 * (g0 * o0 + g1 * o1 + g2 * o2))
        n += 1
    return out_x[:n], out_y[:n], out_scale[:n], out_response[:n]


@njit(nogil=True, cache=True)
def integral_u32(image, out):
    """Integral image of a uint8 or uint16 image, modulo 2**32.

    ``out[y, x]`` is the sum of ``image[:y, :x]`` (``(H + 1, W + 1)`` uint32). The
    sums wrap for very large images, but every box sum taken from them as a
    difference modulo 2**32 is exact while the box's own sum stays below 2**31.
    """
    h, w = image.shape
    out[0, :] = 0
    for y in range(h):
        prev, cur, row = out[y], out[y + 1], image[y]
        cur[0] = 0
        acc = np.uint32(0)
        for x in range(w):
            acc = np.uint32(acc + row[x])
            cur[x + 1] = prev[x + 1] + acc
    return out


@njit(nogil=True, cache=True)
def hessian_layer(integral, size, scale, modular, out):
    """Box-filter Hessian determinant of filter side ``size`` from an integral image.

    Parameters
    ----------
    integral : (H + 1, W + 1) uint32 or float64
        :func:`integral_u32` of an integer image (``modular``), or a float64
        integral image (``cv2.integral``).
    size : int
        Filter side L (9, 15, 21, ...): lobes L / 3 wide.
    scale : float
        Each derivative is multiplied by it (1 / (L^2 unit)).
    out : (H, W) float32
        ``Dxx Dyy - 0.81 Dxy^2`` (derivatives scaled), zero within ``(L - 1) / 2 + 1``
        pixels of the edges, where the filter would leave the image.

    Notes
    -----
    Each box sum is four reads of the integral image. The reads of a row are
    taken from column views that start at their offset, so the inner loop runs
    over one index from 0 and compiles to vector instructions.
    """
    h, w = out.shape
    lobe = size // 3
    r = (size - 1) // 2  # half width of Dxx's three lobes
    m = (lobe - 1) // 2  # half width of the middle lobe
    v = lobe - 1  # half height of Dxx's lobes
    b = min(r + 1, h, w)
    n = w - 2 * b
    s = np.float32(scale)
    k = np.float32(-0.81)
    for y in range(h):
        row = out[y]
        if y < b or y >= h - b or n <= 0:
            row[:] = 0
            continue
        row[:b] = 0
        row[w - b :] = 0
        o = row[b : w - b]
        # Rows: Dxx spans y - v .. y + v; Dyy spans y - r .. y + r with its middle lobe
        # y - m .. y + m; Dxy's quadrants span y - lobe .. y - 1 and y + 1 .. y + lobe.
        a0, a1 = integral[y - v], integral[y + v + 1]
        b0, b1 = integral[y - r], integral[y + r + 1]
        c0, c1 = integral[y - m], integral[y + m + 1]
        q0, q1, q2, q3 = integral[y - lobe], integral[y], integral[y + 1], integral[y + lobe + 1]
        # Dxx: all three lobes (x - r .. x + r) minus 3 x the middle one (x - m .. x + m).
        xx_w = (a1[b + r + 1 :], a0[b + r + 1 :], a1[b - r :], a0[b - r :])
        xx_m = (a1[b + m + 1 :], a0[b + m + 1 :], a1[b - m :], a0[b - m :])
        # Dyy: the same, transposed (columns x - v .. x + v).
        yy_w = (b1[b + v + 1 :], b0[b + v + 1 :], b1[b - v :], b0[b - v :])
        yy_m = (c1[b + v + 1 :], c0[b + v + 1 :], c1[b - v :], c0[b - v :])
        # Dxy: top-left + bottom-right - top-right - bottom-left lobe x lobe quadrants.
        tl = (q1[b:], q0[b:], q1[b - lobe :], q0[b - lobe :])
        br = (q3[b + lobe + 1 :], q2[b + lobe + 1 :], q3[b + 1 :], q2[b + 1 :])
        tr = (q1[b + lobe + 1 :], q0[b + lobe + 1 :], q1[b + 1 :], q0[b + 1 :])
        bl = (q3[b:], q2[b:], q3[b - lobe :], q2[b - lobe :])
        for t in range(n):
            whole = (xx_w[0][t] - xx_w[1][t]) - (xx_w[2][t] - xx_w[3][t])
            mid = (xx_m[0][t] - xx_m[1][t]) - (xx_m[2][t] - xx_m[3][t])
            whole_y = (yy_w[0][t] - yy_w[1][t]) - (yy_w[2][t] - yy_w[3][t])
            mid_y = (yy_m[0][t] - yy_m[1][t]) - (yy_m[2][t] - yy_m[3][t])
            cross = (
                ((tl[0][t] - tl[1][t]) - (tl[2][t] - tl[3][t]))
                + ((br[0][t] - br[1][t]) - (br[2][t] - br[3][t]))
                - ((tr[0][t] - tr[1][t]) - (tr[2][t] - tr[3][t]))
                - ((bl[0][t] - bl[1][t]) - (bl[2][t] - bl[3][t]))
            )
            if modular:  # differences of wrapped sums: exact once truncated to 32 bits
                dxx = np.float32(np.int32(whole - 3 * mid))
                dyy = np.float32(np.int32(whole_y - 3 * mid_y))
                dxy = np.float32(np.int32(cross))
            else:
                dxx = np.float32(whole - 3 * mid)
                dyy = np.float32(whole_y - 3 * mid_y)
                dxy = np.float32(cross)
            o[t] = (dxx * s) * (dyy * s) + k * ((dxy * s) * (dxy * s))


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


@njit(inline="always")
def _reflect101(i, n):
    # OpenCV's BORDER_REFLECT_101 for one step beyond an edge: -1 -> 1, n -> n - 2 (0 when n = 1).
    if n == 1:
        return 0
    if i < 0:
        return -i
    if i >= n:
        return 2 * n - 2 - i
    return i


@njit(nogil=True, cache=True)
def harris_response(image, k, out):
    """``cv2.cornerHarris(image, blockSize=3, ksize=3, k)`` of a uint8 image, in one pass.

    Sobel derivatives scaled by 1 / (4 * 3 * 255) as OpenCV scales them for
    8-bit input, their products summed over 3 x 3 blocks, and
    ``det - k trace**2``; borders are reflected (``BORDER_REFLECT_101``) for the
    image and for the products, as in OpenCV. The rows of products are kept in
    a ring of three, so the image is read once and ``out`` written once
    (OpenCV makes four passes over full-size float images).

    Parameters
    ----------
    image : (H, W) uint8
    k : float
    out : (H, W) float32
    """
    h, w = image.shape
    s = np.float32(1.0 / (4 * 3 * 255))
    kk = np.float32(k)
    # Row sums over 3 columns of dx*dx, dx*dy, dy*dy for three consecutive rows.
    ring = np.empty((3, 3, w), np.float32)
    dx = np.empty(w, np.float32)
    dy = np.empty(w, np.float32)
    prod = np.empty((3, w + 2), np.float32)

    def fill(r, slot):  # the column-summed products of image row r into ring[slot]
        up, mid, dn = image[_reflect101(r - 1, h)], image[r], image[_reflect101(r + 1, h)]
        for x in (0, w - 1):  # the two edge columns, reflected
            xl, xr = _reflect101(x - 1, w), _reflect101(x + 1, w)
            gx = (np.int32(up[xr]) - up[xl]) + 2 * (np.int32(mid[xr]) - mid[xl]) + (np.int32(dn[xr]) - dn[xl])
            gy = (np.int32(dn[xl]) - up[xl]) + 2 * (np.int32(dn[x]) - up[x]) + (np.int32(dn[xr]) - up[xr])
            dx[x] = np.float32(gx) * s
            dy[x] = np.float32(gy) * s
        # The interior on views offset by one column either way (the loop vectorises).
        ul, uc, ur = up[0 : w - 2], up[1 : w - 1], up[2:w]
        ml, mr = mid[0 : w - 2], mid[2:w]
        dl, dc, dr = dn[0 : w - 2], dn[1 : w - 1], dn[2:w]
        ox, oy = dx[1 : w - 1], dy[1 : w - 1]
        for t in range(w - 2):
            gx = (np.int32(ur[t]) - ul[t]) + 2 * (np.int32(mr[t]) - ml[t]) + (np.int32(dr[t]) - dl[t])
            gy = (np.int32(dl[t]) - ul[t]) + 2 * (np.int32(dc[t]) - uc[t]) + (np.int32(dr[t]) - ur[t])
            ox[t] = np.float32(gx) * s
            oy[t] = np.float32(gy) * s
        for x in range(w):
            prod[0, x + 1] = dx[x] * dx[x]
            prod[1, x + 1] = dx[x] * dy[x]
            prod[2, x + 1] = dy[x] * dy[x]
        for c in range(3):  # reflected product columns, then the 3-column sums
            p = prod[c]
            p[0], p[w + 1] = p[1 + _reflect101(-1, w)], p[1 + _reflect101(w, w)]
            left, centre, right, o = p[0:w], p[1 : w + 1], p[2 : w + 2], ring[slot, c]
            for x in range(w):
                o[x] = left[x] + centre[x] + right[x]

    for r in range(min(2, h)):
        fill(r, r)
    for y in range(h):
        # Rows y - 1, y, y + 1 of the ring (reflected at the top and bottom).
        above = ring[_reflect101(y - 1, h) % 3]
        here = ring[y % 3]
        below = ring[_reflect101(y + 1, h) % 3]
        o = out[y]
        for x in range(w):
            a = above[0, x] + here[0, x] + below[0, x]
            b = above[1, x] + here[1, x] + below[1, x]
            c = above[2, x] + here[2, x] + below[2, x]
            o[x] = a * c - b * b - kk * (a + c) * (a + c)
        if y + 2 < h:
            fill(y + 2, (y + 2) % 3)

"""Compiled kernels of the Fast-Hessian (paper 3.4): integral image, determinant layers, extrema.

Inner loops read through views that start at their offsets (numba checks
negative indices, which keeps a loop scalar), so that they vectorise. An
integral image of an integer image is kept modulo 2**32, so box sums stay
exact on any image size. The extrema's quadratic fit is in float64 as the
array code's was (``tests/ahfd/test_kernels.py``).
"""

from __future__ import annotations

import numpy as np

from .jit import njit

# float32 constants: a Python float in numba arithmetic would widen float32 to float64.
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_QUARTER = np.float32(0.25)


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
        # (named apart from the row view ``c`` above: pycc types each name once)
        cl, lo, hi = layer, below, above
        v = cl[y, x]
        # Derivatives in float32 as the samples are; the 3x3 solve (Cramer's rule) in float64.
        gx = (cl[y, x + 1] - cl[y, x - 1]) * _HALF
        gy = (cl[y + 1, x] - cl[y - 1, x]) * _HALF
        gs = (hi[y, x] - lo[y, x]) * _HALF
        hxx = np.float64(cl[y, x + 1] + cl[y, x - 1] - _F2 * v)
        hyy = np.float64(cl[y + 1, x] + cl[y - 1, x] - _F2 * v)
        hss = np.float64(hi[y, x] + lo[y, x] - _F2 * v)
        hxy = np.float64(
            (cl[y + 1, x + 1] - cl[y + 1, x - 1] - cl[y - 1, x + 1] + cl[y - 1, x - 1]) * _QUARTER
        )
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

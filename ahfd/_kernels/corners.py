"""Compiled kernel of the corner branch (paper 3.4): the Harris response in one pass."""

from __future__ import annotations

import numpy as np

from .jit import njit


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

"""Paper 3.4, corner branch: FAST or Harris corners on an image pyramid.

Corners get the scale of the pyramid level they were found on, so that they
can be described like blobs. Their strength is the Harris response at the
corner (FAST's own score does not rank well across images). Their position is
the sub-pixel maximum of the Harris response on their level: from the FAST
pixel uphill to the local maximum, then the vertex of a 2-D quadratic through
its 3 x 3 neighbourhood.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .parallel import scratch

__all__ = ["Corners", "detect_corners", "subpixel_peaks"]

_KERNEL3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True, eq=False)
class Corners:
    """Corners in full-resolution coordinates.

    Attributes
    ----------
    xy : (N, 2) float32
    scale : (N,) float32
        SURF-equivalent scale: ``corner_scale * factor ** level``.
    response : (N,) float32
        Harris response at the corner on its level.
    """

    xy: np.ndarray
    scale: np.ndarray
    response: np.ndarray

    @staticmethod
    def empty() -> Corners:
        return Corners(np.zeros((0, 2), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32))


def _harris(level: np.ndarray) -> np.ndarray:
    """Harris response of a level (``cv2.cornerHarris(level, 3, 3, 0.04)``), in a reused buffer.

    A compiled one-pass kernel (:func:`ahfd._kernels.corners.harris_response`), 4x
    faster than OpenCV's four passes; a fresh buffer would cost more than the filter.
    """
    from ._kernels.corners import harris_response  # loaded on first use

    out = scratch("corners.harris", level.shape)
    harris_response(np.ascontiguousarray(level), 0.04, out)
    return out


def _climb(
    response: np.ndarray, row: np.ndarray, col: np.ndarray, steps: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Move each point to the largest of its 3 x 3 neighbourhood, ``steps`` times.

    FAST's pixel is not always the Harris maximum: a fit there would clip at
    half a pixel (on level 3 of a 1.5x pyramid, 1.7 full-resolution pixels).

    Parameters
    ----------
    response : (h, w) float32
    row, col : (N,) int64

    Returns
    -------
    row, col : (N,) int64
        A local maximum stays where it is.
    """
    h, w = response.shape
    # The point itself first, so that it wins ties (a plateau does not make it drift).
    dy = np.array([0, -1, -1, -1, 0, 0, 1, 1, 1])
    dx = np.array([0, -1, 0, 1, -1, 1, -1, 0, 1])
    every = np.arange(row.size)
    for _ in range(steps):
        r = np.clip(row[:, None] + dy, 0, h - 1)
        c = np.clip(col[:, None] + dx, 0, w - 1)
        best = np.argmax(response[r, c], axis=1)
        row, col = r[every, best], c[every, best]
    return row, col


def _parabola(response: np.ndarray, row: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Peak of a parabola through the response and its neighbours, per axis.

    Returns
    -------
    dx, dy : (N,) float64
        Offsets in [-0.5, 0.5] level pixels (0 where the fit is not a peak).
    """
    h, w = response.shape
    r = np.clip(row, 1, h - 2)
    c = np.clip(col, 1, w - 2)
    centre = response[r, c].astype(np.float64)

    def offset(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        curvature = lo - 2 * centre + hi
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(curvature < 0, 0.5 * (lo - hi) / curvature, 0.0)
        return np.asarray(np.clip(d, -0.5, 0.5))

    return offset(response[r, c - 1], response[r, c + 1]), offset(response[r - 1, c], response[r + 1, c])


def subpixel_peaks(response: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Sub-pixel maxima of a response near integer points, in that image's pixels.

    Each point climbs to its local maximum (:func:`_climb`), where the vertex of
    the quadratic through the 3 x 3 neighbourhood, cross term included, gives the
    position (the response of a corner is elongated along its bisector, which
    per-axis parabolas misplace). Where that fit is not a maximum or its vertex
    lies more than a pixel away, per-axis parabolas give it.

    Parameters
    ----------
    response : (h, w) float32
    row, col : (N,) int64
        Start points, inside the image.

    Returns
    -------
    (N, 2) float32
        (x, y) in pixels of ``response`` (pixel centres at integers).
    """
    row, col = _climb(response, row, col)
    h, w = response.shape
    r = np.clip(row, 1, h - 2)
    c = np.clip(col, 1, w - 2)

    def at(dy: int, dx: int) -> np.ndarray:
        return response[r + dy, c + dx].astype(np.float64)

    z = at(0, 0)
    gx, gy = 0.5 * (at(0, 1) - at(0, -1)), 0.5 * (at(1, 0) - at(-1, 0))
    hxx, hyy = at(0, 1) + at(0, -1) - 2 * z, at(1, 0) + at(-1, 0) - 2 * z
    hxy = 0.25 * (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1))
    det = hxx * hyy - hxy * hxy
    with np.errstate(divide="ignore", invalid="ignore"):
        ox = (hxy * gy - hyy * gx) / det
        oy = (hxy * gx - hxx * gy) / det
    fit = (hxx < 0) & (det > 0) & (np.abs(ox) <= 1) & (np.abs(oy) <= 1)
    dx, dy = _parabola(response, row, col)
    return np.stack([np.where(fit, c + ox, col + dx), np.where(fit, r + oy, row + dy)], -1).astype(np.float32)


def detect_corners(
    image_u8: np.ndarray,
    method: str = "fast",
    levels: int = 4,
    factor: float = 1.5,
    base_scale: float = 2.0,
    fast_threshold: int = 15,
) -> Corners:
    """Corners over ``levels`` pyramid levels.

    Parameters
    ----------
    image_u8 : (H, W) uint8
    method : {"fast", "harris", "none"}
    levels : int
    factor : float
        Downsampling between levels.
    base_scale : float
        Scale given to corners of the finest level.
    fast_threshold : int

    Returns
    -------
    Corners
    """
    if method == "none":
        return Corners.empty()
    h, w = image_u8.shape
    xy_parts, scale_parts, resp_parts = [], [], []
    fast = cv2.FastFeatureDetector.create(fast_threshold, True) if method == "fast" else None
    for k in range(levels):
        f = factor**k
        size = (round(w / f), round(h / f))
        if min(size) < 16:
            break
        level = (
            image_u8
            if k == 0
            else cv2.resize(
                image_u8,
                size,
                dst=scratch("corners.level", (size[1], size[0]), np.uint8),
                interpolation=cv2.INTER_AREA,
            )
        )
        # On 8-bit input OpenCV scales the derivatives by 1/255: the same response as on [0, 1].
        harris = _harris(level)
        if fast is not None:
            found = cv2.KeyPoint.convert(fast.detect(level))
            if len(found) == 0:
                continue
            pts = np.asarray(found, np.float32).reshape(-1, 2)  # FAST corners sit on pixel centres
            col = np.clip(np.rint(pts[:, 0]).astype(np.int64), 0, size[0] - 1)
            row = np.clip(np.rint(pts[:, 1]).astype(np.int64), 0, size[1] - 1)
            resp = harris[row, col]
        else:
            peak = (harris >= cv2.dilate(harris, _KERNEL3)) & (harris > 1e-6)
            row, col = np.nonzero(peak)
            resp = harris[row, col]
        keep = resp > 0  # FAST fires on edges too; Harris rejects them
        at = subpixel_peaks(harris, row[keep], col[keep])
        # Level pixel j covers full-resolution [j r, (j + 1) r) (INTER_AREA), centred at (j + 0.5) r - 0.5.
        rx, ry = w / size[0], h / size[1]
        xy = np.stack([(at[:, 0] + 0.5) * rx - 0.5, (at[:, 1] + 0.5) * ry - 0.5], -1)
        xy_parts.append(xy.astype(np.float32))
        scale_parts.append(np.full(xy.shape[0], base_scale * f, np.float32))
        resp_parts.append(resp[keep].astype(np.float32))
    if not xy_parts:
        return Corners.empty()
    return Corners(np.concatenate(xy_parts), np.concatenate(scale_parts), np.concatenate(resp_parts))

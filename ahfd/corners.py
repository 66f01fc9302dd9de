"""Paper 3.4, corner branch: FAST or Harris corners on an image pyramid.

Corners get the scale of the pyramid level they were found on, so that they
can be described like blobs. Their strength is the Harris response at the
corner (FAST's own score does not rank well across images).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ._kernels.compiled import kernel
from .parallel import scratch

__all__ = ["Corners", "detect_corners"]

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
    harris_response = kernel("harris_response")  # loaded on first use

    out = scratch("corners.harris", level.shape)
    harris_response(np.ascontiguousarray(level), 0.04, out)
    return out


def _subpixel(response: np.ndarray, row: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Peak of a parabola through the response and its neighbours, per axis.

    Corners from coarse pyramid levels would otherwise carry that level's
    pixel quantisation (1.7 px at a factor of 3.4) into full resolution.

    Returns
    -------
    dx, dy : (N,) float32
        Offsets in [-0.5, 0.5] level pixels (0 where the fit is not a peak).
    """
    h, w = response.shape
    r = np.clip(row, 1, h - 2)
    c = np.clip(col, 1, w - 2)
    centre = response[r, c]

    def offset(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        curvature = lo - 2 * centre + hi
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(curvature < 0, 0.5 * (lo - hi) / curvature, 0.0)
        return np.clip(d, -0.5, 0.5).astype(np.float32)

    return offset(response[r, c - 1], response[r, c + 1]), offset(response[r - 1, c], response[r + 1, c])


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
        dx, dy = _subpixel(harris, row[keep], col[keep])
        rx, ry = w / size[0], h / size[1]
        xy = np.stack([(col[keep] + dx + 0.5) * rx - 0.5, (row[keep] + dy + 0.5) * ry - 0.5], -1)
        xy_parts.append(xy.astype(np.float32))
        scale_parts.append(np.full(xy.shape[0], base_scale * f, np.float32))
        resp_parts.append(resp[keep].astype(np.float32))
    if not xy_parts:
        return Corners.empty()
    return Corners(np.concatenate(xy_parts), np.concatenate(scale_parts), np.concatenate(resp_parts))

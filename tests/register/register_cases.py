"""Synthetic registration pairs with exact transforms: the helpers the tests share."""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

__all__ = ["KNOWN", "corner_error", "displaced", "fundus_camera", "fundus_pair", "make_moving"]

#: A similarity-plus-shear transform, moving -> fixed.
KNOWN = np.array([[0.96, -0.12, 24.0], [0.10, 0.98, -12.0], [0.0, 0.0, 1.0]])


def make_moving(fixed: np.ndarray, matrix: np.ndarray, size: tuple[int, int] | None = None) -> np.ndarray:
    """The image whose pixel x shows fixed(matrix @ x): registering it onto ``fixed`` must give ``matrix``."""
    h, w = size or fixed.shape[:2]
    return cv2.warpPerspective(fixed, matrix, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def displaced(
    fixed: np.ndarray,
    matrix: np.ndarray,
    field: Callable[[np.ndarray], np.ndarray],
    margin: int,
    spacing: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A moving image whose pixel x shows fixed(q + field(q)), q = matrix @ x (``field`` maps (N, 2)
    fixed-frame points to their displacements), and true point pairs on a grid of the moving
    image (``spacing`` px apart, ``margin`` px from its edges): (moving, points fixed, points moving)."""
    h, w = fixed.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    q = cv2.perspectiveTransform(np.c_[xx.ravel(), yy.ravel()][None], matrix)[0]
    p = (q + field(q)).reshape(h, w, 2).astype(np.float32)
    moving = cv2.remap(fixed, p[..., 0], p[..., 1], cv2.INTER_LINEAR)
    gy, gx = np.mgrid[margin : h - margin : spacing, margin : w - margin : spacing]
    points_moving = np.c_[gx.ravel(), gy.ravel()].astype(np.float64)
    qm = cv2.perspectiveTransform(points_moving[None], matrix)[0]
    return moving, qm + field(qm), points_moving


def corner_error(found: np.ndarray, truth: np.ndarray, shape: tuple[int, int]) -> float:
    """Largest distance between the moving image's corners mapped by the two transforms."""
    h, w = shape
    c = np.float64([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])[None]
    return float(
        np.max(
            np.linalg.norm(cv2.perspectiveTransform(c, found) - cv2.perspectiveTransform(c, truth), axis=2)
        )
    )


def fundus_camera(image: np.ndarray) -> np.ndarray:
    """``image`` (grey) as a fundus camera shows it: black outside a disc, darker towards its edge,
    a flare at the bottom (the same in every image the camera takes)."""
    h, w = image.shape
    yy, xx = np.mgrid[:h, :w].astype(np.float32)
    r = np.hypot(xx - w / 2, yy - h / 2) / (0.48 * h)
    flare = 90 * np.exp(-(((xx - w / 2) / (0.3 * w)) ** 2 + ((yy - 0.92 * h) / (0.06 * h)) ** 2))
    out = image.astype(np.float32) * np.clip(1 - 0.6 * r**4, 0, 1) + flare
    out[r > 1] = 0
    return np.clip(out, 0, 255).astype(np.uint8)


def fundus_pair(retina: np.ndarray, shift: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two 420 x 480 cuts of the grey fundus ``retina`` (at least 720 px a side), ``shift`` px
    apart (at most 60), both under :func:`fundus_camera`, the moving one through a non-monotonic
    tone curve: (fixed, moving, the true moving -> fixed matrix)."""
    x0, y0, h, w = 110, 140, 420, 480
    fixed = fundus_camera(retina[y0 : y0 + h, x0 : x0 + w])
    (ix, fx), (iy, fy) = ((math.floor(s), s - math.floor(s)) for s in shift)
    cut = retina[y0 + iy - 60 : y0 + iy + h + 60, x0 + ix - 60 : x0 + ix + w + 60]
    sub = np.float32([[1, 0, 60 + fx], [0, 1, 60 + fy]])
    other = cv2.warpAffine(cut, sub, (w, h), flags=cv2.WARP_INVERSE_MAP | cv2.INTER_LINEAR)
    tone = (255 * np.sin(2.2 * np.arange(256) / 255) ** 2).astype(np.uint8)
    moving = fundus_camera(cv2.LUT(other, tone))
    truth = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]], [0.0, 0.0, 1.0]])
    return fixed, moving, truth

"""A synthetic large pair with a known answer, for the coarse-to-fine tests and measurements.

The truth maps moving to fixed pixels as the registration's transforms do: ``q = H x_m``,
``x_f = q + d(q)``, ``d`` a smooth field of a few pixels in the fixed frame. The moving image is
the fixed one resampled through it (``moving(x_m) = fixed(truth(x_m))``), in strips.
"""

from __future__ import annotations

import cv2
import numpy as np
from skimage import data

#: The known homography, for a fixed image of 3000 x 2000: a degree of rotation, 2 % scale,
#: a slight perspective tilt.
H = np.array([[1.015, 0.018, -21.0], [-0.016, 1.01, 14.0], [1.2e-6, -0.8e-6, 1.0]])


def field(q: np.ndarray, size: tuple[int, int], amplitude: float) -> np.ndarray:
    """``d(q)``: (N, 2) displacements, about ``amplitude`` px, one and a half waves over the image."""
    h, w = size
    u, v = q[:, 0] / w, q[:, 1] / h
    return amplitude * np.c_[np.sin(2 * np.pi * (0.8 * v + 0.3 * u)), np.cos(2 * np.pi * (0.7 * u - 0.2 * v))]


def truth(
    xy_moving: np.ndarray, size: tuple[int, int], amplitude: float, matrix: np.ndarray = H
) -> np.ndarray:
    """The true fixed point of moving points (N, 2)."""
    xy = np.asarray(xy_moving, np.float64)
    q = cv2.perspectiveTransform(xy[None], matrix)[0]
    return q + field(q, size, amplitude)


def fixed_image(size: tuple[int, int]) -> np.ndarray:
    """``skimage.data.astronaut``'s grey levels resized to ``size`` (height, width), with fine texture
    (seeded noise smoothed over 2 px) so that level 0 has detail of its own."""
    h, w = size
    base = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY)
    image = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC).astype(np.float32)
    rng = np.random.default_rng(0)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 2.0)
    image += 40 * noise / noise.std()
    return np.clip(image, 0, 255).astype(np.uint8)


def moving_image(fixed: np.ndarray, amplitude: float, matrix: np.ndarray = H, strip: int = 512) -> np.ndarray:
    """The fixed image seen through the truth (zero where it falls outside)."""
    h, w = fixed.shape[:2]
    out = np.zeros_like(fixed)
    xs = np.arange(w, dtype=np.float64)
    for y0 in range(0, h, strip):
        y1 = min(h, y0 + strip)
        gy, gx = np.meshgrid(np.arange(y0, y1, dtype=np.float64), xs, indexing="ij")
        p = truth(np.c_[gx.ravel(), gy.ravel()], (h, w), amplitude, matrix).astype(np.float32)
        map_x, map_y = p[:, 0].reshape(gx.shape), p[:, 1].reshape(gx.shape)
        out[y0:y1] = cv2.remap(fixed, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return out


def known_points(size: tuple[int, int], amplitude: float, n: int = 300, matrix: np.ndarray = H):
    """``n`` seeded (fixed, moving) point pairs, both inside their images, away from the borders."""
    h, w = size
    rng = np.random.default_rng(1)
    moving = np.c_[rng.uniform(0.08 * w, 0.92 * w, 4 * n), rng.uniform(0.08 * h, 0.92 * h, 4 * n)]
    fixed = truth(moving, size, amplitude, matrix)
    inside = (
        (fixed[:, 0] > 0.05 * w)
        & (fixed[:, 0] < 0.95 * w)
        & (fixed[:, 1] > 0.05 * h)
        & (fixed[:, 1] < 0.95 * h)
    )
    return fixed[inside][:n], moving[inside][:n]

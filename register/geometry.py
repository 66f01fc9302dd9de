"""Plane geometry shared by every stage: 3x3 transforms applied to points, resizing, corners.

Points are (N, 2) (x, y) pixels, OpenCV style; matrices are (3, 3) and map the first
frame to the second.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["corner_distance", "corners", "resize_matrix", "transform_points"]


def resize_matrix(scale: float) -> np.ndarray:
    """The 3x3 map from pixel coordinates of an image to those of ``cv2.resize(image, fx=scale, fy=scale)``.

    OpenCV resizes pixel centres, not pixel corners: x' = scale (x + 0.5) - 0.5.
    """
    shift = 0.5 * scale - 0.5
    return np.array([[scale, 0.0, shift], [0.0, scale, shift], [0.0, 0.0, 1.0]])


def transform_points(matrix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Apply a 3x3 transform to (N, 2) points; returns (N, 2) float64."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    if xy.shape[0] == 0:
        return xy
    return cv2.perspectiveTransform(xy[None], np.asarray(matrix, np.float64))[0]


def corners(shape: tuple[int, int]) -> np.ndarray:
    """The centres of the four corner pixels of an image of ``shape`` (height, width): (4, 2) float64,
    clockwise from the top left."""
    h, w = shape
    return np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)


def corner_distance(a: np.ndarray, b: np.ndarray, shape: tuple[int, int]) -> float:
    """The largest distance (px) between the corners of an image of ``shape`` mapped by ``a`` and
    by ``b``: how far apart two transforms put it."""
    box = corners(shape)
    return float(np.max(np.linalg.norm(transform_points(a, box) - transform_points(b, box), axis=1)))

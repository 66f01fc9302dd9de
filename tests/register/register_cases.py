"""Synthetic registration pairs with exact transforms: the helpers the tests share."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["KNOWN", "corner_error", "make_moving"]

#: A similarity-plus-shear transform, moving -> fixed.
KNOWN = np.array([[0.96, -0.12, 24.0], [0.10, 0.98, -12.0], [0.0, 0.0, 1.0]])


def make_moving(fixed: np.ndarray, matrix: np.ndarray, size: tuple[int, int] | None = None) -> np.ndarray:
    """The image whose pixel x shows fixed(matrix @ x): registering it onto ``fixed`` must give ``matrix``."""
    h, w = size or fixed.shape[:2]
    return cv2.warpPerspective(fixed, matrix, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def corner_error(found: np.ndarray, truth: np.ndarray, shape: tuple[int, int]) -> float:
    """Largest distance between the moving image's corners mapped by the two transforms."""
    h, w = shape
    c = np.float64([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])[None]
    return float(
        np.max(
            np.linalg.norm(cv2.perspectiveTransform(c, found) - cv2.perspectiveTransform(c, truth), axis=2)
        )
    )

"""Images seen at a slant, for the view-synthesis tests of ``ahfd match`` and ``ahfd stitch``."""

from __future__ import annotations

import math

import cv2
import numpy as np


def tilted(image: np.ndarray, tilt: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """``image`` under ``diag(1/tilt, 1) R(phi)`` (shifted into view), and that map as 3x3."""
    h, w = image.shape[:2]
    a = math.radians(phi)
    lin = np.diag([1.0 / tilt, 1.0]) @ np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64) @ lin.T
    m = np.hstack([lin, -corners.min(0)[:, None]])
    size = tuple(int(v) for v in np.ceil(corners.max(0) - corners.min(0)) + 1)
    return cv2.warpAffine(image, m, size, flags=cv2.INTER_LINEAR), np.vstack([m, [0.0, 0.0, 1.0]])

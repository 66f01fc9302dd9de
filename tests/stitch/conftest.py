"""Fixtures of the stitching tests: crops of one ``skimage.data`` image at known offsets."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import skimage.data
from stitch_cases import CROP_H, CROP_W, OFFSETS


@pytest.fixture(scope="module")
def source() -> np.ndarray:
    """skimage's coffee (400 x 600) as BGR."""
    return cv2.cvtColor(skimage.data.coffee(), cv2.COLOR_RGB2BGR)


@pytest.fixture(scope="module")
def crops(source: np.ndarray) -> list[np.ndarray]:
    return [np.ascontiguousarray(source[y : y + CROP_H, x : x + CROP_W]) for x, y in OFFSETS]

"""Fixtures of the registration tests: images from ``skimage.data`` (helpers in register_cases.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from skimage import data


@pytest.fixture(scope="session")
def camera() -> np.ndarray:
    return data.camera()


@pytest.fixture(scope="session")
def astronaut_bgr() -> np.ndarray:
    return cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)


@pytest.fixture(scope="session")
def retina() -> np.ndarray:
    """skimage's fundus photograph in grey levels, halved (705 px a side)."""
    gray = cv2.cvtColor(data.retina(), cv2.COLOR_RGB2GRAY)
    return cv2.resize(gray, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)

"""Shared synthetic images and geometry helpers for the AHFD test suite.

Every picture is made here from ``skimage.data`` (which ships with
scikit-image) or drawn with numpy Generators of fixed seed, so the suite needs
no files. Images are kept small (256-384 px) so that the whole suite runs in
well under a minute.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

import ahfd

# tests/ahfd/ mirrors the package and has no __init__.py, so when pytest runs from
# another directory it would be importable as a namespace package called ``ahfd``
# and shadow the real (editable) package. With the project root on sys.path the
# regular package always wins.
_ROOT = str(Path(__file__).resolve().parents[1])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)


def _resize(image: np.ndarray, side: int) -> np.ndarray:
    return cv2.resize(image, (side, side), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="session")
def camera() -> np.ndarray:
    """skimage's cameraman, 256x256 uint8 grey."""
    return _resize(skimage.data.camera(), 256)


@pytest.fixture(scope="session")
def astronaut_bgr() -> np.ndarray:
    """skimage's astronaut, 256x256 uint8 BGR (OpenCV channel order)."""
    return cv2.cvtColor(_resize(skimage.data.astronaut(), 256), cv2.COLOR_RGB2BGR)


@pytest.fixture(scope="session")
def astronaut_gray_384() -> np.ndarray:
    """skimage's astronaut, 384x384 uint8 grey (for the homography tests)."""
    return cv2.cvtColor(_resize(skimage.data.astronaut(), 384), cv2.COLOR_RGB2GRAY)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240607)


@pytest.fixture(scope="session")
def noise_texture() -> np.ndarray:
    """128x128 float32 in [0, 1]: smoothed random texture (fixed seed)."""
    gen = np.random.default_rng(7)
    tex = cv2.GaussianBlur(gen.random((128, 128)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(tex, None, 0.0, 1.0, cv2.NORM_MINMAX)


@pytest.fixture(scope="session")
def gaussian_blob():
    """Factory: ``gaussian_blob(side, cx, cy, sigma, amplitude=1.0, background=0.0)`` -> float32 image."""

    def make(side, cx, cy, sigma, amplitude=1.0, background=0.0):
        y, x = np.mgrid[0:side, 0:side].astype(np.float64)
        blob = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2.0 * sigma**2))
        return (background + amplitude * blob).astype(np.float32)

    return make


@pytest.fixture(scope="session")
def quadrilateral():
    """A bright convex quadrilateral on black, slightly blurred: (image uint8, corners (4, 2) float32)."""
    corners = np.array([[30, 40], [100, 35], [95, 90], [35, 85]], np.int32)
    image = np.zeros((128, 128), np.uint8)
    cv2.fillPoly(image, [corners], 220)
    return cv2.GaussianBlur(image, (0, 0), 1.0), corners.astype(np.float32)


@pytest.fixture(scope="session")
def similarity_homography():
    """Factory: ``similarity_homography(width, height, degrees, scale)`` about the image centre, 3x3."""

    def make(width, height, degrees, scale):
        affine = cv2.getRotationMatrix2D(((width - 1) / 2.0, (height - 1) / 2.0), degrees, scale)
        return np.vstack([affine, [0.0, 0.0, 1.0]])

    return make


@pytest.fixture(scope="session")
def corner_error():
    """Factory: ``corner_error(H_est, H_true, width, height)``, mean distance of the mapped image corners."""

    def error(h_est, h_true, width, height):
        c = np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], np.float64)
        c = c.reshape(-1, 1, 2)
        return float(
            np.linalg.norm(
                cv2.perspectiveTransform(c, h_est) - cv2.perspectiveTransform(c, h_true), axis=2
            ).mean()
        )

    return error


@pytest.fixture(scope="session")
def fit_homography():
    """Factory: ``fit_homography(p1, p2)``: RANSAC (3 px) then a least-squares refit on its inliers.

    Returns ``(H, inliers)``; ``H`` is None when fewer than 4 correspondences are given.
    """

    def fit(p1, p2):
        p1 = np.asarray(p1, np.float32).reshape(-1, 2)
        p2 = np.asarray(p2, np.float32).reshape(-1, 2)
        if len(p1) < 4:
            return None, 0
        h, inl = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
        if h is None:
            return None, 0
        inl = inl.ravel().astype(bool)
        refined, _ = cv2.findHomography(p1[inl], p2[inl], 0)
        return (refined if refined is not None else h), int(inl.sum())

    return fit


@pytest.fixture
def restore_threads():
    """Restore OpenCV's thread count after a test that changes it."""
    before = cv2.getNumThreads()
    yield before
    cv2.setNumThreads(before)


@pytest.fixture(scope="module")
def matched_pair(astronaut_gray_384, similarity_homography):
    """Astronaut and a rotated, scaled copy, their features, matches and a fitted homography."""
    image1 = astronaut_gray_384
    h_true = similarity_homography(384, 384, 15.0, 0.9)
    image2 = cv2.warpPerspective(image1, h_true, (384, 384))
    f1, f2 = ahfd.extract(image1), ahfd.extract(image2)
    matches = ahfd.match(f1, f2)
    p1, p2 = matches.points(f1, f2)
    h, mask = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
    return (image1, image2), (f1, f2), matches, h, mask.ravel().astype(bool)

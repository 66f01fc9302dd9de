"""Exposure compensation (:mod:`stitch.exposure`): every entry of ``COMPENSATORS`` on a known
two-image set, gains applied as OpenCV applies them, and every entry through the stitcher."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from stitch_cases import CROP_H, CROP_W

from stitch import StitchConfig, Stitcher
from stitch.exposure import COMPENSATORS, GAIN_STRIP, apply_gains, fit_gains, gain_maps
from stitch.warp import Warped

#: B's exposure against A's, per channel (B, G, R).
SCALE = np.array([0.7, 0.8, 0.9])


def two_exposures(crop: np.ndarray) -> Warped:
    """Two views of one crop, the second darker by :data:`SCALE` and shifted by 100 px: they
    overlap on 160 columns."""
    dark = np.clip(np.rint(crop * SCALE), 0, 255).astype(np.uint8)
    left, right = np.ascontiguousarray(crop[:, :260]), np.ascontiguousarray(dark[:, 100:360])
    masks = [np.full((CROP_H, 260), 255, np.uint8)] * 2
    return Warped([(0, 0), (100, 0)], [left, right], masks)


def overlap_means(low: Warped, gains: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Mean B, G, R of A and of B on their overlap after the gains."""
    a, b = (apply_gains(im, g) for im, g in zip(low.images, gains, strict=True))
    return a[:, 100:].reshape(-1, 3).mean(0), b[:, :160].reshape(-1, 3).mean(0)


@pytest.fixture(scope="module")
def low(source: np.ndarray) -> Warped:
    return two_exposures(np.ascontiguousarray(source[50 : 50 + CROP_H, :360]))


@pytest.mark.parametrize("kind", list(COMPENSATORS))
def test_every_compensator_evens_out_the_exposures(low: Warped, kind: str) -> None:
    """B is A darker by 0.7, 0.8, 0.9 per channel. Every compensator but none brings B closer to A
    in every channel (OpenCV's gains are pulled towards 1, so only part of the way); gains per
    channel are (by, bx, 3) maps, the others (by, bx); none changes nothing."""
    gains = fit_gains(low, kind)
    assert len(gains) == 2 and all(g.dtype == np.float32 for g in gains)
    a, b = overlap_means(low, gains)
    before = 1 - SCALE
    if kind == "none":
        assert all((g == 1).all() for g in gains)
        assert np.array_equal(apply_gains(low.images[0], gains[0]), low.images[0])
        np.testing.assert_allclose(b / a, SCALE, atol=0.01)
        return
    assert gains[0].ndim == (3 if COMPENSATORS[kind].per_channel else 2)
    after = np.abs(1 - b / a)
    assert (after < before - 0.02).all() and after.sum() < 0.8 * before.sum()


@pytest.mark.parametrize("kind", [k for k in COMPENSATORS if k != "none"])
def test_apply_gains_matches_opencv_compensation(crops: list[np.ndarray], kind: str) -> None:
    """The gains stretched in strips give OpenCV's own ``ExposureCompensator.apply`` result."""
    images = [crops[0], np.ascontiguousarray(cv2.convertScaleAbs(crops[1], alpha=0.8))]
    masks = [cv2.UMat(np.full((CROP_H, CROP_W), 255, np.uint8)) for _ in images]
    compensator = COMPENSATORS[kind].make()
    compensator.feed([(0, 0), (150, 0)], images, masks)
    tall = np.ascontiguousarray(np.vstack([images[1]] * 2))  # more rows than one strip
    assert tall.shape[0] > GAIN_STRIP
    gains = gain_maps(compensator, COMPENSATORS[kind].per_channel)[1]
    for image in (images[1], tall):
        expected = compensator.apply(1, (150, 0), image.copy(), None)
        expected = expected.get() if isinstance(expected, cv2.UMat) else expected
        ours = apply_gains(image, gains)
        assert np.abs(ours.astype(int) - expected).max() <= 1
        assert (ours != expected).mean() < 1e-4
        assert np.mean(ours) > np.mean(image)  # the darker crop is brightened


def test_16_bit_images_get_their_gains_as_int16_halves() -> None:
    image = np.full((3, 4, 3), 40000, np.uint16)
    out = apply_gains(image, np.array([[[1.0, 0.5, 1.5]]], np.float32))
    assert out.dtype == np.int16 and out[0, 0].tolist() == [20000, 10000, 30000]


@pytest.mark.parametrize("kind", list(COMPENSATORS))
def test_every_compensator_through_the_stitcher(crops: list[np.ndarray], kind: str) -> None:
    pano, report = Stitcher(StitchConfig(mode="scans", exposure=kind)).stitch(crops[:2])
    assert report.status == "ok" and abs(pano.shape[1] - 410) <= 3

"""Blenders (:mod:`stitch.blend`): every entry of ``BLENDERS`` on a known two-image canvas,
16-bit pixels kept, and every entry through the stitcher."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stitch import StitchConfig, Stitcher
from stitch.blend import BLENDERS, Claims, blender_for, feedable, from_blender
from stitch.exposure import apply_gains

#: Two flat images (BGR), A on x 0..119 and B on x 80..199 of a 200 x 60 canvas, full masks.
A, B = (40, 80, 120), (200, 160, 100)
CANVAS = (0, 0, 200, 60)


def blend_two(kind: str, strength: float = 5.0) -> np.ndarray:
    blender = blender_for(CANVAS, kind, strength)
    for colour, x0 in ((A, 0), (B, 80)):
        image = np.full((60, 120, 3), colour, np.uint8)
        blender.feed(feedable(blender, image), np.full((60, 120), 255, np.uint8), (x0, 0))
    result, mask = blender.blend(None, None)
    assert (mask > 0).all()
    return from_blender(result, np.uint8)


@pytest.mark.parametrize("kind", list(BLENDERS))
def test_every_blender_keeps_what_one_image_covers(kind: str) -> None:
    out = blend_two(kind).astype(int)
    assert np.abs(out[:, :60] - A).max() <= 1 and np.abs(out[:, 140:] - B).max() <= 1


def test_the_overlap_known_answer() -> None:
    """Both images cover x 80..119 (full masks): multi-band blends them to their mean at its centre,
    rising steadily from A to B; feather weights (distance to the mask's edge, and the image's
    border is no edge) are 1 all over it: the mean; no blending keeps the image fed last."""
    mean = np.add(A, B) / 2
    multiband, feather, plain = blend_two("multiband"), blend_two("feather"), blend_two("none")
    assert np.abs(multiband[30, 100] - mean).max() <= 2
    assert (np.diff(multiband[30, :, 0].astype(int)) >= 0).all()
    assert np.abs(feather[:, 81:119] - mean).max() <= 2
    assert (plain[:, 80:] == B).all()


def test_under_a_pixel_of_transition_is_no_blending() -> None:
    assert np.array_equal(blend_two("multiband", 0.0), blend_two("none"))
    assert np.array_equal(blend_two("feather", 0.0), blend_two("none"))


def test_only_the_multiband_blender_takes_8_bits() -> None:
    image = np.zeros((2, 2, 3), np.uint8)
    for kind in BLENDERS:
        fed = feedable(blender_for(CANVAS, kind, 5.0), image)
        assert fed.dtype == (np.uint8 if kind == "multiband" else np.int16)


@pytest.mark.parametrize(("kind", "strength"), [("multiband", 0.0), *((k, 5.0) for k in BLENDERS)])
def test_blender_keeps_16_bits(kind: str, strength: float) -> None:
    """A 16-bit ramp up to 60000 cut in two overlapping images comes back within 8 levels
    (at 8 bits: up to 128), the overlap given to one image (:class:`Claims`).

    The feather blender truncates each pixel times its weight to int16 before dividing by the
    weight: within a few pixels of a mask's edge, where the weight is small, it is off by up to
    1 / weight halves (OpenCV's arithmetic; at 8 bits as many levels of 255).
    """
    y, x = np.mgrid[0:200, 0:500]
    ramp = (5000 + 100 * x + 20 * y).astype(np.uint16)
    ramp = cv2.merge([ramp, ramp + np.uint16(1), ramp + np.uint16(3)])
    canvas = (0, 0, 500, 200)
    blender, claims = blender_for(canvas, kind, strength), Claims(canvas)
    for x0, width in ((0, 250), (200, 300)):  # a seam at x = 250, inside both images
        image = np.ascontiguousarray(ramp[:, x0 : x0 + 300])
        fed = apply_gains(image, np.ones((1, 1), np.float32))
        assert fed.dtype == np.int16
        mask = np.zeros((200, 300), np.uint8)
        mask[:, :width] = 255
        mask = claims.claim((x0, 0), mask)
        assert (mask == 0).sum() == 50 * 200  # A: beyond its seam; B: what A claimed
        blender.feed(fed, mask, (x0, 0))
    result, mask = blender.blend(None, None)
    out = from_blender(result, np.uint16)
    assert out.dtype == np.uint16 and (mask > 0).all()
    error = np.abs(out.astype(np.int64) - ramp)[4:-4, 4:-4]  # fixed-point pyramid levels
    if kind == "feather":
        assert error[:, 240 - 4 : 260 - 4].max() <= 48
        error = np.delete(error, np.s_[240 - 4 : 260 - 4], axis=1)
    assert error.max() <= 8


def test_from_blender_spans_the_16_bit_range() -> None:
    half = np.array([[[-5, 0, 1], [16384, 32767, 32767]]], np.int16)
    assert from_blender(half, np.uint16).tolist() == [[[0, 0, 2], [32769, 65535, 65535]]]
    assert from_blender(np.array([[[-3, 128, 300]]], np.int16), np.uint8).tolist() == [[[0, 128, 255]]]


@pytest.mark.parametrize("kind", list(BLENDERS))
def test_every_blender_through_the_stitcher(crops: list[np.ndarray], kind: str) -> None:
    """Two translated crops: the known 410 px wide scan, whatever the blender."""
    pano, report = Stitcher(StitchConfig(mode="scans", blender=kind)).stitch(crops[:2])
    assert report.status == "ok" and abs(pano.shape[1] - 410) <= 3

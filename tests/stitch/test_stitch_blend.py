"""Blenders (:mod:`stitch.blend`): every entry of ``BLENDERS`` on a known two-image canvas,
16-bit pixels kept, and every entry through the stitcher."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stitch import StitchConfig, Stitcher
from stitch.blend import (
    BLENDERS,
    Claims,
    StripBlender,
    blender_for,
    feedable,
    from_blender,
    strip_count,
    transition_width,
)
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


def _strip_canvas(axis: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, tuple[int, int]]]:
    """Textured images (with ragged masks, 8 or 16 bits' int16 halves aside) overlapping on a
    long canvas: (image, mask, corner) each."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(4):
        h, w = 700 + 17 * k, 900 - 13 * k
        image = cv2.GaussianBlur((rng.random((h, w, 3)) * 255).astype(np.uint8), (0, 0), 2.0)
        mask = np.zeros((h, w), np.uint8)
        cv2.ellipse(mask, (w // 2, h // 2), (w // 2 - 3 * k, h // 2 - 5), 7.0 * k, 0, 360, 255, -1)
        corner = (3 + 690 * k, 11 + 9 * k) if axis == 0 else (11 + 9 * k, 3 + 690 * k)
        if axis == 1:
            image, mask = np.ascontiguousarray(image.transpose(1, 0, 2)), np.ascontiguousarray(mask.T)
        out.append((image, mask, corner))
    return out


@pytest.mark.parametrize(("axis", "strength"), [(0, 5.0), (1, 5.0), (0, 2.0)])
def test_strips_blend_as_one_blender(axis: int, strength: float) -> None:
    """The multi-band blend in strips (:class:`StripBlender`, on threads) gives the pixels and the
    mask of one blender for the whole canvas, cut across x or y; one thread keeps one blender."""
    fed = _strip_canvas(axis, 3)
    corners, sizes = [c for _, _, c in fed], [(m.shape[1], m.shape[0]) for _, m, _ in fed]
    canvas = tuple(cv2.detail.resultRoi(corners=corners, sizes=sizes))
    one, strips = blender_for(canvas, "multiband", strength, 1), blender_for(canvas, "multiband", strength, 3)
    assert isinstance(one, cv2.detail.MultiBandBlender) and isinstance(strips, StripBlender)
    assert len(strips.strips) > 1 and all(b - a >= 4 * 2**1 for a, b in strips.strips)
    for image, mask, corner in fed:
        for blender in (one, strips):
            blender.feed(feedable(blender, image), mask, corner)
    (a, a_mask), (b, b_mask) = one.blend(None, None), strips.blend()
    assert a.shape == b.shape and np.array_equal(a_mask, b_mask) and (a_mask > 0).mean() > 0.5
    diff = np.abs(a.astype(int) - b)
    # OpenCV's arithmetic on the same pixels: the same values (a vector unit's tail could round
    # a weight's last bit otherwise, hence one grey level on a few pixels at most).
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-4


def test_short_canvases_are_not_cut() -> None:
    """A canvas under MIN_STRIP_PIXELS, or shorter than four margins (STRIP_MARGIN_CELLS cells
    each), keeps one blender; so does the feather blender."""
    assert isinstance(blender_for((0, 0, 600, 400), "multiband", 5.0, 2), cv2.detail.MultiBandBlender)
    assert strip_count((0, 0, 600, 400), transition_width((0, 0, 600, 400), 5.0), 8) == 1
    assert strip_count((0, 0, 12000, 400), transition_width((0, 0, 12000, 400), 5.0), 2) == 2
    # 2,000 x 1,100 px: 5 bands, margins of 3 x 2^5 px; 2,000 px hold 5 strips of 4 margins.
    assert strip_count((0, 0, 2000, 1100), transition_width((0, 0, 2000, 1100), 5.0), 8) == 5
    assert not isinstance(blender_for((0, 0, 12000, 400), "feather", 5.0, 2), StripBlender)

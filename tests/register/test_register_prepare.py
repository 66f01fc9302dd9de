"""Preparation: matching resolution, content masks, the inputs refused, the scale round trip."""

from __future__ import annotations

import numpy as np
import pytest
from register_cases import KNOWN

import ahfd
import register
from ahfd.errors import InvalidImageError
from register.config import RegisterConfig
from register.errors import RegisterError
from register.prepare import check_pair, check_points, prepare, represent, to_full, to_match
from register.represent import ridge_map


def test_large_images_are_matched_at_about_match_megapix(camera):
    big = np.kron(camera, np.ones((4, 4), np.uint8))  # 2048 x 2048
    p = prepare(big, None, RegisterConfig(match_megapix=0.25), "fixed")
    assert p.size == (2048, 2048) and p.scale == pytest.approx(0.5 / 2.048, rel=1e-9)
    assert abs(p.gray.size - 0.25e6) < 0.01e6 and p.mask.shape == p.gray.shape


def test_the_users_mask_is_intersected_with_the_content(camera):
    mask = np.zeros_like(camera)
    mask[:, :256] = 1
    p = prepare(camera, mask, RegisterConfig(), "fixed")
    assert p.mask[:, :256].all() and not p.mask[:, 256:].any()
    with pytest.raises(RegisterError, match="covers nothing"):
        prepare(camera, np.zeros_like(camera), RegisterConfig(), "fixed")


def test_to_full_undoes_to_match(camera):
    fixed = prepare(np.kron(camera, np.ones((2, 2), np.uint8)), None, RegisterConfig(match_megapix=0.3), "f")
    moving = prepare(camera, None, RegisterConfig(match_megapix=0.1), "m")
    np.testing.assert_allclose(to_full(to_match(KNOWN, fixed, moving), fixed, moving), KNOWN, atol=1e-9)


def test_inputs_are_refused_with_the_fix(camera):
    with pytest.raises(InvalidImageError, match="fixed: expected a numpy array"):
        check_pair([[0]], camera)
    with pytest.raises(InvalidImageError, match=r"moving: shape \(2, 2, 2, 2\) is not an image"):
        check_pair(camera, np.zeros((2, 2, 2, 2)))
    with pytest.raises(RegisterError, match="row i of both"):
        check_points((np.zeros((3, 2)), np.zeros((2, 2))))
    with pytest.raises(RegisterError, match=r"\(N, 2\)"):
        check_points((np.zeros((3, 3)), np.zeros((3, 3))))
    pf, pm = check_points(([[1, 2]], [[3, 4]]))
    assert pf.dtype == np.float64 and pm.shape == (1, 2)


@pytest.mark.parametrize(
    "bad",
    [
        [[0] * 32] * 32,  # a list
        np.zeros(100, np.uint8),  # 1-D: was "fixed has 2 dimensions and moving 1"
        np.zeros((20, 20, 3, 2), np.uint8),  # 4-D: "... volumes are not supported"
        np.zeros((8, 8), np.uint8),
        np.zeros((40, 40), np.int32),
        np.full((40, 40), np.nan, np.float32),
        np.zeros((0, 40), np.uint8),
    ],
    ids=["list", "1-D", "4-D", "tiny", "int32", "nan", "empty"],
)
def test_register_refuses_an_image_with_the_detectors_own_message(camera, bad):
    with pytest.raises(InvalidImageError) as detector:
        ahfd.extract(bad, name="moving")
    with pytest.raises(InvalidImageError) as registration:
        register.register(camera, bad)
    assert str(registration.value) == str(detector.value)


def test_more_channels_than_bgra_are_checked_on_the_channel_taken(camera):
    five = np.dstack([camera] * 5)
    assert check_pair(camera, five)[1] is five  # ``channel`` picks one of them
    five = five.astype(np.float32)
    five[:, :, 3] = np.nan
    with pytest.raises(InvalidImageError, match=r"moving: .* NaN or infinite values"):
        register.register(camera, five, register.RegisterConfig(channel=3))


def test_a_representation_is_made_once_per_pair(camera):
    config = RegisterConfig()
    fixed = prepare(camera, None, config, "fixed")
    moving = prepare(camera[::-1].copy(), None, config, "moving")
    a, b = represent("ridge", fixed, moving)
    np.testing.assert_array_equal(a, ridge_map(fixed.gray, fixed.mask))
    np.testing.assert_array_equal(b, ridge_map(moving.gray, moving.mask))
    again = represent("ridge", fixed, moving)
    assert again[0] is a and again[1] is b
    # Another moving image (same pixels, another object) gets its own.
    other = prepare(camera[::-1].copy(), None, config, "moving")
    assert represent("ridge", fixed, other)[1] is not b
    inverted = represent("inverted", fixed, other)
    assert inverted[0] is fixed.gray
    np.testing.assert_array_equal(inverted[1], 255 - other.gray)

import cv2
import numpy as np
import pytest

from ahfd.config import PreprocessConfig
from ahfd.preprocess import enhance_contrast, estimate_noise, preprocess, smoothing_sigma


@pytest.mark.parametrize("sigma", [0.005, 0.02, 0.05])
def test_immerkaer_estimate_of_gaussian_noise_is_within_10_percent(rng, sigma):
    image = (0.5 + rng.normal(0.0, sigma, (256, 256))).astype(np.float32)
    assert estimate_noise(image) == pytest.approx(sigma, rel=0.1)


def test_noise_of_a_constant_image_is_zero():
    assert estimate_noise(np.full((64, 64), 0.3, np.float32)) == pytest.approx(0.0, abs=1e-9)


def test_noise_kernel_cancels_quadratic_structure():
    y, x = np.mgrid[0:64, 0:80].astype(np.float64) / 80.0
    surface = (0.1 + 0.3 * x + 0.2 * y + 0.2 * x**2 - 0.1 * x * y + 0.15 * y**2).astype(np.float32)
    assert estimate_noise(surface) < 1e-5


def test_noise_estimate_follows_immerkaer_formula(rng):
    image = rng.random((40, 50)).astype(np.float32)
    i = image.astype(np.float64)
    c = i[1:-1, 1:-1]
    n, s, w, e = i[:-2, 1:-1], i[2:, 1:-1], i[1:-1, :-2], i[1:-1, 2:]
    nw, ne, sw, se = i[:-2, :-2], i[:-2, 2:], i[2:, :-2], i[2:, 2:]
    conv = 4 * c - 2 * (n + s + w + e) + (nw + ne + sw + se)
    expected = np.sqrt(np.pi / 2) * np.abs(conv).sum() / (6 * 48 * 38)
    assert estimate_noise(image) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize(("noise", "expected"), [(0.0, 0.0), (0.01, 0.6), (0.02, 1.2), (1.0, 2.5)])
def test_adaptive_sigma_is_clipped_proportional_to_noise(noise, expected):
    assert smoothing_sigma(noise, PreprocessConfig()) == pytest.approx(expected)


def test_adaptive_sigma_respects_the_lower_bound():
    assert smoothing_sigma(0.0, PreprocessConfig(sigma_range=(0.8, 2.0))) == pytest.approx(0.8)


def test_explicit_sigma_overrides_the_noise():
    assert smoothing_sigma(0.5, PreprocessConfig(sigma=0.3)) == pytest.approx(0.3)


def test_no_smoothing_and_no_contrast_keeps_the_image(noise_texture):
    pre = preprocess(noise_texture, PreprocessConfig(sigma=0.0, contrast="none"))
    np.testing.assert_array_equal(pre.image, noise_texture)
    np.testing.assert_array_equal(pre.image_u8, np.rint(noise_texture * 255).astype(np.uint8))
    assert pre.smoothing_sigma == 0.0 and pre.contrast == "none"


def test_smoothing_removes_noise(rng):
    noisy = (0.5 + rng.normal(0.0, 0.05, (128, 128))).astype(np.float32)
    pre = preprocess(noisy, PreprocessConfig(sigma=2.0, contrast="none"))
    assert estimate_noise(pre.image) < 0.2 * estimate_noise(noisy)


def test_noisier_image_gets_more_smoothing(noise_texture, rng):
    noisy = noise_texture + rng.normal(0.0, 0.02, noise_texture.shape).astype(np.float32)
    clean, dirty = preprocess(noise_texture), preprocess(noisy)
    assert dirty.noise_sigma > clean.noise_sigma + 0.01
    assert dirty.smoothing_sigma > clean.smoothing_sigma


def test_equalize_flattens_the_histogram(rng):
    dark = np.clip(rng.normal(0.25, 0.08, (128, 128)), 0.0, 1.0).astype(np.float32)
    pre = preprocess(dark, PreprocessConfig(sigma=0.0, contrast="equalize"))
    uniform = np.arange(1, 257) / 256

    def cdf(u8):
        return np.cumsum(np.bincount(u8.ravel(), minlength=256)) / u8.size

    assert np.abs(cdf(np.rint(dark * 255).astype(np.uint8)) - uniform).max() > 0.5
    assert np.abs(cdf(pre.image_u8) - uniform).max() < 0.05


def test_clahe_stretches_a_low_contrast_image(noise_texture):
    flat = (0.45 + 0.1 * noise_texture).astype(np.float32)  # greys 115..140
    pre = preprocess(flat, PreprocessConfig(sigma=0.0, contrast="clahe"))
    assert np.ptp(pre.image_u8) > 2 * np.ptp(np.rint(flat * 255))


def test_enhanced_image_is_the_quantised_one_in_unit_range(noise_texture):
    for contrast in ("clahe", "equalize"):
        pre = preprocess(noise_texture, PreprocessConfig(contrast=contrast))
        np.testing.assert_allclose(pre.image, pre.image_u8 / 255.0, atol=1e-6)
        assert pre.contrast == contrast


def test_enhance_contrast_none_is_identity(noise_texture):
    u8 = np.rint(noise_texture * 255).astype(np.uint8)
    assert enhance_contrast(u8, PreprocessConfig(contrast="none")) is u8


def test_clahe_uses_clip_and_tiles(noise_texture):
    u8 = np.rint(noise_texture * 100 + 50).astype(np.uint8)
    low = enhance_contrast(u8, PreprocessConfig(clahe_clip=1.0, clahe_tiles=4))
    high = enhance_contrast(u8, PreprocessConfig(clahe_clip=8.0, clahe_tiles=4))
    assert np.std(high.astype(float)) > np.std(low.astype(float))
    reference = cv2.createCLAHE(clipLimit=8.0, tileGridSize=(4, 4)).apply(u8)
    np.testing.assert_array_equal(high, reference)


def test_reported_sigma_is_zero_when_no_smoothing_is_applied(rng):
    x = np.tile(np.linspace(0.1, 0.9, 128, dtype=np.float32), (128, 1))
    image = x + rng.normal(0.0, 0.0005, x.shape).astype(np.float32)  # noise 5e-4 -> sigma 0.03
    pre = preprocess(image, PreprocessConfig(contrast="none"))
    assert 0.0 < 60.0 * pre.noise_sigma <= 0.05
    smoothed = not np.array_equal(pre.image, image)
    assert smoothed or pre.smoothing_sigma == 0.0

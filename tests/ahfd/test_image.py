import importlib.util
import re

import cv2
import numpy as np
import pytest

import ahfd
from ahfd import AHFDError, InvalidImageError, InvalidMaskError
from ahfd.image import MIN_IMAGE_SIDE, bit_depth, to_gray_float, validate_mask


def _ramp_u8():
    return np.tile(np.arange(256, dtype=np.uint8), (32, 1))


def test_uint8_is_scaled_by_255():
    gray = to_gray_float(_ramp_u8())
    np.testing.assert_allclose(gray[0], np.arange(256) / 255.0, atol=1e-7)


def test_uint16_is_scaled_by_65535():
    image = np.tile(np.array([0, 257, 32768, 65535], np.uint16), (16, 4))
    gray = to_gray_float(image)
    np.testing.assert_allclose(gray[0, :4], [0.0, 257 / 65535, 32768 / 65535, 1.0], atol=1e-7)


@pytest.mark.parametrize(
    ("top", "depth"), [(0, 8), (255, 8), (256, 10), (1023, 10), (4095, 12), (9000, 14), (65535, 16)]
)
def test_the_bit_depth_of_uint16_values_comes_from_the_data(top, depth):
    image = np.zeros((16, 16), np.uint16)
    image[3, 4] = top
    assert bit_depth(image) == depth
    if top:
        assert to_gray_float(image)[3, 4] == pytest.approx(top / (2**depth - 1))


@pytest.mark.parametrize("shift", [0, 2, 4])
def test_8_10_and_12_bit_values_in_uint16_find_what_8_bit_finds(camera, shift):
    plain = len(ahfd.extract(camera))
    wide = camera.astype(np.uint16) << shift  # 0..255, 10-bit, 12-bit
    assert len(ahfd.extract(wide)) >= 0.9 * plain > 100


def test_one_wild_pixel_does_not_darken_a_float_image(camera):
    image = camera.astype(np.float32) / 255.0
    image[5, 7] = 1e6
    gray = to_gray_float(image)
    assert gray[5, 7] == 1.0 and np.median(gray) == pytest.approx(np.median(camera) / 255.0, abs=0.02)
    assert len(ahfd.extract(image)) >= 0.9 * len(ahfd.extract(camera))


def test_float_in_unit_range_is_kept_as_is(noise_texture):
    image = (0.2 + 0.5 * noise_texture).astype(np.float64)
    np.testing.assert_array_equal(to_gray_float(image), image.astype(np.float32))


def test_float_outside_unit_range_is_stretched_linearly():
    image = np.tile(np.linspace(-2.0, 6.0, 33), (20, 1))
    gray = to_gray_float(image)
    np.testing.assert_allclose(gray[0], (image[0] + 2.0) / 8.0, atol=1e-6)


def test_constant_float_outside_unit_range_becomes_zero():
    np.testing.assert_array_equal(to_gray_float(np.full((20, 20), 7.0)), 0.0)


@pytest.mark.parametrize(
    ("bgr", "weight"), [((255, 0, 0), 0.114), ((0, 255, 0), 0.587), ((0, 0, 255), 0.299)]
)
def test_colour_is_read_as_bgr(bgr, weight):
    image = np.zeros((16, 16, 3), np.uint8)
    image[:] = bgr
    assert to_gray_float(image)[0, 0] == pytest.approx(weight, abs=1e-3)


def test_bgra_ignores_alpha(astronaut_bgr):
    bgra = cv2.cvtColor(astronaut_bgr, cv2.COLOR_BGR2BGRA)
    bgra[..., 3] = np.arange(bgra.shape[1], dtype=np.uint8)[None, :]
    np.testing.assert_allclose(to_gray_float(bgra), to_gray_float(astronaut_bgr), rtol=0, atol=1e-6)


def test_single_channel_axis_is_dropped(camera):
    np.testing.assert_array_equal(to_gray_float(camera[:, :, None]), to_gray_float(camera))


def test_output_is_contiguous_float32_of_the_input_size(camera):
    view = camera[::2, ::-1].T  # non-contiguous input
    gray = to_gray_float(view)
    assert gray.dtype == np.float32 and gray.flags.c_contiguous and gray.shape == view.shape
    np.testing.assert_allclose(gray, view / 255.0, atol=1e-7)


def test_smallest_accepted_side_is_16():
    assert MIN_IMAGE_SIDE == 16
    assert to_gray_float(np.zeros((16, 16), np.uint8)).shape == (16, 16)


@pytest.mark.parametrize(
    ("image", "message"),
    [
        ([[0] * 32] * 32, "expected a numpy array, got list"),
        (None, "expected a numpy array, got NoneType"),
        ("image.png", "expected a numpy array, got str"),
        (np.zeros((0, 0), np.uint8), "empty"),
        (np.zeros(0, np.float32), "empty"),
        (np.zeros(100, np.uint8), r"shape \(100,\) is not an image"),
        (np.zeros((32, 32, 2), np.uint8), r"shape \(32, 32, 2\) is not an image"),
        (np.zeros((32, 32, 5), np.uint8), r"shape \(32, 32, 5\) is not an image"),
        (np.zeros((32, 32, 1, 1), np.uint8), "is not an image"),
        (np.zeros((15, 64), np.uint8), "64x15 px is smaller.*at least 16 px"),
        (np.zeros((64, 15), np.uint8), "15x64 px is smaller.*at least 16 px"),
        (np.full((32, 32), np.nan, np.float32), "1024 NaN or infinite"),
        (np.where(np.eye(32) > 0, np.inf, 0.5), "32 NaN or infinite"),
        (np.zeros((32, 32), bool), "dtype bool is not supported"),
        (np.zeros((32, 32), np.complex128), "dtype complex128 is not supported"),
        (np.zeros((32, 32), np.int64), "dtype int64 is not supported"),
        (np.zeros((32, 32), np.int8), "dtype int8 is not supported"),
        (np.zeros((32, 32), np.float16), "dtype float16 is not supported"),
        (np.zeros((32, 32), object), "dtype object is not supported"),
    ],
)
def test_bad_images_raise_invalid_image_error(image, message):
    with pytest.raises(InvalidImageError, match=message):
        to_gray_float(image)


def test_invalid_image_error_is_an_ahfd_error_and_value_error():
    assert issubclass(InvalidImageError, AHFDError) and issubclass(InvalidImageError, ValueError)


def test_error_message_names_the_image():
    with pytest.raises(InvalidImageError, match=r"^left\.png: "):
        to_gray_float(np.zeros(5), name="left.png")


def test_nan_in_a_colour_image_is_rejected():
    image = np.full((20, 20, 3), 0.5, np.float32)
    image[3, 4, 1] = np.nan
    with pytest.raises(InvalidImageError, match="1 NaN or infinite"):
        to_gray_float(image)


def test_finite_float64_beyond_float32_range_is_stretched():
    image = np.tile(np.linspace(0.0, 1e300, 32), (32, 1))
    gray = to_gray_float(image)
    np.testing.assert_allclose(gray[0], np.linspace(0.0, 1.0, 32), atol=1e-6)


def test_finite_float32_with_a_range_beyond_float32_max_is_stretched():
    image = np.tile(np.linspace(-3e38, 3e38, 32, dtype=np.float32), (32, 1))
    gray = to_gray_float(image)
    np.testing.assert_allclose(gray[0], np.linspace(0.0, 1.0, 32), atol=1e-6)


def test_non_array_hint_points_to_an_existing_loader():
    with pytest.raises(InvalidImageError) as info:
        to_gray_float([[0]])
    for module in re.findall(r"\b(ahfd(?:\.\w+)+)\.\w+\b", str(info.value)):
        assert importlib.util.find_spec(module) is not None, f"{module} does not exist"


def test_mask_none_means_no_mask():
    assert validate_mask(None, (20, 30)) is None


@pytest.mark.parametrize("mask", [np.array([[0, 255], [7, 0]], np.uint8), np.array([[0, 1], [1, 0]], bool)])
def test_mask_is_converted_to_bool_nonzero(mask):
    np.testing.assert_array_equal(validate_mask(mask, (2, 2)), [[False, True], [True, False]])


def test_mask_with_single_channel_axis_is_accepted():
    mask = np.zeros((20, 30, 1), np.uint8)
    mask[5, 6] = 1
    out = validate_mask(mask, (20, 30))
    assert out.shape == (20, 30) and out.sum() == 1 and out[5, 6]


@pytest.mark.parametrize(
    ("mask", "message"),
    [
        (np.ones((30, 20), np.uint8), r"shape \(30, 20\) does not match the image \(20, 30\)"),
        (np.ones((20, 30, 3), np.uint8), r"shape \(20, 30, 3\) does not match"),
        (np.ones(600, np.uint8), r"shape \(600,\) does not match"),
        ([[1] * 30] * 20, "expected a numpy array, got list"),
        (np.ones((20, 30), np.complex64), "dtype complex64 is not a mask"),
        (np.full((20, 30), "a"), "is not a mask"),
    ],
)
def test_bad_masks_raise_invalid_mask_error(mask, message):
    with pytest.raises(InvalidMaskError, match=message):
        validate_mask(mask, (20, 30))


def test_a_mask_with_nan_is_refused_not_taken_as_use_everywhere():
    mask = np.ones((20, 30), np.float32)
    mask[0, 0] = np.nan  # NaN != 0 counted as "detect here"
    with pytest.raises(InvalidMaskError, match="mask: NaN or infinite values"):
        validate_mask(mask, (20, 30))

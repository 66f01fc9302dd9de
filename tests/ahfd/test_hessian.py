import numpy as np
import pytest

from ahfd.hessian import (
    AHFD_LAYER_SIZES,
    Blobs,
    fast_hessian,
    find_extrema,
    hessian_response,
    pyramid_hessian,
    surf_layer_sizes,
)


def _box(image, y0, y1, x0, x1):
    """Sum of image[y0..y1, x0..x1], both ends inclusive."""
    return float(image[y0 : y1 + 1, x0 : x1 + 1].astype(np.float64).sum())


def _brute_force_det(image, y, x, size):
    """SURF's box-filter Hessian determinant at one pixel, from explicit box sums (Bay et al. 2008)."""
    lobe = size // 3
    a, b = lobe // 2, lobe - 1  # half width of the centre lobe, half height of an xx/yy lobe
    dxx = (
        _box(image, y - b, y + b, x - a - lobe, x - a - 1)
        + _box(image, y - b, y + b, x + a + 1, x + a + lobe)
        - 2 * _box(image, y - b, y + b, x - a, x + a)
    )
    dyy = (
        _box(image, y - a - lobe, y - a - 1, x - b, x + b)
        + _box(image, y + a + 1, y + a + lobe, x - b, x + b)
        - 2 * _box(image, y - a, y + a, x - b, x + b)
    )
    dxy = (
        _box(image, y - lobe, y - 1, x - lobe, x - 1)
        + _box(image, y + 1, y + lobe, x + 1, x + lobe)
        - _box(image, y - lobe, y - 1, x + 1, x + lobe)
        - _box(image, y + 1, y + lobe, x - lobe, x - 1)
    )
    return (dxx * dyy - (0.9 * dxy) ** 2) / size**4


@pytest.mark.parametrize("size", [9, 15, 21, 27])
def test_response_equals_brute_force_box_sums(rng, size):
    image = rng.random((64, 72)).astype(np.float32)
    response = hessian_response(image, size)
    half = size // 2
    for y in range(half + 1, 64 - half - 1, 5):
        for x in range(half + 1, 72 - half - 1, 7):
            assert response[y, x] == pytest.approx(_brute_force_det(image, y, x, size), abs=1e-7)


@pytest.mark.parametrize("size", [9, 21])
def test_response_is_zero_where_the_filter_leaves_the_image(rng, size):
    response = hessian_response(rng.random((60, 60)).astype(np.float32), size)
    half = size // 2
    for band in (response[:half], response[-half:], response[:, :half], response[:, -half:]):
        np.testing.assert_array_equal(band, 0.0)


def test_response_is_written_to_out(rng):
    image = rng.random((40, 40)).astype(np.float32)
    out = np.full((40, 40), np.nan, np.float32)
    assert hessian_response(image, 9, out) is out
    np.testing.assert_array_equal(out, hessian_response(image, 9))


def test_response_of_a_constant_image_is_zero():
    np.testing.assert_allclose(hessian_response(np.full((50, 50), 0.7, np.float32), 15), 0.0, atol=1e-9)


def test_surf_layer_sizes_follow_bay_et_al():
    assert surf_layer_sizes(0) == [9, 15, 21, 27]
    assert surf_layer_sizes(1) == [15, 27, 39, 51]
    assert surf_layer_sizes(2) == [27, 51, 75, 99]
    assert tuple(AHFD_LAYER_SIZES) == (9, 15, 21, 27)


def _quadratic_stack(x0, y0, s0, peak=1.0, shape=(3, 48, 48)):
    n, h, w = shape
    s, y, x = np.meshgrid(np.arange(n), np.arange(h), np.arange(w), indexing="ij")
    return (peak - 1e-3 * ((x - x0) ** 2 + (y - y0) ** 2 + 4 * (s - s0) ** 2)).astype(np.float32)


def test_find_extrema_interpolates_the_quadratic_vertex():
    stack = _quadratic_stack(20.3, 23.6, 1.2)
    blobs = find_extrema(stack, [9, 15, 21], threshold=0.5)
    assert len(blobs.xy) == 1
    np.testing.assert_allclose(blobs.xy[0], [20.3, 23.6], atol=1e-3)
    assert blobs.scale[0] == pytest.approx(1.2 / 9 * (15 + 0.2 * 6), rel=1e-4)
    assert blobs.response[0] == pytest.approx(1.0, abs=1e-5)


def test_find_extrema_maps_octave_grid_to_full_resolution():
    blobs = find_extrema(_quadratic_stack(20.0, 24.0, 1.0), [9, 15, 21], threshold=0.5, step=2, factor=2.0)
    # grid (i, j) -> full-resolution ((j * step + 0.5) * factor - 0.5)
    np.testing.assert_allclose(blobs.xy[0], [(40 + 0.5) * 2 - 0.5, (48 + 0.5) * 2 - 0.5], atol=1e-3)
    assert blobs.scale[0] == pytest.approx(1.2 / 9 * 15 * 2.0, rel=1e-4)


def test_find_extrema_respects_the_threshold():
    assert len(find_extrema(_quadratic_stack(20, 24, 1, peak=0.4), [9, 15, 21], threshold=0.5).xy) == 0


def test_find_extrema_needs_three_layers():
    blobs = find_extrema(np.ones((2, 40, 40), np.float32), [9, 15], threshold=0.0)
    assert blobs.xy.shape == (0, 2) and blobs.scale.shape == (0,)


def test_empty_blobs_have_typed_shapes():
    empty = Blobs.empty()
    assert empty.xy.shape == (0, 2) and empty.xy.dtype == np.float32
    assert empty.scale.dtype == np.float32 and empty.response.dtype == np.float32
    assert len(Blobs.concat([]).xy) == 0


@pytest.mark.parametrize("detector", [pyramid_hessian, fast_hessian], ids=["pyramid", "fast"])
@pytest.mark.parametrize(("cx", "cy"), [(100.3, 90.7), (111.8, 104.25)])
def test_bright_blob_is_found_at_its_subpixel_centre(gaussian_blob, detector, cx, cy):
    blobs = detector(gaussian_blob(200, cx, cy, 4.0), 4, threshold=1e-4)
    best = np.argmax(blobs.response)
    assert np.hypot(*(blobs.xy[best] - [cx, cy])) < 0.5


@pytest.mark.parametrize("detector", [pyramid_hessian, fast_hessian], ids=["pyramid", "fast"])
def test_dark_blob_is_found_too(gaussian_blob, detector):
    blobs = detector(gaussian_blob(160, 80.4, 70.6, 3.0, amplitude=-0.8, background=0.9), 4, threshold=1e-4)
    best = np.argmax(blobs.response)
    assert np.hypot(*(blobs.xy[best] - [80.4, 70.6])) < 0.5


@pytest.mark.parametrize("detector", [pyramid_hessian, fast_hessian], ids=["pyramid", "fast"])
def test_blob_scale_is_proportional_to_sigma(gaussian_blob, detector):
    scales = []
    for sigma in (3.0, 6.0, 12.0):
        blobs = detector(gaussian_blob(256, 128.2, 127.6, sigma), 4, threshold=1e-4)
        scales.append(blobs.scale[np.argmax(blobs.response)] / sigma)
    # box-filter DoH peaks near 0.7 sigma in SURF's s = 1.2 L / 9 units; the ratio stays constant
    assert all(0.5 < r < 1.0 for r in scales)
    assert max(scales) / min(scales) < 1.25


@pytest.mark.parametrize("detector", [pyramid_hessian, fast_hessian], ids=["pyramid", "fast"])
def test_constant_image_has_no_blobs(detector):
    blobs = detector(np.full((128, 128), 0.5, np.float32), 4, threshold=1e-6)
    assert blobs.xy.shape == (0, 2)


def test_pyramid_stops_when_the_image_is_too_small(rng):
    assert len(pyramid_hessian(rng.random((20, 20)).astype(np.float32), 4, 0.0).xy) == 0
    blobs = pyramid_hessian(rng.random((40, 40)).astype(np.float32), 4, 0.0)  # octave 0 only
    assert len(blobs.xy) > 0 and blobs.scale.max() < 1.2 / 9 * 27 * 1.01


def test_threshold_drops_weak_blobs(gaussian_blob):
    image = gaussian_blob(128, 64.0, 64.0, 4.0, amplitude=0.5)
    strong = pyramid_hessian(image, 3, 1e-4).response.max()
    assert len(pyramid_hessian(image, 3, float(strong) * 1.01).xy) == 0


@pytest.mark.parametrize("size", [9, 27])
@pytest.mark.parametrize("dtype, unit", [(np.uint8, 255.0), (np.uint16, 255.0 * 16)])
def test_integer_response_equals_the_float_response(rng, size, dtype, unit):
    levels = rng.integers(0, int(unit) + 1, (70, 90)).astype(dtype)
    intensity = levels.astype(np.float64) / unit
    integer = hessian_response(levels, size, unit=unit)
    half = size // 2
    for y in range(half + 1, 70 - half - 1, 5):
        for x in range(half + 1, 90 - half - 1, 7):
            assert integer[y, x] == pytest.approx(_brute_force_det(intensity, y, x, size), rel=1e-5, abs=1e-9)
    as_float = hessian_response(intensity.astype(np.float32), size)
    np.testing.assert_allclose(integer, as_float, rtol=0, atol=1e-5 * np.abs(as_float).max())


def test_pyramid_on_8_bit_input_finds_the_blobs_of_its_float_image(rng):
    import cv2

    u8 = cv2.GaussianBlur(rng.integers(0, 256, (160, 200)).astype(np.uint8), (0, 0), 2.0)
    a = pyramid_hessian(u8.astype(np.float32) / np.float32(255), 3, 1e-5)
    b = pyramid_hessian(u8, 3, 1e-5)
    assert abs(len(a.xy) - len(b.xy)) <= max(2, len(a.xy) // 100)
    from scipy.spatial import cKDTree

    d, j = cKDTree(b.xy).query(a.xy)
    close = d < 1e-2
    assert close.mean() > 0.98
    np.testing.assert_allclose(b.response[j[close]], a.response[close], rtol=1e-4)


def test_float32_above_is_the_strict_threshold():
    from ahfd.hessian import _float32_above

    for t in (2e-5, 0.0, 1.0, 0.1, 1e-30):
        above = np.float32(_float32_above(t))
        below = np.nextafter(above, np.float32(-np.inf))
        assert float(above) > t and float(below) <= t


@pytest.mark.parametrize("sigma", [3.0, 6.0, 12.0], ids=["octave0", "octave1", "octave2"])
@pytest.mark.parametrize("dtype", [np.float32, np.uint8])
def test_blob_centre_is_sub_pixel_on_every_octave(gaussian_blob, sigma, dtype):
    # A half-pixel error in mapping octave o back (or no sub-pixel fit) would put it 0.3-2 px off.
    cx, cy = 128.0 + 0.3, 128.0 - 0.2
    image = gaussian_blob(256, cx, cy, sigma, amplitude=0.7, background=0.1)
    if dtype == np.uint8:
        image = np.rint(image * 255).astype(np.uint8)
    blobs = pyramid_hessian(image, 4, threshold=1e-4)
    best = np.argmax(blobs.response)
    assert np.hypot(*(blobs.xy[best] - [cx, cy])) < 0.1

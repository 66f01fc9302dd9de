import numpy as np
import pytest

from ahfd.corners import Corners, detect_corners, subpixel_peaks


def _distance_to_nearest(xy, points):
    return np.linalg.norm(xy[:, None, :] - points[None, :, :], axis=2).min(axis=1)


@pytest.mark.parametrize("method", ["fast", "harris"])
def test_each_polygon_corner_is_found_on_the_finest_level(quadrilateral, method):
    image, truth = quadrilateral
    corners = detect_corners(image, method, levels=3)
    finest = corners.xy[np.isclose(corners.scale, corners.scale.min())]
    assert corners.scale.min() == pytest.approx(2.0)
    assert _distance_to_nearest(truth, finest).max() < 2.0


@pytest.mark.parametrize("method", ["fast", "harris"])
def test_corners_lie_near_polygon_corners_not_on_edges(quadrilateral, method):
    image, truth = quadrilateral
    corners = detect_corners(image, method, levels=3)
    assert len(corners.xy) >= 4
    assert np.all(_distance_to_nearest(corners.xy, truth) < 0.8 * corners.scale + 1.0)


def test_scales_follow_the_pyramid_levels(quadrilateral):
    image, _ = quadrilateral
    corners = detect_corners(image, "harris", levels=3, factor=1.5, base_scale=2.0)
    assert set(np.unique(corners.scale).tolist()) <= {2.0, 3.0, 4.5}


def test_levels_stop_below_16_px(rng):
    image = (rng.random((40, 40)) * 255).astype(np.uint8)
    corners = detect_corners(image, "harris", levels=12, factor=1.5, base_scale=1.0)
    # 40 / 1.5**k >= 16 only for k <= 2
    assert corners.scale.max() <= 1.5**2 + 1e-6


@pytest.mark.parametrize("method", ["fast", "harris"])
def test_responses_are_positive_harris_values(quadrilateral, method):
    corners = detect_corners(quadrilateral[0], method, levels=3)
    assert np.all(corners.response > 0)
    assert corners.xy.dtype == np.float32 and corners.scale.dtype == np.float32


@pytest.mark.parametrize("method", ["fast", "harris", "none"])
def test_constant_image_has_no_corners(method):
    corners = detect_corners(np.full((64, 64), 90, np.uint8), method)
    assert corners.xy.shape == (0, 2) and corners.scale.shape == (0,) and corners.response.shape == (0,)


def test_method_none_gives_no_corners(quadrilateral):
    assert len(detect_corners(quadrilateral[0], "none").xy) == 0


def test_coarse_corners_map_back_to_full_resolution(quadrilateral):
    image, truth = quadrilateral
    big = np.kron(image, np.ones((3, 3), np.uint8))  # 384 px: the same corners, 3x further out
    truth3 = truth * 3 + 1.0  # pixel centres of the 3x3 upsampled blocks
    corners = detect_corners(big, "harris", levels=4, factor=1.5)
    coarse = corners.xy[np.isclose(corners.scale, corners.scale.max())]
    assert len(coarse) >= 4
    # within one coarse pixel (1.5**3 = 3.4 px) plus the blur
    assert _distance_to_nearest(truth3, coarse).max() < 1.5**3 + 1.5


def test_empty_corners_have_typed_shapes():
    empty = Corners.empty()
    assert empty.xy.shape == (0, 2) and empty.xy.dtype == np.float32


def _square(side, x0, y0, width, supersample=16, low=40, high=200):
    """A bright square whose top-left vertex is at (x0, y0) (pixel centres at integers), area-sampled."""
    s = (np.arange(side * supersample) + 0.5) / supersample - 0.5
    inside = (s[None, :] >= x0) & (s[None, :] < x0 + width) & (s[:, None] >= y0) & (s[:, None] < y0 + width)
    cover = inside.reshape(side, supersample, side, supersample).mean(axis=(1, 3))
    return np.rint(low + (high - low) * cover).astype(np.uint8)


def test_subpixel_peak_is_the_vertex_of_a_tilted_quadratic():
    # A response elongated along a diagonal (as a corner's is along its bisector), peak off the grid.
    y, x = np.mgrid[0:32, 0:40].astype(np.float64)
    dx, dy = x - 20.3, y - 14.8
    response = (1.0 - (0.05 * dx**2 + 0.06 * dx * dy + 0.05 * dy**2)).astype(np.float32)
    # Started a pixel or two away, as a FAST pixel beside the Harris maximum is.
    got = subpixel_peaks(response, np.array([14, 13, 16]), np.array([22, 20, 19]))
    np.testing.assert_allclose(got, [[20.3, 14.8]] * 3, atol=1e-3)


def test_subpixel_peak_of_a_flat_response_stays_on_its_pixel():
    got = subpixel_peaks(np.zeros((8, 8), np.float32), np.array([3]), np.array([4]))
    np.testing.assert_allclose(got, [[4.0, 3.0]], atol=1e-6)


@pytest.mark.parametrize(("levels", "factor"), [(4, 1.5), (3, 2.0)])
@pytest.mark.parametrize("base", [(60.0, 60.0), (60.5, 60.25), (61.1, 59.65), (60.8, 60.6)])
def test_corners_follow_a_subpixel_shift_on_every_level(levels, factor, base):
    # The Harris maximum sits inside a corner by a fixed amount per level, so the absolute
    # position is biased; a shift of the image must move the corner by the shift itself.
    def nearest(x0, y0):
        corners = detect_corners(_square(160, x0, y0, 60), "fast", levels, factor)
        found = {}
        for scale in np.unique(corners.scale):
            xy = corners.xy[corners.scale == scale]
            d = np.linalg.norm(xy - [x0, y0], axis=1)
            if d.min() < 2.0 * scale:  # this level found the vertex
                found[float(scale)] = xy[np.argmin(d)] - [x0, y0]
        return found

    ref = nearest(*base)
    assert len(ref) >= 2
    for shift in [(0.3, -0.2), (-0.4, 0.1), (0.25, 0.45)]:
        moved = nearest(base[0] + shift[0], base[1] + shift[1])
        common = sorted(set(ref) & set(moved))
        assert len(common) >= 2
        for scale in common:
            # Within 0.2 level pixels (here at most 0.16; a fit at the FAST pixel: up to 0.42).
            level_pixel = scale / 2.0
            assert np.hypot(*(moved[scale] - ref[scale])) < 0.2 * level_pixel, (scale, shift)

import numpy as np
import pytest

from ahfd.corners import Corners, detect_corners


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
